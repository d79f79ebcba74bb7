//! The schema of every table cito writes: for each table kind (the `cito.kind`
//! metadata value) its column names, in order, their types and nullability, and its
//! metadata keys.
//!
//! Writers build their tables with [`build`] from a kind's `columns(…)` list, so the
//! order, names and types live only here; the caller supplies the values by the
//! column's role (an enum per kind). Readers take the same names from the functions
//! of each kind's module (`ensemble::mean("x1")` is `mean_x1`) and read them with
//! [`ReadTable`](crate::ReadTable), which accepts any integer type for counts and
//! indices and any float type for values.
//!
//! Nullability: a `nullable` column may hold nulls (a missing value). The writer
//! stores a column that happens to hold no null as a required (non-nullable) Parquet
//! column, and one with a null as an optional one, so a reader must accept either;
//! a column declared non-nullable never holds a null ([`build`] refuses one).
//!
//! Names of matrix entries (`cov_<a>_<b>`) cover the upper triangle `a ≤ b` in the
//! order of the state (or control) names: `(0,0), (0,1), …, (0,m−1), (1,1), …`.

use arrow::datatypes::DataType;

use crate::table::{Column, ColumnData, Table};

/// The metadata key holding a table's kind (one of [`TableKind::name`]).
pub const KIND_KEY: &str = "cito.kind";

/// The type of a column, as the writer stores it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColumnType {
    /// Unsigned 64-bit integers (Arrow `UInt64`, Parquet `INT64` with `UINT_64`).
    U64,
    /// 64-bit floats (Arrow `Float64`, Parquet `DOUBLE`).
    F64,
    /// Flags (Arrow `Boolean`, Parquet `BOOLEAN`).
    Bool,
    /// UTF-8 strings (Arrow `Utf8`, Parquet `BYTE_ARRAY` with `STRING`).
    Str,
}

impl ColumnType {
    /// The Arrow type the writer uses.
    pub fn arrow_type(self) -> DataType {
        match self {
            ColumnType::U64 => DataType::UInt64,
            ColumnType::F64 => DataType::Float64,
            ColumnType::Bool => DataType::Boolean,
            ColumnType::Str => DataType::Utf8,
        }
    }

    /// The Arrow type's name: `UInt64`, `Float64`, `Boolean` or `Utf8`.
    pub fn name(self) -> &'static str {
        match self {
            ColumnType::U64 => "UInt64",
            ColumnType::F64 => "Float64",
            ColumnType::Bool => "Boolean",
            ColumnType::Str => "Utf8",
        }
    }

    /// The type of an in-memory column.
    pub fn of(data: &ColumnData) -> ColumnType {
        match data {
            ColumnData::U64(_) => ColumnType::U64,
            ColumnData::F64(_) => ColumnType::F64,
            ColumnData::Bool(_) => ColumnType::Bool,
            ColumnData::Str(_) => ColumnType::Str,
        }
    }
}

/// One column of a table kind: its name, type, whether it may hold nulls, and its
/// role (what the writer puts in it; an enum of the kind's module).
#[derive(Debug, Clone, PartialEq)]
pub struct ColumnSpec<R> {
    /// The column name.
    pub name: String,
    /// Its type.
    pub ty: ColumnType,
    /// Whether it may hold nulls.
    pub nullable: bool,
    /// What it holds.
    pub role: R,
}

impl<R> ColumnSpec<R> {
    fn new(name: impl Into<String>, ty: ColumnType, nullable: bool, role: R) -> Self {
        ColumnSpec {
            name: name.into(),
            ty,
            nullable,
            role,
        }
    }
    fn u64(name: impl Into<String>, role: R) -> Self {
        Self::new(name, ColumnType::U64, false, role)
    }
    fn f64(name: impl Into<String>, role: R) -> Self {
        Self::new(name, ColumnType::F64, false, role)
    }
    fn opt_f64(name: impl Into<String>, role: R) -> Self {
        Self::new(name, ColumnType::F64, true, role)
    }
    fn bool(name: impl Into<String>, role: R) -> Self {
        Self::new(name, ColumnType::Bool, false, role)
    }
    fn str(name: impl Into<String>, role: R) -> Self {
        Self::new(name, ColumnType::Str, false, role)
    }
}

/// The kinds of table cito writes, by their `cito.kind` value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TableKind {
    /// `cito moments`: the difference equations per step.
    Moments,
    /// `cito run --out`: the ensemble statistics per step.
    Ensemble,
    /// `cito run --paths-out`: kept paths, one row per path and step.
    Paths,
    /// `cito expect --out`: one row per start point.
    Expectation,
    /// `cito validate --report`: one row per case, statistic and step.
    Validation,
    /// `cito validate --calibrate --report`: one row per seed.
    Calibration,
    /// `cito run --shard I/N --out`: a shard's mergeable accumulators, one row per
    /// piece of the merge order and step (read by `cito merge`).
    Partial,
}

impl TableKind {
    /// Every kind.
    pub const ALL: [TableKind; 7] = [
        TableKind::Moments,
        TableKind::Ensemble,
        TableKind::Paths,
        TableKind::Expectation,
        TableKind::Validation,
        TableKind::Calibration,
        TableKind::Partial,
    ];

    /// The `cito.kind` value.
    pub fn name(self) -> &'static str {
        match self {
            TableKind::Moments => "moments",
            TableKind::Ensemble => "ensemble",
            TableKind::Paths => "paths",
            TableKind::Expectation => "expectation",
            TableKind::Validation => "validation",
            TableKind::Calibration => "calibration",
            TableKind::Partial => "partial",
        }
    }

    /// The kind of a `cito.kind` value.
    pub fn from_name(name: &str) -> Option<TableKind> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// The metadata keys a table of this kind carries, in the order written (keys
    /// that only some runs carry included; per-case keys of the validation and
    /// calibration reports are [`meta::case`]).
    pub fn metadata_keys(self) -> &'static [&'static str] {
        match self {
            TableKind::Moments => moments::METADATA,
            TableKind::Ensemble => ensemble::METADATA,
            TableKind::Paths => paths::METADATA,
            TableKind::Expectation => expectation::METADATA,
            TableKind::Validation => validation::METADATA,
            TableKind::Calibration => calibration::METADATA,
            TableKind::Partial => partial::METADATA,
        }
    }
}

/// A column whose values do not fit its [`ColumnSpec`] (a bug of the writer).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SchemaError {
    /// The values are of another type than the column's.
    #[error("column '{column}' is {expected} in the schema but was given {found} values")]
    Type {
        /// The column.
        column: String,
        /// Its type in the schema.
        expected: &'static str,
        /// The type of the values given.
        found: &'static str,
    },
    /// A null in a column the schema declares non-nullable.
    #[error("column '{column}' is not nullable in the schema but holds a null at row {row}")]
    Null {
        /// The column.
        column: String,
        /// The 0-based row.
        row: usize,
    },
}

/// Builds a table of the columns `specs`, in their order, asking `values` for the
/// values of each column by its role. Refuses values of another type than the
/// column's, and nulls in a non-nullable column.
pub fn build<R>(
    specs: &[ColumnSpec<R>],
    mut values: impl FnMut(&R) -> ColumnData,
) -> Result<Table, SchemaError> {
    let mut table = Table::new();
    for spec in specs {
        let data = values(&spec.role);
        let found = ColumnType::of(&data);
        if found != spec.ty {
            return Err(SchemaError::Type {
                column: spec.name.clone(),
                expected: spec.ty.name(),
                found: found.name(),
            });
        }
        if !spec.nullable {
            let null = match &data {
                ColumnData::U64(_) | ColumnData::Str(_) => None,
                ColumnData::F64(v) => v.iter().position(Option::is_none),
                ColumnData::Bool(v) => v.iter().position(Option::is_none),
            };
            if let Some(row) = null {
                return Err(SchemaError::Null {
                    column: spec.name.clone(),
                    row,
                });
            }
        }
        table.columns.push(Column {
            name: spec.name.clone(),
            data,
        });
    }
    Ok(table)
}

/// The names of the columns of `specs`, in order.
pub fn names<R>(specs: &[ColumnSpec<R>]) -> Vec<&str> {
    specs.iter().map(|s| s.name.as_str()).collect()
}

fn vector<R>(
    out: &mut Vec<ColumnSpec<R>>,
    prefix: &str,
    names: &[String],
    nullable: bool,
    role: impl Fn(usize) -> R,
) {
    for (c, n) in names.iter().enumerate() {
        out.push(ColumnSpec::new(
            format!("{prefix}{n}"),
            ColumnType::F64,
            nullable,
            role(c),
        ));
    }
}

fn triangle<R>(
    out: &mut Vec<ColumnSpec<R>>,
    prefix: &str,
    names: &[String],
    nullable: bool,
    role: impl Fn(usize, usize) -> R,
) {
    for i in 0..names.len() {
        for j in i..names.len() {
            out.push(ColumnSpec::new(
                pair(prefix, &names[i], &names[j]),
                ColumnType::F64,
                nullable,
                role(i, j),
            ));
        }
    }
}

