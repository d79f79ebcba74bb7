//! The Lorenz-96 drift (`kind = "lorenz96"`): the right-hand side and the RK4 step
//! against an independent naive implementation, both Jacobians against central
//! finite differences (with a twin showing that a wrong Jacobian fails the same
//! tolerance), the RK4 Jacobian tending to Euler's as `Δt → 0`, the block methods
//! equal to the per-path ones to the bit, and the scenario errors.
//!
//! Random points are `x_i = 2 + 3 z_i`, `z_i ~ N(0, 1)` from a fixed-seed generator
//! (SplitMix64 and Box–Muller), at `m = 4, 5, 40`.

use cito_model::lorenz96::{Integrator, Lorenz96};
use cito_model::{BuiltinDrift, Drift, LoadOptions, Scenario};
use std::path::Path;

const DIMS: [usize; 3] = [4, 5, 40];
const F: f64 = 8.0;
const DT: f64 = 0.05;
const INTEGRATORS: [Integrator; 2] = [Integrator::Euler, Integrator::Rk4];

/// Finite-difference step and the relative tolerance of the Jacobian checks. The
/// truncation error of central differences is `O(h² f''')` ≈ 1e-10 here and the
/// rounding `ε |f| / h` ≈ 1e-8 (|f| ≲ 100), against a Jacobian scale of ≳ 10; a
/// wrong Jacobian is off by O(1) (see the twin).
const H: f64 = 1e-6;
const JAC_TOL: f64 = 1e-6;

struct Rng(u64);
impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform on `(0, 1]`.
    fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) + 1) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
    /// A point `2 + 3 z`.
    fn point(&mut self, m: usize) -> Vec<f64> {
        (0..m).map(|_| 2.0 + 3.0 * self.normal()).collect()
    }
}

/// The Lorenz-96 right-hand side, written out independently of the crate.
fn naive_rhs(x: &[f64], forcing: f64) -> Vec<f64> {
    let m = x.len() as isize;
    let at = |i: isize| x[i.rem_euclid(m) as usize];
    (0..m)
        .map(|i| (at(i + 1) - at(i - 2)) * at(i - 1) - at(i) + forcing)
        .collect()
}

