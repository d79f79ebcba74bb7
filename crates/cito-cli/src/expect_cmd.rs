//! `cito expect`: backward expectations `C_0(x)` of a terminal function (the paper's
//! §2.3, eq:d_01 … d_03), by Monte Carlo over free paths with the potential as a
//! discount, with the closed form of `cito-moments` in the linear-Gaussian case; and
//! with `--identity`, both sides of `∫ C_N P_N = ∫ C_0 P_0`.

use anyhow::{Context, Result, bail};
use cito_engine::registry::WEIGHTED;
use cito_engine::{ExpectConfig, RunConfig};
use cito_io::ColumnData as D;
use cito_io::ReadTable;
use cito_io::schema::{self, TableKind, expectation, expectation::Col};
use cito_model::terminal::Terminal;
use cito_model::{Model, ModelVisitor, Scenario};
use cito_moments::{StepMoments, UpdateForm, backward_trajectory, trajectory};
use cito_paths::{DOMAIN_AUX, stream_state};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use crate::progress::Bar;

/// Arguments of `cito expect`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("starts").required(true).args(["from", "grid", "identity"])))]
pub(crate) struct ExpectArgs {
    /// Scenario file (TOML).
    scenario: PathBuf,
    /// The terminal function C_N: const | const:c | NAME | NAME*NAME… |
    /// box:lo..hi,… | call:NAME:K | put:NAME:K | exp:a1,a2,… | expr:EXPRESSION (see the README).
    #[arg(long)]
    terminal: String,
    /// Free paths per start point N.
    #[arg(long, allow_hyphen_values = true, value_parser = crate::positive_count)]
    paths: u64,
    /// Seed: path i of start point j draws from the stream (seed, j·2⁴⁰ + i).
    #[arg(long)]
    seed: u64,
    /// A start point x1,x2,… (repeat the flag for several).
    #[arg(long, allow_hyphen_values = true)]
    from: Vec<String>,
    /// Start points from a CSV or Parquet file with one column per state name.
    #[arg(long)]
    grid: Option<PathBuf>,
    /// Both sides of the identity ∫ C_N P_N = ∫ C_0 P_0: the weighted sampler and the
    /// backward expectation averaged over x₀ ~ N(x̂₀, P₀).
    #[arg(long, conflicts_with = "out")]
    identity: bool,
    /// --identity: independent weighted runs for the left side's error.
    #[arg(long, default_value_t = 8)]
    replicates: u64,
    /// --identity: particles per weighted run (default: --paths). The weighted sampler
    /// holds all its particles in memory (about 100 bytes each in 2-D).
    #[arg(long)]
    particles: Option<u64>,
    #[command(flatten)]
    engine: crate::engine_flags::EngineFlags,
    /// Output Parquet file (written atomically).
    #[arg(long)]
    out: Option<PathBuf>,
}

fn parse_point(s: &str, names: &[String]) -> Result<Vec<f64>> {
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != names.len() {
        bail!(
            "--from `{s}`: expected {} comma-separated numbers ({}), found {}",
            names.len(),
            names.join(", "),
            parts.len()
        );
    }
    parts
        .iter()
        .map(|p| match p.trim().parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => bail!("--from `{s}`: `{p}` is not a finite number"),
        })
        .collect()
}

/// The forward equations (for `log N_k = −log Z_k`) and the Monte Carlo estimates.
struct Point<'a> {
    terminal: &'a Terminal,
    starts: &'a [Option<Vec<f64>>],
    cfg: ExpectConfig,
    exact: bool,
    progress: &'a Bar,
}

struct PointOutput {
    estimates: Vec<cito_engine::Estimate>,
    closed_form: Vec<Option<f64>>,
}

fn forward<M: Model>(model: &M) -> Result<Vec<StepMoments>> {
    trajectory(model, UpdateForm::CounterTerm, false)
        .context("the forward difference equations (for the normalisers N_k = 1/Z_k) failed")
}

