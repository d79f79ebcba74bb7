//! The dual backward formula in closed form: a backward Riccati recursion for
//! Gaussian-exponential terminal functions (the paper's §2.3, eq:d_01 … d_03).
//!
//! # What is computed
//!
//! The backward function of a terminal `C_N` is (eq:d_02, with eq:trans)
//!
//! ```text
//! C_k(x) = N_{k+1} ∫ N(x'; x + f(t_k, x) Δt, Q Δt) exp(−V(t_{k+1}, l(x')) Δt) C_{k+1}(x') dx'
//! ```
//!
//! with `N_{k+1} = 1/Z_{k+1}` the normaliser of the forward equations (MODEL.md §3,
//! `log N = −log Z` of [`trajectory`](crate::trajectory)); the noise covariance of a
//! step is `Σ = Q Δt` (MODEL.md §1). Unrolled it is the Feynman–Kac formula
//! `C_0(x) = E_x[C_N(x_N) Π_k exp(−V(l(x_k)) Δt)] · Π_k N_k` over free paths from
//! `x` (eq:d_03), and `∫ C_N P_N = ∫ C_0 P_0` (eq:d_01).
//!
//! # The recursion
//!
//! Write `C_{k+1}(x') = p(x') exp(−½ x'ᵀH x' + hᵀx' + c)` with the polynomial
//! prefactor `p(x') = x'ᵀΠx' + ψᵀx' + φ`. Linearise the drift at the forward mean
//! `x̄ = x̂_k` (`F = I + J_f(t_k, x̄) Δt`, `μ(x) = F x + β`, `β = x̄ + f(t_k, x̄)Δt − F x̄`)
//! and expand the potential to second order at the forward predicted mean
//! `x* = x̂⁻_{k+1}` with the counter term (MODEL.md §2: `D = ∂l/∂x = −H_l`,
//! `g = ∇_l V`, `W = ∇²_l V`):
//!
//! ```text
//! V(x')Δt ≈ U* + ∇Uᵀ(x' − x*) + ½ (x' − x*)ᵀ Λ (x' − x*),
//!     U* = V(l(x*))Δt,  ∇U = Dᵀg Δt,  Λ = DᵀWD Δt
//! exp(−V Δt) ≈ exp(−½ x'ᵀΛx' + λᵀx' − γ),  λ = Λx* − ∇U,  γ = U* − ∇Uᵀx* + ½ x*ᵀΛx*
//! ```
//!
//! The integrand is then `p(x')` times a Gaussian exponential with `J = H + Λ`,
//! `j = h + λ`. With `Σ = L Lᵀ`, `M = I + LᵀJL` (must be positive definite, i.e.
//! `Σ⁻¹ + J > 0`: otherwise `C_k` is not integrable) and `K = (Σ⁻¹ + J)⁻¹ = L M⁻¹ Lᵀ`,
//! the Gaussian integral over `x' ~ N(μ, Σ)` gives (completing the square,
//! `J̃ = J − JKJ`, `j̃ = j − JKj`):
//!
//! ```text
//! H_k = Fᵀ J̃ F
//! h_k = Fᵀ (j̃ − J̃ β)
//! c_k = c − γ + log N_{k+1} − ½ log|M| − ½ βᵀJ̃β + j̃ᵀβ + ½ jᵀKj
//! ```
//!
//! and the prefactor becomes its expectation under the tilted Gaussian
//! `N(m*(x), K)`, `m*(x) = G x + g₀`, `G = (I − KJ)F`, `g₀ = (I − KJ)β + Kj`:
//!
//! ```text
//! Π_k = GᵀΠG,   ψ_k = Gᵀ(2Πg₀ + ψ),   φ_k = φ + tr(ΠK) + g₀ᵀΠg₀ + ψᵀg₀
//! ```
//!
//! # Requirements on the problem
//!
//! Exact (no approximation at all) when the drift is affine, the residual affine
//! and `V` quadratic in `l` (`cito_model::Scenario::is_linear_gaussian`): then both
//! linearisations are exact whatever the expansion points, and `log Z` of the forward
//! equations is the exact log normaliser, so `∫ C_0 P_0 = ∫ C_N P_N` holds exactly.
//! Elsewhere it is the Gaussian closure of the backward function (the same expansion
//! the forward equations make), not a reference.
//!
//! ```
//! use cito_model::{ItoModel, ModelSpec, NoPotential, drift::Affine, terminal::GaussianForm};
//! use cito_moments::{UpdateForm, backward_trajectory, trajectory};
//! // 1-D free process x' = 0.5 x + ε, ε ~ N(0, 0.5): C_0(x) = E[x_1 | x_0 = x] = 0.5 x.
//! let spec = ModelSpec::new(vec!["x".into()], 1.0, 0.0, 1, vec![1.0], vec![1.0], vec![0.5]).unwrap();
//! let drift = Affine::new(vec![-0.5], vec![0.0]).unwrap();
//! let model = ItoModel::<_, NoPotential> { spec: &spec, drift: &drift, potential: None };
//! let rows = trajectory(&model, UpdateForm::CounterTerm, false).unwrap();
//! let mut coord = GaussianForm::constant(1, 0.0);
//! coord.poly_lin[0] = 1.0;
//! let c = backward_trajectory(&model, &rows, &coord).unwrap();
//! assert!((c[0].eval(&[2.0]) - 1.0).abs() < 1e-15);
//! ```

