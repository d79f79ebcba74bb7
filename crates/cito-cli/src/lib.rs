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
mod compare_cmd;
mod engine_flags;
mod expect_cmd;
mod figures_cmd;
mod merge_cmd;
mod moments_cmd;
mod mpi_ranks;
mod observe_cmd;
mod partial;
mod plan_cmd;
mod plot_cmd;
mod progress;
mod run_across;
mod run_cmd;
mod validate_cmd;

use anyhow::{Context, Result};
use cito_model::{LoadOptions, Scenario};
use clap::{Parser, Subcommand};
use std::path::Path;
use std::process::ExitCode;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};

/// cito: Monte Carlo ensembles of constrained Ito processes in discrete time.
#[derive(Debug, Parser)]
#[command(name = "cito", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Refuse to replace an existing output file (by default outputs are replaced,
    /// atomically).
    #[arg(long, global = true)]
    no_clobber: bool,
    /// No progress bar, no summary or timing line on stderr (warnings still print).
    #[arg(long, global = true)]
    quiet: bool,
    /// Override a scenario parameter (`[parameters]`): `--set name=value`,
    /// repeatable; recorded in the output metadata (`cito.parameters`).
    #[arg(long = "set", global = true, value_name = "NAME=VALUE", value_parser = parse_parameter)]
    set: Vec<(String, f64)>,
}

/// `--set`, read by [`load_scenario`] and [`parameter_overrides`].
static PARAMETERS: OnceLock<Vec<(String, f64)>> = OnceLock::new();

/// The `--set` overrides of this command.
pub(crate) fn parameter_overrides() -> Vec<(String, f64)> {
    PARAMETERS.get().cloned().unwrap_or_default()
}