fn log_normaliser(rows: &[StepMoments]) -> f64 {
    -rows.last().and_then(|r| r.log_z).unwrap_or(0.0)
}

impl ModelVisitor for Point<'_> {
    type Output = Result<PointOutput>;
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        let rows = forward(model)?;
        let estimates = cito_engine::expect_with(
            model,
            self.terminal,
            self.starts,
            log_normaliser(&rows),
            &self.cfg,
            self.progress,
        )?;
        let m = model.spec().dim();
        let closed = match (self.exact, self.terminal.gaussian_form(m)) {
            (true, Some(form)) => Some(
                backward_trajectory(model, &rows, &form)
                    .context("the backward Riccati recursion failed")?,
            ),
            _ => None,
        };
        let closed_form = self
            .starts
            .iter()
            .map(|s| match (&closed, s) {
                (Some(c), Some(x)) => Some(c[0].eval(x)),
                _ => None,
            })
            .collect();
        Ok(PointOutput {
            estimates,
            closed_form,
        })
    }
}

/// Both sides of eq:d_01.
struct Identity<'a> {
    terminal: &'a Terminal,
    cfg: ExpectConfig,
    replicates: u64,
    particles: u64,
    progress: &'a Bar,
}

struct IdentityOutput {
    log_z: f64,
    right: cito_engine::Estimate,
    left: Vec<(f64, f64)>,
}

impl ModelVisitor for Identity<'_> {
    type Output = Result<IdentityOutput>;
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        let rows = forward(model)?;
        let right = cito_engine::expect_with(
            model,
            self.terminal,
            &[None],
            log_normaliser(&rows),
            &self.cfg,
            self.progress,
        )?
        .remove(0);
        let mut left = Vec::new();
        for r in 0..self.replicates {
            let seed = stream_state(self.cfg.seed, DOMAIN_AUX, r)[0];
            let mut rc = RunConfig::new(WEIGHTED, self.particles, seed);
            rc.block = self.cfg.block;
            left.push(cito_engine::weighted_terminal_mean_with(
                model,
                &rc,
                self.terminal,
                self.progress,
            )?);
        }
        Ok(IdentityOutput {
            log_z: -log_normaliser(&rows),
            right,
            left,
        })
    }
}

/// An estimate whose discount weights have an ESS below this is flagged
/// `degenerate` in the output and warned about: its standard error is no longer a
/// reliable measure of its error (README, "Backward expectations").
const ESS_WARNING: f64 = 100.0;

/// The warning for a degenerate estimate (`what`: the start point, or the right side).
fn degenerate_warning(what: &str, ess: f64, paths: u64) -> String {
    format!(
        "warning: {what}: the discount weights have an ESS of {ess:.1} of {paths} paths \
         (below {ESS_WARNING}): the estimate has degenerated and its standard error is not \
         reliable (use fewer steps, more paths, or a start point nearer the target)"
    )
}

fn mean_se(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or_else(|| "–".to_string(), |v| format!("{v:.6e}"))
}

/// The start points of `--grid`, one column per state (`cito_io::schema::grid`): a
/// Parquet file through `cito_io::ReadTable` (any integer or float type), else CSV.
fn read_grid(path: &Path, names: &[String]) -> Result<Vec<Vec<f64>>> {
    let cols: Vec<String> = names.iter().map(|a| schema::grid::state(a)).collect();
    let parquet = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("parquet"));
    if parquet {
        let table = ReadTable::open(path)?;
        return cols.iter().map(|c| Ok(table.f64_column(c)?)).collect();
    }
    let cols: Vec<&str> = cols.iter().map(String::as_str).collect();
    Ok(cito_io::read_numeric_columns(path, &cols)?)
}