fn pair(prefix: &str, a: &str, b: &str) -> String {
    format!("{prefix}{a}_{b}")
}

/// Metadata keys shared by the kinds.
pub mod meta {
    /// The cito version that wrote the file.
    pub const VERSION: &str = "cito.version";
    /// The table kind ([`super::KIND_KEY`]).
    pub const KIND: &str = super::KIND_KEY;
    /// The scenario's name.
    pub const SCENARIO_NAME: &str = "cito.scenario_name";
    /// The scenario's TOML text.
    pub const SCENARIO: &str = "cito.scenario";
    /// The sampler: free | weighted | closed-loop.
    pub const SAMPLER: &str = "cito.sampler";
    /// The seed.
    pub const SEED: &str = "cito.seed";
    /// The number of paths N.
    pub const PATHS: &str = "cito.paths";
    /// Paths per block.
    pub const BLOCK: &str = "cito.block";
    /// The number of steps K.
    pub const STEPS: &str = "cito.steps";
    /// Whether the run stopped at the first failed path.
    pub const STRICT: &str = "cito.strict";
    /// Weighted: the resampling scheme.
    pub const RESAMPLER: &str = "cito.resampler";
    /// Weighted: the ESS threshold R.
    pub const RESAMPLE_THRESHOLD: &str = "cito.resample_threshold";
    /// Closed-loop: `mean` (every path starts at x̂₀) or `drawn` (x₀ ~ N(x̂₀, P₀)).
    pub const CLOSED_LOOP_START: &str = "cito.closed_loop_start";
    /// Closed-loop: `shared` when the paths used one shared covariance (`--covariance
    /// shared`); absent for the default, a covariance per path.
    pub const CLOSED_LOOP_COVARIANCE: &str = "cito.closed_loop_covariance";
    /// Weighted: `guided` when the particles were proposed by the update of the
    /// difference equations (`--proposal guided`); absent for the default, the
    /// bootstrap proposal (the free process).
    pub const PROPOSAL: &str = "cito.proposal";
    /// Weighted, guided: how many particle moves of the whole run fell back to the
    /// bootstrap proposal because their update failed.
    pub const PROPOSAL_FALLBACKS: &str = "cito.proposal_fallbacks";
    /// The guided proposal's defensive mixture weight `β` (written only when `β > 0`).
    pub const PROPOSAL_DEFENSIVE: &str = "cito.proposal_defensive";
    /// Weighted, `--tempering α`: the ESS fraction each tempering increment keeps
    /// (absent without tempering).
    pub const TEMPERING: &str = "cito.tempering";
    /// Weighted, with tempering: the Metropolis–Hastings sweeps after each resampling
    /// between increments.
    pub const TEMPERING_MOVES: &str = "cito.tempering_moves";
    /// Weighted, with tempering: the transitions each move reaches back over.
    pub const TEMPERING_LAG: &str = "cito.tempering_lag";
    /// `cito run --stats`: the second moments of the states the run kept, `full`
    /// (every `cov_<a>_<b>`), `diag` (only `cov_<a>_<a>`) or `mean` (no `cov_`
    /// column); see [`super::ensemble::Stats`]. Written only when it is not `full`
    /// (a file without it has full statistics).
    pub const STATS: &str = "cito.stats";
    /// The same for the controls (`u_cov_` columns), written only when it differs from
    /// the states' level (by default the levels follow the state and the control
    /// dimension separately; without it the controls have the states' level).
    pub const CONTROL_STATS: &str = "cito.control_stats";
    /// `cito run --quantiles`: bins per coordinate of the quantile histograms.
    pub const QUANTILE_BINS: &str = "cito.quantile_bins";
    /// The command line that wrote the file, without the flags that cannot change its
    /// content (`--threads`, `--quiet`, `--no-clobber`) and without the output paths
    /// (`--out`, `--out-dir`, `--paths-out`, `--report`).
    pub const COMMAND: &str = "cito.command";
    /// The git commit the binary was built from (`unknown` outside a git checkout).
    pub const GIT_REVISION: &str = "cito.git_revision";
    /// An observation scenario's observation file: the scenario's `file`, resolved
    /// against the scenario's directory (e.g. `data/scenarios/../observations/x.csv`).
    pub const OBSERVATIONS_FILE: &str = "cito.observations_file";
    /// The SHA-256 of that file's bytes (hex).
    pub const OBSERVATIONS_SHA256: &str = "cito.observations_sha256";
    /// The values of the scenario's `[parameters]` after `--set`, `name=value`
    /// comma-separated in name order (values as [`number`]); absent when the
    /// scenario has none.
    pub const PARAMETERS: &str = "cito.parameters";

    /// A readable, exact decimal of `x` for a metadata value: plain (`0.05`,
    /// `123456`) for 0 and for 1e-4 ≤ |x| < 1e15, else Rust's shortest round-trip
    /// scientific form (`1.2345e-300`, `1e20`); NaN and infinities as `NaN`, `inf`,
    /// `-inf`. Parsing the text as an `f64` gives `x` back exactly.
    pub fn number(x: f64) -> String {
        let a = x.abs();
        if !x.is_finite() || x == 0.0 || (1e-4..1e15).contains(&a) {
            format!("{x}")
        } else {
            format!("{x:e}")
        }
    }

    /// The key `cito.case.<i>.<key>` of case `i` of a validation or calibration
    /// report (`key` one of [`super::validation::CASE_KEYS`]).
    pub fn case(i: usize, key: &str) -> String {
        format!("cito.case.{i}.{key}")
    }
}

/// `cito moments`: one row per step `k = 0..=K`.
///
/// `step, t, mean_<a>…, cov_<a>_<b>…, pred_mean_<a>…, pred_cov_<a>_<b>…, u_<u>…,
/// log_z_step, log_z, cl_mean_<a>…, cl_cov_<a>_<b>…, cl_u_mean_<u>…, cl_u_cov_<u>_<v>…`
pub mod moments {
    use super::{ColumnSpec, triangle, vector};

    /// The step index k (UInt64).
    pub const STEP: &str = "step";
    /// The time t_k.
    pub const T: &str = "t";
    /// Prefix of the filtered mean.
    pub const MEAN_PREFIX: &str = "mean_";
    /// Prefix of the filtered covariance.
    pub const COV_PREFIX: &str = "cov_";
    /// Prefix of the predicted mean.
    pub const PRED_MEAN_PREFIX: &str = "pred_mean_";
    /// Prefix of the predicted covariance.
    pub const PRED_COV_PREFIX: &str = "pred_cov_";
    /// Prefix of the control.
    pub const CONTROL_PREFIX: &str = "u_";
    /// Prefix of the closed-loop mean.
    pub const CL_MEAN_PREFIX: &str = "cl_mean_";
    /// Prefix of the closed-loop covariance.
    pub const CL_COV_PREFIX: &str = "cl_cov_";
    /// Prefix of the closed-loop control mean.
    pub const CL_U_MEAN_PREFIX: &str = "cl_u_mean_";
    /// Prefix of the closed-loop control covariance.
    pub const CL_U_COV_PREFIX: &str = "cl_u_cov_";
    /// log Z of the step.
    pub const LOG_Z_STEP: &str = "log_z_step";
    /// Cumulative log Z.
    pub const LOG_Z: &str = "log_z";

    /// Whether the update used the counter term (`true`/`false`).
    pub const COUNTER_TERM: &str = "cito.counter_term";

    /// The metadata keys, in order.
    pub const METADATA: &[&str] = &[
        super::meta::VERSION,
        super::meta::KIND,
        super::meta::GIT_REVISION,
        super::meta::COMMAND,
        super::meta::SCENARIO_NAME,
        super::meta::SCENARIO,
        super::meta::STEPS,
        super::meta::OBSERVATIONS_FILE,
        super::meta::OBSERVATIONS_SHA256,
        super::meta::PARAMETERS,
        COUNTER_TERM,
        super::meta::CLOSED_LOOP_START,
    ];

    /// `mean_<a>`.
    pub fn mean(a: &str) -> String {
        format!("{MEAN_PREFIX}{a}")
    }
    /// `cov_<a>_<b>`.
    pub fn cov(a: &str, b: &str) -> String {
        super::pair(COV_PREFIX, a, b)
    }
    /// `pred_mean_<a>`.
    pub fn pred_mean(a: &str) -> String {
        format!("{PRED_MEAN_PREFIX}{a}")
    }
    /// `pred_cov_<a>_<b>`.
    pub fn pred_cov(a: &str, b: &str) -> String {
        super::pair(PRED_COV_PREFIX, a, b)
    }
    /// `u_<u>`: the control of the difference equations.
    pub fn control(u: &str) -> String {
        format!("{CONTROL_PREFIX}{u}")
    }
    /// `cl_mean_<a>`.
    pub fn cl_mean(a: &str) -> String {
        format!("{CL_MEAN_PREFIX}{a}")
    }
    /// `cl_cov_<a>_<b>`.
    pub fn cl_cov(a: &str, b: &str) -> String {
        super::pair(CL_COV_PREFIX, a, b)
    }
    /// `cl_u_mean_<u>`.
    pub fn cl_u_mean(u: &str) -> String {
        format!("{CL_U_MEAN_PREFIX}{u}")
    }
    /// `cl_u_cov_<u>_<v>`.
    pub fn cl_u_cov(u: &str, v: &str) -> String {
        super::pair(CL_U_COV_PREFIX, u, v)
    }

