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
