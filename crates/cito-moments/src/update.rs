//! Prediction and update steps (MODEL.md §3).

use crate::{Gaussian, MomentError, check_finite, entries, mat, symmetrize};
use cito_model::{Drift, Model, Potential};
use faer::Mat;
use faer::Side;
use faer::linalg::solvers::{DenseSolveCore, Solve};

/// Which update of the covariance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum UpdateForm {
    /// With the counter term (the default): the curvature `C` of `l` is cancelled
    /// (eq:03-04, 03-05; A02-02-02, A02-03-02).
    #[default]
    CounterTerm,
    /// Without it: `P⁺ = (P⁻⁻¹ + HᵀWHΔt + CΔt)⁻¹`; `log Z` is not defined.
    NoCounterTerm,
}

/// The predicted moments of step `k + 1` and the one-step Jacobian that made them.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// `x̂⁻` and `P⁻`.
    pub state: Gaussian,
    /// `F = I + J_f(t_k, x̂) Δt`.
    pub transition: Mat<f64>,
}

/// The updated moments of a step.
#[derive(Debug, Clone, PartialEq)]
pub struct Update {
    /// `x̂⁺` and `P⁺`.
    pub state: Gaussian,
    /// The control input `u` (length `p`).
    pub control: Vec<f64>,
    /// `log Z` of this step; `None` without the counter term.
    pub log_z: Option<f64>,
}

/// Prediction from step `k` to `k + 1` (eq:03-02, 03-03), with the diffusion
/// covariance `Q(t_k)` ([`ModelSpec::diffusion_at`](cito_model::ModelSpec::diffusion_at)).
pub fn predict<M: Model>(model: &M, k: usize, prior: &Gaussian) -> Result<Prediction, MomentError> {
    let spec = model.spec();
    let m = spec.dim();
    let (t, dt) = (spec.time(k), spec.dt);
    let x = &prior.mean;
    let mut f = vec![0.0; m];
    let mut jac = vec![0.0; m * m];
    model.drift().eval(t, x, &mut f);
    model.drift().jacobian(t, x, &mut jac);
    let mean: Vec<f64> = x.iter().zip(&f).map(|(x, f)| x + f * dt).collect();
    let transition = Mat::from_fn(
        m,
        m,
        |i, j| if i == j { 1.0 } else { 0.0 } + jac[i * m + j] * dt,
    );
    let q = mat(m, m, &spec.diffusion_at(k)); // Q(t_k)
    let cov = symmetrize(&(&transition * &prior.cov * transition.transpose() + &q * dt));
    check_finite(k + 1, "the predicted mean x̂⁻", &mean)?;
    check_finite(k + 1, "the predicted covariance P⁻", entries(&cov))?;
    Ok(Prediction {
        state: Gaussian { mean, cov },
        transition,
    })
}

