//! The closed-loop sampler's per-path update against the reference difference
//! equations of `cito-moments` (faer): one noise-free step of a single path from
//! various states and covariances must give the same `x̂⁺`, `P⁺` and `u` as
//! `cito_moments::predict` followed by `cito_moments::update` (with the counter term)
//! to 1e-12, and fail exactly where the reference fails, with the matching kind.
//!
//! The 2-D paper scenarios exercise the batched structure-of-arrays kernel (and the
//! built-ins' `eval_jacobian_block` / `linearize_block`); the 3-D affine model with a
//! quadratic target exercises the general per-path kernel.
//!
//! Tolerances are relative to the size of each quantity (max-abs norm): a component
//! that is zero in exact arithmetic is compared against the scale of its matrix or
//! vector. For `u` the scale also includes `x̂⁺`, because the reference forms
//! `u = G (x̂⁺ − x̂⁻)` by a difference of two nearby means, which carries an absolute
//! rounding error of order `ε |x̂⁺|`.

use cito_model::drift::Affine;
use cito_model::potential::{QuadraticTarget, Target};
use cito_model::{ItoModel, LoadOptions, Model, ModelSpec, ModelVisitor, Scenario};
use cito_moments::{Gaussian, MomentError, UpdateForm, predict, update};
use cito_samplers::FailureKind;
use cito_samplers::closed_loop::{ClosedLoopBlock, ClosedLoopSetup};
use faer::Mat;
use std::path::PathBuf;

const TOL: f64 = 1e-12;

fn scenario(name: &str) -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/scenarios")
        .join(format!("{name}.toml"));
    Scenario::load(&path, &LoadOptions::default()).expect("bundled scenario loads")
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |a, b| a.max(b.abs()))
}

/// `a ≈ b` to `TOL` relative to `scale`.
fn assert_close(what: &str, a: &[f64], b: &[f64], scale: f64) {
    assert_eq!(a.len(), b.len(), "{what}: length");
    let scale = scale.max(f64::MIN_POSITIVE);
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        let err = (x - y).abs() / scale;
        assert!(
            err <= TOL,
            "{what}[{i}]: kernel {x:e}, reference {y:e}, relative error {err:e}"
        );
    }
}

fn matches(kind: FailureKind, err: &MomentError) -> bool {
    matches!(
        (kind, err),
        (FailureKind::Domain, MomentError::Domain { .. })
            | (
                FailureKind::NotPositiveDefinite,
                MomentError::NotPositiveDefinite { .. }
            )
            | (FailureKind::NonFinite, MomentError::NonFinite { .. })
    )
}

/// Compares one step `k → k + 1` from `(x, p)`; returns whether the update succeeded.
fn check_one<M: Model>(label: &str, model: &M, k: usize, x: &[f64], p: &[f64]) -> bool {
    let m = x.len();
    let setup = ClosedLoopSetup::new(model, false).expect("model has a potential");
    let ours = ClosedLoopBlock::update_single(model, &setup, k, x, p);
    let prior = Gaussian {
        mean: x.to_vec(),
        cov: Mat::from_fn(m, m, |i, j| p[i * m + j]),
    };
    let reference = predict(model, k, &prior)
        .and_then(|pred| update(model, k + 1, &pred.state, UpdateForm::CounterTerm));
    let ctx = format!("{label}, step {k}, x = {x:?}, P = {p:?}");
    match (ours, reference) {
        (Ok(o), Ok(r)) => {
            let cov: Vec<f64> = (0..m * m).map(|i| r.state.cov[(i / m, i % m)]).collect();
            let mean_scale = max_abs(&r.state.mean);
            assert_close(&format!("x̂⁺ ({ctx})"), &o.mean, &r.state.mean, mean_scale);
            assert_close(&format!("P⁺ ({ctx})"), &o.cov, &cov, max_abs(&cov));
            assert_close(
                &format!("u ({ctx})"),
                &o.control,
                &r.control,
                max_abs(&r.control).max(mean_scale),
            );
            true
        }
        (Err(kind), Err(e)) => {
            assert!(matches(kind, &e), "{ctx}: kernel {kind:?}, reference {e}");
            false
        }
        (Ok(o), Err(e)) => panic!("{ctx}: kernel succeeded ({o:?}), reference failed: {e}"),
        (Err(kind), Ok(_)) => panic!("{ctx}: kernel failed ({kind:?}), reference succeeded"),
    }
}