    /// What a column holds (indices into the state or control names).
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Col {
        /// `step`.
        Step,
        /// `t`.
        T,
        /// `mean_<a>`.
        Mean(usize),
        /// `cov_<a>_<b>`.
        Cov(usize, usize),
        /// `pred_mean_<a>` (null without a prediction, at step 0).
        PredMean(usize),
        /// `pred_cov_<a>_<b>`.
        PredCov(usize, usize),
        /// `u_<u>` (null without a control).
        Control(usize),
        /// `log_z_step`.
        LogZStep,
        /// `log_z`.
        LogZ,
        /// `cl_mean_<a>` (null where the closed-loop moments are not defined).
        ClMean(usize),
        /// `cl_cov_<a>_<b>`.
        ClCov(usize, usize),
        /// `cl_u_mean_<u>`.
        ClUMean(usize),
        /// `cl_u_cov_<u>_<v>`.
        ClUCov(usize, usize),
    }

    /// The columns, in order, for these state and control names.
    pub fn columns(states: &[String], controls: &[String]) -> Vec<ColumnSpec<Col>> {
        let mut c = vec![ColumnSpec::u64(STEP, Col::Step), ColumnSpec::f64(T, Col::T)];
        vector(&mut c, MEAN_PREFIX, states, false, Col::Mean);
        triangle(&mut c, COV_PREFIX, states, false, Col::Cov);
        vector(&mut c, PRED_MEAN_PREFIX, states, true, Col::PredMean);
        triangle(&mut c, PRED_COV_PREFIX, states, true, Col::PredCov);
        vector(&mut c, CONTROL_PREFIX, controls, true, Col::Control);
        c.push(ColumnSpec::opt_f64(LOG_Z_STEP, Col::LogZStep));
        c.push(ColumnSpec::opt_f64(LOG_Z, Col::LogZ));
        vector(&mut c, CL_MEAN_PREFIX, states, true, Col::ClMean);
        triangle(&mut c, CL_COV_PREFIX, states, true, Col::ClCov);
        vector(&mut c, CL_U_MEAN_PREFIX, controls, true, Col::ClUMean);
        triangle(&mut c, CL_U_COV_PREFIX, controls, true, Col::ClUCov);
        c
    }
}

/// `cito run --out`: the ensemble statistics, one row per step `k = 0..=K`.
///
/// `step, t, mean_<a>…, cov_<a>_<b>…, n_paths, n_failed, ess, resampled,
/// log_z_step, log_z, u_mean_<u>…, u_cov_<u>_<v>…[, q05_<a>, q25_<a>, q50_<a>,
/// q75_<a>, q95_<a> for each state a]` (the quantile columns only when the run asked
/// for quantiles). A run with `--stats diag` has only the diagonal `cov_<a>_<a>…`
/// (`u_cov_<u>_<u>…`), one with `--stats mean` no `cov_` (`u_cov_`) column at all
/// ([`ensemble::Stats`], metadata [`meta::STATS`] and
/// [`meta::CONTROL_STATS`]).
pub mod ensemble {
    use super::{ColumnSpec, ColumnType, triangle, vector};

    /// Which covariance columns an ensemble table has: the level of statistics of
    /// `cito run --stats`, recorded in [`super::meta::STATS`] (states) and
    /// [`super::meta::CONTROL_STATS`] (controls, when it differs).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
    pub enum Stats {
        /// `full`: every `cov_<a>_<b>`, `a ≤ b`.
        #[default]
        Full,
        /// `diag`: only `cov_<a>_<a>`.
        Diag,
        /// `mean`: no covariance column.
        Mean,
    }

    impl Stats {
        /// Every level.
        pub const ALL: [Stats; 3] = [Stats::Full, Stats::Diag, Stats::Mean];

        /// The metadata value: `full`, `diag` or `mean`.
        pub fn name(self) -> &'static str {
            match self {
                Stats::Full => "full",
                Stats::Diag => "diag",
                Stats::Mean => "mean",
            }
        }

        /// The level of a metadata value.
        pub fn from_name(name: &str) -> Option<Stats> {
            Self::ALL.into_iter().find(|s| s.name() == name)
        }

        /// Whether a table of this level has the covariance column
        /// `<prefix><a>_<b>` of the entry `(i, j)`, `i ≤ j`.
        pub fn keeps(self, i: usize, j: usize) -> bool {
            match self {
                Stats::Full => true,
                Stats::Diag => i == j,
                Stats::Mean => false,
            }
        }

