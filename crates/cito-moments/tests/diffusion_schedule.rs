//! A time-dependent diffusion covariance `Q(t)` ([`DiffusionSchedule`]) in the moment
//! equations: the prediction uses `Q(t_k)` for the step `k → k + 1`, checked against an
//! independent recursion; and [`ModelSpec::check_diffusion_schedule`] names the first
//! step whose `Q(t_k)` is not positive definite.

use cito_model::drift::Affine;
use cito_model::{DiffusionSchedule, ItoModel, ModelError, ModelSpec, NoPotential};
use cito_moments::{UpdateForm, trajectory};

const Q0: [f64; 4] = [0.3, 0.1, 0.1, 0.2];

/// `Q(t) = Q₀ (1 + 0.5 sin t)`.
fn sine_schedule() -> DiffusionSchedule {
    DiffusionSchedule::new("Q0 (1 + 0.5 sin t)", |t, out: &mut [f64]| {
        let s = 1.0 + 0.5 * t.sin();
        for (o, q) in out.iter_mut().zip(Q0) {
            *o = q * s;
        }
    })
}

fn spec_with(schedule: Option<DiffusionSchedule>, dt: f64, t0: f64, steps: usize) -> ModelSpec {
    let q_at_t0 = match &schedule {
        Some(s) => {
            let mut q = vec![0.0; 4];
            s.eval(t0, &mut q);
            q
        }
        None => Q0.to_vec(),
    };
    let mut spec = ModelSpec::new(
        vec!["x1".into(), "x2".into()],
        dt,
        t0,
        steps,
        vec![1.0, -0.5],
        vec![0.5, 0.05, 0.05, 0.4],
        q_at_t0,
    )
    .expect("valid spec");
    spec.diffusion_schedule = schedule;
    spec
}

fn rel_err(a: f64, b: f64, scale: f64) -> f64 {
    (a - b).abs() / scale.max(f64::MIN_POSITIVE)
}

/// The predicted moments of an affine 2-D model with `Q(t) = Q₀ (1 + 0.5 sin t)` equal
/// the recursion `P ← F P Fᵀ + Q(t_k) Δt`, `x̂ ← x̂ + (A x̂ + b) Δt` (`F = I + A Δt`)
/// written out here, to 1e-12 relative at every step. The twin: the same model with
/// the constant `Q₀` departs from that recursion by far more than the tolerance, so
/// the comparison would see a prediction that ignored the schedule.
#[test]
fn predicted_covariance_follows_the_schedule() {
    let (dt, t0, steps) = (0.1, 0.3, 80);
    let a = [-0.4, 0.7, -0.9, -0.2];
    let b = [0.1, -0.05];
    let drift = Affine::new(a.to_vec(), b.to_vec()).unwrap();
    let scheduled = spec_with(Some(sine_schedule()), dt, t0, steps);
    let constant = spec_with(None, dt, t0, steps);
    scheduled.check_diffusion_schedule().unwrap();
    let run = |spec: &ModelSpec| {
        let model = ItoModel::<Affine, NoPotential> {
            spec,
            drift: &drift,
            potential: None,
        };
        trajectory(&model, UpdateForm::CounterTerm, false).unwrap()
    };
    let rows = run(&scheduled);
    let rows_constant = run(&constant);
    assert_eq!(rows.len(), steps + 1);

    let mut mean = scheduled.mean0.clone();
    let mut p = scheduled.cov0.clone();
    let (mut worst, mut worst_constant) = (0.0f64, 0.0f64);
    for k in 0..steps {
        let t = t0 + k as f64 * dt;
        let s = 1.0 + 0.5 * t.sin();
        let f = [1.0 + a[0] * dt, a[1] * dt, a[2] * dt, 1.0 + a[3] * dt];
        // F P
        let mut fp = [0.0; 4];
        for i in 0..2 {
            for j in 0..2 {
                fp[i * 2 + j] = (0..2).map(|r| f[i * 2 + r] * p[r * 2 + j]).sum();
            }
        }
        let mut next = vec![0.0; 4];
        for i in 0..2 {
            for j in 0..2 {
                next[i * 2 + j] = (0..2).map(|r| fp[i * 2 + r] * f[j * 2 + r]).sum::<f64>()
                    + Q0[i * 2 + j] * s * dt;
            }
        }
        p = next;
        mean = (0..2)
            .map(|i| mean[i] + ((0..2).map(|j| a[i * 2 + j] * mean[j]).sum::<f64>() + b[i]) * dt)
            .collect();

        let pred = rows[k + 1].predicted.as_ref().expect("prediction");
        let pred_constant = rows_constant[k + 1].predicted.as_ref().expect("prediction");
        let scale = p.iter().fold(0.0f64, |s, v| s.max(v.abs()));
        for i in 0..2 {
            for j in 0..2 {
                worst = worst.max(rel_err(pred.cov[(i, j)], p[i * 2 + j], scale));
                worst_constant =
                    worst_constant.max(rel_err(pred_constant.cov[(i, j)], p[i * 2 + j], scale));
            }
            let ms = mean[i].abs().max(1.0);
            worst = worst.max(rel_err(pred.mean[i], mean[i], ms));
        }
        // No potential: the updated state is the prediction.
        assert_eq!(rows[k + 1].state.cov, pred.cov);
    }
    assert!(
        worst <= 1e-12,
        "moments vs recursion: worst relative error {worst:e}"
    );
    assert!(
        worst_constant > 1e-3,
        "the constant-Q twin should differ, worst relative error {worst_constant:e}"
    );
}

