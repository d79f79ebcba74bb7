//! Small dense kernels for the closed-loop sampler's per-path Riccati update.
//!
//! Row-major `f64` slices, no allocation: the caller owns the scratch. They are the
//! fast twins of the faer code in `cito-moments` (a faer call costs ~40 ns and a small
//! faer update ~250 ns here, more than the whole 2-D path-step); the closed-loop tests
//! compare the two. With dimensions known at compile time ([`Fixed`]) every loop
//! below has a constant trip count and unrolls.

use wide::f64x4;

/// The dimensions of a kernel call: state `m`, residual `n`, control `p`.
pub trait Dims: Copy + Send + Sync {
    /// State dimension.
    fn m(&self) -> usize;
    /// Residual dimension.
    fn n(&self) -> usize;
    /// Control dimension.
    fn p(&self) -> usize;
}

/// Dimensions fixed at compile time.
#[derive(Debug, Clone, Copy)]
pub struct Fixed<const M: usize, const N: usize, const P: usize>;

impl<const M: usize, const N: usize, const P: usize> Dims for Fixed<M, N, P> {
    #[inline(always)]
    fn m(&self) -> usize {
        M
    }
    #[inline(always)]
    fn n(&self) -> usize {
        N
    }
    #[inline(always)]
    fn p(&self) -> usize {
        P
    }
}

/// Dimensions known at run time.
#[derive(Debug, Clone, Copy)]
pub struct Dynamic {
    /// State dimension.
    pub m: usize,
    /// Residual dimension.
    pub n: usize,
    /// Control dimension.
    pub p: usize,
}

impl Dims for Dynamic {
    fn m(&self) -> usize {
        self.m
    }
    fn n(&self) -> usize {
        self.n
    }
    fn p(&self) -> usize {
        self.p
    }
}

/// `c = a b` with `a` `r × s`, `b` `s × t`.
#[inline(always)]
pub fn mul(a: &[f64], b: &[f64], c: &mut [f64], r: usize, s: usize, t: usize) {
    for i in 0..r {
        for j in 0..t {
            let mut acc = 0.0;
            for k in 0..s {
                acc += a[i * s + k] * b[k * t + j];
            }
            c[i * t + j] = acc;
        }
    }
}

/// `c = a bᵀ` with `a` `r × s`, `b` `t × s`.
#[inline(always)]
pub fn mul_t(a: &[f64], b: &[f64], c: &mut [f64], r: usize, s: usize, t: usize) {
    for i in 0..r {
        for j in 0..t {
            let mut acc = 0.0;
            for k in 0..s {
                acc += a[i * s + k] * b[j * s + k];
            }
            c[i * t + j] = acc;
        }
    }
}

/// In-place lower Cholesky factor (one home: `cito_model::dense`).
pub use cito_model::dense::cholesky_in_place;

/// Solves `(L Lᵀ) X = B` in place for `B` `n × t` (`L` from [`cholesky_in_place`]).
#[inline(always)]
pub fn cholesky_solve(l: &[f64], b: &mut [f64], n: usize, t: usize) {
    for col in 0..t {
        for i in 0..n {
            let mut s = b[i * t + col];
            for k in 0..i {
                s -= l[i * n + k] * b[k * t + col];
            }
            b[i * t + col] = s / l[i * n + i];
        }
        for i in (0..n).rev() {
            let mut s = b[i * t + col];
            for k in (i + 1)..n {
                s -= l[k * n + i] * b[k * t + col];
            }
            b[i * t + col] = s / l[i * n + i];
        }
    }
}

/// The first `K` columns of length `stride` of a structure-of-arrays buffer
/// (`buf[c * stride + i]`).
#[inline(always)]
pub fn split_cols<const K: usize>(buf: &[f64], stride: usize) -> [&[f64]; K] {
    std::array::from_fn(|c| &buf[c * stride..(c + 1) * stride])
}

/// The first `K` columns of length `stride` of a structure-of-arrays buffer, mutable.
#[inline(always)]
pub fn split_cols_mut<const K: usize>(buf: &mut [f64], stride: usize) -> [&mut [f64]; K] {
    let mut rest = &mut buf[..K * stride];
    std::array::from_fn(|_| {
        let (col, tail) = std::mem::take(&mut rest).split_at_mut(stride);
        rest = tail;
        col
    })
}

