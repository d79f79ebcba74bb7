//! The difference equations on the paper's scenarios: EKF against a textbook EKF,
//! covariances symmetric positive definite over every step, the update without the
//! counter term failing cleanly where its information matrix is indefinite.

mod common;
use cito::model::{Model, ModelVisitor};
use cito::moments::{MomentError, StepMoments, UpdateForm, trajectory};
use common::*;
use faer::linalg::solvers::Solve;
use faer::{Mat, Side};

struct Run(UpdateForm);
impl ModelVisitor for Run {
    type Output = Result<Vec<StepMoments>, MomentError>;
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        trajectory(model, self.0, false)
    }
}

fn is_spd(a: &Mat<f64>) -> bool {
    let n = a.nrows();
    (0..n).all(|i| (0..n).all(|j| a[(i, j)] == a[(j, i)])) && a.llt(Side::Lower).is_ok()
}

#[test]
fn covariances_stay_symmetric_positive_definite() {
    for name in [
        "paper-free.toml",
        "paper-quadratic-target.toml",
        "paper-log-barrier.toml",
        "paper-double-well.toml",
        "paper-ekf.toml",
    ] {
        let s = load(name, None);
        let rows = s
            .visit(Run(UpdateForm::CounterTerm))
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(rows.len(), s.spec.steps + 1);
        let mut largest: f64 = 0.0;
        for r in &rows {
            assert!(
                is_spd(&r.state.cov),
                "{name}: P at step {} is not SPD",
                r.step
            );
            if let Some(p) = &r.predicted {
                assert!(is_spd(&p.cov), "{name}: P⁻ at step {}", r.step);
            }
            if let Some(c) = &r.closed_loop {
                // C₀ = 0 at k = 0; from then on C ⪰ P⁺ ≻ 0.
                assert!(
                    r.step == 0 || is_spd(&c.cov),
                    "{name}: closed-loop C at step {}",
                    r.step
                );
            }
            largest = largest.max(r.state.cov[(0, 0)]);
        }
        eprintln!(
            "{name}: {} steps SPD, largest P[x1,x1] = {largest:.3e}",
            s.spec.steps
        );
    }
}

/// MODEL.md §5: on the paper's free scenario the linearised covariance grows to ~1e7.
#[test]
fn free_scenario_linearised_covariance_explodes() {
    let s = load("paper-free.toml", None);
    let rows = s.visit(Run(UpdateForm::CounterTerm)).unwrap();
    let peak = rows
        .iter()
        .map(|r| r.state.cov[(0, 0)].max(r.state.cov[(1, 1)]))
        .fold(0.0, f64::max);
    assert!(peak > 1e6, "peak linearised variance {peak:e}");
}

