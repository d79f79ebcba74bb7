//! The closed-loop sampler with `Covariance::Shared` against the per-path sampler on
//! the same noise. In the exact cases (affine drift, quadratic target) every path's
//! covariance is the same matrix, so the two samplers differ only by rounding: the
//! states and controls must agree to 1e-12 of their scale over 40 steps. The twin, a
//! log barrier (the path covariances then depend on the path), must differ by more
//! than 1e-6: the shared covariance is an approximation there, and the test could
//! not tell if it were not.

use cito_model::drift::Affine;
use cito_model::potential::{LogBarrier, QuadraticTarget, Target};
use cito_model::{ItoModel, Model, ModelSpec};
use cito_samplers::closed_loop::{ClosedLoop, ClosedLoopBlock, Covariance};
use cito_samplers::{BlockRange, Sampler};

/// Paths per block: more than two of the shared kernel's chunks of 64, and a tail.
const N: usize = 150;

fn spec(m: usize, mean: f64) -> ModelSpec {
    let names = (1..=m).map(|i| format!("x{i}")).collect();
    let eye = |s: f64| -> Vec<f64> {
        (0..m * m)
            .map(|k| {
                if k % (m + 1) == 0 {
                    s
                } else {
                    0.3 * s / m as f64
                }
            })
            .collect()
    };
    ModelSpec::new(names, 0.5, 0.0, 100, vec![mean; m], eye(0.05), eye(0.01)).unwrap()
}

fn drift(m: usize) -> Affine {
    let a = (0..m * m)
        .map(|k| {
            let (i, j) = (k / m, k % m);
            if i == j {
                -0.2
            } else {
                0.05 * ((i + 2 * j) % 5) as f64 - 0.1
            }
        })
        .collect();
    Affine::new(a, vec![0.01; m]).unwrap()
}

/// The largest difference of states and controls between the two samplers, relative
/// to the states' scale, over `steps` steps of one block.
fn largest_difference<M: Model>(model: &M, steps: usize) -> f64 {
    let range = BlockRange {
        seed: 5,
        first_path: 0,
        n: N,
    };
    let per_path = ClosedLoop::new(model, true).unwrap();
    let shared = ClosedLoop::with_covariance(model, true, Covariance::Shared).unwrap();
    let mut a: ClosedLoopBlock = per_path.init(model, range);
    let mut b: ClosedLoopBlock = shared.init(model, range);
    let mut worst = 0.0f64;
    for k in 0..steps {
        per_path.step(model, &mut a, k, false).unwrap();
        shared.step(model, &mut b, k, false).unwrap();
        let ((xa, _, ua, la), (xb, _, ub, lb)) = (a.raw_state(), b.raw_state());
        // Paths live in both runs (`x` and `u` hold columns of `n = N`).
        let both = |i: usize| la[i % N] && lb[i % N];
        let scale = xa.iter().fold(1e-300f64, |s, v| s.max(v.abs()));
        for (i, (u, v)) in xa.iter().zip(xb).enumerate() {
            if both(i) {
                worst = worst.max((u - v).abs() / scale);
            }
        }
        for (i, (u, v)) in ua.iter().zip(ub).enumerate() {
            if both(i) && k > 0 {
                worst = worst.max((u - v).abs() / scale);
            }
        }
    }
    worst
}

/// Whether a shared run of the model keeps all its paths for 40 steps.
fn a_live<M: Model>(model: &M) -> bool {
    let shared = ClosedLoop::with_covariance(model, true, Covariance::Shared).unwrap();
    let range = BlockRange {
        seed: 5,
        first_path: 0,
        n: N,
    };
    let mut b: ClosedLoopBlock = shared.init(model, range);
    (0..40).all(|k| shared.step(model, &mut b, k, true).is_ok())
}

#[test]
fn shared_covariance_is_the_per_path_sampler_in_the_exact_case() {
    for m in [2, 3, 5, 12] {
        let (spec, f) = (spec(m, 0.3), drift(m));
        let pot = QuadraticTarget::new(
            Target::Constant(vec![0.2; m]),
            (0..m * m)
                .map(|k| if k % (m + 1) == 0 { 40.0 } else { 0.0 })
                .collect(),
        )
        .unwrap();
        let model = ItoModel {
            spec: &spec,
            drift: &f,
            potential: Some(&pot),
        };
        let d = largest_difference(&model, 40);
        assert!(
            a_live(&model),
            "m = {m}: the exact case should not fail paths"
        );
        assert!(d <= 1e-12, "m = {m}: shared and per-path differ by {d:e}");
    }
}

#[test]
fn shared_covariance_differs_where_the_covariances_depend_on_the_path() {
    let m = 3;
    let (spec, f) = (spec(m, 1.0), drift(m));
    let pot = LogBarrier::new(vec![0.05; m]).unwrap();
    let model = ItoModel {
        spec: &spec,
        drift: &f,
        potential: Some(&pot),
    };
    let d = largest_difference(&model, 10);
    assert!(
        d > 1e-6,
        "the log barrier's shared run differs only by {d:e}"
    );
}