/// Index of `(i, j)`, `i ≤ j`, in the packed upper triangle of an `m × m` matrix.
#[inline(always)]
pub fn packed_index(i: usize, j: usize, m: usize) -> usize {
    debug_assert!(i <= j);
    i * m - i * (i + 1) / 2 + j
}

/// Inclusive prefix sums `cum[i] = w[0] + … + w[i]` of non-negative `w`; returns
/// the total (0 for an empty slice). The sums are taken four at a time: the partial
/// sums within a group do not depend on the running total, so the serial dependency
/// is one addition per four entries. The result is non-decreasing, and a zero entry
/// repeats the previous sum exactly.
pub fn inclusive_prefix(w: &[f64], cum: &mut [f64]) -> f64 {
    let n = w.len();
    let cum = &mut cum[..n];
    let mut s = 0.0;
    let mut wc = w.chunks_exact(4);
    let mut cc = cum.chunks_exact_mut(4);
    for (w, c) in (&mut wc).zip(&mut cc) {
        let p1 = w[0] + w[1];
        let p2 = p1 + w[2];
        let p3 = p2 + w[3];
        c[0] = s + w[0];
        c[1] = s + p1;
        c[2] = s + p2;
        c[3] = s + p3;
        s = c[3];
    }
    for (w, c) in wc.remainder().iter().zip(cc.into_remainder()) {
        s += w;
        *c = s;
    }
    s
}

/// `eˣ` for `x ≤ 0`, branch-free (one home: `cito_stats::logscale`; the degree-12
/// variant, which the weighted sampler's weights have always used).
pub use cito_stats::exp_nonpos_deg12 as exp_nonpos;

cito_paths::multiversion! {
    /// The linear weights `w[i] = exp(log_w[i] − lmax)` ([`exp_nonpos`]), compiled
    /// for both vector widths (`cito_paths::simd`): the map is the weighted
    /// sampler's widest loop after the normals.
    pub fn linear_weights(log_w: &[f64], lmax: f64, w: &mut [f64]) {
        let w = &mut w[..log_w.len()];
        for (w, lw) in w.iter_mut().zip(log_w) {
            *w = exp_nonpos(lw - lmax);
        }
    }
}

/// Independent accumulator lanes of the weight reductions below (they vectorise and
/// keep a fixed summation order).
const LANES: usize = 8;

const NEG_INF: f64x4 = f64x4::splat(f64::NEG_INFINITY);

/// The lane-wise running maximum and the count of `−∞` entries of the reductions
/// below: [`LANES`] accumulator lanes as two 4-wide vectors, lane `l` taking the
/// entries `≡ l (mod LANES)` with `if x > max { x } else { max }` (a NaN never
/// replaces the maximum), the lanes folded with `f64::max` in lane order at the end.
/// The same values as the plain loop over lane arrays, which LLVM left scalar with a
/// branch per entry (the `u64::from(bool)` count and the `is_finite` select stopped
/// its vectoriser): written with `wide` vectors, the reductions are vector code.
#[derive(Debug, Clone, Copy)]
struct MaxDead {
    max: [f64x4; 2],
    dead: u64,
}

impl MaxDead {
    fn new() -> Self {
        MaxDead {
            max: [NEG_INF; 2],
            dead: 0,
        }
    }

    /// Takes the entries `4 h .. 4 h + 4` of a chunk of [`LANES`].
    #[inline(always)]
    fn push(&mut self, h: usize, x: f64x4) {
        self.max[h] = x.simd_gt(self.max[h]).select(x, self.max[h]);
        self.dead += u64::from(x.simd_eq(NEG_INF).to_bitmask().count_ones());
    }

    /// The maximum of the lanes, folded in lane order.
    fn lanes_max(&self) -> f64 {
        let (a, b) = (self.max[0].to_array(), self.max[1].to_array());
        a.iter()
            .chain(&b)
            .fold(f64::NEG_INFINITY, |acc, &v| acc.max(v))
    }
}

/// Four entries of a slice as a vector.
#[inline(always)]
fn load4(s: &[f64]) -> f64x4 {
    f64x4::from([s[0], s[1], s[2], s[3]])
}