        /// Whether a table of this level leaves out the column `name` of prefix
        /// `prefix` (`cov_` or `u_cov_`): every such column at level mean, the
        /// off-diagonal ones (`<prefix><a>_<b>` with `a ≠ b`) at level diag.
        pub fn omits(self, prefix: &str, name: &str) -> bool {
            let Some(pair) = name.strip_prefix(prefix) else {
                return false;
            };
            match self {
                Stats::Full => false,
                Stats::Mean => true,
                Stats::Diag => {
                    // `<a>_<a>`: odd length 2|a| + 1, `_` in the middle, equal halves.
                    let b = pair.as_bytes();
                    let h = b.len() / 2;
                    let diagonal = b.len() % 2 == 1 && b[h] == b'_' && b[..h] == b[h + 1..];
                    !diagonal
                }
            }
        }
    }

    /// The step index k (UInt64).
    pub const STEP: &str = "step";
    /// The time t_k.
    pub const T: &str = "t";
    /// Prefix of the ensemble mean.
    pub const MEAN_PREFIX: &str = "mean_";
    /// Prefix of the ensemble covariance.
    pub const COV_PREFIX: &str = "cov_";
    /// Paths alive at the step (UInt64).
    pub const N_PATHS: &str = "n_paths";
    /// Paths failed so far (UInt64).
    pub const N_FAILED: &str = "n_failed";
    /// The effective sample size.
    pub const ESS: &str = "ess";
    /// Whether the weighted sampler resampled at the step (Boolean, null otherwise).
    pub const RESAMPLED: &str = "resampled";
    /// log Ẑ of the step.
    pub const LOG_Z_STEP: &str = "log_z_step";
    /// Cumulative log Ẑ.
    pub const LOG_Z: &str = "log_z";
    /// Prefix of the mean control (closed-loop).
    pub const U_MEAN_PREFIX: &str = "u_mean_";
    /// Prefix of the control covariance (closed-loop).
    pub const U_COV_PREFIX: &str = "u_cov_";
    /// The quantile levels, in percent, of the `q<level>_<a>` columns.
    pub const QUANTILE_LEVELS: [u32; 5] = [5, 25, 50, 75, 95];
    /// Tempered runs: the increments the step's factor was split into.
    pub const TEMPER_INCREMENTS: &str = "temper_increments";
    /// Tempered runs: the acceptance rate of the step's moves (null without a move).
    pub const TEMPER_ACCEPTANCE: &str = "temper_acceptance";
    /// Tempered runs: the fewest distinct ancestors of the step's resamplings between
    /// increments (null without one).
    pub const TEMPER_DISTINCT: &str = "temper_distinct";

    /// The metadata keys, in order (`resampler` and `resample_threshold` for a
    /// weighted run, `proposal` and `proposal_fallbacks` for a guided one,
    /// `closed_loop_start` for a closed-loop one, `closed_loop_covariance` for a
    /// shared one, `control_stats` when it differs from `stats`, `quantile_bins` with
    /// quantiles).
    pub const METADATA: &[&str] = &[
        super::meta::VERSION,
        super::meta::KIND,
        super::meta::GIT_REVISION,
        super::meta::COMMAND,
        super::meta::SCENARIO_NAME,
        super::meta::SCENARIO,
        super::meta::STEPS,
        super::meta::OBSERVATIONS_FILE,
        super::meta::OBSERVATIONS_SHA256,
        super::meta::PARAMETERS,
        super::meta::SAMPLER,
        super::meta::SEED,
        super::meta::PATHS,
        super::meta::BLOCK,
        super::meta::STRICT,
        super::meta::RESAMPLER,
        super::meta::RESAMPLE_THRESHOLD,
        super::meta::PROPOSAL,
        super::meta::PROPOSAL_DEFENSIVE,
        super::meta::TEMPERING,
        super::meta::TEMPERING_MOVES,
        super::meta::TEMPERING_LAG,
        super::meta::CLOSED_LOOP_START,
        super::meta::CLOSED_LOOP_COVARIANCE,
        super::meta::STATS,
        super::meta::CONTROL_STATS,
        super::meta::QUANTILE_BINS,
        super::meta::PROPOSAL_FALLBACKS,
    ];

    /// `mean_<a>`.
    pub fn mean(a: &str) -> String {
        format!("{MEAN_PREFIX}{a}")
    }
    /// `cov_<a>_<b>`.
    pub fn cov(a: &str, b: &str) -> String {
        super::pair(COV_PREFIX, a, b)
    }
    /// `u_mean_<u>`.
    pub fn u_mean(u: &str) -> String {
        format!("{U_MEAN_PREFIX}{u}")
    }
    /// `u_cov_<u>_<v>`.
    pub fn u_cov(u: &str, v: &str) -> String {
        super::pair(U_COV_PREFIX, u, v)
    }
    /// `q<level>_<a>`, the level in percent with two digits: `quantile(5, "x1")` is
    /// `q05_x1`.
    pub fn quantile(level: u32, a: &str) -> String {
        format!("q{level:02}_{a}")
    }

    /// What a column holds (indices into the state or control names, and into
    /// [`QUANTILE_LEVELS`]).
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Col {
        /// `step`.
        Step,
        /// `t`.
        T,
        /// `mean_<a>` (null when no path is alive).
        Mean(usize),
        /// `cov_<a>_<b>`.
        Cov(usize, usize),
        /// `n_paths`.
        NPaths,
        /// `n_failed`.
        NFailed,
        /// `ess`.
        Ess,
        /// `resampled`.
        Resampled,
        /// `log_z_step`.
        LogZStep,
        /// `log_z`.
        LogZ,
        /// `u_mean_<u>` (null but for a closed-loop run).
        UMean(usize),
        /// `u_cov_<u>_<v>`.
        UCov(usize, usize),
        /// `q<level>_<a>`: `Quantile(level index, state index)`.
        Quantile(usize, usize),
        /// `temper_increments`.
        TemperIncrements,
        /// `temper_acceptance`.
        TemperAcceptance,
        /// `temper_distinct`.
        TemperDistinct,
    }

    /// The columns of a tempered run (`--tempering`), after all others: the
    /// UInt64 `temper_increments`, and the nullable Float64 `temper_acceptance` and
    /// `temper_distinct` (a count, Float64 so that a step without a resampling can be
    /// null).
    pub fn tempering_columns() -> Vec<ColumnSpec<Col>> {
        vec![
            ColumnSpec::u64(TEMPER_INCREMENTS, Col::TemperIncrements),
            ColumnSpec::opt_f64(TEMPER_ACCEPTANCE, Col::TemperAcceptance),
            ColumnSpec::opt_f64(TEMPER_DISTINCT, Col::TemperDistinct),
        ]
    }

    /// The columns, in order, for these state and control names, of a run with full
    /// statistics; with `quantiles`, the [`quantile_columns`] at the end.
    pub fn columns(
        states: &[String],
        controls: &[String],
        quantiles: bool,
    ) -> Vec<ColumnSpec<Col>> {
        columns_with(states, controls, quantiles, Stats::Full, Stats::Full)
    }

    /// [`columns`] of a run that kept the statistics `stats` of the states and
    /// `control_stats` of the controls: the `cov_` (`u_cov_`) columns those keep
    /// ([`Stats::keeps`]), in the same order.
    pub fn columns_with(
        states: &[String],
        controls: &[String],
        quantiles: bool,
        stats: Stats,
        control_stats: Stats,
    ) -> Vec<ColumnSpec<Col>> {
        let mut c = vec![ColumnSpec::u64(STEP, Col::Step), ColumnSpec::f64(T, Col::T)];
        vector(&mut c, MEAN_PREFIX, states, true, Col::Mean);
        kept_triangle(&mut c, COV_PREFIX, states, stats, Col::Cov);
        c.push(ColumnSpec::u64(N_PATHS, Col::NPaths));
        c.push(ColumnSpec::u64(N_FAILED, Col::NFailed));
        c.push(ColumnSpec::f64(ESS, Col::Ess));
        c.push(ColumnSpec::new(
            RESAMPLED,
            ColumnType::Bool,
            true,
            Col::Resampled,
        ));
        c.push(ColumnSpec::opt_f64(LOG_Z_STEP, Col::LogZStep));
        c.push(ColumnSpec::opt_f64(LOG_Z, Col::LogZ));
        vector(&mut c, U_MEAN_PREFIX, controls, true, Col::UMean);
        kept_triangle(&mut c, U_COV_PREFIX, controls, control_stats, Col::UCov);
        if quantiles {
            c.extend(quantile_columns(states));
        }
        c
    }

    /// The nullable covariance columns of `names` that `stats` keeps.
    fn kept_triangle(
        out: &mut Vec<ColumnSpec<Col>>,
        prefix: &str,
        names: &[String],
        stats: Stats,
        role: impl Fn(usize, usize) -> Col,
    ) {
        let mut all = Vec::new();
        triangle(&mut all, prefix, names, true, role);
        out.extend(all.into_iter().filter(|s| match s.role {
            Col::Cov(i, j) | Col::UCov(i, j) => stats.keeps(i, j),
            _ => true,
        }));
    }

    /// The quantile columns: for each state `a` in order, for each level of
    /// [`QUANTILE_LEVELS`], the nullable Float64 `q<level>_<a>` (`q05_x1, q25_x1,
    /// q50_x1, q75_x1, q95_x1, q05_x2, …`).
    pub fn quantile_columns(states: &[String]) -> Vec<ColumnSpec<Col>> {
        let mut c = Vec::new();
        for (s, a) in states.iter().enumerate() {
            for (l, &level) in QUANTILE_LEVELS.iter().enumerate() {
                c.push(ColumnSpec::opt_f64(quantile(level, a), Col::Quantile(l, s)));
            }
        }
        c
    }
}

/// `cito run --shard I/N --out part.parquet`: the mergeable accumulators of one
/// shard of a free or closed-loop run (README, "Scaling out"). One row per piece of
/// the merge order and step; the columns of the states' moments (`x_…`) and of the
/// controls' (`u_…`, closed-loop only) are the stored fields of the accumulator, the
/// vectors by index (`x_pivot_0`, …). The metadata are those of the merged file
/// (`cito.kind = partial`) followed by the shard's keys.
pub mod partial {
    use super::{ColumnSpec, ColumnType};

    /// The piece's kind: `node`, `prefix` or `block`.
    pub const PIECE: &str = "piece";
    /// Node: its level; prefix: its chunk; block: its index.
    pub const PIECE_A: &str = "piece_a";
    /// Node: its index; prefix: its length in blocks; block: 0.
    pub const PIECE_B: &str = "piece_b";
    /// The step index k.
    pub const STEP: &str = "step";
    /// The time t_k.
    pub const T: &str = "t";
    /// Paths failed.
    pub const N_FAILED: &str = "n_failed";
    /// Proposal fallbacks.
    pub const N_FALLBACK: &str = "n_fallback";
    /// `ln Σ w` of the incoming weights (null for `−∞`: no weights).
    pub const LOG_W_IN: &str = "log_w_in";
    /// Prefix of the states' accumulator columns.
    pub const STATES: &str = "x_";
    /// Prefix of the controls' accumulator columns.
    pub const CONTROLS: &str = "u_";
    /// Piece kinds, as written in [`PIECE`].
    pub const PIECE_NODE: &str = "node";
    /// See [`PIECE_NODE`].
    pub const PIECE_PREFIX: &str = "prefix";
    /// See [`PIECE_NODE`].
    pub const PIECE_BLOCK: &str = "block";

    /// `I/N`: which shard of how many.
    pub const SHARD: &str = "cito.shard";
    /// `a..b`: the shard's blocks.
    pub const SHARD_BLOCKS: &str = "cito.shard_blocks";
    /// `p..q`: the shard's paths.
    pub const SHARD_PATHS: &str = "cito.shard_paths";
    /// The run's number of blocks.
    pub const BLOCKS: &str = "cito.blocks";
    /// The state names, comma-separated.
    pub const STATE_NAMES: &str = "cito.state_names";
    /// The control names, comma-separated (closed-loop).
    pub const CONTROL_NAMES: &str = "cito.control_names";
    /// The kind of the merged file: `ensemble` (`cito run --shard`) or `expectation`
    /// (`cito expect --shard`).
    pub const MERGES_TO: &str = "cito.merges_to";
    /// Expectations: the number of start points (the shard's range is of the
    /// `(start point, block)` pairs, start-major).
    pub const STARTS: &str = "cito.starts";
    /// Expectations: `log Π_k N_k`, applied at the merge.
    pub const LOG_NORMALISER: &str = "cito.log_normaliser";
    /// The keys that differ between the shards of one run (everything else is the
    /// run's identity and must agree).
    pub const SHARD_KEYS: &[&str] = &[SHARD, SHARD_BLOCKS, SHARD_PATHS];
    /// The keys a partial file adds to its merged file's metadata.
    pub const ADDED: &[&str] = &[
        MERGES_TO,
        SHARD,
        SHARD_BLOCKS,
        SHARD_PATHS,
        BLOCKS,
        STARTS,
        LOG_NORMALISER,
        STATE_NAMES,
        CONTROL_NAMES,
    ];