/// The update of step `k` (the potential at `t_k`) from the predicted moments `pred`.
/// A model without a potential returns `pred` unchanged with `u = 0` and `log Z = 0`.
pub fn update<M: Model>(
    model: &M,
    k: usize,
    pred: &Gaussian,
    form: UpdateForm,
) -> Result<Update, MomentError> {
    let spec = model.spec();
    let Some(pot) = model.potential() else {
        return Ok(Update {
            state: pred.clone(),
            control: vec![0.0; spec.control_dim()],
            log_z: Some(0.0),
        });
    };
    let m = spec.dim();
    let n = pot.residual_dim();
    let dt = spec.dt;
    let at = spec.at(k);
    let x = &pred.mean;
    let p = &pred.cov;

    // Residual, potential and its derivatives at the predicted mean (eq:05-08 … 05-15).
    let mut l0 = vec![0.0; n];
    pot.residual(at, x, &mut l0);
    check_finite(k, "the residual l(x̂⁻)", &l0)?;
    let v0 = pot.value(at, &l0);
    if !v0.is_finite() {
        return Err(MomentError::Domain {
            step: k,
            mean: x.clone(),
            quantity: "V(l(x̂⁻))".into(),
            value: v0,
        });
    }
    let mut buf = vec![0.0; n * m];
    pot.residual_jacobian(at, x, &mut buf);
    let h = Mat::from_fn(n, m, |i, j| -buf[i * m + j]);
    let mut g = vec![0.0; n];
    pot.gradient(at, &l0, &mut g);
    let mut wbuf = vec![0.0; n * n];
    pot.hessian(at, &l0, &mut wbuf);
    check_finite(k, "∇_l V", &g)?;
    check_finite(k, "∇²_l V", &wbuf)?;
    let w = symmetrize(&mat(n, n, &wbuf));
    let w_llt = w
        .llt(Side::Lower)
        .map_err(|_| MomentError::NotPositiveDefinite {
            step: k,
            what: "∇²_l V = Σ_ν⁻¹ (eq:05-17-01)".into(),
        })?;
    let g_col = Mat::from_fn(n, 1, |i, _| g[i]);

    let (mean, cov, log_z) = match form {
        UpdateForm::CounterTerm => {
            let sigma = w_llt.inverse(); // Σ_ν
            let s = symmetrize(&(&sigma * (1.0 / dt) + &h * p * h.transpose()));
            let s_llt = s
                .llt(Side::Lower)
                .map_err(|_| MomentError::NotPositiveDefinite {
                    step: k,
                    what: "S = Σ_ν/Δt + H P⁻ Hᵀ".into(),
                })?;
            // K = P⁻ Hᵀ S⁻¹ = (S⁻¹ H P⁻)ᵀ, both S and P⁻ symmetric.
            let gain = s_llt.solve(&h * p).transpose().to_owned();
            let nu = &sigma * &g_col; // ν = Σ_ν g
            let dx = &gain * &nu;
            let mean: Vec<f64> = (0..m).map(|i| x[i] + dx[(i, 0)]).collect();
            let i_kh = Mat::<f64>::identity(m, m) - &gain * &h;
            let cov = symmetrize(
                &(&i_kh * p * i_kh.transpose() + &gain * &sigma * gain.transpose() * (1.0 / dt)),
            );
            let s_inv_nu = s_llt.solve(&nu);
            let g_nu: f64 = (0..n).map(|i| g[i] * nu[(i, 0)]).sum();
            let nu_s_nu: f64 = (0..n).map(|i| nu[(i, 0)] * s_inv_nu[(i, 0)]).sum();
            let log_det_s = 2.0 * (0..n).map(|i| s_llt.L()[(i, i)].ln()).sum::<f64>();
            let log_det_sigma = -2.0 * (0..n).map(|i| w_llt.L()[(i, i)].ln()).sum::<f64>();
            let log_z = -(v0 - 0.5 * g_nu) * dt - 0.5 * nu_s_nu - 0.5 * log_det_s
                + 0.5 * log_det_sigma
                - 0.5 * n as f64 * dt.ln();
            (mean, cov, Some(log_z))
        }
        UpdateForm::NoCounterTerm => {
            let mut cbuf = vec![0.0; m * m];
            pot.residual_curvature(at, x, &g, &mut cbuf);
            check_finite(k, "the curvature C", &cbuf)?;
            let c = symmetrize(&mat(m, m, &cbuf));
            let p_llt = p
                .llt(Side::Lower)
                .map_err(|_| MomentError::NotPositiveDefinite {
                    step: k,
                    what: "the predicted covariance P⁻".into(),
                })?;
            let info = symmetrize(&(p_llt.inverse() + (h.transpose() * &w * &h + &c) * dt));
            let info_llt = info
                .llt(Side::Lower)
                .map_err(|_| MomentError::NotPositiveDefinite {
                    step: k,
                    what: "P⁻⁻¹ + (HᵀWH + C)Δt (the update without the counter term)".into(),
                })?;
            let cov = info_llt.inverse();
            let dx = &cov * h.transpose() * &g_col * dt;
            let mean: Vec<f64> = (0..m).map(|i| x[i] + dx[(i, 0)]).collect();
            (mean, cov, None)
        }
    };
    check_finite(k, "the updated mean x̂⁺", &mean)?;
    check_finite(k, "the updated covariance P⁺", entries(&cov))?;
    if let Some(z) = log_z {
        check_finite(k, "log Z", [&z])?;
    }
    let delta: Vec<f64> = mean.iter().zip(x).map(|(a, b)| a - b).collect();
    let control = crate::ControlMap::new(spec).apply(&delta);
    Ok(Update {
        state: Gaussian { mean, cov },
        control,
        log_z,
    })
}