/// `log_w −= V Δt` (`−∞` where `V` is `+∞`, outside the domain, or NaN, a non-finite
/// state), and the largest new log-weight with the count of `−∞` ones, in one pass
/// (lane-wise vector code, see `MaxDead`).
pub fn reweight_max(log_w: &mut [f64], v: &[f64], dt: f64) -> (f64, u64) {
    let v = &v[..log_w.len()];
    let vdt = f64x4::splat(dt);
    let mut acc = MaxDead::new();
    let mut lc = log_w.chunks_exact_mut(LANES);
    let mut vc = v.chunks_exact(LANES);
    for (lw, v) in (&mut lc).zip(&mut vc) {
        for h in 0..2 {
            let (lw, v) = (&mut lw[4 * h..4 * h + 4], load4(&v[4 * h..]));
            // `lw − V Δt` (the product, then the difference: the scalar operations).
            let x = v.is_finite().select(load4(lw) - v * vdt, NEG_INF);
            lw.copy_from_slice(&x.to_array());
            acc.push(h, x);
        }
    }
    let mut lmax = acc.lanes_max();
    let mut killed = acc.dead;
    for (lw, v) in lc.into_remainder().iter_mut().zip(vc.remainder()) {
        *lw = if v.is_finite() {
            *lw - v * dt
        } else {
            f64::NEG_INFINITY
        };
        lmax = lmax.max(*lw);
        killed += u64::from(*lw == f64::NEG_INFINITY);
    }
    (lmax, killed)
}