use crate::{MomentError, StepMoments, check_finite, entries, mat, symmetrize};
use cito_model::terminal::GaussianForm;
use cito_model::{Drift, Model, Potential};
use faer::linalg::solvers::DenseSolveCore;
use faer::{Mat, Side};

/// A backward function `C_k(x) = (xᵀΠx + ψᵀx + φ) exp(−½ xᵀHx + hᵀx + c)`.
#[derive(Debug, Clone, PartialEq)]
pub struct BackwardFunction {
    /// The step `k`.
    pub step: usize,
    /// `Π` (symmetric).
    pub poly_quad: Mat<f64>,
    /// `ψ`.
    pub poly_lin: Vec<f64>,
    /// `φ`.
    pub poly_const: f64,
    /// `H` (symmetric).
    pub hess: Mat<f64>,
    /// `h`.
    pub lin: Vec<f64>,
    /// `c`.
    pub log_scale: f64,
}

impl BackwardFunction {
    /// The terminal function at step `step`.
    pub fn terminal(step: usize, form: &GaussianForm) -> Self {
        let m = form.lin.len();
        BackwardFunction {
            step,
            poly_quad: symmetrize(&mat(m, m, &form.poly_quad)),
            poly_lin: form.poly_lin.clone(),
            poly_const: form.poly_const,
            hess: symmetrize(&mat(m, m, &form.hess)),
            lin: form.lin.clone(),
            log_scale: form.log_scale,
        }
    }

    /// `(log |C_k(x)|, sign C_k(x))`; `(−∞, 0)` where `C_k(x) = 0`.
    pub fn log_abs(&self, x: &[f64]) -> (f64, f64) {
        let m = x.len();
        let mut poly = self.poly_const;
        let mut expo = self.log_scale;
        for i in 0..m {
            poly += self.poly_lin[i] * x[i];
            expo += self.lin[i] * x[i];
            for j in 0..m {
                poly += x[i] * self.poly_quad[(i, j)] * x[j];
                expo -= 0.5 * x[i] * self.hess[(i, j)] * x[j];
            }
        }
        if poly == 0.0 {
            (f64::NEG_INFINITY, 0.0)
        } else {
            (expo + poly.abs().ln(), poly.signum())
        }
    }

    /// `C_k(x)`.
    pub fn eval(&self, x: &[f64]) -> f64 {
        let (l, s) = self.log_abs(x);
        if s == 0.0 { 0.0 } else { s * l.exp() }
    }
}

fn col(v: &[f64]) -> Mat<f64> {
    Mat::from_fn(v.len(), 1, |i, _| v[i])
}

fn dot(a: &Mat<f64>, b: &Mat<f64>) -> f64 {
    (0..a.nrows()).map(|i| a[(i, 0)] * b[(i, 0)]).sum()
}