    /// The metadata keys, in order: the merged file's (ensemble or expectation), then
    /// the keys of [`ADDED`] it carries.
    pub const METADATA: &[&str] = &[
        super::meta::VERSION,
        super::meta::KIND,
        super::meta::GIT_REVISION,
        super::meta::COMMAND,
        super::meta::SCENARIO_NAME,
        super::meta::SCENARIO,
        super::meta::STEPS,
        super::meta::OBSERVATIONS_FILE,
        super::meta::OBSERVATIONS_SHA256,
        super::meta::PARAMETERS,
        super::meta::SAMPLER,
        super::meta::SEED,
        super::meta::PATHS,
        super::meta::BLOCK,
        super::meta::STRICT,
        super::meta::CLOSED_LOOP_START,
        super::meta::CLOSED_LOOP_COVARIANCE,
        super::meta::STATS,
        super::meta::CONTROL_STATS,
        super::expectation::TERMINAL,
        super::expectation::EXACT,
        super::expectation::ESS_WARNING,
        MERGES_TO,
        SHARD,
        SHARD_BLOCKS,
        SHARD_PATHS,
        BLOCKS,
        STARTS,
        LOG_NORMALISER,
        STATE_NAMES,
        CONTROL_NAMES,
    ];

    /// Which accumulator a column belongs to.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Part {
        /// The states' (`x_`).
        States,
        /// The controls' (`u_`).
        Controls,
    }

    impl Part {
        fn prefix(self) -> &'static str {
            match self {
                Part::States => STATES,
                Part::Controls => CONTROLS,
            }
        }
    }

    /// What a column holds.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Col {
        /// `piece`.
        Piece,
        /// `piece_a`.
        PieceA,
        /// `piece_b`.
        PieceB,
        /// `step`.
        Step,
        /// `t`.
        T,
        /// `n_failed`.
        NFailed,
        /// `n_fallback`.
        NFallback,
        /// `log_w_in`.
        LogWIn,
        /// `<part>count`.
        Count(Part),
        /// `<part>log_shift`.
        LogShift(Part),
        /// `<part>sum_w`.
        SumW(Part),
        /// `<part>sum_w2`.
        SumW2(Part),
        /// `<part>pivot_<i>`.
        Pivot(Part, usize),
        /// `<part>mean_<i>`.
        Mean(Part, usize),
        /// `<part>com_<i>`: the co-moments the level keeps, in the accumulator's order.
        Com(Part, usize),
    }

    /// The columns of one accumulator: dimension `m`, `com` co-moments.
    fn accumulator(out: &mut Vec<ColumnSpec<Col>>, part: Part, m: usize, com: usize) {
        let p = part.prefix();
        out.push(ColumnSpec::u64(format!("{p}count"), Col::Count(part)));
        out.push(ColumnSpec::f64(
            format!("{p}log_shift"),
            Col::LogShift(part),
        ));
        out.push(ColumnSpec::f64(format!("{p}sum_w"), Col::SumW(part)));
        out.push(ColumnSpec::f64(format!("{p}sum_w2"), Col::SumW2(part)));
        for i in 0..m {
            out.push(ColumnSpec::f64(
                format!("{p}pivot_{i}"),
                Col::Pivot(part, i),
            ));
        }
        for i in 0..m {
            out.push(ColumnSpec::f64(format!("{p}mean_{i}"), Col::Mean(part, i)));
        }
        for i in 0..com {
            out.push(ColumnSpec::f64(format!("{p}com_{i}"), Col::Com(part, i)));
        }
    }

    /// Expectations (`cito expect --shard`): the start point.
    pub const START: &str = "start";
    /// Expectations: prefix of the start point's coordinates (`start_x_0`, …).
    pub const START_X: &str = "start_x_";
    /// Expectations: the closed form at the start point (null off the exact case).
    pub const CLOSED_FORM: &str = "closed_form";
    /// Expectations: values pushed.
    pub const N: &str = "n";
    /// Expectations: paths of discount zero.
    pub const N_KILLED: &str = "n_killed";
    /// Expectations: the accumulator's float fields (`log_scale`, `mean`, `m2`,
    /// `log_w`, `log_w2`; a null log is `−∞`).
    pub const EXPECT_FIELDS: [&str; 5] = ["log_scale", "mean", "m2", "log_w", "log_w2"];

    /// What a column of an expectation's partial file holds.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum ExpectCol {
        /// `start`.
        Start,
        /// `start_x_<i>`.
        StartX(usize),
        /// `closed_form`.
        ClosedForm,
        /// `piece`.
        Piece,
        /// `piece_a`.
        PieceA,
        /// `piece_b`.
        PieceB,
        /// `n`.
        N,
        /// `n_failed`.
        NFailed,
        /// `n_killed`.
        NKilled,
        /// One of [`EXPECT_FIELDS`] (nullable: the logs may be `−∞`).
        Field(usize),
    }

    /// The columns of an expectation's partial file, for dimension `m`.
    pub fn expectation_columns(m: usize) -> Vec<ColumnSpec<ExpectCol>> {
        let mut c = vec![ColumnSpec::u64(START, ExpectCol::Start)];
        for i in 0..m {
            c.push(ColumnSpec::f64(
                format!("{START_X}{i}"),
                ExpectCol::StartX(i),
            ));
        }
        c.push(ColumnSpec::opt_f64(CLOSED_FORM, ExpectCol::ClosedForm));
        c.push(ColumnSpec::new(
            PIECE,
            ColumnType::Str,
            false,
            ExpectCol::Piece,
        ));
        c.push(ColumnSpec::u64(PIECE_A, ExpectCol::PieceA));
        c.push(ColumnSpec::u64(PIECE_B, ExpectCol::PieceB));
        c.push(ColumnSpec::u64(N, ExpectCol::N));
        c.push(ColumnSpec::u64(N_FAILED, ExpectCol::NFailed));
        c.push(ColumnSpec::u64(N_KILLED, ExpectCol::NKilled));
        for (i, f) in EXPECT_FIELDS.iter().enumerate() {
            c.push(ColumnSpec::opt_f64(*f, ExpectCol::Field(i)));
        }
        c
    }

    /// The columns, in order: the states' accumulator of dimension `m` with `com`
    /// co-moments, and the controls' (`(p, com)`) when the sampler reports controls.
    pub fn columns(m: usize, com: usize, controls: Option<(usize, usize)>) -> Vec<ColumnSpec<Col>> {
        let mut c = vec![
            ColumnSpec::new(PIECE, ColumnType::Str, false, Col::Piece),
            ColumnSpec::u64(PIECE_A, Col::PieceA),
            ColumnSpec::u64(PIECE_B, Col::PieceB),
            ColumnSpec::u64(STEP, Col::Step),
            ColumnSpec::f64(T, Col::T),
            ColumnSpec::u64(N_FAILED, Col::NFailed),
            ColumnSpec::u64(N_FALLBACK, Col::NFallback),
            ColumnSpec::opt_f64(LOG_W_IN, Col::LogWIn),
        ];
        accumulator(&mut c, Part::States, m, com);
        if let Some((p, com)) = controls {
            accumulator(&mut c, Part::Controls, p, com);
        }
        c
    }
}

/// `cito run --paths-out` (and `cito figures --keep-data`): kept paths in long
/// format, one row per path and kept step.
///
/// `path, step, t, x_<a>…, u_<u>…, log_w` and, in a weighted run's file, `ancestor`
pub mod paths {
    use super::{ColumnSpec, vector};

    /// The path index (UInt64).
    pub const PATH: &str = "path";
    /// The step index (UInt64).
    pub const STEP: &str = "step";
    /// The time.
    pub const T: &str = "t";
    /// Prefix of the state.
    pub const STATE_PREFIX: &str = "x_";
    /// Prefix of the control.
    pub const CONTROL_PREFIX: &str = "u_";
    /// The log weight (weighted runs).
    pub const LOG_W: &str = "log_w";
    /// Weighted runs only (UInt64): the path index, at the previous recorded step, of
    /// the particle this row's particle descends from (through the resamplings in
    /// between); at the first recorded step, the row's own path index.
    pub const ANCESTOR: &str = "ancestor";
    /// Paths kept (`--keep`).
    pub const KEEP: &str = "cito.keep";
    /// Every how many steps a row is kept (`--every`).
    pub const EVERY: &str = "cito.every";