/// A textbook EKF on the bundled observations: predict with `F = I + J_f Δt`, update
/// with `H = ∂h/∂x`, `R = Σ_ν/Δt`, `K = P⁻Hᵀ(HP⁻Hᵀ + R)⁻¹`, innovation `y − h(x̂⁻)`
/// with the bearing wrapped, `P⁺ = (I − KH)P⁻`. All 5000 steps agree to 1e-9 relative.
#[test]
fn ekf_update_equals_textbook_ekf() {
    use cito::model::potential::{Measurement, RangeBearing, wrap_angle};
    use cito::model::{Drift, drift::LimitCycle};
    let s = load("paper-ekf.toml", None);
    let rows = s.visit(Run(UpdateForm::CounterTerm)).unwrap();
    let spec = &s.spec;
    let dt = spec.dt;
    let drift = LimitCycle::paper();
    let h = RangeBearing::new(2, [-3.0, 0.0]).unwrap();
    let r = Mat::from_fn(2, 2, |i, j| [0.0025, 0.0, 0.0, 0.0001][i * 2 + j] / dt);
    let q = Mat::from_fn(2, 2, |i, j| spec.q[i * 2 + j] * dt);
    let obs = cito::io::read_numeric_columns(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/observations/paper-ekf.csv"),
        &["range", "bearing"],
    )
    .unwrap();
    let mut x = spec.mean0.clone();
    let mut p = Mat::from_fn(2, 2, |i, j| spec.cov0[i * 2 + j]);
    let (mut worst_mean, mut worst_cov): (f64, f64) = (0.0, 0.0);
    for (k, row) in rows.iter().enumerate().skip(1) {
        let t = spec.time(k - 1);
        let (mut f, mut jf) = ([0.0; 2], [0.0; 4]);
        drift.eval(t, &x, &mut f);
        drift.jacobian(t, &x, &mut jf);
        let fm = Mat::from_fn(
            2,
            2,
            |i, j| if i == j { 1.0 } else { 0.0 } + jf[i * 2 + j] * dt,
        );
        let xp = [x[0] + f[0] * dt, x[1] + f[1] * dt];
        let pp = &fm * &p * fm.transpose() + &q;
        let (mut hx, mut hj) = ([0.0; 2], [0.0; 4]);
        h.eval(&xp, &mut hx);
        h.jacobian(&xp, &mut hj);
        let hm = Mat::from_fn(2, 2, |i, j| hj[i * 2 + j]);
        let sm = &hm * &pp * hm.transpose() + &r;
        let gain = sm
            .llt(Side::Lower)
            .unwrap()
            .solve(&hm * &pp)
            .transpose()
            .to_owned();
        let innov = Mat::from_fn(2, 1, |i, _| {
            let d = obs[i][k - 1] - hx[i];
            if i == 1 { wrap_angle(d) } else { d }
        });
        let dx = &gain * &innov;
        x = vec![xp[0] + dx[(0, 0)], xp[1] + dx[(1, 0)]];
        p = (Mat::<f64>::identity(2, 2) - &gain * &hm) * &pp;
        for i in 0..2 {
            worst_mean = worst_mean.max((row.state.mean[i] - x[i]).abs() / x[i].abs().max(1.0));
            for j in 0..2 {
                worst_cov = worst_cov.max(
                    (row.state.cov[(i, j)] - p[(i, j)]).abs()
                        / p[(0, 0)].abs().max(p[(1, 1)].abs()),
                );
            }
        }
    }
    eprintln!(
        "EKF, 5000 steps: largest relative difference of the mean {worst_mean:.2e}, of the covariance {worst_cov:.2e}"
    );
    assert!(
        worst_mean < 1e-9 && worst_cov < 1e-9,
        "mean {worst_mean:e}, cov {worst_cov:e}"
    );
}

#[test]
fn no_counter_term_fails_cleanly_where_the_information_matrix_is_indefinite() {
    // The EKF's range–bearing curvature makes P⁻⁻¹ + (HᵀWH + C)Δt indefinite.
    let s = load("paper-ekf.toml", None);
    match s.visit(Run(UpdateForm::NoCounterTerm)) {
        Err(MomentError::NotPositiveDefinite { step, what }) => {
            assert!(
                (1..=5000).contains(&step) && what.contains("without the counter term"),
                "{step} {what}"
            );
        }
        other => panic!(
            "expected NotPositiveDefinite, got {:?}",
            other.map(|r| r.len())
        ),
    }
    // A double well whose mean sits between the wells: HᵀWH = 0 and C = −2d²Σ_ν⁻¹,
    // indefinite at the first step. With the counter term the same model is fine.
    let text = std::fs::read_to_string(scenario_path("paper-double-well.toml"))
        .unwrap()
        .replace("mean = [0.5, 0.5]", "mean = [0.0, 0.0]")
        .replace(
            "kind = \"tanh\", scale = [0.2, 0.2], rate = 0.01, center = 2500.0",
            "kind = \"constant\", value = [0.2, 0.2]",
        )
        .replace("steps = 5000", "steps = 10");
    let s = cito::model::Scenario::from_toml(&text, &scenario_path("dw.toml"), &Default::default())
        .unwrap();
    match s.visit(Run(UpdateForm::NoCounterTerm)) {
        Err(MomentError::NotPositiveDefinite { step, .. }) => assert_eq!(step, 1),
        other => panic!(
            "expected NotPositiveDefinite at step 1, got {:?}",
            other.map(|r| r.len())
        ),
    }
    if let Err(e) = s.visit(Run(UpdateForm::CounterTerm)) {
        panic!("with the counter term: {e}");
    }
}