/// `NAME=VALUE` of `--set`.
fn parse_parameter(s: &str) -> std::result::Result<(String, f64), String> {
    let (name, value) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}`: expected NAME=VALUE, e.g. --set mu=0.5"))?;
    let v: f64 = value
        .trim()
        .parse()
        .map_err(|_| format!("`{s}`: `{value}` is not a number"))?;
    if !v.is_finite() {
        return Err(format!("`{s}`: the value must be finite"));
    }
    Ok((name.trim().to_string(), v))
}

/// `--no-clobber`, read by [`check_output_path`].
static NO_CLOBBER: AtomicBool = AtomicBool::new(false);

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
    /// Merge the partial files of every shard of a run (`cito run --shard I/N`) into
    /// the run's statistics file: the same bytes as the run in one process.
    Merge(merge_cmd::MergeArgs),
    /// Backward expectations C_0(x) of a terminal function (the dual backward formula,
    /// the paper's §2.3), or both sides of its identity with --identity.
    Expect(expect_cmd::ExpectArgs),
    /// Measure path-steps per second of each sampler with 1 and 2 threads.
    Bench(bench_cmd::BenchArgs),
    /// Test a Monte Carlo ensemble against the difference equations with calibrated,
    /// family-wise controlled hypothesis tests (or report the closure error).
    Validate(validate_cmd::ValidateArgs),
    /// Check independent runs against each other, with no reference equations: two
    /// runs by their own standard errors, three or more by their spread, two sets of
    /// runs (e.g. two samplers of one target) by Welch's t.
    Compare(compare_cmd::CompareArgs),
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
    quiet_on_a_closed_pipe();
    let cli = Cli::parse();
    NO_CLOBBER.store(cli.no_clobber, Ordering::Relaxed);
    progress::set_quiet(cli.quiet);
    let _ = PARAMETERS.set(cli.set.clone());
    // `args_os`: a path that is not UTF-8 is recorded lossily, never a panic.
    let _ = COMMAND.set(recorded_command(
        std::env::args_os().map(|a| a.to_string_lossy().into_owned()),
    ));
    // An interrupted command leaves no temporary file and the old outputs intact.
    let _ = ctrlc::set_handler(|| {
        cito_io::remove_temporary_files();
        std::process::exit(130);
    });
    let name = match &cli.command {
        Command::Moments(_) => "cito moments",
        Command::Observe(_) => "cito observe",
        Command::Run(_) => "cito run",
        Command::Expect(_) => "cito expect",
        Command::Merge(_) => "cito merge",
        Command::Bench(_) => "cito bench",
        Command::Validate(_) => "cito validate",
        Command::Compare(_) => "cito compare",
        Command::Plan(_) => "cito plan",
        Command::Plot(_) => "cito plot",
        Command::Figures(_) => "cito figures",
    };
    // `cito run` decides itself (it runs across ranks in the mpi build).
    let result = match cli.command {
        Command::Run(_) => Ok(()),
        _ => mpi_ranks::refuse_multi_process(name),
    }
    .and_then(|()| match cli.command {
        Command::Moments(args) => moments_cmd::run(&args),
        Command::Observe(args) => observe_cmd::run(&args),
        Command::Run(args) => run_cmd::run(&args),
        Command::Expect(args) => expect_cmd::run(&args),
        Command::Merge(args) => merge_cmd::run(&args),
        Command::Bench(args) => bench_cmd::run(&args),
        Command::Validate(args) => validate_cmd::run(&args),
        Command::Compare(args) => compare_cmd::run(&args),
        Command::Plan(args) => plan_cmd::run(&args),
        Command::Plot(cmd) => plot_cmd::run(&cmd),
        Command::Figures(args) => figures_cmd::run(&args),
    });
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", error_text(&e));
            ExitCode::from(2)
        }
    }
}

/// `cito plan … | head -1`: when the reader of stdout goes away, `println!` panics
/// with "failed printing to stdout: Broken pipe". That is the reader's choice, not a
/// bug: exit quietly with 141 (128 + SIGPIPE, what a shell reports for a command
/// killed by SIGPIPE), and leave every other panic to the default hook.
fn quiet_on_a_closed_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let text = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        if text.contains("failed printing to stdout") && text.contains("Broken pipe") {
            cito_io::remove_temporary_files();
            std::process::exit(141);
        }
        default(info);
    }));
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

/// Loads a scenario with its observations, `steps` overriding `time.steps` and the
/// `--set` parameters applied.
pub(crate) fn load_scenario(path: &Path, steps: Option<usize>) -> Result<Scenario> {
    let reader = read_table;
    Ok(Scenario::load(
        path,
        &LoadOptions {
            steps,
            observations: Some(&reader),
            parameters: parameter_overrides(),
        },
    )?)
}

/// Refuses, before any work, an output that cannot be written: a directory, no file
/// name, a parent that is a regular file, a directory where no file can be created,
/// or (with `--no-clobber`) an existing file. The error names the user's path.
pub(crate) fn check_output_path(path: &Path, flag: &str) -> Result<()> {
    if NO_CLOBBER.load(Ordering::Relaxed) && path.exists() {
        anyhow::bail!(
            "{flag} {}: exists, and --no-clobber refuses to replace it",
            path.display()
        );
    }
    if let Err(cito_io::IoError::Io { source, .. }) = cito_io::check_writable(path) {
        anyhow::bail!("{flag} {}: {source}", path.display());
    }
    Ok(())
}

/// One output of a command: its path, its table and its metadata.
pub(crate) type Output<'a> = (&'a Path, &'a cito_io::Table, &'a [(String, String)]);

/// Writes several tables all or none: each is staged (written and synced beside its
/// target), and only when all are staged are they renamed into place.
pub(crate) fn write_tables(outputs: &[Output<'_>]) -> Result<()> {
    let mut staged = Vec::with_capacity(outputs.len());
    for (path, table, metadata) in outputs {
        staged.push(
            cito_io::stage_parquet(path, table, metadata)
                .with_context(|| format!("writing {}", path.display()))?,
        );
    }
    cito_io::commit_all(staged).context("renaming the outputs into place")
}

/// A count that must be at least 1 (`--paths`): a clear error for 0, a negative
/// number or a non-number, naming the value.
pub(crate) fn positive_count(s: &str) -> std::result::Result<u64, String> {
    match s.parse::<u64>() {
        Ok(0) => Err("must be at least 1, found 0".into()),
        Ok(v) => Ok(v),
        Err(_) => Err(format!("must be a whole number ≥ 1, found `{s}`")),
    }
}

/// The command line of this process as [`cito_io::schema::meta::COMMAND`] records it.
static COMMAND: OnceLock<String> = OnceLock::new();

/// Flags that cannot change an output's content: left out of `cito.command`, so
/// that the bytes do not depend on them (the thread count above all).
const UNRECORDED_SWITCHES: &[&str] = &["--quiet", "--no-clobber"];
/// Flags with a value left out of `cito.command`: the thread count and the output
/// paths (where a file is written does not change what is in it).
/// `--shard` too: a shard's partial file carries the command of the whole run, which
/// its merged file must have.
const UNRECORDED_VALUES: &[&str] = &[
    "--threads",
    "--out",
    "--out-dir",
    "--paths-out",
    "--report",
    "--shard",
];

/// The command line for the metadata: `cito` and the arguments as given, without
/// [`UNRECORDED_SWITCHES`] and [`UNRECORDED_VALUES`] (in `--flag value` and
/// `--flag=value` form); an argument with a space or a quote is single-quoted.
fn recorded_command(args: impl Iterator<Item = String>) -> String {
    let mut kept = vec!["cito".to_string()];
    let mut args = args.skip(1);
    while let Some(a) = args.next() {
        let flag = a.split_once('=').map_or(a.as_str(), |(f, _)| f);
        if UNRECORDED_SWITCHES.contains(&a.as_str()) {
            continue;
        }
        if UNRECORDED_VALUES.contains(&flag) {
            if flag == a {
                args.next();
            }
            continue;
        }
        let plain = !a.is_empty()
            && a.chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_.,:/=+@%^*".contains(c));
        kept.push(if plain {
            a
        } else {
            format!("'{}'", a.replace('\'', "'\\''"))
        });
    }
    kept.join(" ")
}

/// The metadata every output file carries: version, kind, the build's git revision,
/// the command line, the scenario (name, text, steps after `--steps`) and, for an
/// observation scenario, the observation file and its SHA-256.
/// `meta` with its `cito.kind` set to `kind` (a file written beside, or instead of, the
/// file the metadata was made for).
pub(crate) fn with_kind(
    mut meta: Vec<(String, String)>,
    kind: cito_io::schema::TableKind,
) -> Vec<(String, String)> {
    for (k, v) in &mut meta {
        if k == cito_io::schema::KIND_KEY {
            *v = kind.name().into();
        }
    }
    meta
}

pub(crate) fn base_metadata(kind: &str, scenario: &Scenario) -> Vec<(String, String)> {
    use cito_io::schema::meta;
    let mut m = metadata_head(kind);
    m.extend([
        (meta::SCENARIO_NAME.into(), scenario.name.clone()),
        (meta::SCENARIO.into(), scenario.text.clone()),
        (meta::STEPS.into(), scenario.spec.steps.to_string()),
    ]);
    if let Some(obs) = &scenario.observation_file {
        m.push((
            meta::OBSERVATIONS_FILE.into(),
            obs.path.display().to_string(),
        ));
        if let Ok(bytes) = std::fs::read(&obs.path) {
            use sha2::Digest;
            let hex: String = sha2::Sha256::digest(&bytes)
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect();
            m.push((meta::OBSERVATIONS_SHA256.into(), hex));
        }
    }
    if !scenario.parameters.is_empty() {
        let list: Vec<String> = scenario
            .parameters
            .iter()
            .map(|(n, v)| format!("{n}={}", meta::number(*v)))
            .collect();
        m.push((meta::PARAMETERS.into(), list.join(",")));
    }
    m
}

/// The first keys of every output (those that do not depend on a scenario):
/// version, kind, git revision, command line.
pub(crate) fn metadata_head(kind: &str) -> Vec<(String, String)> {
    use cito_io::schema::meta;
    vec![
        (meta::VERSION.into(), env!("CARGO_PKG_VERSION").into()),
        (meta::KIND.into(), kind.into()),
        (meta::GIT_REVISION.into(), env!("CITO_GIT_REVISION").into()),
        (
            meta::COMMAND.into(),
            COMMAND.get().cloned().unwrap_or_default(),
        ),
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

#[cfg(test)]
mod tests {
    use super::recorded_command;

    fn rec(args: &[&str]) -> String {
        recorded_command(args.iter().map(|s| s.to_string()))
    }

    #[test]
    fn the_command_line_leaves_out_threads_outputs_and_quiet() {
        let got = rec(&[
            "/usr/bin/cito",
            "run",
            "s.toml",
            "--threads",
            "2",
            "--out",
            "a.parquet",
            "--seed",
            "1",
            "--quiet",
            "--paths-out=p.parquet",
            "--threads=1",
            "--no-clobber",
        ]);
        assert_eq!(got, "cito run s.toml --seed 1");
    }

    #[test]
    fn an_argument_with_a_space_or_quote_is_quoted() {
        assert_eq!(
            rec(&["cito", "expect", "--from", "-1, 0", "--terminal", "it's"]),
            "cito expect --from '-1, 0' --terminal 'it'\\''s'"
        );
    }
}
