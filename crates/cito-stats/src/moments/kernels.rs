//! Lane-parallel summation kernels (fixed reduction order, no FMA).
//!
//! Each kernel keeps `LANES` independent partial sums (lane `l` sums the elements with
//! index `≡ l mod LANES` in order, the remainder is added after the lane reduction), so
//! the result is a fixed function of the input. Skipped points are removed with a bit
//! mask (not a branch or a float select), which keeps the loops vectorised; their
//! coordinates only enter products that are then masked to `+0`.

/// Number of independent accumulator lanes in the block kernels.
pub(super) const LANES: usize = 16;

const _: () = assert!(LANES == 16, "reduce() is written for 16 lanes");

/// An element of a weight slice: linear weight (`f64`) or live flag (`bool`).
pub(super) trait Wt: Copy {
    /// Whether the point counts (`w > 0`, or the flag).
    fn live(self) -> bool;
    /// The effective weight `w * scale` (only meaningful when `live`).
    fn value(self, scale: f64) -> f64;
}
impl Wt for f64 {
    #[inline(always)]
    fn live(self) -> bool {
        self > 0.0
    }
    #[inline(always)]
    fn value(self, scale: f64) -> f64 {
        self * scale
    }
}
impl Wt for bool {
    #[inline(always)]
    fn live(self) -> bool {
        self
    }
    #[inline(always)]
    fn value(self, _scale: f64) -> f64 {
        1.0
    }
}

/// `v` if `keep`, else `+0.0` (bitwise, so NaN/inf in `v` are removed too).
#[inline(always)]
pub(super) fn keep(keep: bool, v: f64) -> f64 {
    f64::from_bits(v.to_bits() & 0u64.wrapping_sub(u64::from(keep)))
}

/// Lane reduction in vector-halving order. Kept out of line: inlined, its shape
/// steers the SLP vectoriser to narrow vectors in the loops.
#[inline(never)]
fn reduce(a: &[f64; LANES]) -> f64 {
    const H: usize = LANES / 2;
    let mut t = [0.0; H];
    for l in 0..H {
        t[l] = a[l] + a[l + H];
    }
    let u = [t[0] + t[4], t[1] + t[5], t[2] + t[6], t[3] + t[7]];
    (u[0] + u[2]) + (u[1] + u[3])
}

cito_paths::multiversion! {
    /// `Σ x`.
    pub(super) fn sum(x: &[f64]) -> f64 {
        let mut acc = [0.0; LANES];
        let mut it = x.chunks_exact(LANES);
        for ch in &mut it {
            for l in 0..LANES {
                acc[l] += ch[l];
            }
        }
        let mut s = reduce(&acc);
        for &v in it.remainder() {
            s += v;
        }
        s
    }
}

cito_paths::multiversion! {
    /// `(Σ (x − μ), Σ (x − μ)²)`.
    pub(super) fn dev(x: &[f64], mu: f64) -> (f64, f64) {
        let mut a1 = [0.0; LANES];
        let mut a2 = [0.0; LANES];
        let mut it = x.chunks_exact(LANES);
        for ch in &mut it {
            for l in 0..LANES {
                let d = ch[l] - mu;
                a1[l] += d;
                a2[l] += d * d;
            }
        }
        let (mut s1, mut s2) = (reduce(&a1), reduce(&a2));
        for &v in it.remainder() {
            let d = v - mu;
            s1 += d;
            s2 += d * d;
        }
        (s1, s2)
    }
}

cito_paths::multiversion! {
    /// `Σ (x − μ)`: the first sum of [`dev`], the same bits.
    pub(super) fn dev_sum(x: &[f64], mu: f64) -> f64 {
        let mut a1 = [0.0; LANES];
        let mut it = x.chunks_exact(LANES);
        for ch in &mut it {
            for l in 0..LANES {
                a1[l] += ch[l] - mu;
            }
        }
        let mut s1 = reduce(&a1);
        for &v in it.remainder() {
            s1 += v - mu;
        }
        s1
    }
}

cito_paths::multiversion! {
    /// `Σ (x − μx)(y − μy)`.
    pub(super) fn cross(x: &[f64], mx: f64, y: &[f64], my: f64) -> f64 {
        let y = &y[..x.len()];
        let mut acc = [0.0; LANES];
        let mut ix = x.chunks_exact(LANES);
        let mut iy = y.chunks_exact(LANES);
        for (cx, cy) in (&mut ix).zip(&mut iy) {
            for l in 0..LANES {
                acc[l] += (cx[l] - mx) * (cy[l] - my);
            }
        }
        let mut s = reduce(&acc);
        for (&a, &b) in ix.remainder().iter().zip(iy.remainder()) {
            s += (a - mx) * (b - my);
        }
        s
    }
}