/// One step back, `C_{k+1} → C_k` (module docs): the drift linearised at `x̄ = x̂_k`,
/// the potential of `t_{k+1}` expanded at `x* = x̂⁻_{k+1}`, and `log N_{k+1} = log_n`.
/// Errors name the step `k` being computed.
pub fn backward_step<M: Model>(
    model: &M,
    k: usize,
    next: &BackwardFunction,
    x_bar: &[f64],
    x_star: &[f64],
    log_n: f64,
) -> Result<BackwardFunction, MomentError> {
    let spec = model.spec();
    let m = spec.dim();
    let dt = spec.dt;
    let t = spec.time(k);

    // The drift: μ(x) = F x + β.
    let mut f = vec![0.0; m];
    let mut jac = vec![0.0; m * m];
    model.drift().eval(t, x_bar, &mut f);
    model.drift().jacobian(t, x_bar, &mut jac);
    let fmat = Mat::from_fn(m, m, |i, j| {
        (if i == j { 1.0 } else { 0.0 }) + jac[i * m + j] * dt
    });
    let fx = &fmat * col(x_bar);
    let beta = Mat::from_fn(m, 1, |i, _| x_bar[i] + f[i] * dt - fx[(i, 0)]);
    check_finite(k, "the backward drift linearisation", entries(&fmat))?;
    check_finite(k, "the backward drift offset", entries(&beta))?;

    // The potential's quadratic form: exp(−VΔt) ≈ exp(−½ x'ᵀΛx' + λᵀx' − γ).
    let (lambda_mat, lambda, gamma) = match model.potential() {
        None => (Mat::zeros(m, m), Mat::zeros(m, 1), 0.0),
        Some(pot) => {
            let n = pot.residual_dim();
            let at = spec.at(k + 1);
            let mut l0 = vec![0.0; n];
            pot.residual(at, x_star, &mut l0);
            let v0 = if l0.iter().all(|v| v.is_finite()) {
                pot.value(at, &l0)
            } else {
                f64::NAN
            };
            if !v0.is_finite() {
                return Err(MomentError::Domain {
                    step: k + 1,
                    mean: x_star.to_vec(),
                    quantity: "V(l(x̂⁻)) (the backward expansion point)".into(),
                    value: v0,
                });
            }
            let mut dbuf = vec![0.0; n * m];
            pot.residual_jacobian(at, x_star, &mut dbuf);
            let mut g = vec![0.0; n];
            pot.gradient(at, &l0, &mut g);
            let mut wbuf = vec![0.0; n * n];
            pot.hessian(at, &l0, &mut wbuf);
            check_finite(k + 1, "∂l/∂x", &dbuf)?;
            check_finite(k + 1, "∇_l V", &g)?;
            check_finite(k + 1, "∇²_l V", &wbuf)?;
            let d = mat(n, m, &dbuf);
            let w = symmetrize(&mat(n, n, &wbuf));
            let lam = symmetrize(&(d.transpose() * &w * &d * dt));
            let grad = d.transpose() * col(&g) * dt;
            let xs = col(x_star);
            let lx = &lam * &xs;
            let lambda = &lx - &grad;
            let gamma = v0 * dt - dot(&grad, &xs) + 0.5 * dot(&xs, &lx);
            (lam, lambda, gamma)
        }
    };

    // J = H + Λ, j = h + λ; M = I + LᵀJL with Σ = Q(t_k) Δt = L Lᵀ.
    let jm = symmetrize(&(&next.hess + &lambda_mat));
    let jv = &col(&next.lin) + &lambda;
    let sdt = dt.sqrt();
    let q_chol = spec.diffusion_chol_at(k);
    let l = Mat::from_fn(m, m, |i, j| q_chol[i * m + j] * sdt);
    let mmat = symmetrize(&(Mat::<f64>::identity(m, m) + l.transpose() * &jm * &l));
    let m_llt = mmat
        .llt(Side::Lower)
        .map_err(|_| MomentError::NotPositiveDefinite {
            step: k,
            what: "Σ⁻¹ + J (the backward function is not integrable against the step's noise)"
                .into(),
        })?;
    let log_det_m = 2.0 * (0..m).map(|i| m_llt.L()[(i, i)].ln()).sum::<f64>();
    let kmat = symmetrize(&(&l * m_llt.inverse() * l.transpose()));
    let jk = &jm * &kmat;
    let jt = symmetrize(&(&jm - &jk * &jm));
    let jtv = &jv - &jk * &jv;
    let kj = &kmat * &jv;

    let hess = symmetrize(&(fmat.transpose() * &jt * &fmat));
    let lin_m = fmat.transpose() * (&jtv - &jt * &beta);
    let jt_beta = &jt * &beta;
    let log_scale = next.log_scale - gamma + log_n - 0.5 * log_det_m - 0.5 * dot(&beta, &jt_beta)
        + dot(&jtv, &beta)
        + 0.5 * dot(&jv, &kj);

    // The prefactor under the tilted Gaussian N(G x + g₀, K).
    let i_kj = Mat::<f64>::identity(m, m) - &kmat * &jm;
    let gmat = &i_kj * &fmat;
    let g0 = &i_kj * &beta + &kj;
    let pi = &next.poly_quad;
    let pi_g0 = pi * &g0;
    let psi = col(&next.poly_lin);
    let poly_quad = symmetrize(&(gmat.transpose() * pi * &gmat));
    let poly_lin_m = gmat.transpose() * (&pi_g0 * 2.0 + &psi);
    let trace_pi_k: f64 = (0..m)
        .map(|i| (0..m).map(|j| pi[(i, j)] * kmat[(j, i)]).sum::<f64>())
        .sum();
    let poly_const = next.poly_const + trace_pi_k + dot(&g0, &pi_g0) + dot(&psi, &g0);

    let lin: Vec<f64> = (0..m).map(|i| lin_m[(i, 0)]).collect();
    let poly_lin: Vec<f64> = (0..m).map(|i| poly_lin_m[(i, 0)]).collect();
    check_finite(k, "the backward H_k", entries(&hess))?;
    check_finite(k, "the backward h_k", &lin)?;
    check_finite(k, "the backward c_k", [&log_scale])?;
    check_finite(k, "the backward prefactor", entries(&poly_quad))?;
    check_finite(k, "the backward prefactor", &poly_lin)?;
    check_finite(k, "the backward prefactor", [&poly_const])?;
    Ok(BackwardFunction {
        step: k,
        poly_quad,
        poly_lin,
        poly_const,
        hess,
        lin,
        log_scale,
    })
}