    /// The metadata keys, in order: those of the ensemble, then `keep`, `every`.
    pub const METADATA: &[&str] = &[
        super::meta::VERSION,
        super::meta::KIND,
        super::meta::GIT_REVISION,
        super::meta::COMMAND,
        super::meta::SCENARIO_NAME,
        super::meta::SCENARIO,
        super::meta::STEPS,
        super::meta::OBSERVATIONS_FILE,
        super::meta::OBSERVATIONS_SHA256,
        super::meta::PARAMETERS,
        super::meta::SAMPLER,
        super::meta::SEED,
        super::meta::PATHS,
        super::meta::BLOCK,
        super::meta::STRICT,
        super::meta::RESAMPLER,
        super::meta::RESAMPLE_THRESHOLD,
        super::meta::PROPOSAL,
        super::meta::PROPOSAL_DEFENSIVE,
        super::meta::TEMPERING,
        super::meta::TEMPERING_MOVES,
        super::meta::TEMPERING_LAG,
        super::meta::CLOSED_LOOP_START,
        super::meta::CLOSED_LOOP_COVARIANCE,
        super::meta::STATS,
        super::meta::CONTROL_STATS,
        super::meta::QUANTILE_BINS,
        super::meta::PROPOSAL_FALLBACKS,
        KEEP,
        EVERY,
    ];

    /// `x_<a>`.
    pub fn state(a: &str) -> String {
        format!("{STATE_PREFIX}{a}")
    }
    /// `u_<u>`.
    pub fn control(u: &str) -> String {
        format!("{CONTROL_PREFIX}{u}")
    }

    /// What a column holds.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Col {
        /// `path`.
        Path,
        /// `step`.
        Step,
        /// `t`.
        T,
        /// `x_<a>` (null after the path failed).
        State(usize),
        /// `u_<u>` (null but for closed-loop paths).
        Control(usize),
        /// `log_w` (null but for weighted paths).
        LogW,
        /// `ancestor` (weighted paths only).
        Ancestor,
    }

    /// The columns, in order; `ancestry`: the file of a particle system (a weighted
    /// run), whose rows carry their ancestors.
    pub fn columns(states: &[String], controls: &[String], ancestry: bool) -> Vec<ColumnSpec<Col>> {
        let mut c = vec![
            ColumnSpec::u64(PATH, Col::Path),
            ColumnSpec::u64(STEP, Col::Step),
            ColumnSpec::f64(T, Col::T),
        ];
        vector(&mut c, STATE_PREFIX, states, true, Col::State);
        vector(&mut c, CONTROL_PREFIX, controls, true, Col::Control);
        c.push(ColumnSpec::opt_f64(LOG_W, Col::LogW));
        if ancestry {
            c.push(ColumnSpec::u64(ANCESTOR, Col::Ancestor));
        }
        c
    }
}

/// `cito expect --out`: one row per start point.
///
/// `point, x_<a>…, estimate, std_error, log_estimate, closed_form, ess, n_killed,
/// n_failed, degenerate`
pub mod expectation {
    use super::{ColumnSpec, vector};

    /// The start point's index (UInt64).
    pub const POINT: &str = "point";
    /// Prefix of the start point's coordinates.
    pub const STATE_PREFIX: &str = "x_";
    /// The Monte Carlo estimate of C_0(x).
    pub const ESTIMATE: &str = "estimate";
    /// Its standard error.
    pub const STD_ERROR: &str = "std_error";
    /// Its logarithm.
    pub const LOG_ESTIMATE: &str = "log_estimate";
    /// The closed form (linear-Gaussian scenarios with a Gaussian terminal).
    pub const CLOSED_FORM: &str = "closed_form";
    /// The ESS of the discount weights.
    pub const ESS: &str = "ess";
    /// Paths killed (UInt64).
    pub const N_KILLED: &str = "n_killed";
    /// Paths failed (UInt64).
    pub const N_FAILED: &str = "n_failed";
    /// Whether the estimate's discount ESS is below `cito.ess_warning` (a degenerate,
    /// unreliable estimate).
    pub const DEGENERATE: &str = "degenerate";
    /// The terminal function.
    pub const TERMINAL: &str = "cito.terminal";
    /// Whether the closed form was computed.
    pub const EXACT: &str = "cito.exact";
    /// The discount ESS below which an estimate is flagged `degenerate` (and warned
    /// about).
    pub const ESS_WARNING: &str = "cito.ess_warning";

    /// The metadata keys, in order.
    pub const METADATA: &[&str] = &[
        super::meta::VERSION,
        super::meta::KIND,
        super::meta::GIT_REVISION,
        super::meta::COMMAND,
        super::meta::SCENARIO_NAME,
        super::meta::SCENARIO,
        super::meta::STEPS,
        super::meta::OBSERVATIONS_FILE,
        super::meta::OBSERVATIONS_SHA256,
        super::meta::PARAMETERS,
        TERMINAL,
        super::meta::SEED,
        super::meta::PATHS,
        super::meta::BLOCK,
        EXACT,
        ESS_WARNING,
    ];

    /// `x_<a>`.
    pub fn state(a: &str) -> String {
        format!("{STATE_PREFIX}{a}")
    }

    /// What a column holds.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Col {
        /// `point`.
        Point,
        /// `x_<a>`.
        State(usize),
        /// `estimate`.
        Estimate,
        /// `std_error`.
        StdError,
        /// `log_estimate`.
        LogEstimate,
        /// `closed_form`.
        ClosedForm,
        /// `ess`.
        Ess,
        /// `n_killed`.
        NKilled,
        /// `n_failed`.
        NFailed,
        /// `degenerate`.
        Degenerate,
    }

    /// The columns, in order.
    pub fn columns(states: &[String]) -> Vec<ColumnSpec<Col>> {
        let mut c = vec![ColumnSpec::u64(POINT, Col::Point)];
        vector(&mut c, STATE_PREFIX, states, false, Col::State);
        c.extend([
            ColumnSpec::opt_f64(ESTIMATE, Col::Estimate),
            ColumnSpec::opt_f64(STD_ERROR, Col::StdError),
            ColumnSpec::opt_f64(LOG_ESTIMATE, Col::LogEstimate),
            ColumnSpec::opt_f64(CLOSED_FORM, Col::ClosedForm),
            ColumnSpec::f64(ESS, Col::Ess),
            ColumnSpec::u64(N_KILLED, Col::NKilled),
            ColumnSpec::u64(N_FAILED, Col::NFailed),
            ColumnSpec::bool(DEGENERATE, Col::Degenerate),
        ]);
        c
    }
}

/// `cito validate --report`: one row per case, statistic and checked step (the
/// long form). `cito plot validation` also reads a wide form: `step`, `t` and per
/// statistic `S` the columns [`stat`](validation::stat), [`p`](validation::p),
/// [`p_adj`](validation::p_adj).
///
/// `case, statistic, statistic_name, step, t, value, df1, df2, p_raw, p_adjusted,
/// reject, se, n_paths, ess`
pub mod validation {
    use super::{ColumnSpec, ColumnType};

    /// The case index (UInt64; named by `cito.case.<i>.name`).
    pub const CASE: &str = "case";
    /// The statistic's code (UInt64; named by `cito.statistics`).
    pub const STATISTIC: &str = "statistic";
    /// The statistic's name (Utf8), e.g. `mean_chi2`; the same as `cito.statistics`
    /// maps `statistic` to.
    pub const STATISTIC_NAME: &str = "statistic_name";
    /// The step (UInt64).
    pub const STEP: &str = "step";
    /// The time.
    pub const T: &str = "t";
    /// The statistic's value (null when not finite).
    pub const VALUE: &str = "value";
    /// First degrees of freedom.
    pub const DF1: &str = "df1";
    /// Second degrees of freedom.
    pub const DF2: &str = "df2";
    /// The raw p-value.
    pub const P_RAW: &str = "p_raw";
    /// The Holm-adjusted p-value.
    pub const P_ADJUSTED: &str = "p_adjusted";
    /// Whether the test rejects at the family-wise α (Boolean).
    pub const REJECT: &str = "reject";
    /// The Monte Carlo standard error of a closure error.
    pub const SE: &str = "se";
    /// Paths of the ensemble (UInt64).
    pub const N_PATHS: &str = "n_paths";
    /// The ensemble's effective sample size.
    pub const ESS: &str = "ess";
    /// Wide form: prefix of a statistic's value.
    pub const STAT_PREFIX: &str = "stat_";

    /// The family-wise level α.
    pub const ALPHA: &str = "cito.alpha";
    /// The suite's name (suite runs, instead of the scenario).
    pub const SUITE_NAME: &str = "cito.suite_name";
    /// The suite file's text.
    pub const SUITE: &str = "cito.suite";
    /// The statistic codes: `code=name,…`.
    pub const STATISTICS: &str = "cito.statistics";
    /// The number of tests.
    pub const N_TESTS: &str = "cito.n_tests";
    /// The adjusted p-value of the run.
    pub const P_RUN: &str = "cito.p_run";
    /// pass | fail | report.
    pub const VERDICT: &str = "cito.verdict";
    /// The per-case keys `cito.case.<i>.<key>` ([`super::meta::case`]).
    pub const CASE_KEYS: &[&str] = &[
        "name",
        "scenario_name",
        "scenario",
        "sampler",
        "paths",
        "seed",
        "steps",
        "every",
        "perturb",
        "block",
        "replicates",
        "resampler",
        "resample_threshold",
        "closed_loop_start",
        "tested",
        "verdict",
        "inexact",
    ];

