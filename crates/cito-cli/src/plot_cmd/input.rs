//! A table to plot ([`Input`]): its kind and metadata, and its columns read through
//! `cito_io::ReadTable` with errors that name the file, the column and what the
//! figure needed it for.

use anyhow::{Result, bail};
use cito_io::ReadTable;
use cito_io::schema::{self, TableKind, meta};
use cito_model::{LoadOptions, Scenario};
use std::collections::HashMap;
use std::path::Path;

/// A table to plot: a file read (or a table built in memory by `cito figures`), with
/// its metadata.
#[derive(Clone, Copy)]
pub(crate) struct Input<'a> {
    table: &'a ReadTable,
}

impl<'a> Input<'a> {
    /// The table to plot.
    pub(crate) fn new(table: &'a ReadTable) -> Self {
        Input { table }
    }

    /// The file it came from (for messages).
    pub(super) fn path(&self) -> &'a Path {
        self.table.path()
    }

    pub(super) fn meta(&self, key: &str) -> Option<&'a str> {
        self.table.meta(key)
    }

    /// The column names, listed for a message.
    pub(super) fn column_list(&self) -> String {
        let names = self.table.column_names();
        if names.is_empty() {
            "no columns".into()
        } else {
            names.join(", ")
        }
    }

    /// The column names.
    pub(super) fn column_names(&self) -> Vec<&'a str> {
        self.table.column_names()
    }

    pub(super) fn has_column(&self, name: &str) -> bool {
        self.table.has_column(name)
    }

    /// Refuses a file whose `cito.kind` is not `kind` (files without one are judged by
    /// their columns), and an empty table.
    pub(super) fn expect(&self, kind: TableKind, what: &str) -> Result<()> {
        let kind = kind.name();
        if let Some(k) = self.table.kind()
            && k != kind
        {
            bail!(
                "{}: is a `{k}` file ({} = {k}), but this needs {what} ({} = {kind})",
                self.path().display(),
                schema::KIND_KEY,
                schema::KIND_KEY
            );
        }
        if self.table.num_columns() == 0 || self.table.num_rows() == 0 {
            bail!(
                "{}: the table has no rows; nothing to plot (expected {what})",
                self.path().display()
            );
        }
        Ok(())
    }

    /// Refuses a table without the column `name` (described as `what`); for a
    /// covariance column that a run of reduced statistics left out, says so.
    fn require(&self, name: &str, what: &str) -> Result<()> {
        if let Some((key, stats)) = self.table.omitted_by_stats(name) {
            let stats = stats.name();
            bail!(
                "{}: no column `{name}` ({what}): the run kept `{stats}` statistics \
                 ({key} = {stats}), which leave it out; rerun `cito run` with `--stats full` \
                 (or `--stats diag`, which keeps the variances)",
                self.path().display()
            );
        }
        if !self.table.has_column(name) {
            bail!(
                "{}: no column `{name}` ({what}); the file has: {}",
                self.path().display(),
                self.column_list()
            );
        }
        Ok(())
    }

    /// The numbers of column `name` (any float or integer type; `None` for a null or
    /// NaN).
    pub(super) fn f64s(&self, name: &str, what: &str) -> Result<Vec<Option<f64>>> {
        self.require(name, what)?;
        Ok(self.table.opt_f64_column(name)?)
    }

    /// The non-negative integers of column `name` (any integer type).
    pub(super) fn u64s(&self, name: &str, what: &str) -> Result<Vec<u64>> {
        self.require(name, what)?;
        Ok(self.table.u64_column(name)?)
    }

    /// The time of each row (column `t`, no nulls).
    pub(super) fn times(&self) -> Result<Vec<f64>> {
        let t = schema::ensemble::T;
        self.require(t, "the time of each row")?;
        Ok(self.table.f64_column(t)?)
    }

    /// The scenario in the metadata, if it parses.
    pub(super) fn scenario(&self) -> Option<Scenario> {
        let text = self.meta(meta::SCENARIO)?;
        let name = self.meta(meta::SCENARIO_NAME).unwrap_or("scenario");
        Scenario::from_toml(text, Path::new(name), &LoadOptions::default()).ok()
    }

    pub(super) fn scenario_name(&self) -> String {
        self.meta(meta::SCENARIO_NAME)
            .map(str::to_string)
            .or_else(|| {
                self.path()
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
            })
            .unwrap_or_default()
    }

    pub(super) fn sampler(&self) -> Option<&'a str> {
        self.meta(meta::SAMPLER)
    }

    /// Names of the state (or control) coordinates: the scenario's, else those of the
    /// columns starting with `prefix`.
    pub(super) fn names(&self, control: bool, prefix: &str) -> Vec<String> {
        if let Some(s) = self.scenario() {
            return if control {
                s.spec.control_names
            } else {
                s.spec.state_names
            };
        }
        self.table
            .column_names()
            .iter()
            .filter_map(|c| c.strip_prefix(prefix))
            .filter(|n| !n.is_empty())
            .map(str::to_string)
            .collect()
    }

    pub(super) fn x_label(&self) -> String {
        match self.scenario() {
            Some(s) => format!("time t  (Δt = {}, t₀ = {})", s.spec.dt, s.spec.t0),
            None => "time t".into(),
        }
    }

    /// Rows by step, for joining on `step`.
    pub(super) fn steps(&self, what: &str) -> Result<HashMap<u64, usize>> {
        let steps = self.u64s(schema::moments::STEP, what)?;
        Ok(steps.iter().enumerate().map(|(i, &s)| (s, i)).collect())
    }

    /// Warns when `other` is of another scenario than this table.
    pub(super) fn warn_mismatch(&self, other: &Input<'_>) {
        if let (Some(x), Some(y)) = (
            self.meta(meta::SCENARIO_NAME),
            other.meta(meta::SCENARIO_NAME),
        ) && x != y
        {
            eprintln!(
                "warning: {} is of scenario `{x}` but the reference {} is of `{y}`",
                self.path().display(),
                other.path().display()
            );
        }
    }
}

/// How a figure names the sampler of a file without `cito.sampler`.
pub(super) fn sampler_phrase(s: Option<&str>) -> &str {
    s.unwrap_or("Monte Carlo")
}