cito_paths::multiversion! {
    /// `(Σ w, Σ w², #live)` of the effective weights.
    pub(super) fn weights<T: Wt>(w: &[T], scale: f64) -> (f64, f64, u64) {
        let mut a1 = [0.0; LANES];
        let mut a2 = [0.0; LANES];
        let mut n = [0u64; LANES];
        let mut it = w.chunks_exact(LANES);
        for ch in &mut it {
            for l in 0..LANES {
                let (live, we) = (ch[l].live(), ch[l].value(scale));
                a1[l] += keep(live, we);
                a2[l] += keep(live, we * we);
                n[l] += u64::from(live);
            }
        }
        let (mut s1, mut s2) = (reduce(&a1), reduce(&a2));
        let mut cnt: u64 = n.iter().sum();
        for &v in it.remainder() {
            let (live, we) = (v.live(), v.value(scale));
            s1 += keep(live, we);
            s2 += keep(live, we * we);
            cnt += u64::from(live);
        }
        (s1, s2, cnt)
    }
}

cito_paths::multiversion! {
    /// `Σ w x` over live points.
    pub(super) fn wsum<T: Wt>(w: &[T], scale: f64, x: &[f64]) -> f64 {
        let x = &x[..w.len()];
        let mut acc = [0.0; LANES];
        let mut iw = w.chunks_exact(LANES);
        let mut ix = x.chunks_exact(LANES);
        for (cw, cx) in (&mut iw).zip(&mut ix) {
            for l in 0..LANES {
                acc[l] += keep(cw[l].live(), cw[l].value(scale) * cx[l]);
            }
        }
        let mut s = reduce(&acc);
        for (&v, &xv) in iw.remainder().iter().zip(ix.remainder()) {
            s += keep(v.live(), v.value(scale) * xv);
        }
        s
    }
}

cito_paths::multiversion! {
    /// `(Σ w (x − μ), Σ w (x − μ)²)` over live points.
    pub(super) fn wdev<T: Wt>(w: &[T], scale: f64, x: &[f64], mu: f64) -> (f64, f64) {
        let x = &x[..w.len()];
        let mut a1 = [0.0; LANES];
        let mut a2 = [0.0; LANES];
        let mut iw = w.chunks_exact(LANES);
        let mut ix = x.chunks_exact(LANES);
        for (cw, cx) in (&mut iw).zip(&mut ix) {
            for l in 0..LANES {
                let live = cw[l].live();
                let d = cx[l] - mu;
                let wd = cw[l].value(scale) * d;
                a1[l] += keep(live, wd);
                a2[l] += keep(live, wd * d);
            }
        }
        let (mut s1, mut s2) = (reduce(&a1), reduce(&a2));
        for (&v, &xv) in iw.remainder().iter().zip(ix.remainder()) {
            let live = v.live();
            let d = xv - mu;
            let wd = v.value(scale) * d;
            s1 += keep(live, wd);
            s2 += keep(live, wd * d);
        }
        (s1, s2)
    }
}

cito_paths::multiversion! {
    /// `Σ w (x − μ)` over live points: the first sum of [`wdev`], the same bits.
    pub(super) fn wdev_sum<T: Wt>(w: &[T], scale: f64, x: &[f64], mu: f64) -> f64 {
        let x = &x[..w.len()];
        let mut a1 = [0.0; LANES];
        let mut iw = w.chunks_exact(LANES);
        let mut ix = x.chunks_exact(LANES);
        for (cw, cx) in (&mut iw).zip(&mut ix) {
            for l in 0..LANES {
                let wd = cw[l].value(scale) * (cx[l] - mu);
                a1[l] += keep(cw[l].live(), wd);
            }
        }
        let mut s1 = reduce(&a1);
        for (&v, &xv) in iw.remainder().iter().zip(ix.remainder()) {
            s1 += keep(v.live(), v.value(scale) * (xv - mu));
        }
        s1
    }
}