    /// The metadata keys, in order (`scenario_name`, `scenario` for a single case,
    /// `suite_name`, `suite` for a suite; then the [`CASE_KEYS`] of each case before
    /// `statistics`, and `tested`, `verdict`, `inexact` after `verdict`).
    pub const METADATA: &[&str] = &[
        super::meta::VERSION,
        super::meta::KIND,
        super::meta::GIT_REVISION,
        super::meta::COMMAND,
        super::meta::SCENARIO_NAME,
        super::meta::SCENARIO,
        super::meta::STEPS,
        super::meta::OBSERVATIONS_FILE,
        super::meta::OBSERVATIONS_SHA256,
        super::meta::PARAMETERS,
        SUITE_NAME,
        SUITE,
        ALPHA,
        STATISTICS,
        N_TESTS,
        P_RUN,
        VERDICT,
    ];

    /// Wide form: `stat_<S>`.
    pub fn stat(s: &str) -> String {
        format!("{STAT_PREFIX}{s}")
    }
    /// Wide form: `p_<S>`, the raw p-value.
    pub fn p(s: &str) -> String {
        format!("p_{s}")
    }
    /// Wide form: `p_adj_<S>`, the adjusted p-value.
    pub fn p_adj(s: &str) -> String {
        format!("p_adj_{s}")
    }

    /// What a column holds.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Col {
        /// `case`.
        Case,
        /// `statistic`.
        Statistic,
        /// `statistic_name`.
        StatisticName,
        /// `step`.
        Step,
        /// `t`.
        T,
        /// `value`.
        Value,
        /// `df1`.
        Df1,
        /// `df2`.
        Df2,
        /// `p_raw`.
        PRaw,
        /// `p_adjusted`.
        PAdjusted,
        /// `reject`.
        Reject,
        /// `se`.
        Se,
        /// `n_paths`.
        NPaths,
        /// `ess`.
        Ess,
    }

    /// The columns, in order.
    pub fn columns() -> Vec<ColumnSpec<Col>> {
        vec![
            ColumnSpec::u64(CASE, Col::Case),
            ColumnSpec::u64(STATISTIC, Col::Statistic),
            ColumnSpec::str(STATISTIC_NAME, Col::StatisticName),
            ColumnSpec::u64(STEP, Col::Step),
            ColumnSpec::f64(T, Col::T),
            ColumnSpec::opt_f64(VALUE, Col::Value),
            ColumnSpec::opt_f64(DF1, Col::Df1),
            ColumnSpec::opt_f64(DF2, Col::Df2),
            ColumnSpec::opt_f64(P_RAW, Col::PRaw),
            ColumnSpec::opt_f64(P_ADJUSTED, Col::PAdjusted),
            ColumnSpec::new(REJECT, ColumnType::Bool, true, Col::Reject),
            ColumnSpec::opt_f64(SE, Col::Se),
            ColumnSpec::u64(N_PATHS, Col::NPaths),
            ColumnSpec::f64(ESS, Col::Ess),
        ]
    }
}

/// `cito validate --calibrate --report`: one row per seed.
///
/// `seed, p_run, reject, n_tests`
pub mod calibration {
    use super::{ColumnSpec, ColumnType};

    /// The seed (UInt64).
    pub const SEED: &str = "seed";
    /// The adjusted p-value of the run (null without a test).
    pub const P_RUN: &str = "p_run";
    /// Whether the run rejected (Boolean).
    pub const REJECT: &str = "reject";
    /// The number of tests (UInt64).
    pub const N_TESTS: &str = "n_tests";
    /// Number of seeds.
    pub const SEEDS: &str = "cito.seeds";
    /// Number of rejecting runs.
    pub const REJECTIONS: &str = "cito.rejections";
    /// The rejection rate.
    pub const RATE: &str = "cito.rate";
    /// Lower end of its 99 % Clopper–Pearson interval.
    pub const CI99_LOWER: &str = "cito.ci99_lower";
    /// Upper end.
    pub const CI99_UPPER: &str = "cito.ci99_upper";

    /// The metadata keys, in order (as the validation report's up to the cases,
    /// then these).
    pub const METADATA: &[&str] = &[
        super::meta::VERSION,
        super::meta::KIND,
        super::meta::GIT_REVISION,
        super::meta::COMMAND,
        super::meta::SCENARIO_NAME,
        super::meta::SCENARIO,
        super::meta::STEPS,
        super::meta::OBSERVATIONS_FILE,
        super::meta::OBSERVATIONS_SHA256,
        super::meta::PARAMETERS,
        super::validation::SUITE_NAME,
        super::validation::SUITE,
        super::validation::ALPHA,
        SEEDS,
        REJECTIONS,
        RATE,
        CI99_LOWER,
        CI99_UPPER,
    ];

    /// What a column holds.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Col {
        /// `seed`.
        Seed,
        /// `p_run`.
        PRun,
        /// `reject`.
        Reject,
        /// `n_tests`.
        NTests,
    }

    /// The columns, in order.
    pub fn columns() -> Vec<ColumnSpec<Col>> {
        vec![
            ColumnSpec::u64(SEED, Col::Seed),
            ColumnSpec::opt_f64(P_RUN, Col::PRun),
            ColumnSpec::new(REJECT, ColumnType::Bool, false, Col::Reject),
            ColumnSpec::u64(N_TESTS, Col::NTests),
        ]
    }
}

/// `cito observe` (CSV, no `cito.kind`): the hidden path and its observations, one
/// row per step `k = 1..=K`.
///
/// `<step column>, t, true_<a>…, <observation columns>…` (the step column and the
/// observation columns are named by the scenario's observation file).
pub mod observations {
    use super::{ColumnSpec, vector};

    /// The time.
    pub const T: &str = "t";
    /// Prefix of the hidden state.
    pub const TRUE_PREFIX: &str = "true_";

    /// `true_<a>`.
    pub fn true_state(a: &str) -> String {
        format!("{TRUE_PREFIX}{a}")
    }

    /// What a column holds.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Col {
        /// The step (the scenario's step column).
        Step,
        /// `t`.
        T,
        /// `true_<a>`.
        True(usize),
        /// An observation column.
        Observation(usize),
    }

    /// The columns, in order.
    pub fn columns(
        step_column: &str,
        states: &[String],
        observations: &[String],
    ) -> Vec<ColumnSpec<Col>> {
        let mut c = vec![
            ColumnSpec::u64(step_column, Col::Step),
            ColumnSpec::f64(T, Col::T),
        ];
        vector(&mut c, TRUE_PREFIX, states, false, Col::True);
        vector(&mut c, "", observations, false, Col::Observation);
        c
    }
}

