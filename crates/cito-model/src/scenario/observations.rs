//! Observation tables: the [`TableReader`] the caller supplies (the model crate reads
//! no file but the scenario), the [`ObservationFile`] a scenario names, and the
//! layout of its rows by step.

use super::fields::{BuildResult, Builder};
use std::path::{Path, PathBuf};

/// Reads named numeric columns of an observation table (CSV or Parquet). The model
/// crate does no file I/O beyond the scenario itself; the caller supplies this
/// (`cito-io` implements it). Any closure of the right shape is a reader.
pub trait TableReader {
    /// One `Vec<f64>` per requested column, in order; an error message otherwise.
    fn read_columns(&self, path: &Path, names: &[&str]) -> Result<Vec<Vec<f64>>, String>;
}

impl<F> TableReader for F
where
    F: Fn(&Path, &[&str]) -> Result<Vec<Vec<f64>>, String>,
{
    fn read_columns(&self, path: &Path, names: &[&str]) -> Result<Vec<Vec<f64>>, String> {
        self(path, names)
    }
}

/// What the observation potential needs to generate observations.
#[derive(Debug, Clone)]
pub struct ObservationFile {
    /// The file, resolved against the scenario's directory.
    pub path: PathBuf,
    /// The column holding the step index.
    pub step_column: String,
    /// The columns holding `y`, in order.
    pub columns: Vec<String>,
}

impl Builder<'_> {
    /// Reads the observations and lays them out by step; steps `1..=steps` must all be
    /// present.
    pub(super) fn observations(
        &self,
        reader: &dyn TableReader,
        file: &ObservationFile,
        n: usize,
        steps: usize,
    ) -> BuildResult<Vec<f64>> {
        let field = "potential.observations.file";
        let mut names: Vec<&str> = vec![file.step_column.as_str()];
        names.extend(file.columns.iter().map(String::as_str));
        let cols = reader
            .read_columns(&file.path, &names)
            .map_err(|e| self.err(field, format!("{}: {e}", file.path.display())))?;
        let (step_col, ys) = cols.split_first().expect("step column requested");
        let max_step = step_col.iter().fold(0.0f64, |a, b| a.max(*b));
        if max_step as usize > super::MAX_STEPS {
            return Err(self.err(
                field,
                format!(
                    "{}: step {max_step} is implausibly large",
                    file.path.display()
                ),
            ));
        }
        let mut y = vec![f64::NAN; (max_step as usize + 1).max(steps + 1) * n];
        let mut seen = vec![false; max_step as usize + 1];
        for (row, s) in step_col.iter().enumerate() {
            if !(*s >= 0.0 && s.fract() == 0.0) {
                return Err(self.err(
                    field,
                    format!(
                        "{}: row {row}: step `{s}` is not a non-negative integer",
                        file.path.display()
                    ),
                ));
            }
            let k = *s as usize;
            if seen[k] {
                return Err(self.err(
                    field,
                    format!("{}: step {k} appears twice", file.path.display()),
                ));
            }
            seen[k] = true;
            for j in 0..n {
                let v = ys[j][row];
                if !v.is_finite() {
                    return Err(self.err(
                        field,
                        format!(
                            "{}: column `{}`, step {k}: value {v} is not finite",
                            file.path.display(),
                            file.columns[j]
                        ),
                    ));
                }
                y[k * n + j] = v;
            }
        }
        if let Some(k) = (1..=steps).find(|&k| k >= seen.len() || !seen[k]) {
            return Err(self.err(
                field,
                format!(
                    "{}: no observation for step {k} (the run needs steps 1..={steps})",
                    file.path.display()
                ),
            ));
        }
        Ok(y)
    }
}
