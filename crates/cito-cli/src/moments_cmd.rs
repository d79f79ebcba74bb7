//! `cito moments`: the Gaussian difference equations to Parquet.

use anyhow::{Context, Result};
use cito_io::Table;
use cito_io::schema::{self, TableKind, moments};
use cito_model::{Model, ModelVisitor, Scenario};
use cito_moments::{MomentError, StepMoments, UpdateForm, trajectory};
use faer::Mat;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `cito moments`.
#[derive(Debug, clap::Args)]
pub(crate) struct MomentsArgs {
    /// Scenario file (TOML).
    scenario: PathBuf,
    /// Output Parquet file (written atomically).
    #[arg(long)]
    out: PathBuf,
    /// Update without the counter term (P⁺ = (P⁻⁻¹ + HᵀWHΔt + CΔt)⁻¹; log Z is null).
    #[arg(long)]
    no_counter_term: bool,
    /// Number of steps K (overrides the scenario's `time.steps`).
    #[arg(long)]
    steps: Option<usize>,
    /// Closed-loop moments for paths drawn from N(x̂₀, P₀) (C₀ = P₀) instead of
    /// starting at x̂₀ (C₀ = 0).
    #[arg(long)]
    closed_loop_drawn: bool,
}

struct Solve(UpdateForm, bool);

impl ModelVisitor for Solve {
    type Output = Result<Vec<StepMoments>, MomentError>;
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        trajectory(model, self.0, self.1)
    }
}

pub(crate) fn run(args: &MomentsArgs) -> Result<ExitCode> {
    crate::check_output_path(&args.out, "--out")?;
    let scenario = crate::load_scenario(&args.scenario, args.steps)?;
    let form = if args.no_counter_term {
        UpdateForm::NoCounterTerm
    } else {
        UpdateForm::CounterTerm
    };
    let rows = scenario
        .visit(Solve(form, args.closed_loop_drawn))
        .with_context(|| {
            format!(
                "{}: the difference equations failed",
                args.scenario.display()
            )
        })?;
    let table = moments_table(&scenario, &rows);
    let mut meta = crate::base_metadata(TableKind::Moments.name(), &scenario);
    meta.push((
        moments::COUNTER_TERM.into(),
        (!args.no_counter_term).to_string(),
    ));
    meta.push((
        schema::meta::CLOSED_LOOP_START.into(),
        if args.closed_loop_drawn {
            "drawn"
        } else {
            "mean"
        }
        .into(),
    ));
    crate::write_table(&args.out, &table, &meta)?;
    Ok(ExitCode::SUCCESS)
}

/// The `cito moments` table: the columns of `cito_io::schema::moments` (README,
/// "Output schema"), filled from the difference equations' rows.
pub(crate) fn moments_table(scenario: &Scenario, rows: &[StepMoments]) -> Table {
    use cito_io::ColumnData as D;
    use cito_io::schema::moments::{self, Col};
    let spec = &scenario.spec;
    let opt = |f: &dyn Fn(&StepMoments) -> Option<f64>| D::opt_f64s(rows.iter().map(f));
    let entry = |a: Option<&Mat<f64>>, i: usize, j: usize| a.map(|a| a[(i, j)]);
    let columns = moments::columns(&spec.state_names, &spec.control_names);
    cito_io::schema::build(&columns, |col| match *col {
        Col::Step => D::u64s(rows.iter().map(|r| r.step as u64)),
        Col::T => D::f64s(rows.iter().map(|r| r.t)),
        Col::Mean(c) => opt(&|r| Some(r.state.mean[c])),
        Col::Cov(i, j) => opt(&|r| Some(r.state.cov[(i, j)])),
        Col::PredMean(c) => opt(&|r| r.predicted.as_ref().map(|p| p.mean[c])),
        Col::PredCov(i, j) => opt(&|r| entry(r.predicted.as_ref().map(|p| &p.cov), i, j)),
        Col::Control(c) => opt(&|r| r.control.as_deref().map(|v| v[c])),
        Col::LogZStep => opt(&|r| r.log_z_step),
        Col::LogZ => opt(&|r| r.log_z),
        Col::ClMean(c) => opt(&|r| r.closed_loop.as_ref().map(|m| m.mean[c])),
        Col::ClCov(i, j) => opt(&|r| entry(r.closed_loop.as_ref().map(|m| &m.cov), i, j)),
        Col::ClUMean(c) => opt(&|r| r.closed_loop_control.as_ref().map(|u| u.0[c])),
        Col::ClUCov(i, j) => opt(&|r| entry(r.closed_loop_control.as_ref().map(|u| &u.1), i, j)),
    })
    .expect("the moments table follows its schema")
}
