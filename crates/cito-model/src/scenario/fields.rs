//! The checks of single fields of a scenario file: finite numbers, vectors and
//! matrices of the right shape, symmetric positive-definite matrices, names and
//! targets. Each error names the file and the dotted field.

use super::error::ScenarioError;
use super::toml_types::RawTarget;
use crate::dense::{NonPositivePivot, PIVOT_REL_TOL, asymmetry, cholesky_lower_checked};
use crate::error::ModelError;
use crate::potential::Target;
use std::path::Path;

/// Validates the parts of one file; every error it makes names `file`.
pub(super) struct Builder<'a> {
    /// The scenario file.
    pub(super) file: &'a Path,
}

pub(super) type BuildResult<T> = std::result::Result<T, ScenarioError>;

impl Builder<'_> {
    pub(super) fn err(&self, field: &str, message: impl Into<String>) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.file.to_path_buf(),
            field: field.to_string(),
            message: message.into(),
        }
    }

    /// A model constructor's result, its error reported against `field`. The field
    /// checks run first, so this only catches what they do not check.
    pub(super) fn constructed<T>(
        &self,
        field: &str,
        result: Result<T, ModelError>,
    ) -> BuildResult<T> {
        result.map_err(|e| self.err(field, e.to_string()))
    }

    pub(super) fn finite(&self, field: &str, v: f64) -> BuildResult<f64> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.err(field, format!("must be a finite number, found {v}")))
        }
    }

    pub(super) fn vector(&self, field: &str, v: &[f64], len: usize) -> BuildResult<Vec<f64>> {
        if v.len() != len {
            return Err(self.err(
                field,
                format!(
                    "expected {len} numbers (one per state coordinate), found {}",
                    v.len()
                ),
            ));
        }
        for (i, x) in v.iter().enumerate() {
            if !x.is_finite() {
                return Err(self.err(
                    &format!("{field}[{i}]"),
                    format!("must be finite, found {x}"),
                ));
            }
        }
        Ok(v.to_vec())
    }

    /// A `rows × cols` matrix as row-major data.
    pub(super) fn matrix(
        &self,
        field: &str,
        rows_in: &[Vec<f64>],
        rows: usize,
        cols: usize,
    ) -> BuildResult<Vec<f64>> {
        if rows_in.len() != rows {
            return Err(self.err(
                field,
                format!(
                    "expected a {rows} × {cols} matrix ({rows} rows), found {} rows",
                    rows_in.len()
                ),
            ));
        }
        let mut out = Vec::with_capacity(rows * cols);
        for (i, row) in rows_in.iter().enumerate() {
            if row.len() != cols {
                return Err(self.err(
                    field,
                    format!(
                        "expected a {rows} × {cols} matrix: row {i} has {} entries",
                        row.len()
                    ),
                ));
            }
            for (j, v) in row.iter().enumerate() {
                if !v.is_finite() {
                    return Err(self.err(
                        &format!("{field}[{i}][{j}]"),
                        format!("must be finite, found {v}"),
                    ));
                }
                out.push(*v);
            }
        }
        Ok(out)
    }

    /// A symmetric positive-definite `n × n` matrix; returns it and its Cholesky factor.
    pub(super) fn spd(
        &self,
        field: &str,
        rows_in: &[Vec<f64>],
        n: usize,
    ) -> BuildResult<(Vec<f64>, Vec<f64>)> {
        let a = self.matrix(field, rows_in, n, n)?;
        let asym = asymmetry(&a, n);
        if asym > 1e-12 {
            return Err(self.err(
                field,
                format!("must be symmetric (relative asymmetry {asym:.3e})"),
            ));
        }
        let l = self.positive_definite(field, &a, n)?;
        Ok((a, l))
    }

    /// The Cholesky factor of the symmetric `n × n` matrix `a`, refusing pivots
    /// `≤ PIVOT_REL_TOL · max_i a_ii` (a singular or nearly singular matrix; see
    /// [`PIVOT_REL_TOL`]); the error names the pivot.
    pub(super) fn positive_definite(
        &self,
        field: &str,
        a: &[f64],
        n: usize,
    ) -> BuildResult<Vec<f64>> {
        cholesky_lower_checked(a, n, PIVOT_REL_TOL).map_err(|e| {
            self.err(
                field,
                format!("must be positive definite, but {}", refused_pivot(&e)),
            )
        })
    }

    pub(super) fn names(&self, field: &str, names: &[String]) -> BuildResult<()> {
        if names.is_empty() {
            return Err(self.err(field, "needs at least one name"));
        }
        for (i, n) in names.iter().enumerate() {
            let ok = n
                .chars()
                .next()
                .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
                && n.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
            if !ok {
                return Err(self.err(
                    &format!("{field}[{i}]"),
                    format!("`{n}` is not a valid name (letters, digits and `_`, not starting with a digit)"),
                ));
            }
            if names[..i].contains(n) {
                return Err(self.err(&format!("{field}[{i}]"), format!("`{n}` appears twice")));
            }
        }
        Ok(())
    }

    pub(super) fn target(&self, field: &str, t: &RawTarget, m: usize) -> BuildResult<Target> {
        Ok(match t {
            RawTarget::Constant { value } => {
                Target::Constant(self.vector(&format!("{field}.value"), value, m)?)
            }
            RawTarget::Tanh {
                scale,
                rate,
                center,
            } => Target::Tanh {
                scale: self.vector(&format!("{field}.scale"), scale, m)?,
                rate: self.finite(&format!("{field}.rate"), *rate)?,
                center: self.finite(&format!("{field}.center"), *center)?,
            },
        })
    }
}

/// Why [`cholesky_lower_checked`] refused a matrix, for an error message.
pub(super) fn refused_pivot(e: &NonPositivePivot) -> String {
    format!(
        "its Cholesky pivot {} is {:.3e}, not above {:.3e} = {PIVOT_REL_TOL:e} × its largest \
         diagonal entry (the matrix is singular or nearly so)",
        e.index, e.pivot, e.threshold
    )
}