pub(crate) fn run(args: &ExpectArgs) -> Result<ExitCode> {
    if let Some(out) = &args.out {
        crate::check_output_path(out, "--out")?;
    }
    if args.paths == 0 {
        bail!("--paths must be at least 1");
    }
    let scenario = crate::load_scenario(&args.scenario, args.engine.steps)?;
    let names = &scenario.spec.state_names;
    let terminal = Terminal::parse_in(&args.terminal, names, &scenario.parameters)?;
    let mut cfg = ExpectConfig::new(args.paths, args.seed);
    cfg.block = args.engine.block;
    if args.identity {
        if args.replicates < 2 {
            bail!("--replicates must be at least 2 (the left side's error is their spread)");
        }
        return identity(args, &scenario, &terminal, cfg);
    }
    let mut starts: Vec<Option<Vec<f64>>> = Vec::new();
    for s in &args.from {
        starts.push(Some(parse_point(s, names)?));
    }
    if let Some(grid) = &args.grid {
        let data = read_grid(grid, names).with_context(|| format!("--grid {}", grid.display()))?;
        let rows = data.first().map_or(0, Vec::len);
        if rows == 0 {
            bail!("--grid {}: no start points (no rows)", grid.display());
        }
        for i in 0..rows {
            starts.push(Some(data.iter().map(|c| c[i]).collect()));
        }
    }
    let exact = scenario.is_linear_gaussian();
    let total = (starts.len() as u64)
        .saturating_mul(args.paths)
        .saturating_mul(scenario.spec.steps as u64);
    let bar = Bar::new(total, "cito expect");
    let out = cito_engine::with_threads(args.engine.threads, || {
        scenario.visit(Point {
            terminal: &terminal,
            starts: &starts,
            cfg,
            exact,
            progress: &bar,
        })
    })?
    .with_context(|| format!("{}", args.scenario.display()))?;
    bar.finish();

    println!(
        "C_0(x) = E_x[C_N(x_N) Π exp(−VΔt)] · Π N_k  ({}, N = {} steps, terminal {}, {} paths per point, seed {})",
        scenario.name, scenario.spec.steps, args.terminal, args.paths, args.seed
    );
    println!(
        "{:>5}  {:<24} {:>14} {:>12} {:>14} {:>9}",
        "point", "x", "estimate", "std error", "closed form", "ESS"
    );
    for (j, ((s, e), c)) in starts
        .iter()
        .zip(&out.estimates)
        .zip(&out.closed_form)
        .enumerate()
    {
        let x = s
            .as_ref()
            .expect("explicit start points")
            .iter()
            .map(|v| format!("{v}"))
            .collect::<Vec<_>>()
            .join(",");
        println!(
            "{j:>5}  {x:<24} {:>14} {:>12} {:>14} {:>9.1}",
            fmt_opt(e.value),
            fmt_opt(e.std_error),
            fmt_opt(*c),
            e.ess
        );
    }
    for (j, e) in out.estimates.iter().enumerate() {
        if e.ess < ESS_WARNING {
            eprintln!(
                "{}",
                degenerate_warning(&format!("point {j}"), e.ess, args.paths)
            );
        }
    }
    if let Some(path) = &args.out {
        let e = &out.estimates;
        let opt = |f: &dyn Fn(&cito_engine::Estimate) -> Option<f64>| D::opt_f64s(e.iter().map(f));
        let columns = expectation::columns(names);
        let t = schema::build(&columns, |col| match *col {
            Col::Point => D::u64s(0..starts.len() as u64),
            Col::State(c) => D::f64s(starts.iter().map(|s| s.as_ref().expect("explicit")[c])),
            Col::Estimate => opt(&|e| e.value),
            Col::StdError => opt(&|e| e.std_error),
            Col::LogEstimate => opt(&|e| e.log_value),
            Col::ClosedForm => D::opt_f64s(out.closed_form.iter().copied()),
            Col::Ess => D::f64s(e.iter().map(|e| e.ess)),
            Col::NKilled => D::u64s(e.iter().map(|e| e.n_killed)),
            Col::NFailed => D::u64s(e.iter().map(|e| e.n_failed)),
            Col::Degenerate => D::bools(e.iter().map(|e| e.ess < ESS_WARNING)),
        })
        .expect("the expectation table follows its schema");
        let mut meta = crate::base_metadata(TableKind::Expectation.name(), &scenario);
        meta.extend([
            (expectation::TERMINAL.to_string(), args.terminal.clone()),
            (schema::meta::SEED.to_string(), args.seed.to_string()),
            (schema::meta::PATHS.to_string(), args.paths.to_string()),
            (
                schema::meta::BLOCK.to_string(),
                args.engine.block.to_string(),
            ),
            (expectation::EXACT.to_string(), exact.to_string()),
            (
                expectation::ESS_WARNING.to_string(),
                schema::meta::number(ESS_WARNING),
            ),
        ]);
        crate::write_table(path, &t, &meta)?;
    }
    Ok(ExitCode::SUCCESS)
}