/// A few symmetric positive-definite 2 × 2 covariances, from the paper's `P₀ = I` to
/// small, large and strongly correlated ones.
fn covariances_2d() -> Vec<[f64; 4]> {
    vec![
        [1.0, 0.0, 0.0, 1.0],
        [1e-3, 0.0, 0.0, 1e-3],
        [2.0, 0.9, 0.9, 0.5],
        [4e-4, -1.5e-4, -1.5e-4, 1e-4],
        [30.0, 5.0, 5.0, 2.0],
    ]
}

/// Runs [`check_one`] on a grid of states, steps and covariances; returns the number of
/// successful comparisons.
struct Grid<'a> {
    label: &'a str,
    states: &'a [[f64; 2]],
    steps: &'a [usize],
}

impl ModelVisitor for Grid<'_> {
    type Output = usize;
    fn visit<M: Model>(self, model: &M) -> usize {
        let mut ok = 0;
        for &k in self.steps {
            for x in self.states {
                for p in covariances_2d() {
                    ok += usize::from(check_one(self.label, model, k, x, &p));
                }
            }
        }
        ok
    }
}

#[test]
fn quadratic_target_matches_reference() {
    let states = [
        [0.5, 0.5],
        [0.2, -0.1],
        [-1.3, 0.7],
        [0.21, -0.09],
        [2.5, -3.0],
    ];
    let ok = scenario("paper-quadratic-target").visit(Grid {
        label: "paper-quadratic-target",
        states: &states,
        steps: &[0, 1, 314, 4999],
    });
    assert_eq!(ok, 4 * states.len() * covariances_2d().len());
}

#[test]
fn double_well_matches_reference() {
    let states = [
        [0.5, 0.5],
        [0.0, 0.0],
        [-0.35, 0.42],
        [1e-3, -2e-3],
        [1.5, -0.8],
    ];
    let ok = scenario("paper-double-well").visit(Grid {
        label: "paper-double-well",
        states: &states,
        steps: &[0, 2499, 2500, 4000],
    });
    assert_eq!(ok, 4 * states.len() * covariances_2d().len());
}

#[test]
fn log_barrier_matches_reference_and_fails_alike() {
    // Inside the domain, near its edge, and states whose predicted mean leaves it
    // (x₂ < 0): those must fail as Domain in both.
    let states = [
        [0.5, 0.5],
        [3.0, 0.2],
        [0.05, 0.02],
        [6.8, 0.5],
        [0.5, -0.1],
        [-0.2, 0.3],
    ];
    let ok = scenario("paper-log-barrier").visit(Grid {
        label: "paper-log-barrier",
        states: &states,
        steps: &[0, 17, 399],
    });
    assert_eq!(
        ok,
        3 * 4 * covariances_2d().len(),
        "the two outside states fail"
    );
}

#[test]
fn three_dimensional_affine_quadratic_matches_reference() {
    let names: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
    let q = vec![0.02, 0.005, 0.0, 0.005, 0.01, 0.002, 0.0, 0.002, 0.03];
    let spec = ModelSpec::new(
        names,
        0.5,
        0.0,
        100,
        vec![0.1, -0.2, 0.3],
        vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        q,
    )
    .unwrap();
    let drift = Affine::new(
        vec![-0.3, 0.1, 0.0, -0.05, -0.2, 0.15, 0.02, 0.0, -0.4],
        vec![0.01, -0.02, 0.005],
    )
    .unwrap();
    let w = vec![50.0, 10.0, 0.0, 10.0, 80.0, -5.0, 0.0, -5.0, 20.0];
    let pot = QuadraticTarget::new(Target::Constant(vec![0.4, 0.0, -0.3]), w).unwrap();
    let model = ItoModel {
        spec: &spec,
        drift: &drift,
        potential: Some(&pot),
    };
    let states = [[0.1, -0.2, 0.3], [0.0, 0.0, 0.0], [1.5, -2.0, 0.7]];
    let covs = [
        vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        vec![2.0, 0.5, 0.1, 0.5, 1.0, -0.3, 0.1, -0.3, 0.8],
        vec![1e-3, 0.0, 2e-4, 0.0, 5e-3, 0.0, 2e-4, 0.0, 1e-2],
    ];
    for k in [0, 7] {
        for x in &states {
            for p in &covs {
                assert!(check_one("3-D affine + quadratic target", &model, k, x, p));
            }
        }
    }
}