/// A schedule that returns the constant `Q₀` gives bit-identical moments to the model
/// with the constant `Q₀` and no schedule (the schedule path adds no rounding).
#[test]
fn a_constant_schedule_gives_identical_moments() {
    let drift = Affine::new(vec![-0.4, 0.7, -0.9, -0.2], vec![0.1, -0.05]).unwrap();
    let constant = spec_with(None, 0.1, 0.0, 40);
    let scheduled = spec_with(
        Some(DiffusionSchedule::new("Q0", |_, out: &mut [f64]| {
            out.copy_from_slice(&Q0)
        })),
        0.1,
        0.0,
        40,
    );
    let run = |spec: &ModelSpec| {
        let model = ItoModel::<Affine, NoPotential> {
            spec,
            drift: &drift,
            potential: None,
        };
        trajectory(&model, UpdateForm::CounterTerm, false).unwrap()
    };
    assert_eq!(run(&scheduled), run(&constant));
}

/// `Q(t) = (1 − t/5) I` with `Δt = 1`, `t_0 = 0`: positive definite at steps 0 … 4,
/// zero at step 5 (`t = 5`), so the check names step 5; with only 4 steps it passes.
#[test]
fn check_names_the_step_where_q_stops_being_positive_definite() {
    let make = |steps: usize| {
        let mut spec = ModelSpec::new(
            vec!["x1".into(), "x2".into()],
            1.0,
            0.0,
            steps,
            vec![0.0, 0.0],
            vec![1.0, 0.0, 0.0, 1.0],
            vec![1.0, 0.0, 0.0, 1.0],
        )
        .unwrap();
        spec.diffusion_schedule = Some(DiffusionSchedule::new(
            "(1 - t/5) I",
            |t, out: &mut [f64]| {
                let d = 1.0 - t / 5.0;
                out.copy_from_slice(&[d, 0.0, 0.0, d]);
            },
        ));
        spec
    };
    assert_eq!(make(4).check_diffusion_schedule(), Ok(()));
    let err = make(10).check_diffusion_schedule().unwrap_err();
    match &err {
        ModelError::DiffusionAtStep {
            param,
            step,
            t,
            reason,
        } => {
            assert_eq!(param, "q");
            assert_eq!(*step, 5);
            assert_eq!(*t, 5.0);
            assert!(
                matches!(**reason, ModelError::NotPositiveDefinite { .. }),
                "{reason:?}"
            );
        }
        other => panic!("expected DiffusionAtStep, got {other:?}"),
    }
    let msg = err.to_string();
    assert!(
        msg.contains("step 5") && msg.contains("t = 5") && msg.contains("positive definite"),
        "{msg}"
    );
    // The factor of a step whose Q(t) has none is NaN (the loader checks first).
    let spec = make(10);
    assert!(spec.diffusion_chol_at(6).iter().all(|v| v.is_nan()));
    let d = 1.0 - 6.0 / 5.0;
    assert_eq!(spec.diffusion_at(6).as_ref(), &[d, 0.0, 0.0, d]);
}

/// Non-finite and asymmetric `Q(t)` are named with their step too; without a schedule
/// the check passes and `diffusion_at` borrows the constant `q`.
#[test]
fn check_refuses_non_finite_and_asymmetric_q() {
    let base = || {
        ModelSpec::new(
            vec!["x1".into(), "x2".into()],
            0.5,
            0.0,
            6,
            vec![0.0, 0.0],
            vec![1.0, 0.0, 0.0, 1.0],
            vec![1.0, 0.0, 0.0, 1.0],
        )
        .unwrap()
    };
    let plain = base();
    assert_eq!(plain.check_diffusion_schedule(), Ok(()));
    assert!(matches!(
        plain.diffusion_at(3),
        std::borrow::Cow::Borrowed(_)
    ));
    assert!(matches!(
        plain.diffusion_chol_at(3),
        std::borrow::Cow::Borrowed(_)
    ));

    let mut nan = base();
    nan.diffusion_schedule = Some(DiffusionSchedule::new(
        "1/(t - 1.5) I",
        |t, out: &mut [f64]| {
            let d = if t == 1.5 { f64::NAN } else { 1.0 };
            out.copy_from_slice(&[d, 0.0, 0.0, d]);
        },
    ));
    match nan.check_diffusion_schedule() {
        Err(ModelError::DiffusionAtStep {
            step: 3, reason, ..
        }) => {
            assert!(
                matches!(*reason, ModelError::NonFinite { .. }),
                "{reason:?}"
            )
        }
        other => panic!("expected step 3 non-finite, got {other:?}"),
    }

    let mut asym = base();
    asym.diffusion_schedule = Some(DiffusionSchedule::new(
        "skewed after t = 2",
        |t, out: &mut [f64]| {
            let e = if t >= 2.0 { 0.3 } else { 0.0 };
            out.copy_from_slice(&[1.0, e, 0.0, 1.0]);
        },
    ));
    match asym.check_diffusion_schedule() {
        Err(ModelError::DiffusionAtStep {
            step: 4, reason, ..
        }) => {
            assert!(
                matches!(*reason, ModelError::NotSymmetric { .. }),
                "{reason:?}"
            )
        }
        other => panic!("expected step 4 asymmetric, got {other:?}"),
    }
    // Equality and Debug go by the label.
    let s1 = DiffusionSchedule::new("a", |_, _: &mut [f64]| {});
    let s2 = DiffusionSchedule::new("a", |_, out: &mut [f64]| out.fill(1.0));
    assert_eq!(s1, s2);
    assert_ne!(s1, DiffusionSchedule::new("b", |_, _: &mut [f64]| {}));
    assert_eq!(format!("{s1:?}"), "DiffusionSchedule(\"a\")");
}
