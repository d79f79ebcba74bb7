//! [`ModelError`]: why a model type could not be constructed, and the checks the
//! validating constructors of [`crate::traits`], [`crate::drift`] and
//! [`crate::potential`] share.

use crate::dense::{NonPositivePivot, PIVOT_REL_TOL, asymmetry, cholesky_lower_checked};

/// Why a model type could not be constructed. Every variant names the offending
/// parameter (`param`, with its index when it is an entry, e.g. `a[3]`) and value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// A vector or matrix has the wrong number of entries.
    #[error("`{param}` must have {expected} entries, found {found}")]
    WrongLength {
        /// The parameter.
        param: String,
        /// The number of entries its dimensions require.
        expected: usize,
        /// The number it has.
        found: usize,
    },
    /// A vector of rows has a length that is not a multiple of the row length.
    #[error("`{param}` must have a multiple of {of} entries, found {found}")]
    NotMultiple {
        /// The parameter.
        param: String,
        /// The row length.
        of: usize,
        /// The number of entries it has.
        found: usize,
    },
    /// A dimension is too small (e.g. a residual with no component).
    #[error("`{param}` must be at least {min}, found {found}")]
    DimensionTooSmall {
        /// The dimension.
        param: String,
        /// Its least allowed value.
        min: usize,
        /// Its value.
        found: usize,
    },
    /// A value is NaN or infinite.
    #[error("`{param}` must be finite, found {value}")]
    NonFinite {
        /// The parameter or entry.
        param: String,
        /// Its value.
        value: f64,
    },
    /// A value that must be positive is not.
    #[error("`{param}` must be positive, found {value}")]
    NotPositive {
        /// The parameter or entry.
        param: String,
        /// Its value.
        value: f64,
    },
    /// A matrix that must be symmetric is not.
    #[error("`{param}` must be symmetric (relative asymmetry {asymmetry:.3e})")]
    NotSymmetric {
        /// The matrix.
        param: String,
        /// Largest `|a_ij − a_ji|` relative to the largest `|a_ij|`.
        asymmetry: f64,
    },
    /// A matrix that must be positive definite is not: a Cholesky pivot is at most
    /// [`crate::dense::PIVOT_REL_TOL`] times its largest diagonal entry.
    #[error(
        "`{param}` must be positive definite (Cholesky pivot {} is {:.3e}, not above {:.3e} = {:e} × the largest diagonal entry)",
        .pivot.index, .pivot.pivot, .pivot.threshold, PIVOT_REL_TOL
    )]
    NotPositiveDefinite {
        /// The matrix.
        param: String,
        /// The refused pivot.
        pivot: NonPositivePivot,
    },
    /// A time-dependent diffusion covariance `Q(t)` fails a check at one step
    /// ([`ModelSpec::check_diffusion_schedule`](crate::ModelSpec::check_diffusion_schedule)).
    #[error("the diffusion covariance at step {step} (t = {t}): {reason}")]
    DiffusionAtStep {
        /// The matrix (`q`, as in `reason`).
        param: String,
        /// The step `k` whose `Q(t_k)` fails.
        step: usize,
        /// Its time `t_k`.
        t: f64,
        /// The failed check (about the matrix `q`).
        reason: Box<ModelError>,
    },
}

/// Relative asymmetry above which a matrix is refused (as the scenario loader does).
const SYMMETRY_TOLERANCE: f64 = 1e-12;

/// `v` has `expected` entries.
pub(crate) fn check_len(param: &str, v: &[f64], expected: usize) -> Result<(), ModelError> {
    if v.len() == expected {
        Ok(())
    } else {
        Err(ModelError::WrongLength {
            param: param.to_string(),
            expected,
            found: v.len(),
        })
    }
}

/// A dimension `found ≥ min`.
pub(crate) fn check_dim(param: &str, found: usize, min: usize) -> Result<(), ModelError> {
    if found >= min {
        Ok(())
    } else {
        Err(ModelError::DimensionTooSmall {
            param: param.to_string(),
            min,
            found,
        })
    }
}

/// A finite scalar.
pub(crate) fn check_finite(param: &str, value: f64) -> Result<(), ModelError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(ModelError::NonFinite {
            param: param.to_string(),
            value,
        })
    }
}

/// Every entry of `v` finite; the error names the first that is not as `param[i]`.
pub(crate) fn check_all_finite(param: &str, v: &[f64]) -> Result<(), ModelError> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(ModelError::NonFinite {
            param: format!("{param}[{i}]"),
            value: v[i],
        }),
    }
}

/// A finite positive scalar.
pub(crate) fn check_positive(param: &str, value: f64) -> Result<(), ModelError> {
    check_finite(param, value)?;
    if value > 0.0 {
        Ok(())
    } else {
        Err(ModelError::NotPositive {
            param: param.to_string(),
            value,
        })
    }
}

/// A finite symmetric positive-definite `n × n` row-major matrix; returns its lower
/// Cholesky factor.
pub(crate) fn check_spd(param: &str, a: &[f64], n: usize) -> Result<Vec<f64>, ModelError> {
    check_len(param, a, n * n)?;
    check_all_finite(param, a)?;
    let asym = asymmetry(a, n);
    if asym > SYMMETRY_TOLERANCE {
        return Err(ModelError::NotSymmetric {
            param: param.to_string(),
            asymmetry: asym,
        });
    }
    cholesky_lower_checked(a, n, PIVOT_REL_TOL).map_err(|pivot| ModelError::NotPositiveDefinite {
        param: param.to_string(),
        pivot,
    })
}