/// A 2-D potential with a general constant Jacobian, written with the scalar methods
/// only: the batched kernel then takes the default `linearize_block` and its general
/// (unspecialised) path.
#[derive(Debug)]
struct Skewed {
    c: [f64; 4],
    d: [f64; 2],
    w: [f64; 4],
}

impl cito_model::Potential for Skewed {
    fn residual_dim(&self) -> usize {
        2
    }
    fn residual(&self, _: cito_model::At, x: &[f64], l: &mut [f64]) {
        l[0] = self.c[0] * x[0] + self.c[1] * x[1] - self.d[0];
        l[1] = self.c[2] * x[0] + self.c[3] * x[1] - self.d[1];
    }
    fn residual_jacobian(&self, _: cito_model::At, _: &[f64], out: &mut [f64]) {
        out.copy_from_slice(&self.c);
    }
    fn residual_curvature(&self, _: cito_model::At, _: &[f64], _: &[f64], out: &mut [f64]) {
        out.fill(0.0);
    }
    fn value(&self, _: cito_model::At, l: &[f64]) -> f64 {
        let w = &self.w;
        0.5 * (l[0] * (w[0] * l[0] + w[1] * l[1]) + l[1] * (w[2] * l[0] + w[3] * l[1]))
    }
    fn gradient(&self, _: cito_model::At, l: &[f64], out: &mut [f64]) {
        out[0] = self.w[0] * l[0] + self.w[1] * l[1];
        out[1] = self.w[2] * l[0] + self.w[3] * l[1];
    }
    fn hessian(&self, _: cito_model::At, _: &[f64], out: &mut [f64]) {
        out.copy_from_slice(&self.w);
    }
}

/// The 2-D kernel's variants for `Δt ≠ 1`, for a non-identity `∂l/∂x` with a
/// constant and with a varying `∇²V`, and for a potential with only scalar methods
/// (also with an indefinite `∇²V`, which must fail every update).
#[test]
fn two_dimensional_variants_match_reference() {
    use cito_model::drift::LimitCycle;
    use cito_model::potential::{DoubleWell, LogBarrier};
    let names: Vec<String> = ["a", "b"].iter().map(|s| s.to_string()).collect();
    let drift = LimitCycle::paper();
    let states = [[0.5, 0.5], [0.31, -0.2], [1.2, 0.8]];
    for dt in [0.25, 1.0, 3.0] {
        let spec = ModelSpec::new(
            names.clone(),
            dt,
            10.0,
            100,
            vec![0.5, 0.5],
            vec![1.0, 0.0, 0.0, 1.0],
            vec![2e-3, 5e-4, 5e-4, 1e-3],
        )
        .unwrap();
        let quad = QuadraticTarget::new(
            Target::Constant(vec![0.2, -0.1]),
            vec![800.0, 150.0, 150.0, 3000.0],
        )
        .unwrap();
        let well = DoubleWell::new(
            Target::Tanh {
                scale: vec![0.2, 0.3],
                rate: 0.01,
                center: 50.0,
            },
            vec![1000.0, 0.0, 0.0, 400.0],
        )
        .unwrap();
        let barrier = LogBarrier::new(vec![10.0, 4.0]).unwrap();
        let skewed = Skewed {
            c: [1.0, 0.4, -0.3, 0.9],
            d: [0.1, 0.2],
            w: [500.0, -40.0, -40.0, 200.0],
        };
        // `∇²V` indefinite at every point: every update fails (not positive definite),
        // in the kernel as in the reference.
        let saddle = Skewed {
            w: [500.0, -40.0, -40.0, -200.0],
            ..skewed
        };
        let mut ok = 0;
        for k in [0, 3, 60] {
            for x in &states {
                for p in covariances_2d() {
                    let label = format!("Δt = {dt}");
                    assert!(!check_one(
                        &format!("{label}, saddle"),
                        &ItoModel {
                            spec: &spec,
                            drift: &drift,
                            potential: Some(&saddle),
                        },
                        k,
                        x,
                        &p,
                    ));
                    ok += usize::from(check_one(
                        &format!("{label}, quadratic"),
                        &ItoModel {
                            spec: &spec,
                            drift: &drift,
                            potential: Some(&quad),
                        },
                        k,
                        x,
                        &p,
                    ));
                    ok += usize::from(check_one(
                        &format!("{label}, double well"),
                        &ItoModel {
                            spec: &spec,
                            drift: &drift,
                            potential: Some(&well),
                        },
                        k,
                        x,
                        &p,
                    ));
                    ok += usize::from(check_one(
                        &format!("{label}, log barrier"),
                        &ItoModel {
                            spec: &spec,
                            drift: &drift,
                            potential: Some(&barrier),
                        },
                        k,
                        x,
                        &p,
                    ));
                    ok += usize::from(check_one(
                        &format!("{label}, skewed"),
                        &ItoModel {
                            spec: &spec,
                            drift: &drift,
                            potential: Some(&skewed),
                        },
                        k,
                        x,
                        &p,
                    ));
                }
            }
        }
        assert!(
            ok >= 3 * 3 * 5 * 3,
            "Δt = {dt}: only {ok} updates succeeded"
        );
    }
}

