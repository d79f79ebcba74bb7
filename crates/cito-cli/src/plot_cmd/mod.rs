//! `cito plot`: figures from cito's Parquet outputs.
//!
//! This module reads the tables (through `cito_io::ReadTable`, which accepts any
//! integer type for `step`/`path` and any float type for values, so files rewritten
//! by pandas, polars or pyarrow plot too), checks that they are of the right kind
//! and have the columns a figure needs (every error names the file and the missing
//! column), and hands plain vectors to `cito-plot`, which draws them. The column
//! names come from `cito_io::schema`.
//!
//! Files: `args` (the flags, the canvas and the time window), `input` (a table to
//! plot and its checked column accessors), and one file per figure: `paths`,
//! `moments`, `validation`.
//!
//! Inputs:
//!
//! * `cito plot paths PATHS.parquet` — a paths file of `cito run --paths-out`
//!   (`cito.kind = paths`; columns `path`, `t`, `x_<a>`…, `u_<u>`…);
//! * `cito plot moments STATS.parquet [--reference MOMENTS.parquet]` — the statistics
//!   of `cito run` (`cito.kind = ensemble`; `t`, `mean_<a>`, `cov_<a>_<a>`, and for a
//!   weighted run `ess`, `log_z`; `u_mean_<u>`, `u_cov_<u>_<u>` with `--control`) over
//!   the difference equations of `cito moments` (`cito.kind = moments`): `cl_mean_*`,
//!   `cl_cov_*` (`cl_u_mean_*`, `cl_u_cov_*`) for a closed-loop ensemble, `mean_*`,
//!   `cov_*` and `log_z` for a free or weighted one;
//! * `cito plot validation REPORT.parquet` — a validation report (`cito.kind =
//!   validation`, the level in `cito.alpha`; `--alpha` overrides or supplies it), in
//!   either of two forms:
//!   - long, as `cito validate --out` writes it: one row per case, statistic and
//!     step, with `case`, `statistic` (integer codes, named by the metadata
//!     `cito.statistics = "1=mean-chi2,2=cov-lr,…"` and by the `statistic_name`
//!     column, which the plot does not need), `step`, `t`, `value` (the test
//!     statistic), `p_raw`, `p_adjusted`; case names in `cito.case.<i>.name`;
//!   - wide: `step` (an integer), `t` and, for each statistic `S`, the float columns
//!     `stat_<S>`, `p_<S>` and `p_adj_<S>` (null where not tested).

mod args;
mod input;
mod moments;
mod paths;
mod validation;

pub(crate) use args::{MomentsArgs, OutputArgs, PathsArgs, ValidationArgs, View, canvas};
pub(crate) use input::Input;
pub(crate) use moments::moments_figure;
pub(crate) use paths::paths_figure;
pub(crate) use validation::validation_figure;

use anyhow::Result;
use cito_io::ReadTable;
use cito_plot::{Canvas, Figure};
use std::path::Path;
use std::process::ExitCode;

/// The figures `cito plot` draws.
#[derive(Debug, clap::Subcommand)]
pub(crate) enum PlotCommand {
    /// Sample paths of each state coordinate against t (from `cito run --paths-out`;
    /// the paper's Figs. 1, 2, 4, 6), or with --control their control inputs
    /// (Figs. 3, 5, 7).
    Paths(PathsArgs),
    /// The ensemble mean with a ±2σ band per coordinate (from `cito run --out`), the
    /// difference-equation mean and band drawn over it (from `cito moments`); ESS and
    /// log Z panels for a weighted run.
    Moments(MomentsArgs),
    /// The test statistics and adjusted p-values of a validation report over time,
    /// with the α line.
    Validation(ValidationArgs),
}

/// Runs `cito plot …`.
pub(crate) fn run(cmd: &PlotCommand) -> Result<ExitCode> {
    match cmd {
        PlotCommand::Paths(a) => {
            let canvas = canvas(&a.output)?;
            let data = read(&a.file)?;
            let reference = a.reference.as_deref().map(read).transpose()?;
            let fig = paths_figure(
                &Input::new(&data),
                reference.as_ref().map(Input::new).as_ref(),
                a.control,
                a.max_paths,
                a.lineages,
                &a.output.view(),
            )?;
            draw(&fig, &canvas, &a.output.out)?;
        }
        PlotCommand::Moments(a) => {
            let canvas = canvas(&a.output)?;
            let data = read(&a.file)?;
            let reference = a.reference.as_deref().map(read).transpose()?;
            let fig = moments_figure(
                &Input::new(&data),
                reference.as_ref().map(Input::new).as_ref(),
                a.control,
                &a.output.view(),
            )?;
            draw(&fig, &canvas, &a.output.out)?;
        }
        PlotCommand::Validation(a) => {
            let mut canvas = canvas(&a.output)?;
            let data = read(&a.file)?;
            let fig = validation_figure(&Input::new(&data), a.alpha, a.case, &a.output.view())?;
            if a.output.height.is_none() && fig.panels.len() > 2 {
                canvas.height = (150 + 150 * fig.panels.len() as u32).min(cito_plot::MAX_SIZE);
            }
            draw(&fig, &canvas, &a.output.out)?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Draws `fig` to `out`.
pub(crate) fn draw(fig: &Figure, canvas: &Canvas, out: &Path) -> Result<()> {
    cito_plot::render(fig, canvas, out)?;
    Ok(())
}

/// Reads a table to plot.
fn read(path: &Path) -> Result<ReadTable> {
    Ok(ReadTable::open(path)?)
}
