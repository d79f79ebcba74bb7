//! Every block override of the built-ins (`Drift::eval_block`, `euler_block`,
//! `eval_jacobian_block`; `Potential::value_block`, `gradient_block`,
//! `linearize_block`; `Measurement::eval_block` through the observation) gives the
//! same bits as the trait's per-path default, on random inputs (a fixed-seed
//! xorshift generator, `n = 7` paths, several times and steps).
//!
//! The default is reached through [`PerPath`], a wrapper that forwards only the
//! scalar methods, so its block methods are the trait's defaults.

use cito_model::drift::{Affine, LimitCycle};
use cito_model::potential::{
    DoubleWell, LinearMeasurement, LogBarrier, Observation, QuadraticTarget, RangeBearing, Ranges,
    Target,
};
use cito_model::traits::LinearizationMut;
use cito_model::{At, Drift, Potential};

/// Paths per block (more than one, not a multiple of a SIMD width).
const N: usize = 7;

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform on `(lo, hi)`.
    fn in_range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
    fn vec(&mut self, len: usize, lo: f64, hi: f64) -> Vec<f64> {
        (0..len).map(|_| self.in_range(lo, hi)).collect()
    }
    /// A symmetric positive-definite `n × n` matrix `L Lᵀ + I/2`.
    fn spd(&mut self, n: usize) -> Vec<f64> {
        let l = self.vec(n * n, -1.0, 1.0);
        let mut a = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                a[i * n + j] = (0..n).map(|k| l[i * n + k] * l[j * n + k]).sum::<f64>();
            }
            a[i * n + i] += 0.5;
        }
        a
    }
}

/// The scalar methods of `T` only: its block methods are the trait defaults.
struct PerPath<'a, T>(&'a T);

impl<D: Drift> Drift for PerPath<'_, D> {
    fn dim(&self) -> usize {
        self.0.dim()
    }
    fn eval(&self, t: f64, x: &[f64], out: &mut [f64]) {
        self.0.eval(t, x, out)
    }
    fn jacobian(&self, t: f64, x: &[f64], out: &mut [f64]) {
        self.0.jacobian(t, x, out)
    }
}

impl<P: Potential> Potential for PerPath<'_, P> {
    fn residual_dim(&self) -> usize {
        self.0.residual_dim()
    }
    fn residual(&self, at: At, x: &[f64], l: &mut [f64]) {
        self.0.residual(at, x, l)
    }
    fn residual_jacobian(&self, at: At, x: &[f64], out: &mut [f64]) {
        self.0.residual_jacobian(at, x, out)
    }
    fn residual_curvature(&self, at: At, x: &[f64], g: &[f64], out: &mut [f64]) {
        self.0.residual_curvature(at, x, g, out)
    }
    fn value(&self, at: At, l: &[f64]) -> f64 {
        self.0.value(at, l)
    }
    fn gradient(&self, at: At, l: &[f64], out: &mut [f64]) {
        self.0.gradient(at, l, out)
    }
    fn hessian(&self, at: At, l: &[f64], out: &mut [f64]) {
        self.0.hessian(at, l, out)
    }
}

fn assert_bits(what: &str, got: &[f64], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        assert_eq!(
            g.to_bits(),
            w.to_bits(),
            "{what}[{k}]: override {g:e}, per-path default {w:e}"
        );
    }
}

