//! The update on the exact (Kalman) case against textbook filters, and `log Z` against
//! the Kalman likelihood and a direct quadrature.

use cito_model::potential::{QuadraticTarget, Target};
use cito_model::{ItoModel, LoadOptions, Model, ModelSpec, ModelVisitor, Scenario};
use cito_moments::{Gaussian, StepMoments, UpdateForm, predict, trajectory, update};
use faer::linalg::solvers::{DenseSolveCore, Solve};
use faer::{Mat, Side};
use std::path::PathBuf;

fn linear_target() -> Scenario {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/scenarios/linear-target.toml");
    Scenario::load(&path, &LoadOptions::default()).unwrap()
}

struct Run;
impl ModelVisitor for Run {
    type Output = Vec<StepMoments>;
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        trajectory(model, UpdateForm::CounterTerm, false).unwrap()
    }
}

fn rel(a: f64, b: f64, scale: f64) -> f64 {
    (a - b).abs() / scale.max(b.abs())
}

/// The textbook Kalman filter for `x_{k+1} = F x_k + bΔt + w`, `w ~ N(0, QΔt)`,
/// observed as `y = x + v`, `v ~ N(0, R)` with `y = d`, `R = Σ_ν/Δt` — in the gain form
/// and in the information form — agrees with the counter-term update at every step
/// to 1e-12 relative (mean scaled by max(1, |x|), covariance by the largest entry).
#[test]
fn update_equals_textbook_kalman_filter() {
    let s = linear_target();
    let rows = s.visit(Run);
    let spec = &s.spec;
    let dt = spec.dt;
    let (a, b) = match &s.drift {
        cito_model::BuiltinDrift::Affine(d) => (d.a().to_vec(), d.b().to_vec()),
        _ => unreachable!(),
    };
    let f = Mat::from_fn(
        2,
        2,
        |i, j| if i == j { 1.0 } else { 0.0 } + a[i * 2 + j] * dt,
    );
    let q = Mat::from_fn(2, 2, |i, j| spec.q[i * 2 + j] * dt);
    let r = Mat::from_fn(2, 2, |i, j| [0.1, 0.0, 0.0, 0.05][i * 2 + j] / dt);
    let y = Mat::from_fn(2, 1, |i, _| [0.2, -0.1][i]);
    let mut x_gain = Mat::from_fn(2, 1, |i, _| spec.mean0[i]);
    let mut p_gain = Mat::from_fn(2, 2, |i, j| spec.cov0[i * 2 + j]);
    let (mut x_info, mut p_info) = (x_gain.clone(), p_gain.clone());
    let bcol = Mat::from_fn(2, 1, |i, _| b[i] * dt);
    let mut worst: [f64; 4] = [0.0; 4];
    let mut worst_log_z: f64 = 0.0;
    for row in &rows[1..] {
        // Gain form.
        let xp = &f * &x_gain + &bcol;
        let pp = &f * &p_gain * f.transpose() + &q;
        let sm = &pp + &r;
        let s_llt = sm.llt(Side::Lower).unwrap();
        let k = s_llt.solve(&pp).transpose().to_owned();
        x_gain = &xp + &k * (&y - &xp);
        p_gain = (Mat::<f64>::identity(2, 2) - &k) * &pp;
        // Information form.
        let xpi = &f * &x_info + &bcol;
        let ppi = &f * &p_info * f.transpose() + &q;
        let ppi_inv = ppi.llt(Side::Lower).unwrap().inverse();
        let r_inv = r.llt(Side::Lower).unwrap().inverse();
        p_info = (&ppi_inv + &r_inv).llt(Side::Lower).unwrap().inverse();
        x_info = &p_info * (&ppi_inv * &xpi + &r_inv * &y);
        // Kalman log-likelihood of y = d, plus ½ log|2π R| (the weight has no
        // Gaussian normalising constant).
        let innov = &y - &xp;
        let quad = (innov.transpose() * s_llt.solve(&innov))[(0, 0)];
        let log_det_s = 2.0 * (0..2).map(|i| s_llt.L()[(i, i)].ln()).sum::<f64>();
        let log_lik = -0.5 * quad - 0.5 * log_det_s - (2.0 * std::f64::consts::PI).ln();
        let log_det_2pi_r = (0..2)
            .map(|i| (2.0 * std::f64::consts::PI * r[(i, i)]).ln())
            .sum::<f64>();
        let expect = log_lik + 0.5 * log_det_2pi_r;
        worst_log_z = worst_log_z.max(rel(row.log_z_step.unwrap(), expect, 1.0));

        let pscale = (0..2)
            .flat_map(|i| (0..2).map(move |j| (i, j)))
            .fold(0.0f64, |m, (i, j)| m.max(p_gain[(i, j)].abs()));
        for i in 0..2 {
            worst[0] = worst[0].max(rel(row.state.mean[i], x_gain[(i, 0)], 1.0));
            worst[1] = worst[1].max(rel(row.state.mean[i], x_info[(i, 0)], 1.0));
            for j in 0..2 {
                worst[2] = worst[2].max((row.state.cov[(i, j)] - p_gain[(i, j)]).abs() / pscale);
                worst[3] = worst[3].max((row.state.cov[(i, j)] - p_info[(i, j)]).abs() / pscale);
            }
        }
    }
    eprintln!(
        "Kalman, {} steps: largest relative differences: mean vs gain form {:.2e}, mean vs information form {:.2e}, cov vs gain {:.2e}, cov vs information {:.2e}; log Z vs Kalman log-likelihood {:.2e}",
        rows.len() - 1,
        worst[0],
        worst[1],
        worst[2],
        worst[3],
        worst_log_z
    );
    for w in worst {
        assert!(w < 1e-12, "{worst:?}");
    }
    assert!(
        worst_log_z < 1e-12,
        "log Z differs from the Kalman log-likelihood by {worst_log_z:e}"
    );
}