/// `C_0 … C_K` of the terminal `form` at step `K = forward.len() − 1`, along the
/// forward trajectory `forward` (from [`trajectory`](crate::trajectory) with the
/// counter term: its means are the expansion points and its `log Z_k` the
/// normalisers, `log N_k = −log Z_k`). Index `k` of the result is `C_k`.
pub fn backward_trajectory<M: Model>(
    model: &M,
    forward: &[StepMoments],
    form: &GaussianForm,
) -> Result<Vec<BackwardFunction>, MomentError> {
    let log_n: Vec<f64> = forward
        .iter()
        .skip(1)
        .map(|r| {
            r.log_z_step.map(|z| -z).ok_or(MomentError::NonFinite {
                step: r.step,
                quantity: "log Z (the forward equations were solved without the counter term)"
                    .into(),
                value: f64::NAN,
            })
        })
        .collect::<Result<_, _>>()?;
    backward_trajectory_with(model, forward, form, &log_n)
}

/// [`backward_trajectory`] with the normalisers given: `log_n[k]` is `log N_{k+1}`
/// (so a deliberately wrong normalisation can be tested).
pub fn backward_trajectory_with<M: Model>(
    model: &M,
    forward: &[StepMoments],
    form: &GaussianForm,
    log_n: &[f64],
) -> Result<Vec<BackwardFunction>, MomentError> {
    let steps = forward.len().saturating_sub(1);
    assert_eq!(log_n.len(), steps, "one normaliser per step");
    let mut out = vec![BackwardFunction::terminal(steps, form)];
    for k in (0..steps).rev() {
        let x_star = forward[k + 1]
            .predicted
            .as_ref()
            .map_or(&forward[k + 1].state.mean, |p| &p.mean);
        let prev = backward_step(
            model,
            k,
            out.last().expect("non-empty"),
            &forward[k].state.mean,
            x_star,
            log_n[k],
        )?;
        out.push(prev);
    }
    out.reverse();
    Ok(out)
}
