//! # cito-cli
//!
//! The `cito` command: argument parsing, scenario loading, progress and error
//! reporting. The maths lives in `cito-model`/`cito-moments`, the running in
//! `cito-engine`, the files in `cito-io`; this crate only wires them together.
//!
//! Exit status: 0 success, 1 a validation that failed, 2 an error (bad input,
//! domain error, I/O), with the message on stderr.
#![warn(missing_docs)]

mod bench_cmd;
mod expect_cmd;
mod figures_cmd;
mod moments_cmd;
mod observe_cmd;
mod plan_cmd;
mod plot_cmd;
mod run_cmd;
mod validate_cmd;

use anyhow::{Context, Result};
use cito_model::{LoadOptions, Scenario};
use clap::{Parser, Subcommand};
use std::path::Path;
use std::process::ExitCode;

/// cito: Monte Carlo ensembles of constrained Ito processes in discrete time.
#[derive(Debug, Parser)]
#[command(name = "cito", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Solve the Gaussian difference equations of a scenario and write them to Parquet.
    Moments(moments_cmd::MomentsArgs),
    /// Generate an observation series for an observation (EKF) scenario from a
    /// hidden, seeded true path.
    Observe(observe_cmd::ObserveArgs),
    /// Run a Monte Carlo ensemble (free, weighted or closed-loop) and write its
    /// per-step statistics to Parquet.
    Run(run_cmd::RunArgs),
    /// Backward expectations C_0(x) of a terminal function (the dual backward formula,
    /// the paper's §2.3), or both sides of its identity with --identity.
    Expect(expect_cmd::ExpectArgs),
    /// Measure path-steps per second of each sampler with 1 and 2 threads.
    Bench(bench_cmd::BenchArgs),
    /// Test a Monte Carlo ensemble against the difference equations with calibrated,
    /// family-wise controlled hypothesis tests (or report the closure error).
    Validate(validate_cmd::ValidateArgs),
    /// The number of paths needed for a target precision or power.
    Plan(plan_cmd::PlanArgs),
    /// Draw figures from cito's Parquet outputs.
    #[command(subcommand)]
    Plot(plot_cmd::PlotCommand),
    /// Run the paper's scenarios and write its seven figures plus moment bands.
    Figures(figures_cmd::FiguresArgs),
}

/// Runs the command line; the binary's `main`.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Moments(args) => moments_cmd::run(&args),
        Command::Observe(args) => observe_cmd::run(&args),
        Command::Run(args) => run_cmd::run(&args),
        Command::Expect(args) => expect_cmd::run(&args),
        Command::Bench(args) => bench_cmd::run(&args),
        Command::Validate(args) => validate_cmd::run(&args),
        Command::Plan(args) => plan_cmd::run(&args),
        Command::Plot(cmd) => plot_cmd::run(&cmd),
        Command::Figures(args) => figures_cmd::run(&args),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", error_text(&e));
            ExitCode::from(2)
        }
    }
}

/// An error and its causes joined by `: `, leaving out a cause whose text the message
/// already carries (the library errors quote their source).
fn error_text(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let s = cause.to_string();
        if text.contains(&s) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&s);
    }
    text
}

/// Reads the observation tables a scenario refers to (CSV or Parquet).
fn read_table(path: &Path, names: &[&str]) -> std::result::Result<Vec<Vec<f64>>, String> {
    cito_io::read_numeric_columns(path, names).map_err(|e| e.to_string())
}

/// Loads a scenario with its observations, `steps` overriding `time.steps`.
pub(crate) fn load_scenario(path: &Path, steps: Option<usize>) -> Result<Scenario> {
    let reader = read_table;
    Ok(Scenario::load(
        path,
        &LoadOptions {
            steps,
            observations: Some(&reader),
        },
    )?)
}

/// Refuses an output path that is a directory or has no file name, before any work.
pub(crate) fn check_output_path(path: &Path, flag: &str) -> Result<()> {
    if path.is_dir() || path.file_name().is_none() {
        anyhow::bail!("{flag} {}: is a directory, not a file name", path.display());
    }
    Ok(())
}

/// The metadata every output file carries.
pub(crate) fn base_metadata(kind: &str, scenario: &Scenario) -> Vec<(String, String)> {
    vec![
        ("cito.version".into(), env!("CARGO_PKG_VERSION").into()),
        ("cito.kind".into(), kind.into()),
        ("cito.scenario_name".into(), scenario.name.clone()),
        ("cito.scenario".into(), scenario.text.clone()),
    ]
}

/// Writes a table, naming the output file in any error.
pub(crate) fn write_table(
    path: &Path,
    table: &cito_io::Table,
    metadata: &[(String, String)],
) -> Result<()> {
    cito_io::write_parquet_atomic(path, table, metadata)
        .with_context(|| format!("writing {}", path.display()))
}