fn identity(
    args: &ExpectArgs,
    scenario: &Scenario,
    terminal: &Terminal,
    cfg: ExpectConfig,
) -> Result<ExitCode> {
    let particles = args.particles.unwrap_or(args.paths);
    if particles == 0 {
        bail!("--particles must be at least 1");
    }
    let steps = scenario.spec.steps as u64;
    let total = args
        .paths
        .saturating_add(args.replicates.saturating_mul(particles))
        .saturating_mul(steps);
    let bar = Bar::new(total, "cito expect --identity");
    let out = cito_engine::with_threads(args.engine.threads, || {
        scenario.visit(Identity {
            terminal,
            cfg,
            replicates: args.replicates,
            particles,
            progress: &bar,
        })
    })?
    .with_context(|| format!("{}", args.scenario.display()))?;
    bar.finish();
    let lefts: Vec<f64> = out.left.iter().map(|l| l.0).collect();
    let (left, left_se) = mean_se(&lefts);
    // Ẑ is unbiased on the linear scale: average the replicates' Ẑ, not their log.
    let log_zs: Vec<f64> = out.left.iter().map(|l| l.1).collect();
    let zmax = log_zs.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let rel: Vec<f64> = log_zs.iter().map(|l| (l - zmax).exp()).collect();
    let (zrel, zrel_se) = mean_se(&rel);
    let log_zhat = zmax + zrel.ln();
    let log_zhat_se = zrel_se / zrel;
    let (Some(right), Some(right_se)) = (out.right.value, out.right.std_error) else {
        bail!(
            "the right side ∫ C_0 P_0 could not be estimated (every discount weight is zero or it overflows; ESS {})",
            out.right.ess
        );
    };
    let ratio = left / right;
    let ratio_se = ratio.abs() * ((left_se / left).powi(2) + (right_se / right).powi(2)).sqrt();
    println!(
        "identity ∫ C_N P_N = ∫ C_0 P_0 ({}, N = {} steps, terminal {}, seed {})",
        scenario.name, scenario.spec.steps, args.terminal, args.seed
    );
    println!(
        "left   E_P_N[C_N]  weighted sampler, {} runs × {particles} particles:  {left:.6e} ± {left_se:.2e}",
        args.replicates
    );
    println!(
        "right  ∫ C_0 P_0   cito expect, {} free paths from N(x̂₀, P₀):  {right:.6e} ± {right_se:.2e}  (discount ESS {:.1}, killed {})",
        args.paths, out.right.ess, out.right.n_killed
    );
    println!(
        "ratio  left/right = {ratio:.6e} ± {ratio_se:.2e}   (log: {:.6} ± {:.6})",
        ratio.ln(),
        ratio_se / ratio.abs()
    );
    println!(
        "log Z (moments) = {:.6},  log Ẑ (weighted) = {log_zhat:.6} ± {log_zhat_se:.6},  Z/Ẑ = {:.6e} (log {:.6})",
        out.log_z,
        (out.log_z - log_zhat).exp(),
        out.log_z - log_zhat
    );
    if out.right.ess < ESS_WARNING {
        eprintln!(
            "{} (Z/Ẑ above does not depend on it)",
            degenerate_warning("the right side ∫ C_0 P_0", out.right.ess, args.paths)
        );
    }
    Ok(ExitCode::SUCCESS)
}