/// Each drift block method against the default, at several times.
fn check_drift(name: &str, d: &impl Drift, rng: &mut Rng, lo: f64, hi: f64) {
    let m = d.dim();
    let per = PerPath(d);
    for trial in 0..20 {
        let t = rng.in_range(-5.0, 50.0);
        let xs = rng.vec(m * N, lo, hi);

        let (mut a, mut b) = (vec![0.0; m * N], vec![0.0; m * N]);
        d.eval_block(t, &xs, N, &mut a);
        per.eval_block(t, &xs, N, &mut b);
        assert_bits(&format!("{name} eval_block trial {trial}"), &a, &b);

        let (mut fa, mut ja) = (vec![0.0; m * N], vec![0.0; m * m * N]);
        let (mut fb, mut jb) = (vec![0.0; m * N], vec![0.0; m * m * N]);
        d.eval_jacobian_block(t, &xs, N, &mut fa, &mut ja);
        per.eval_jacobian_block(t, &xs, N, &mut fb, &mut jb);
        assert_bits(
            &format!("{name} eval_jacobian_block f trial {trial}"),
            &fa,
            &fb,
        );
        assert_bits(
            &format!("{name} eval_jacobian_block J trial {trial}"),
            &ja,
            &jb,
        );

        // A lower-triangular B with some zero entries below the diagonal (the
        // default skips B_cj = 0).
        let mut bm = vec![0.0; m * m];
        for i in 0..m {
            for j in 0..=i {
                if (i + j + trial) % 3 != 0 || i == j {
                    bm[i * m + j] = rng.in_range(-0.3, 0.3);
                }
            }
        }
        let eps = rng.vec(m * N, -3.0, 3.0);
        let dt = rng.in_range(0.01, 2.0);
        let (mut xa, mut xb) = (xs.clone(), xs.clone());
        let (mut sa, mut sb) = (vec![0.0; m * N], vec![0.0; m * N]);
        let oka = d.euler_block(t, dt, &bm, &eps, &mut xa, N, &mut sa);
        let okb = per.euler_block(t, dt, &bm, &eps, &mut xb, N, &mut sb);
        assert_eq!(oka, okb, "{name} euler_block finite flag trial {trial}");
        assert_bits(&format!("{name} euler_block trial {trial}"), &xa, &xb);
    }
    // One path starts huge, NaN or infinite: the finite flag is the default's (false
    // for NaN and ∞; for 1e160 wherever the drift overflows), and the other paths'
    // new states are its bits.
    let bad_path = N / 2;
    for bad in [1e160, f64::NAN, f64::INFINITY] {
        let mut xs = rng.vec(m * N, lo, hi);
        xs[bad_path] = bad;
        let bm: Vec<f64> = (0..m * m)
            .map(|k| if k % (m + 1) == 0 { 0.1 } else { 0.0 })
            .collect();
        let eps = rng.vec(m * N, -3.0, 3.0);
        let (mut xa, mut xb) = (xs.clone(), xs.clone());
        let (mut sa, mut sb) = (vec![0.0; m * N], vec![0.0; m * N]);
        let oka = d.euler_block(1.0, 0.5, &bm, &eps, &mut xa, N, &mut sa);
        let okb = per.euler_block(1.0, 0.5, &bm, &eps, &mut xb, N, &mut sb);
        assert_eq!(oka, okb, "{name} euler_block finite flag, x = {bad:e}");
        assert!(
            bad.is_finite() || !okb,
            "{name}: a path at {bad:e} is not finite"
        );
        let others = |x: &[f64]| -> Vec<f64> {
            (0..m * N)
                .filter(|k| k % N != bad_path)
                .map(|k| x[k])
                .collect()
        };
        assert_bits(
            &format!("{name} euler_block beside a path at {bad:e}"),
            &others(&xa),
            &others(&xb),
        );
    }
}

#[test]
fn drift_block_overrides_equal_the_per_path_defaults() {
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    check_drift(
        "limit-cycle (paper)",
        &LimitCycle::paper(),
        &mut rng,
        -3.0,
        3.0,
    );
    let lc = LimitCycle {
        rate: 0.3,
        forcing: -0.7,
        frequency: 2.5,
    };
    check_drift("limit-cycle", &lc, &mut rng, -3.0, 3.0);
    for m in [1, 2, 3, 5] {
        let a = rng.vec(m * m, -1.0, 1.0);
        let b = rng.vec(m, -1.0, 1.0);
        let affine = Affine::new(a, b).unwrap();
        check_drift(&format!("affine m = {m}"), &affine, &mut rng, -10.0, 10.0);
    }
    // Overflow to ±∞: the finite flag and the bits of the non-finite results agree.
    let huge = Affine::new(vec![1e308, 0.0, 0.0, 1e308], vec![0.0, 0.0]).unwrap();
    check_drift("affine overflowing", &huge, &mut rng, 1.0, 10.0);
}

/// The potential's block methods against the default at `m`, steps `0..steps`.
fn check_potential(name: &str, p: &impl Potential, m: usize, steps: usize, rng: &mut Rng) {
    check_potential_in(name, p, m, steps, rng, -3.0, 3.0);
}