/// One classical RK4 step of the ODE, allocating freely.
fn naive_rk4_step(x: &[f64], forcing: f64, h: f64) -> Vec<f64> {
    let axpy =
        |a: f64, k: &[f64]| -> Vec<f64> { x.iter().zip(k).map(|(x, k)| x + a * k).collect() };
    let k1 = naive_rhs(x, forcing);
    let k2 = naive_rhs(&axpy(h / 2.0, &k1), forcing);
    let k3 = naive_rhs(&axpy(h / 2.0, &k2), forcing);
    let k4 = naive_rhs(&axpy(h, &k3), forcing);
    (0..x.len())
        .map(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
        .collect()
}

fn drift(m: usize, integrator: Integrator, dt: f64) -> Lorenz96 {
    Lorenz96::new(m, F, integrator, dt).unwrap()
}

fn jacobian(d: &impl Drift, x: &[f64]) -> Vec<f64> {
    let m = d.dim();
    let mut j = vec![0.0; m * m];
    d.jacobian(0.0, x, &mut j);
    j
}

/// Central differences of the drift at `x`, `m × m` row-major.
fn fd_jacobian(d: &impl Drift, x: &[f64]) -> Vec<f64> {
    let m = d.dim();
    let mut out = vec![0.0; m * m];
    let (mut xp, mut fp, mut fm) = (x.to_vec(), vec![0.0; m], vec![0.0; m]);
    for j in 0..m {
        xp[j] = x[j] + H;
        d.eval(0.0, &xp, &mut fp);
        xp[j] = x[j] - H;
        d.eval(0.0, &xp, &mut fm);
        xp[j] = x[j];
        for i in 0..m {
            out[i * m + j] = (fp[i] - fm[i]) / (2.0 * H);
        }
    }
    out
}

/// `max |got − want| / max(1, max |want|)`.
fn rel_err(got: &[f64], want: &[f64]) -> f64 {
    let scale = want.iter().fold(1.0f64, |s, v| s.max(v.abs()));
    got.iter()
        .zip(want)
        .fold(0.0f64, |e, (g, w)| e.max((g - w).abs()))
        / scale
}

#[test]
fn euler_drift_is_the_right_hand_side() {
    let mut rng = Rng(1);
    for m in DIMS {
        let d = drift(m, Integrator::Euler, DT);
        for _ in 0..5 {
            let x = rng.point(m);
            let mut f = vec![0.0; m];
            d.eval(0.0, &x, &mut f);
            let want = naive_rhs(&x, F);
            assert!(rel_err(&f, &want) <= 1e-15, "m = {m}: {f:?} vs {want:?}");
        }
    }
}

#[test]
fn rk4_step_equals_a_naive_rk4_step() {
    let mut rng = Rng(2);
    for m in DIMS {
        for dt in [DT, 0.01, 0.2] {
            let d = drift(m, Integrator::Rk4, dt);
            for _ in 0..5 {
                let x = rng.point(m);
                let mut f = vec![0.0; m];
                d.eval(0.0, &x, &mut f);
                let step: Vec<f64> = x.iter().zip(&f).map(|(x, f)| x + f * dt).collect();
                let want = naive_rk4_step(&x, F, dt);
                let e = rel_err(&step, &want);
                assert!(e <= 1e-13, "m = {m}, dt = {dt}: relative error {e:.3e}");
            }
        }
    }
}

#[test]
fn jacobians_match_finite_differences() {
    let mut rng = Rng(3);
    for m in DIMS {
        for integrator in INTEGRATORS {
            let d = drift(m, integrator, DT);
            for _ in 0..5 {
                let x = rng.point(m);
                let e = rel_err(&jacobian(&d, &x), &fd_jacobian(&d, &x));
                assert!(
                    e <= JAC_TOL,
                    "m = {m}, {integrator:?}: Jacobian off finite differences by {e:.3e}"
                );
            }
        }
    }
}

/// The twin: the Euler Jacobian `J_g` passed off as the RK4 drift's fails the same
/// finite-difference check by orders of magnitude, and so does a Jacobian built
/// from a tangent model that skips the stage propagation (`J_g` of each stage point
/// summed without the factors `I + c J`).
#[test]
fn a_wrong_jacobian_fails_the_finite_difference_check() {
    let mut rng = Rng(4);
    for m in DIMS {
        let rk4 = drift(m, Integrator::Rk4, DT);
        let euler = drift(m, Integrator::Euler, DT);
        let x = rng.point(m);
        let fd = fd_jacobian(&rk4, &x);
        let e = rel_err(&jacobian(&euler, &x), &fd);
        assert!(
            e > 1e3 * JAC_TOL,
            "m = {m}: the Euler Jacobian passes for RK4's ({e:.3e})"
        );
        // Stage Jacobians without propagation: Σ w_s J_g(y_s) / 6.
        let h = DT;
        let k1 = naive_rhs(&x, F);
        let y2: Vec<f64> = x.iter().zip(&k1).map(|(x, k)| x + h / 2.0 * k).collect();
        let k2 = naive_rhs(&y2, F);
        let y3: Vec<f64> = x.iter().zip(&k2).map(|(x, k)| x + h / 2.0 * k).collect();
        let k3 = naive_rhs(&y3, F);
        let y4: Vec<f64> = x.iter().zip(&k3).map(|(x, k)| x + h * k).collect();
        let mut wrong = vec![0.0; m * m];
        for (y, w) in [(&x, 1.0), (&y2, 2.0), (&y3, 2.0), (&y4, 1.0)] {
            for (o, j) in wrong.iter_mut().zip(jacobian(&euler, y)) {
                *o += w * j / 6.0;
            }
        }
        let e = rel_err(&wrong, &fd);
        assert!(
            e > 1e2 * JAC_TOL,
            "m = {m}: the unpropagated stage Jacobian passes ({e:.3e})"
        );
    }
}

/// `J_RK4 = J_g + Δt/2 (J_g² + D J_g[g]) + O(Δt²)`: the difference from the Euler
/// Jacobian shrinks linearly in `Δt`, and the RK4 drift tends to `g`.
#[test]
fn rk4_jacobian_tends_to_euler_as_dt_shrinks() {
    let mut rng = Rng(5);
    for m in DIMS {
        let x = rng.point(m);
        let je = jacobian(&drift(m, Integrator::Euler, DT), &x);
        let g = naive_rhs(&x, F);
        let diffs: Vec<(f64, f64)> = [1e-3, 1e-4, 1e-5]
            .iter()
            .map(|&dt| {
                let d = drift(m, Integrator::Rk4, dt);
                let mut f = vec![0.0; m];
                d.eval(0.0, &x, &mut f);
                (rel_err(&jacobian(&d, &x), &je), rel_err(&f, &g))
            })
            .collect();
        for w in diffs.windows(2) {
            let (rj, rf) = (w[1].0 / w[0].0, w[1].1 / w[0].1);
            assert!(
                (0.07..0.14).contains(&rj),
                "m = {m}: Jacobian differences {diffs:?} do not shrink like Δt"
            );
            assert!(
                (0.07..0.14).contains(&rf),
                "m = {m}: drift differences {diffs:?} do not shrink like Δt"
            );
        }
        assert!(diffs[2].0 < 1e-3, "m = {m}: {diffs:?}");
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

fn same_bits(what: &str, got: &[f64], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        assert_eq!(g.to_bits(), w.to_bits(), "{what}[{k}]: {g} vs {w}");
    }
}

#[test]
fn block_methods_equal_the_per_path_ones_to_the_bit() {
    let mut rng = Rng(6);
    for m in DIMS {
        for integrator in INTEGRATORS {
            let d = drift(m, integrator, DT);
            // Several block sizes, so the thread-local scratch grows and is reused, and
            // blocks of several RK4 tiles (64 paths) with a tail.
            for n in [7, 1, 33, 7, 64, 200] {
                let what = format!("m = {m}, {integrator:?}, n = {n}");
                let mut xs = vec![0.0; m * n];
                for i in 0..n {
                    let x = rng.point(m);
                    for c in 0..m {
                        xs[c * n + i] = x[c];
                    }
                }
                // eval_block against eval, path by path.
                let mut block = vec![0.0; m * n];
                d.eval_block(0.0, &xs, n, &mut block);
                let mut per_path = vec![0.0; m * n];
                PerPath(&d).eval_block(0.0, &xs, n, &mut per_path);
                same_bits(&format!("{what}: eval_block"), &block, &per_path);

                // euler_block with a lower-triangular B.
                let mut b = vec![0.0; m * m];
                for c in 0..m {
                    for j in 0..=c {
                        b[c * m + j] = if c == j { 0.1 } else { 0.01 * rng.normal() };
                    }
                }
                let eps: Vec<f64> = (0..m * n).map(|_| rng.normal()).collect();
                let (mut x1, mut x2) = (xs.clone(), xs.clone());
                let (mut f1, mut f2) = (vec![0.0; m * n], vec![0.0; m * n]);
                let ok1 = d.euler_block(0.0, DT, &b, &eps, &mut x1, n, &mut f1);
                let ok2 = PerPath(&d).euler_block(0.0, DT, &b, &eps, &mut x2, n, &mut f2);
                assert_eq!(ok1, ok2, "{what}: euler_block finiteness");
                same_bits(&format!("{what}: euler_block"), &x1, &x2);

                // eval_jacobian_block.
                let (mut fa, mut ja) = (vec![0.0; m * n], vec![0.0; m * m * n]);
                let (mut fb, mut jb) = (vec![0.0; m * n], vec![0.0; m * m * n]);
                d.eval_jacobian_block(0.0, &xs, n, &mut fa, &mut ja);
                PerPath(&d).eval_jacobian_block(0.0, &xs, n, &mut fb, &mut jb);
                same_bits(&format!("{what}: eval_jacobian_block f"), &fa, &fb);
                same_bits(&format!("{what}: eval_jacobian_block J"), &ja, &jb);
                same_bits(&format!("{what}: f of eval_block"), &fa, &block);
            }
        }
    }
}

#[test]
fn the_constructor_refuses_bad_parameters() {
    assert!(Lorenz96::new(3, F, Integrator::Euler, DT).is_err());
    assert!(Lorenz96::new(4, f64::NAN, Integrator::Euler, DT).is_err());
    assert!(Lorenz96::new(4, F, Integrator::Rk4, 0.0).is_err());
    assert!(Lorenz96::new(4, F, Integrator::Rk4, DT).is_ok());
    assert_eq!(Integrator::from_name("rk4"), Some(Integrator::Rk4));
    assert_eq!(Integrator::from_name("RK4"), None);
    assert_eq!(Integrator::Euler.name(), "euler");
}

/// A scenario of `m` coordinates with the given `[drift]` lines.
fn scenario(m: usize, drift_lines: &str) -> String {
    let names: Vec<String> = (1..=m).map(|i| format!("\"x{i}\"")).collect();
    let row = |i: usize, v: f64| -> String {
        let r: Vec<String> = (0..m)
            .map(|j| if i == j { format!("{v}") } else { "0.0".into() })
            .collect();
        format!("[{}]", r.join(", "))
    };
    let mat = |v: f64| -> String {
        let rows: Vec<String> = (0..m).map(|i| row(i, v)).collect();
        format!("[{}]", rows.join(", "))
    };
    let mean: Vec<String> = (0..m).map(|_| "8.0".to_string()).collect();
    format!(
        "[time]\ndt = {DT}\nsteps = 10\n[state]\nnames = [{}]\nmean = [{}]\ncov = {}\n\
         [drift]\nkind = \"lorenz96\"\n{drift_lines}\n[diffusion]\nq = {}\n",
        names.join(", "),
        mean.join(", "),
        mat(0.1),
        mat(0.01)
    )
}

fn load(text: &str) -> Result<Scenario, String> {
    Scenario::from_toml(text, Path::new("dir/l96.toml"), &LoadOptions::default())
        .map_err(|e| e.to_string())
}

fn refused(text: &str, needles: &[&str]) {
    let e = load(text).expect_err("refused");
    assert!(e.contains("dir/l96.toml"), "{e}");
    for n in needles {
        assert!(e.contains(n), "`{e}` lacks `{n}`");
    }
}

#[test]
fn scenarios_load_with_the_step_of_the_file() {
    let s = load(&scenario(5, "forcing = 8.0")).unwrap();
    let BuiltinDrift::Lorenz96(d) = &s.drift else {
        panic!("not a Lorenz-96 drift: {:?}", s.drift)
    };
    assert_eq!(
        (d.dim(), d.forcing(), d.integrator(), d.dt()),
        (5, 8.0, Integrator::Euler, DT)
    );
    assert!(!s.is_linear_gaussian());
    let s = load(&scenario(4, "forcing = 2.5\nintegrator = \"rk4\"")).unwrap();
    let BuiltinDrift::Lorenz96(d) = &s.drift else {
        panic!("not a Lorenz-96 drift")
    };
    assert_eq!(
        (d.dim(), d.forcing(), d.integrator(), d.dt()),
        (4, 2.5, Integrator::Rk4, DT)
    );
    let s = load(&scenario(4, "forcing = 8\nintegrator = \"euler\"")).unwrap();
    assert!(matches!(&s.drift, BuiltinDrift::Lorenz96(d) if d.integrator() == Integrator::Euler));
}

#[test]
fn scenario_errors_name_the_field() {
    refused(
        &scenario(3, "forcing = 8.0"),
        &["drift.kind", "lorenz96", "at least 4", "has 3"],
    );
    refused(
        &scenario(5, "forcing = 8.0\nintegrator = \"rk45\""),
        &["drift.integrator", "rk45", "\"euler\"", "\"rk4\""],
    );
    refused(&scenario(5, ""), &["drift", "forcing"]);
    refused(&scenario(5, "forcing = \"8\""), &["drift.forcing"]);
    refused(
        &scenario(5, "forcing = 8.0\nintegrator = 4"),
        &["drift.integrator"],
    );
    refused(&scenario(5, "forcing = 8.0\nrate = 1.0"), &["rate"]);
    refused(&scenario(5, "forcing = nan"), &["drift.forcing", "finite"]);
}

const L96: &str = include_str!("../../../data/scenarios/lorenz96-40.toml");
const L96_EKF: &str = include_str!("../../../data/scenarios/lorenz96-40-ekf.toml");

#[test]
fn the_bundled_scenarios_load() {
    for (text, potential) in [(L96, "none"), (L96_EKF, "observation")] {
        let s = load(text).unwrap();
        let BuiltinDrift::Lorenz96(d) = &s.drift else {
            panic!("not a Lorenz-96 drift")
        };
        assert_eq!(
            (d.dim(), d.forcing(), d.integrator(), d.dt()),
            (40, 8.0, Integrator::Rk4, 0.05)
        );
        assert_eq!(s.potential_kind(), potential);
        assert_eq!(s.spec.steps, 1000);
    }
}

/// The bundled start `state.mean` is the deterministic orbit of `8 + 0.008 e₂₀` after
/// 1000 classical RK4 steps at `Δt = 0.05`, to the 6 decimals written. The naive step
/// above does the operations of the script that made it in the same order, so the
/// (chaotic) orbit is reproduced to the bit, not merely approximately.
#[test]
fn the_bundled_start_is_on_the_deterministic_orbit() {
    let s = load(L96).unwrap();
    let mut x = vec![8.0; 40];
    x[19] = 8.008;
    for _ in 0..1000 {
        x = naive_rk4_step(&x, 8.0, 0.05);
    }
    for (c, (want, got)) in x.iter().zip(&s.spec.mean0).enumerate() {
        assert_eq!(format!("{want:.6}"), format!("{got:.6}"), "x{}", c + 1);
    }
    let t = load(L96_EKF).unwrap();
    assert_eq!(s.spec.mean0, t.spec.mean0);
    assert_eq!(s.spec.q, t.spec.q);
    assert_eq!(s.spec.cov0, t.spec.cov0);
}