cito_paths::multiversion! {
    /// `Σ w (x − μx)(y − μy)` over live points.
    pub(super) fn wcross<T: Wt>(w: &[T], scale: f64, x: &[f64], mx: f64, y: &[f64], my: f64) -> f64 {
        let n = w.len();
        let (x, y) = (&x[..n], &y[..n]);
        let mut acc = [0.0; LANES];
        let mut iw = w.chunks_exact(LANES);
        let mut ix = x.chunks_exact(LANES);
        let mut iy = y.chunks_exact(LANES);
        for ((cw, cx), cy) in (&mut iw).zip(&mut ix).zip(&mut iy) {
            for l in 0..LANES {
                let p = (cw[l].value(scale) * (cx[l] - mx)) * (cy[l] - my);
                acc[l] += keep(cw[l].live(), p);
            }
        }
        let mut s = reduce(&acc);
        for ((&v, &xv), &yv) in iw
            .remainder()
            .iter()
            .zip(ix.remainder())
            .zip(iy.remainder())
        {
            s += keep(v.live(), (v.value(scale) * (xv - mx)) * (yv - my));
        }
        s
    }
}

/// Paths per tile of [`cross_pairs`] (a multiple of [`LANES`]): a tile's factors,
/// `2 m × TILE` values, stay in the L2 cache up to m ≈ 100.
const TILE: usize = 128;

/// Every pair's cross sum of a block, `out[p]` for the pairs `c < e` row by row
/// (`p = 0` is `(0, 1)`): the bits of [`cross`]`(x_c, μ_c, x_e, μ_e)` when `w` is
/// `None` and of [`wcross`]`(w, scale, …)` when it is `Some((w, scale))` (then
/// `n = w.len()`), pair by pair. The block is taken in tiles of [`TILE`] points:
/// each tile's deviations `x − μ` (times the weight on the left) are formed once,
/// not once per pair, and all pairs accumulate from the cached tile. A pair's
/// lanes still add its chunks in order, and each factor is the value the
/// pairwise kernel forms, so only the interleaving of the pairs changes.
pub(super) fn cross_pairs<'a, T: Wt>(
    col: &impl Fn(usize) -> &'a [f64],
    mean: &[f64],
    n: usize,
    w: Option<(&[T], f64)>,
    out: &mut [f64],
) {
    let m = mean.len();
    let full = n - n % LANES;
    let mut acc = vec![[0.0f64; LANES]; m * m.saturating_sub(1) / 2];
    let mut left = vec![0.0; m * TILE];
    let mut right = vec![0.0; if w.is_some() { m * TILE } else { 0 }];
    let mut mask = vec![0u64; TILE];
    for t0 in (0..full).step_by(TILE) {
        let t = TILE.min(full - t0);
        for c in 0..m {
            let x = &col(c)[t0..t0 + t];
            let lc = &mut left[c * t..(c + 1) * t];
            match w {
                None => {
                    for (d, x) in lc.iter_mut().zip(x) {
                        *d = x - mean[c];
                    }
                }
                Some((w, scale)) => {
                    let rc = &mut right[c * t..(c + 1) * t];
                    for (((l, r), x), w) in lc.iter_mut().zip(rc).zip(x).zip(&w[t0..]) {
                        let d = x - mean[c];
                        *r = d;
                        *l = w.value(scale) * d;
                    }
                }
            }
        }
        let right = match w {
            None => &left,
            Some((w, _)) => {
                for (k, w) in mask[..t].iter_mut().zip(&w[t0..]) {
                    *k = 0u64.wrapping_sub(u64::from(w.live()));
                }
                &right
            }
        };
        let mut p = 0;
        for c in 0..m {
            let lc = &left[c * t..(c + 1) * t];
            // Two pairs at a time: eight independent sums, one load of the left factor.
            let mut e = c + 1;
            while e < m {
                let r0 = &right[e * t..(e + 1) * t];
                if e + 1 < m {
                    let r1 = &right[(e + 1) * t..(e + 2) * t];
                    let (a0, a1) = acc[p..p + 2].split_at_mut(1);
                    let (a0, a1) = (&mut a0[0], &mut a1[0]);
                    match w {
                        None => add_products2(a0, a1, lc, r0, r1, None),
                        Some(_) => add_products2(a0, a1, lc, r0, r1, Some(&mask[..t])),
                    }
                    (p, e) = (p + 2, e + 2);
                } else {
                    match w {
                        None => add_products(&mut acc[p], lc, r0),
                        Some(_) => add_masked_products(&mut acc[p], lc, r0, &mask[..t]),
                    }
                    (p, e) = (p + 1, e + 1);
                }
            }
        }
    }
    let mut p = 0;
    for c in 0..m {
        let (xc, mc) = (col(c), mean[c]);
        for e in c + 1..m {
            let (xe, me) = (col(e), mean[e]);
            let mut s = reduce(&acc[p]);
            for i in full..n {
                s += match w {
                    None => (xc[i] - mc) * (xe[i] - me),
                    Some((w, scale)) => keep(
                        w[i].live(),
                        (w[i].value(scale) * (xc[i] - mc)) * (xe[i] - me),
                    ),
                };
            }
            out[p] = s;
            p += 1;
        }
    }
}