fn check_potential_in(
    name: &str,
    p: &impl Potential,
    m: usize,
    steps: usize,
    rng: &mut Rng,
    lo: f64,
    hi: f64,
) {
    let r = p.residual_dim();
    let per = PerPath(p);
    for trial in 0..20 {
        let at = At {
            step: trial % steps,
            t: rng.in_range(-5.0, 50.0),
        };
        let mut xs = rng.vec(m * N, lo, hi);
        if trial == 0 {
            // Signed zeros: the log barrier's edge, products with zero.
            for (k, x) in xs.iter_mut().enumerate() {
                *x = if k % 2 == 0 { 0.0 } else { -0.0 };
            }
        }
        let what = |s: &str| format!("{name} {s} trial {trial} step {}", at.step);

        let (mut va, mut vb) = (vec![0.0; N], vec![0.0; N]);
        p.value_block(at, m, &xs, N, &mut va);
        per.value_block(at, m, &xs, N, &mut vb);
        assert_bits(&what("value_block"), &va, &vb);

        // gradient_block: `l` always, `V` where `l` is finite, `∇V` where `V` is; and
        // the default itself against the scalar methods.
        let (mut la, mut vga, mut ga) = (vec![0.0; r * N], vec![0.0; N], vec![0.0; r * N]);
        let (mut lb, mut vgb, mut gb) = (vec![0.0; r * N], vec![0.0; N], vec![0.0; r * N]);
        p.gradient_block(at, m, &xs, N, &mut la, &mut vga, &mut ga);
        per.gradient_block(at, m, &xs, N, &mut lb, &mut vgb, &mut gb);
        assert_bits(&what("gradient_block l"), &la, &lb);
        for i in 0..N {
            let x: Vec<f64> = (0..m).map(|c| xs[c * N + i]).collect();
            let mut l = vec![0.0; r];
            p.residual(at, &x, &mut l);
            let l_b: Vec<f64> = (0..r).map(|j| lb[j * N + i]).collect();
            assert_bits(
                &what(&format!("gradient_block default l path {i}")),
                &l_b,
                &l,
            );
            if !l.iter().all(|v| v.is_finite()) {
                continue;
            }
            let v = p.value(at, &l);
            assert_bits(
                &what(&format!("gradient_block V path {i}")),
                &[vga[i]],
                &[v],
            );
            assert_bits(
                &what(&format!("gradient_block default V path {i}")),
                &[vgb[i]],
                &[v],
            );
            if v.is_finite() {
                let mut g = vec![0.0; r];
                p.gradient(at, &l, &mut g);
                let at_i = |s: &[f64]| (0..r).map(|j| s[j * N + i]).collect::<Vec<_>>();
                assert_bits(&what(&format!("gradient_block g path {i}")), &at_i(&ga), &g);
                assert_bits(
                    &what(&format!("gradient_block default g path {i}")),
                    &at_i(&gb),
                    &g,
                );
            }
        }

        let bufs = |_: ()| {
            (
                vec![0.0; r * N],
                vec![0.0; r * m * N],
                vec![0.0; N],
                vec![0.0; r * N],
                vec![0.0; r * r * N],
            )
        };
        let (mut la, mut dla, mut vla, mut ga, mut wa) = bufs(());
        let (mut lb, mut dlb, mut vlb, mut gb, mut wb) = bufs(());
        p.linearize_block(
            at,
            m,
            &xs,
            N,
            LinearizationMut {
                l: &mut la,
                dl: &mut dla,
                v: &mut vla,
                g: &mut ga,
                w: &mut wa,
            },
        );
        per.linearize_block(
            at,
            m,
            &xs,
            N,
            LinearizationMut {
                l: &mut lb,
                dl: &mut dlb,
                v: &mut vlb,
                g: &mut gb,
                w: &mut wb,
            },
        );
        // `l` always; where `l` is finite `V`; where `V` is finite the derivatives
        // (elsewhere the trait leaves them unspecified).
        assert_bits(&what("linearize_block l"), &la, &lb);
        for i in 0..N {
            let l_finite = (0..r).all(|j| lb[j * N + i].is_finite());
            if !l_finite {
                continue;
            }
            let at_i = |v: &[f64], len: usize| (0..len).map(|k| v[k * N + i]).collect::<Vec<_>>();
            assert_bits(
                &what(&format!("linearize_block V path {i}")),
                &[vla[i]],
                &[vlb[i]],
            );
            if vlb[i].is_finite() {
                assert_bits(
                    &what(&format!("linearize_block dl path {i}")),
                    &at_i(&dla, r * m),
                    &at_i(&dlb, r * m),
                );
                assert_bits(
                    &what(&format!("linearize_block g path {i}")),
                    &at_i(&ga, r),
                    &at_i(&gb, r),
                );
                assert_bits(
                    &what(&format!("linearize_block w path {i}")),
                    &at_i(&wa, r * r),
                    &at_i(&wb, r * r),
                );
            }
        }

        // The lean form, into buffers of NaN: the same shape and the same `l`, `V`,
        // `∇V` as the full one, `∂l/∂x` unless the shape says identity, `∇²V` at the
        // first point (and at all unless the shape says constant).
        let nan = |len: usize| vec![f64::NAN; len];
        let (mut lc, mut dlc, mut vlc, mut gc, mut wc) = (
            nan(r * N),
            nan(r * m * N),
            nan(N),
            nan(r * N),
            nan(r * r * N),
        );
        let full = p.linearize_block(
            at,
            m,
            &xs,
            N,
            LinearizationMut {
                l: &mut la,
                dl: &mut dla,
                v: &mut vla,
                g: &mut ga,
                w: &mut wa,
            },
        );
        let lean = p.linearize_block_lean(
            at,
            m,
            &xs,
            N,
            LinearizationMut {
                l: &mut lc,
                dl: &mut dlc,
                v: &mut vlc,
                g: &mut gc,
                w: &mut wc,
            },
        );
        assert_eq!(lean, full, "{}", what("linearize_block_lean shape"));
        assert_bits(&what("linearize_block_lean l"), &lc, &la);
        for i in 0..N {
            if !(0..r).all(|j| la[j * N + i].is_finite()) {
                continue;
            }
            let at_i = |v: &[f64], len: usize| (0..len).map(|k| v[k * N + i]).collect::<Vec<_>>();
            assert_bits(&what("linearize_block_lean V"), &[vlc[i]], &[vla[i]]);
            if !vla[i].is_finite() {
                continue;
            }
            assert_bits(
                &what("linearize_block_lean g"),
                &at_i(&gc, r),
                &at_i(&ga, r),
            );
            if !full.identity_jacobian {
                let (c, a) = (at_i(&dlc, r * m), at_i(&dla, r * m));
                assert_bits(&what("linearize_block_lean dl"), &c, &a);
            }
            if i == 0 || !full.constant_hessian {
                let (c, a) = (at_i(&wc, r * r), at_i(&wa, r * r));
                assert_bits(&what("linearize_block_lean w"), &c, &a);
            }
        }
    }
}