/// A 1-D quadratic target: `log Z` of one update against a direct quadrature of
/// `∫ exp(−V(x) Δt) N(x; x̂⁻, P⁻) dx` (composite Simpson, 40001 nodes over ±14σ),
/// to 1e-9, for several Δt and offsets, including a badly conditioned `P⁻ ≫ Σ_ν/Δt`.
#[test]
fn log_z_equals_quadrature_in_one_dimension() {
    let mut worst: f64 = 0.0;
    for (dt, sigma_nu, d, p_pred, mean) in [
        (1.0, 0.1, 0.2, 1.0, 0.5),
        (0.1, 0.02, -0.3, 0.4, 0.6),
        (0.5, 1.0, 2.0, 0.01, -1.0),
        (1.0, 1e-4, 0.0, 100.0, 3.0),
    ] {
        let spec = ModelSpec::new(
            vec!["x".into()],
            dt,
            0.0,
            1,
            vec![mean],
            vec![p_pred],
            vec![1.0],
        )
        .unwrap();
        let pot = QuadraticTarget::new(Target::Constant(vec![d]), vec![1.0 / sigma_nu]).unwrap();
        let drift = cito_model::drift::Affine::new(vec![0.0], vec![0.0]).unwrap();
        let model = ItoModel {
            spec: &spec,
            drift: &drift,
            potential: Some(&pot),
        };
        let pred = Gaussian {
            mean: vec![mean],
            cov: Mat::from_fn(1, 1, |_, _| p_pred),
        };
        let log_z = update(&model, 1, &pred, UpdateForm::CounterTerm)
            .unwrap()
            .log_z
            .unwrap();
        // The integrand is a product of two Gaussians: integrate around the mode of
        // the product, over ±14 of its standard deviations.
        let prec = 1.0 / p_pred + dt / sigma_nu;
        let centre = (mean / p_pred + d * dt / sigma_nu) / prec;
        let half = 14.0 / prec.sqrt();
        let nodes = 40_001;
        let h = 2.0 * half / (nodes - 1) as f64;
        let integrand = |x: f64| {
            let v = 0.5 * (x - d) * (x - d) / sigma_nu;
            (-v * dt).exp() * (-(x - mean) * (x - mean) / (2.0 * p_pred)).exp()
                / (2.0 * std::f64::consts::PI * p_pred).sqrt()
        };
        let mut sum = integrand(centre - half) + integrand(centre + half);
        for i in 1..nodes - 1 {
            sum += integrand(centre - half + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        let z = sum * h / 3.0;
        worst = worst.max((log_z - z.ln()).abs());
        assert!(
            (log_z - z.ln()).abs() < 1e-9,
            "Δt = {dt}: log Z {log_z} vs quadrature {}",
            z.ln()
        );
    }
    eprintln!("log Z vs quadrature: largest difference {worst:.2e}");
}

/// The first step of a Kalman case with `P⁻ ≫ Σ_ν/Δt` keeps its digits: the paper's
/// literal `−V₀Δt + ½Δt² gᵀHP⁺Hᵀg − …` cancels there (MODEL.md §3).
#[test]
fn log_z_is_well_conditioned_when_the_prior_is_wide() {
    let spec = ModelSpec::new(
        vec!["x".into()],
        1.0,
        0.0,
        1,
        vec![0.0],
        vec![1e6],
        vec![1.0],
    )
    .unwrap();
    let pot = QuadraticTarget::new(Target::Constant(vec![1.0]), vec![1e4]).unwrap();
    let drift = cito_model::drift::Affine::new(vec![0.0], vec![0.0]).unwrap();
    let model = ItoModel {
        spec: &spec,
        drift: &drift,
        potential: Some(&pot),
    };
    let pred = predict(&model, 0, &Gaussian::initial(&spec)).unwrap();
    let log_z = update(&model, 1, &pred.state, UpdateForm::CounterTerm)
        .unwrap()
        .log_z
        .unwrap();
    // Exact: log N(1; 0, P⁻ + Σ_ν) + ½ log(2π Σ_ν), Σ_ν = 1e-4, P⁻ = 1e6 + 1.
    let s = 1e6 + 1.0 + 1e-4;
    let exact = -0.5 / s - 0.5 * (2.0 * std::f64::consts::PI * s).ln()
        + 0.5 * (2.0 * std::f64::consts::PI * 1e-4).ln();
    assert!(
        (log_z - exact).abs() < 1e-12 * exact.abs(),
        "{log_z} vs {exact}"
    );
}