/// `acc[l] += a_i b_i` for the indices `i ≡ l mod LANES`, in order.
#[inline(always)]
fn add_products(acc: &mut [f64; LANES], a: &[f64], b: &[f64]) {
    let mut s = *acc;
    for (ca, cb) in a.chunks_exact(LANES).zip(b.chunks_exact(LANES)) {
        for l in 0..LANES {
            s[l] += ca[l] * cb[l];
        }
    }
    *acc = s;
}

/// [`add_products`] (or [`add_masked_products`] with `mask`) for two right factors
/// `b0`, `b1` at once.
#[inline(always)]
fn add_products2(
    acc0: &mut [f64; LANES],
    acc1: &mut [f64; LANES],
    a: &[f64],
    b0: &[f64],
    b1: &[f64],
    mask: Option<&[u64]>,
) {
    let (mut s0, mut s1) = (*acc0, *acc1);
    let chunks = a.chunks_exact(LANES).zip(b0.chunks_exact(LANES));
    for (k, ((ca, c0), c1)) in chunks.zip(b1.chunks_exact(LANES)).enumerate() {
        match mask {
            None => {
                for l in 0..LANES {
                    s0[l] += ca[l] * c0[l];
                    s1[l] += ca[l] * c1[l];
                }
            }
            Some(mask) => {
                let ck = &mask[k * LANES..(k + 1) * LANES];
                for l in 0..LANES {
                    s0[l] += f64::from_bits((ca[l] * c0[l]).to_bits() & ck[l]);
                    s1[l] += f64::from_bits((ca[l] * c1[l]).to_bits() & ck[l]);
                }
            }
        }
    }
    (*acc0, *acc1) = (s0, s1);
}

/// [`add_products`] with each product masked by `mask` (all ones keeps it, zero
/// turns it into `+0`, as [`keep`]).
#[inline(always)]
fn add_masked_products(acc: &mut [f64; LANES], a: &[f64], b: &[f64], mask: &[u64]) {
    let mut s = *acc;
    let chunks = a.chunks_exact(LANES).zip(b.chunks_exact(LANES));
    for ((ca, cb), ck) in chunks.zip(mask.chunks_exact(LANES)) {
        for l in 0..LANES {
            s[l] += f64::from_bits((ca[l] * cb[l]).to_bits() & ck[l]);
        }
    }
    *acc = s;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points with a tail (`n mod LANES ≠ 0`), several tiles, dead points holding NaN.
    fn block(m: usize, n: usize) -> (Vec<Vec<f64>>, Vec<f64>, Vec<bool>) {
        let mut s = 0x853c_49e6_748f_ea9bu64;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let cols: Vec<Vec<f64>> = (0..m)
            .map(|c| (0..n).map(|_| 3.0 * next() - 1.0 + c as f64).collect())
            .collect();
        let w: Vec<f64> = (0..n).map(|_| next()).collect();
        let live: Vec<bool> = (0..n).map(|i| i % 7 != 3).collect();
        (cols, w, live)
    }

    #[test]
    fn cross_pairs_has_the_bits_of_the_pairwise_kernels() {
        for (m, n) in [
            (2, 5),
            (3, 16),
            (9, 1000 + 7),
            (13, 3 * TILE + 2 * LANES + 5),
        ] {
            let (mut cols, w, live) = block(m, n);
            let mean: Vec<f64> = (0..m)
                .map(|c| cols[c].iter().sum::<f64>() / n as f64)
                .collect();
            let pairs = m * (m - 1) / 2;
            let col = |c: usize| &cols[c][..];
            let mut got = vec![0.0; pairs];
            cross_pairs::<bool>(&col, &mean, n, None, &mut got);
            let mut p = 0;
            for c in 0..m {
                for e in c + 1..m {
                    let want = cross(&cols[c], mean[c], &cols[e], mean[e]);
                    assert_eq!(
                        got[p].to_bits(),
                        want.to_bits(),
                        "unit m = {m} n = {n} ({c}, {e})"
                    );
                    p += 1;
                }
            }
            // Weighted, with dead points whose coordinates are NaN.
            let wl: Vec<f64> = w
                .iter()
                .zip(&live)
                .map(|(&w, &l)| if l { w } else { 0.0 })
                .collect();
            for (i, &l) in live.iter().enumerate() {
                if !l {
                    cols[i % m][i] = f64::NAN;
                }
            }
            let col = |c: usize| &cols[c][..];
            cross_pairs(&col, &mean, n, Some((&wl[..], 0.7)), &mut got);
            let mut flags = vec![0.0; pairs];
            cross_pairs(&col, &mean, n, Some((&live[..], 1.0)), &mut flags);
            let mut p = 0;
            for c in 0..m {
                for e in c + 1..m {
                    let want = wcross(&wl, 0.7, &cols[c], mean[c], &cols[e], mean[e]);
                    assert_eq!(
                        got[p].to_bits(),
                        want.to_bits(),
                        "weighted m = {m} ({c}, {e})"
                    );
                    assert!(
                        got[p].is_finite(),
                        "a dead point's NaN leaked into ({c}, {e})"
                    );
                    let want = wcross(&live, 1.0, &cols[c], mean[c], &cols[e], mean[e]);
                    assert_eq!(
                        flags[p].to_bits(),
                        want.to_bits(),
                        "live flags m = {m} ({c}, {e})"
                    );
                    p += 1;
                }
            }
        }
    }
}