/// A random symmetric positive-definite `m × m` matrix (`B Bᵀ / m + floor I`, scaled),
/// from a SplitMix64 stream.
fn random_spd(state: &mut u64, m: usize, scale: f64, floor: f64) -> Vec<f64> {
    let b: Vec<f64> = (0..m * m).map(|_| uniform(state)).collect();
    (0..m * m)
        .map(|k| {
            let (i, j) = (k / m, k % m);
            let s: f64 = (0..m).map(|c| b[i * m + c] * b[j * m + c]).sum();
            scale * (s / m as f64 + if i == j { floor } else { 0.0 })
        })
        .collect()
}

/// SplitMix64 in `[-1, 1)`.
fn uniform(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// Every kernel the dimension selects (the lane kernel up to m = 8, the per-path
/// kernel beyond) against the faer reference, on random affine models with a random
/// quadratic target, from random states and covariances.
#[test]
fn every_dimension_matches_reference() {
    let mut r = 20261220u64;
    for m in [3, 4, 5, 8, 13, 40] {
        let names: Vec<String> = (1..=m).map(|i| format!("x{i}")).collect();
        let q = random_spd(&mut r, m, 0.02, 0.3);
        let spec = ModelSpec::new(
            names,
            0.5,
            0.0,
            100,
            vec![0.0; m],
            random_spd(&mut r, m, 1.0, 0.5),
            q,
        )
        .unwrap();
        let a = (0..m * m)
            .map(|k| 0.1 * uniform(&mut r) - if k % (m + 1) == 0 { 0.2 } else { 0.0 })
            .collect();
        let b = (0..m).map(|_| 0.01 * uniform(&mut r)).collect();
        let drift = Affine::new(a, b).unwrap();
        let target = (0..m).map(|_| uniform(&mut r)).collect();
        let w = random_spd(&mut r, m, 20.0, 1.0);
        let pot = QuadraticTarget::new(Target::Constant(target), w).unwrap();
        let model = ItoModel {
            spec: &spec,
            drift: &drift,
            potential: Some(&pot),
        };
        for k in [0, 9] {
            for scale in [1e-3, 1.0, 30.0] {
                let x: Vec<f64> = (0..m).map(|_| 2.0 * uniform(&mut r)).collect();
                let p = random_spd(&mut r, m, scale, 0.2);
                assert!(check_one(&format!("m = {m}"), &model, k, &x, &p));
            }
        }
    }
}