/// The start points of `cito expect --grid` (CSV or Parquet, any kind): one numeric
/// column per state, named by the state.
pub mod grid {
    /// The column of state `a`: `a` itself.
    pub fn state(a: &str) -> String {
        a.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(v: &[&str]) -> Vec<String> {
        v.iter().map(|x| x.to_string()).collect()
    }

    #[test]
    fn ensemble_names_in_order() {
        let c = ensemble::columns(&s(&["x1", "x2"]), &s(&["x1"]), false);
        assert_eq!(
            names(&c),
            [
                "step",
                "t",
                "mean_x1",
                "mean_x2",
                "cov_x1_x1",
                "cov_x1_x2",
                "cov_x2_x2",
                "n_paths",
                "n_failed",
                "ess",
                "resampled",
                "log_z_step",
                "log_z",
                "u_mean_x1",
                "u_cov_x1_x1"
            ]
        );
        let q = ensemble::columns(&s(&["x1", "x2"]), &s(&["x1"]), true);
        assert_eq!(q.len(), c.len() + 10);
        assert_eq!(q[c.len()].name, "q05_x1");
        assert_eq!(q[c.len() + 4].name, "q95_x1");
        assert_eq!(q[c.len() + 5].name, "q05_x2");
        assert!(
            q[c.len()..]
                .iter()
                .all(|c| c.nullable && c.ty == ColumnType::F64)
        );
        assert_eq!(q[c.len() + 6].role, ensemble::Col::Quantile(1, 1));
        assert_eq!(ensemble::quantile(50, "v"), "q50_v");
    }

    #[test]
    fn ensemble_columns_of_each_level() {
        use ensemble::Stats;
        let (x, u) = (s(&["x1", "x2", "x3"]), s(&["a", "b"]));
        let cov_names = |st: Stats, ct: Stats| -> Vec<String> {
            ensemble::columns_with(&x, &u, false, st, ct)
                .into_iter()
                .map(|c| c.name)
                .filter(|n| n.contains("cov_"))
                .collect()
        };
        assert_eq!(
            ensemble::columns_with(&x, &u, true, Stats::Full, Stats::Full),
            ensemble::columns(&x, &u, true)
        );
        assert_eq!(
            cov_names(Stats::Diag, Stats::Diag),
            [
                "cov_x1_x1",
                "cov_x2_x2",
                "cov_x3_x3",
                "u_cov_a_a",
                "u_cov_b_b"
            ]
        );
        assert_eq!(
            cov_names(Stats::Diag, Stats::Full),
            [
                "cov_x1_x1",
                "cov_x2_x2",
                "cov_x3_x3",
                "u_cov_a_a",
                "u_cov_a_b",
                "u_cov_b_b"
            ]
        );
        assert!(cov_names(Stats::Mean, Stats::Mean).is_empty());
        let d = ensemble::columns_with(&x, &u, false, Stats::Diag, Stats::Mean);
        assert!(d.iter().any(|c| c.role == ensemble::Col::Cov(1, 1)));
        assert!(!d.iter().any(|c| matches!(c.role, ensemble::Col::UCov(..))));
        for l in Stats::ALL {
            assert_eq!(Stats::from_name(l.name()), Some(l));
        }
        assert_eq!(Stats::from_name("Diag"), None);
    }

    #[test]
    fn omitted_columns_by_level() {
        use ensemble::Stats;
        let p = ensemble::COV_PREFIX;
        for name in ["cov_x1_x1", "cov_a_b_a_b", "cov__", "cov_é_é"] {
            assert!(!Stats::Diag.omits(p, name), "{name}");
            assert!(Stats::Mean.omits(p, name), "{name}");
            assert!(!Stats::Full.omits(p, name), "{name}");
        }
        for name in ["cov_x1_x2", "cov_a_b_a_c", "cov_x1x1", "cov_é_e"] {
            assert!(Stats::Diag.omits(p, name), "{name}");
        }
        assert!(!Stats::Mean.omits(p, "mean_x1"));
        assert!(Stats::Diag.omits(ensemble::U_COV_PREFIX, "u_cov_a_b"));
    }

    #[test]
    fn moments_and_paths_names() {
        let c = moments::columns(&s(&["a", "b"]), &s(&["a"]));
        let n = names(&c);
        assert_eq!(
            &n[..7],
            [
                "step", "t", "mean_a", "mean_b", "cov_a_a", "cov_a_b", "cov_b_b"
            ]
        );
        assert!(n.contains(&"pred_cov_a_b") && n.contains(&"cl_u_cov_a_a"));
        assert_eq!(n.last(), Some(&"cl_u_cov_a_a"));
        let p = paths::columns(&s(&["a"]), &s(&["a"]), false);
        assert_eq!(names(&p), ["path", "step", "t", "x_a", "u_a", "log_w"]);
        let p = paths::columns(&s(&["a"]), &[], true);
        assert_eq!(names(&p), ["path", "step", "t", "x_a", "log_w", "ancestor"]);
    }

    #[test]
    fn kinds_round_trip() {
        for k in TableKind::ALL {
            assert_eq!(TableKind::from_name(k.name()), Some(k));
            assert_eq!(k.metadata_keys()[1], KIND_KEY);
        }
        assert_eq!(TableKind::from_name("nope"), None);
    }

    #[test]
    fn build_checks_types_and_nulls() {
        let c = paths::columns(&s(&["a"]), &[], false);
        let ok = build(&c, |r| match r {
            paths::Col::Path | paths::Col::Step => ColumnData::U64(vec![0, 1]),
            paths::Col::T => ColumnData::F64(vec![Some(0.0), Some(1.0)]),
            _ => ColumnData::F64(vec![None, Some(2.0)]),
        })
        .unwrap();
        assert_eq!(ok.column_names(), ["path", "step", "t", "x_a", "log_w"]);
        let wrong = build(&c, |_| ColumnData::U64(vec![0]));
        assert!(matches!(wrong, Err(SchemaError::Type { ref column, .. }) if column == "t"));
        let null = build(&c, |r| match r {
            paths::Col::Path | paths::Col::Step => ColumnData::U64(vec![0, 1]),
            _ => ColumnData::F64(vec![Some(0.0), None]),
        });
        assert_eq!(
            null,
            Err(SchemaError::Null {
                column: "t".into(),
                row: 1
            })
        );
    }

    #[test]
    fn validation_and_expectation_columns() {
        let v = validation::columns();
        assert_eq!(
            names(&v),
            [
                "case",
                "statistic",
                "statistic_name",
                "step",
                "t",
                "value",
                "df1",
                "df2",
                "p_raw",
                "p_adjusted",
                "reject",
                "se",
                "n_paths",
                "ess"
            ]
        );
        assert_eq!(v[2].role, validation::Col::StatisticName);
        assert_eq!((v[2].ty, v[2].nullable), (ColumnType::Str, false));
        assert_eq!(v[2].ty.arrow_type(), DataType::Utf8);
        assert_eq!(v[2].ty.name(), "Utf8");
        let e = expectation::columns(&s(&["a"]));
        assert_eq!(
            names(&e),
            [
                "point",
                "x_a",
                "estimate",
                "std_error",
                "log_estimate",
                "closed_form",
                "ess",
                "n_killed",
                "n_failed",
                "degenerate"
            ]
        );
        let last = e.last().unwrap();
        assert_eq!(last.role, expectation::Col::Degenerate);
        assert_eq!((last.ty, last.nullable), (ColumnType::Bool, false));
        assert_eq!(expectation::ESS_WARNING, "cito.ess_warning");
    }

    #[test]
    fn build_checks_string_columns() {
        let v = validation::columns();
        // Values for every column but `statistic` and `statistic_name`.
        let base = |r: &validation::Col| match r {
            validation::Col::Case | validation::Col::Step | validation::Col::NPaths => {
                ColumnData::u64s([0])
            }
            validation::Col::Reject => ColumnData::bools([false]),
            _ => ColumnData::f64s([1.0]),
        };
        let ok = build(&v, |r| match r {
            validation::Col::Statistic => ColumnData::u64s([3]),
            validation::Col::StatisticName => ColumnData::strs(["mean_chi2"]),
            r => base(r),
        })
        .unwrap();
        assert_eq!(
            ok.column("statistic_name").unwrap().as_str(),
            Some(&["mean_chi2".to_string()][..])
        );
        // A string where the schema says UInt64, and the converse.
        let str_for_u64 = build(&v, |r| match r {
            validation::Col::Statistic | validation::Col::StatisticName => {
                ColumnData::strs(["mean_chi2"])
            }
            r => base(r),
        });
        assert_eq!(
            str_for_u64,
            Err(SchemaError::Type {
                column: "statistic".into(),
                expected: "UInt64",
                found: "Utf8"
            })
        );
        let u64_for_str = build(&v, |r| match r {
            validation::Col::Statistic | validation::Col::StatisticName => ColumnData::u64s([3]),
            r => base(r),
        });
        assert_eq!(
            u64_for_str,
            Err(SchemaError::Type {
                column: "statistic_name".into(),
                expected: "Utf8",
                found: "UInt64"
            })
        );
    }

    #[test]
    fn metadata_numbers_are_exact_and_short() {
        let values = [
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.05,
            0.1,
            1e-4,
            9.999_999_999_999_999e-5,
            123456.0,
            1e15,
            999_999_999_999_999.9,
            1e20,
            1e-300,
            1.2345e-300,
            5e-324,
            f64::MIN_POSITIVE,
            f64::MAX,
            -f64::MAX,
            -3.5e-7,
            std::f64::consts::PI,
            -0.000_123_456_789_012_345_67,
            1.0 / 3.0,
            -123_456_789_012_345.67,
            -1.234_567_890_123_456_7e-300,
        ];
        for x in values {
            let t = meta::number(x);
            assert_eq!(t.parse::<f64>(), Ok(x), "{t}");
            assert!(t.len() <= 25, "{t} is {} characters", t.len());
        }
        assert_eq!(meta::number(0.05), "0.05");
        assert_eq!(meta::number(123456.0), "123456");
        assert_eq!(meta::number(1e20), "1e20");
        assert_eq!(meta::number(1e-300), "1e-300");
        assert_eq!(meta::number(1.2345e-300), "1.2345e-300");
        assert_eq!(meta::number(5e-324), "5e-324");
        assert_eq!(meta::number(-3.5e-7), "-3.5e-7");
        assert_eq!(meta::number(0.0), "0");
        assert_eq!(meta::number(1e-4), "0.0001");
        assert_eq!(meta::number(1e15), "1e15");
        assert_eq!(meta::number(f64::NAN), "NaN");
        assert_eq!(meta::number(f64::NEG_INFINITY), "-inf");
    }
}