fn tanh_target(rng: &mut Rng, m: usize) -> Target {
    Target::Tanh {
        scale: rng.vec(m, -1.0, 1.0),
        rate: rng.in_range(0.01, 0.5),
        center: rng.in_range(0.0, 20.0),
    }
}

#[test]
fn potential_block_overrides_equal_the_per_path_defaults() {
    let mut rng = Rng(0x2545_f491_4f6c_dd1d);
    for m in [1, 2, 3, 5] {
        let d = Target::Constant(rng.vec(m, -1.0, 1.0));
        let w = rng.spd(m);
        let p = QuadraticTarget::new(d, w).unwrap();
        check_potential(
            &format!("quadratic-target const m = {m}"),
            &p,
            m,
            1,
            &mut rng,
        );
        let d = tanh_target(&mut rng, m);
        let w = rng.spd(m);
        let p = QuadraticTarget::new(d, w).unwrap();
        check_potential(
            &format!("quadratic-target tanh m = {m}"),
            &p,
            m,
            1,
            &mut rng,
        );

        let d = Target::Constant(rng.vec(m, -1.0, 1.0));
        let w = rng.spd(m);
        let p = DoubleWell::new(d, w).unwrap();
        check_potential(&format!("double-well const m = {m}"), &p, m, 1, &mut rng);
        let d = tanh_target(&mut rng, m);
        let w = rng.spd(m);
        let p = DoubleWell::new(d, w).unwrap();
        check_potential(&format!("double-well tanh m = {m}"), &p, m, 1, &mut rng);

        // The log barrier inside its domain, and across its edge (V = +∞ there).
        let p = LogBarrier::new(rng.vec(m, 0.1, 10.0)).unwrap();
        check_potential_in(
            &format!("log-barrier m = {m}"),
            &p,
            m,
            1,
            &mut rng,
            0.01,
            5.0,
        );
        check_potential_in(
            &format!("log-barrier edge m = {m}"),
            &p,
            m,
            1,
            &mut rng,
            -1.0,
            5.0,
        );
    }

    // Observations: 4 steps, step 2 without an observation (NaN row).
    let y = |rng: &mut Rng, n: usize| {
        let mut y = rng.vec(4 * n, -2.0, 2.0);
        y[2 * n..3 * n].fill(f64::NAN);
        y
    };
    for (n, m) in [(1, 1), (2, 3), (3, 5)] {
        let h = LinearMeasurement::new(n, m, rng.vec(n * m, -1.0, 1.0)).unwrap();
        let w = rng.spd(n);
        let yv = y(&mut rng, n);
        let p = Observation::new(h, w, yv).unwrap();
        check_potential(&format!("observation linear {n}×{m}"), &p, m, 4, &mut rng);
    }
    for m in [2, 4] {
        let h = RangeBearing::new(m, [0.3, -0.2]).unwrap();
        let w = rng.spd(2);
        let yv = y(&mut rng, 2);
        let p = Observation::new(h, w, yv).unwrap();
        check_potential(
            &format!("observation range-bearing m = {m}"),
            &p,
            m,
            4,
            &mut rng,
        );
        let h = Ranges::new(m, vec![[0.0, 0.0], [1.0, 2.0], [-3.0, 0.5]]).unwrap();
        let w = rng.spd(3);
        let yv = y(&mut rng, 3);
        let p = Observation::new(h, w, yv).unwrap();
        check_potential(&format!("observation ranges m = {m}"), &p, m, 4, &mut rng);
    }
}