#[cfg(test)]
mod width_tests {
    use super::*;
    use cito_paths::simd::force_wide;

    #[test]
    fn kernels_do_not_depend_on_the_vector_width() {
        for n in [5usize, 16, 37, 128, 1000, 4099] {
            let x: Vec<f64> = (0..n)
                .map(|i| ((i * 7919) % 1013) as f64 * 0.37 - 90.0)
                .collect();
            let y: Vec<f64> = (0..n)
                .map(|i| ((i * 104_729) % 997) as f64 * 1e-3 + 0.1)
                .collect();
            // Weights with dead points (0 and a flag false), and their weighted sums.
            let w: Vec<f64> = (0..n)
                .map(|i| {
                    if i % 5 == 3 {
                        0.0
                    } else {
                        0.1 + (i % 11) as f64
                    }
                })
                .collect();
            let live: Vec<bool> = w.iter().map(|&v| v > 0.0).collect();
            let weighted = || {
                let mut v = vec![
                    wsum(&w, 0.7, &x),
                    wdev_sum(&w, 0.7, &x, 1.3),
                    wcross(&w, 0.7, &x, 1.3, &y, 0.2),
                    wsum(&live, 1.0, &x),
                    wcross(&live, 1.0, &x, 1.3, &y, 0.2),
                ];
                let (a, b) = wdev(&w, 0.7, &x, 1.3);
                let (c, d, k) = weights(&w, 0.7);
                let (e, f, l) = weights(&live, 1.0);
                v.extend([a, b, c, d, e, f, k as f64, l as f64]);
                v.iter().map(|v| v.to_bits()).collect::<Vec<u64>>()
            };
            assert!(force_wide(false));
            let a = (
                sum(&x),
                dev(&x, 1.3),
                dev_sum(&x, 1.3),
                cross(&x, 1.3, &y, 0.2),
            );
            let wa = weighted();
            if !force_wide(true) {
                return;
            }
            let b = (
                sum(&x),
                dev(&x, 1.3),
                dev_sum(&x, 1.3),
                cross(&x, 1.3, &y, 0.2),
            );
            assert_eq!(weighted(), wa, "weighted kernels n={n}");
            assert_eq!(a.0.to_bits(), b.0.to_bits(), "sum n={n}");
            assert_eq!(a.1.0.to_bits(), b.1.0.to_bits(), "dev.0 n={n}");
            assert_eq!(a.1.1.to_bits(), b.1.1.to_bits(), "dev.1 n={n}");
            assert_eq!(a.2.to_bits(), b.2.to_bits(), "dev_sum n={n}");
            assert_eq!(a.3.to_bits(), b.3.to_bits(), "cross n={n}");
        }
    }
}