/// The largest log-weight and the count of `−∞` ones (lane-wise vector code, see
/// `MaxDead`).
pub fn max_and_dead(log_w: &[f64]) -> (f64, u64) {
    let mut acc = MaxDead::new();
    let mut chunks = log_w.chunks_exact(LANES);
    for ch in &mut chunks {
        for h in 0..2 {
            acc.push(h, load4(&ch[4 * h..]));
        }
    }
    let mut lmax = acc.lanes_max();
    let mut killed = acc.dead;
    for &lw in chunks.remainder() {
        lmax = lmax.max(lw);
        killed += u64::from(lw == f64::NEG_INFINITY);
    }
    (lmax, killed)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The plain lane-array loops the vector reductions replace (the code before
    /// them), as the reference of their bits.
    fn reweight_max_plain(log_w: &mut [f64], v: &[f64], dt: f64) -> (f64, u64) {
        let mut max = [f64::NEG_INFINITY; LANES];
        let mut dead = [0u64; LANES];
        let n = log_w.len() / LANES * LANES;
        for i in 0..n {
            let l = i % LANES;
            let x = if v[i].is_finite() {
                log_w[i] - v[i] * dt
            } else {
                f64::NEG_INFINITY
            };
            log_w[i] = x;
            max[l] = if x > max[l] { x } else { max[l] };
            dead[l] += u64::from(x == f64::NEG_INFINITY);
        }
        let mut lmax = max.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b));
        let mut killed: u64 = dead.iter().sum();
        for i in n..log_w.len() {
            log_w[i] = if v[i].is_finite() {
                log_w[i] - v[i] * dt
            } else {
                f64::NEG_INFINITY
            };
            lmax = lmax.max(log_w[i]);
            killed += u64::from(log_w[i] == f64::NEG_INFINITY);
        }
        (lmax, killed)
    }

    /// The vector reductions give the plain loops' bits: log-weights and potentials
    /// with ±∞, NaN, signed zeros and ordinary values mixed, every length 0..40 (full
    /// chunks and remainders), several `Δt`.
    #[test]
    fn vector_reductions_equal_the_plain_loops() {
        let special = [
            0.0,
            -0.0,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            1.5,
            -2.25,
            1e300,
            -1e300,
            5e-324,
        ];
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let value = |r: u64| {
            if r.is_multiple_of(3) {
                special[(r / 3) as usize % special.len()]
            } else {
                ((r >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 40.0
            }
        };
        for len in 0..40 {
            for trial in 0..25 {
                let lw: Vec<f64> = (0..len).map(|_| value(next())).collect();
                let v: Vec<f64> = (0..len).map(|_| value(next())).collect();
                let dt = [0.01, 1.0, 3.5][trial % 3];
                let (mut a, mut b) = (lw.clone(), lw.clone());
                let (ma, ka) = reweight_max(&mut a, &v, dt);
                let (mb, kb) = reweight_max_plain(&mut b, &v, dt);
                assert_eq!((ma.to_bits(), ka), (mb.to_bits(), kb), "len {len}");
                let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&a), bits(&b), "len {len}");
                // `max_and_dead` of the new log-weights: the plain loop's fold.
                let (mc, kc) = max_and_dead(&a);
                let mut max = [f64::NEG_INFINITY; LANES];
                let n = len / LANES * LANES;
                for i in 0..n {
                    let l = i % LANES;
                    max[l] = if a[i] > max[l] { a[i] } else { max[l] };
                }
                let mut want = max.iter().fold(f64::NEG_INFINITY, |x, &y| x.max(y));
                for &x in &a[n..] {
                    want = want.max(x);
                }
                let dead = a.iter().filter(|&&x| x == f64::NEG_INFINITY).count() as u64;
                assert_eq!((mc.to_bits(), kc), (want.to_bits(), dead), "len {len}");
            }
        }
    }

    #[test]
    fn inclusive_prefix_sums() {
        let w = [0.5, 0.0, 0.25, 1.0, 0.0, 0.0, 2.0];
        let mut c = [0.0; 7];
        assert_eq!(inclusive_prefix(&w, &mut c), 3.75);
        assert_eq!(c, [0.5, 0.5, 0.75, 1.75, 1.75, 1.75, 3.75]);
        assert_eq!(inclusive_prefix(&[], &mut []), 0.0);
    }

    /// The map of the weighted sampler's linear weights gives the bits of
    /// [`exp_nonpos`] point by point at both vector widths (the wide one where the CPU
    /// has it), for lengths with every remainder, `−∞` and NaN log-weights included;
    /// the twin, another maximum, changes them.
    #[test]
    fn linear_weights_are_exp_nonpos_at_both_widths() {
        for n in [1usize, 7, 8, 9, 31, 1000, 4097] {
            let lw: Vec<f64> = (0..n)
                .map(|i| match i % 13 {
                    5 => f64::NEG_INFINITY,
                    9 => f64::NAN,
                    k => -((i * 7919 % 1009) as f64) * 0.37 - k as f64 * 40.0,
                })
                .collect();
            let want: Vec<u64> = lw.iter().map(|v| exp_nonpos(v - 0.5).to_bits()).collect();
            for wide in [false, true] {
                if !cito_paths::simd::force_wide(wide) {
                    continue;
                }
                let mut w = vec![f64::NAN; n];
                linear_weights(&lw, 0.5, &mut w);
                let got: Vec<u64> = w.iter().map(|v| v.to_bits()).collect();
                assert_eq!(got, want, "n = {n}, wide = {wide}");
                linear_weights(&lw, 0.75, &mut w);
                assert_ne!(w.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), want);
            }
        }
    }

    #[test]
    fn exp_nonpos_matches_libm() {
        assert_eq!(exp_nonpos(0.0), 1.0);
        assert_eq!(exp_nonpos(-0.0), 1.0);
        assert_eq!(exp_nonpos(f64::NEG_INFINITY), 0.0);
        assert_eq!(exp_nonpos(f64::NAN), 0.0);
        assert_eq!(exp_nonpos(-746.0), 0.0);
        let mut worst = 0.0f64;
        for i in 0..=200_000 {
            let x = -708.0 * (i as f64 / 200_000.0).powi(2);
            let (a, b) = (exp_nonpos(x), x.exp());
            worst = worst.max(((a - b) / b).abs() / f64::EPSILON);
        }
        assert!(worst <= 4.0, "worst error {worst} ulp");
        for i in 0..=1000 {
            let x = -708.0 - 37.0 * (i as f64 / 1000.0);
            let (a, b) = (exp_nonpos(x), x.exp());
            assert!(
                (a - b).abs() <= 4.0 * 4.9e-324 + 4.0 * f64::EPSILON * b,
                "{x}"
            );
        }
    }

    #[test]
    fn cholesky_solve_inverts() {
        let a = [4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0];
        let mut l = a;
        assert!(cholesky_in_place(&mut l, 3));
        let mut b = [1.0, 0.0, 0.0, 1.0, 2.0, -1.0];
        let b0 = b;
        cholesky_solve(&l, &mut b, 3, 2);
        let mut back = [0.0; 6];
        mul(&a, &b, &mut back, 3, 3, 2);
        for (x, y) in back.iter().zip(&b0) {
            assert!((x - y).abs() < 1e-14);
        }
        let mut bad = [1.0, 2.0, 2.0, 1.0];
        assert!(!cholesky_in_place(&mut bad, 2));
        assert_eq!(packed_index(0, 0, 3), 0);
        assert_eq!(packed_index(1, 1, 3), 3);
        assert_eq!(packed_index(2, 2, 3), 5);
    }
}
