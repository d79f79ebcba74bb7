//! # cito-moments
//!
//! The Gaussian difference equations of the weighted distribution (MODEL.md §3), as
//! pure step functions: state in, state out. The validation compares Monte Carlo
//! against exactly these functions, and the closed-loop sampler calls the same maths
//! per path (through its own small-matrix kernels, tested against these).
//!
//! Prediction (eq:03-02, 03-03), with `F = I + J_f(t_k, x̂) Δt`:
//!
//! ```text
//! x̂⁻ = x̂ + f(t_k, x̂) Δt,    P⁻ = F P Fᵀ + Q Δt
//! ```
//!
//! Update with the counter term, the default (eq:03-04, 03-05), at `l₀ = l(x̂⁻)`,
//! `H = −∂l/∂x`, `g = ∇_l V`, `W = Σ_ν⁻¹ = ∇²_l V`:
//!
//! ```text
//! S = Σ_ν/Δt + H P⁻ Hᵀ,   K = P⁻ Hᵀ S⁻¹,   x̂⁺ = x̂⁻ + K Σ_ν g
//! P⁺ = (I − K H) P⁻ (I − K H)ᵀ + K (Σ_ν/Δt) Kᵀ          (Joseph form of P⁻ − K H P⁻)
//! ```
//!
//! Without the counter term (an option): `P⁺ = (P⁻⁻¹ + HᵀWHΔt + CΔt)⁻¹`,
//! `x̂⁺ = x̂⁻ + P⁺ Hᵀ g Δt`, failing with [`MomentError::NotPositiveDefinite`] when the
//! information matrix is indefinite.
//!
//! Control input (eq:cm-01, 03-04-02): `u = R⁻¹ Bᵀ (B R⁻¹ Bᵀ)⁻¹ (x̂⁺ − x̂⁻)`.
//!
//! Log normaliser (eq:05-16, 05-17, in MODEL.md's well-conditioned form), `ν = Σ_ν g`:
//!
//! ```text
//! log Z = −(V(l₀) − ½ gᵀν) Δt − ½ νᵀ S⁻¹ ν − ½ log|S| + ½ log|Σ_ν| − (n/2) log Δt
//! ```
//!
//! The closed-loop moments (MODEL.md §5) follow the mean `m_{k+1} = x̂⁺(m_k)` with the
//! covariance `C_{k+1} = M C_k Mᵀ + P⁺_k`, `M = ∂x̂⁺/∂x` at `m_k` with the path
//! covariance `P_k` held fixed, by central differences ([`closed_loop_step`]).
//!
//! The dual backward formula (the paper's §2.3) in closed form for
//! Gaussian-exponential terminal functions, a backward Riccati recursion beside these
//! forward equations: [`backward_trajectory`] (derivation in its module docs).
//!
//! ```
//! use cito_model::{ItoModel, ModelSpec, NoPotential, drift::Affine};
//! use cito_moments::{Gaussian, predict};
//! let spec = ModelSpec::new(vec!["x".into()], 1.0, 0.0, 10, vec![1.0], vec![1.0], vec![0.5]).unwrap();
//! let drift = Affine::new(vec![-0.5], vec![0.0]).unwrap();
//! let model = ItoModel::<_, NoPotential> { spec: &spec, drift: &drift, potential: None };
//! let p = predict(&model, 0, &Gaussian::initial(&spec)).unwrap();
//! assert_eq!(p.state.mean[0], 0.5);                 // 1 − 0.5 · 1
//! assert!((p.state.cov[(0, 0)] - 0.75).abs() < 1e-15); // 0.5² · 1 + 0.5
//! ```
#![warn(missing_docs)]

mod backward;
mod closed_loop;
mod control;
mod trajectory;
mod update;

pub use backward::{
    BackwardFunction, backward_step, backward_trajectory, backward_trajectory_with,
};
pub use closed_loop::{ClosedLoopState, ClosedLoopStep, closed_loop_step};
pub use control::ControlMap;
pub use trajectory::{StepMoments, trajectory};
pub use update::{Prediction, Update, UpdateForm, predict, update};

use faer::Mat;

/// A mean and a covariance.
#[derive(Debug, Clone, PartialEq)]
pub struct Gaussian {
    /// Mean (length `m`).
    pub mean: Vec<f64>,
    /// Covariance (`m × m`).
    pub cov: Mat<f64>,
}

impl Gaussian {
    /// `N(x̂₀, P₀)` of a model.
    pub fn initial(spec: &cito_model::ModelSpec) -> Self {
        let m = spec.dim();
        Gaussian {
            mean: spec.mean0.clone(),
            cov: Mat::from_fn(m, m, |i, j| spec.cov0[i * m + j]),
        }
    }
}

/// Why the difference equations could not take a step. Every variant names the step
/// being computed (the row of the output that would have held the result).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MomentError {
    /// The predicted mean left the potential's domain (e.g. the log barrier's `l > 0`).
    #[error(
        "step {step}: the predicted mean {mean:?} is outside the potential's domain ({quantity} is {value})"
    )]
    Domain {
        /// Step index.
        step: usize,
        /// The predicted mean `x̂⁻`.
        mean: Vec<f64>,
        /// What was evaluated.
        quantity: String,
        /// Its value.
        value: f64,
    },
    /// A matrix that must be positive definite is not.
    #[error("step {step}: {what} is not positive definite")]
    NotPositiveDefinite {
        /// Step index.
        step: usize,
        /// Which matrix.
        what: String,
    },
    /// A value turned non-finite.
    #[error("step {step}: {quantity} is not finite ({value})")]
    NonFinite {
        /// Step index.
        step: usize,
        /// Which quantity.
        quantity: String,
        /// Its first non-finite entry.
        value: f64,
    },
    /// The closed-loop equations were asked of a model without a potential.
    #[error(
        "the closed-loop equations need a potential: without one the path covariance only grows"
    )]
    NoPotential,
}

/// `Ok` if every value of `v` is finite, otherwise `NonFinite` naming `quantity`.
pub(crate) fn check_finite<'a>(
    step: usize,
    quantity: &str,
    v: impl IntoIterator<Item = &'a f64>,
) -> Result<(), MomentError> {
    match v.into_iter().find(|x| !x.is_finite()) {
        None => Ok(()),
        Some(x) => Err(MomentError::NonFinite {
            step,
            quantity: quantity.to_string(),
            value: *x,
        }),
    }
}

/// All entries of a column-major faer matrix, for finiteness checks.
pub(crate) fn entries(a: &Mat<f64>) -> impl Iterator<Item = &f64> {
    (0..a.ncols()).flat_map(move |j| (0..a.nrows()).map(move |i| &a[(i, j)]))
}

/// `(A + Aᵀ) / 2`.
pub(crate) fn symmetrize(a: &Mat<f64>) -> Mat<f64> {
    Mat::from_fn(a.nrows(), a.ncols(), |i, j| 0.5 * (a[(i, j)] + a[(j, i)]))
}

/// A row-major slice as a faer matrix.
pub(crate) fn mat(rows: usize, cols: usize, a: &[f64]) -> Mat<f64> {
    Mat::from_fn(rows, cols, |i, j| a[i * cols + j])
}
