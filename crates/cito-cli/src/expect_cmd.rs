//! `cito expect`: backward expectations `C_0(x)` of a terminal function (the paper's
//! §2.3, eq:d_01 … d_03), by Monte Carlo over free paths with the potential as a
//! discount, with the closed form of `cito-moments` in the linear-Gaussian case; and
//! with `--identity`, both sides of `∫ C_N P_N = ∫ C_0 P_0`.

use anyhow::{Context, Result, bail};
use cito_engine::registry::WEIGHTED;
use cito_engine::{ExpectConfig, ExpectPartial, RunConfig, Shard};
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
    /// Run only shard I of N of the (start point × block) pairs (`auto/N`: I from
    /// SLURM_ARRAY_TASK_ID, JOB_COMPLETION_INDEX or CITO_SHARD_INDEX) and write its
    /// partial file to --out; `cito merge` makes the expectation file from all N.
    #[arg(long, value_name = "I/N|auto/N", value_parser = crate::partial::parse_shard, requires = "out", conflicts_with = "identity")]
    shard: Option<crate::partial::ShardArg>,
    /// Output Parquet file (written atomically); with --shard, the partial file.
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
    /// Only this shard's pieces (`--shard`), no estimates.
    shard: Option<Shard>,
    progress: &'a Bar,
}

struct PointOutput {
    estimates: Vec<cito_engine::Estimate>,
    closed_form: Vec<Option<f64>>,
    /// `--shard`: the shard's pieces and `log Π N_k`.
    partial: Option<(ExpectPartial, f64)>,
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
        let (estimates, partial) = match self.shard {
            None => (
                cito_engine::expect_with(
                    model,
                    self.terminal,
                    self.starts,
                    log_normaliser(&rows),
                    &self.cfg,
                    self.progress,
                )?,
                None,
            ),
            Some(shard) => {
                let p = cito_engine::expect_shard(
                    model,
                    self.terminal,
                    self.starts,
                    &self.cfg,
                    shard,
                    self.progress,
                )?;
                (Vec::new(), Some((p, log_normaliser(&rows))))
            }
        };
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
            partial,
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
    let shard = match args.shard {
        Some(a) => Some(a.resolve(|v| std::env::var(v).ok())?),
        None => None,
    };
    let n_tasks = starts.len() as u64 * args.paths.div_ceil(args.engine.block.max(1) as u64);
    let shard_paths = match shard {
        None => starts.len() as u64 * args.paths,
        Some(s) => {
            let b = args.engine.block.max(1) as u64;
            let nb = args.paths.div_ceil(b);
            s.blocks(n_tasks)
                .map(|t| (args.paths - (t % nb) * b).min(b))
                .sum()
        }
    };
    let total = shard_paths.saturating_mul(scenario.spec.steps as u64);
    let bar = Bar::new(total, "cito expect");
    let out = cito_engine::with_threads(args.engine.threads, || {
        scenario.visit(Point {
            terminal: &terminal,
            starts: &starts,
            cfg,
            exact,
            shard,
            progress: &bar,
        })
    })?
    .with_context(|| format!("{}", args.scenario.display()))?;
    bar.finish();
    let mut meta = expectation_metadata(args, &scenario, exact);
    if let (Some((partial, log_n)), Some(path)) = (&out.partial, &args.out) {
        meta = crate::with_kind(meta, TableKind::Partial);
        let table = partial_table(partial, &starts, &out.closed_form, names.len());
        meta.extend([
            (
                schema::partial::MERGES_TO.into(),
                TableKind::Expectation.name().into(),
            ),
            (schema::partial::SHARD.into(), partial.shard.to_string()),
            (
                schema::partial::SHARD_BLOCKS.into(),
                format!("{}..{}", partial.tasks.start, partial.tasks.end),
            ),
            (schema::partial::BLOCKS.into(), partial.n_blocks.to_string()),
            (schema::partial::STARTS.into(), starts.len().to_string()),
            (
                schema::partial::LOG_NORMALISER.into(),
                schema::meta::number(*log_n),
            ),
            (schema::partial::STATE_NAMES.into(), names.join(",")),
        ]);
        crate::write_table(path, &table, &meta)?;
        if !crate::progress::quiet() {
            eprintln!(
                "cito expect: shard {}: (start, block) pairs {}..{} of {n_tasks}",
                partial.shard, partial.tasks.start, partial.tasks.end
            );
        }
        return Ok(ExitCode::SUCCESS);
    }
    let header = format!(
        "C_0(x) = E_x[C_N(x_N) Π exp(−VΔt)] · Π N_k  ({}, N = {} steps, terminal {}, {} paths per point, seed {})",
        scenario.name, scenario.spec.steps, args.terminal, args.paths, args.seed
    );
    let points: Vec<&[f64]> = starts
        .iter()
        .map(|s| s.as_deref().expect("explicit start points"))
        .collect();
    print_estimates(
        &header,
        &points,
        &out.estimates,
        &out.closed_form,
        args.paths,
    );
    if let Some(path) = &args.out {
        let t = expectation_table(names, &points, &out.estimates, &out.closed_form);
        crate::write_table(path, &t, &meta)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The metadata of an expectation file (also of its shards' partial files, which add
/// their keys).
fn expectation_metadata(
    args: &ExpectArgs,
    scenario: &Scenario,
    exact: bool,
) -> Vec<(String, String)> {
    let mut meta = crate::base_metadata(TableKind::Expectation.name(), scenario);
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
    meta
}

/// The estimates on stdout, under `header`, and a warning for each degenerate one.
pub(crate) fn print_estimates(
    header: &str,
    starts: &[&[f64]],
    estimates: &[cito_engine::Estimate],
    closed_form: &[Option<f64>],
    paths: u64,
) {
    println!("{header}");
    println!(
        "{:>5}  {:<24} {:>14} {:>12} {:>14} {:>9}",
        "point", "x", "estimate", "std error", "closed form", "ESS"
    );
    for (j, ((s, e), c)) in starts.iter().zip(estimates).zip(closed_form).enumerate() {
        let x = s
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
    for (j, e) in estimates.iter().enumerate() {
        if e.ess < ESS_WARNING {
            eprintln!(
                "{}",
                degenerate_warning(&format!("point {j}"), e.ess, paths)
            );
        }
    }
}

/// The expectation table (`cito.kind = expectation`).
pub(crate) fn expectation_table(
    names: &[String],
    starts: &[&[f64]],
    e: &[cito_engine::Estimate],
    closed_form: &[Option<f64>],
) -> cito_io::Table {
    let opt = |f: &dyn Fn(&cito_engine::Estimate) -> Option<f64>| D::opt_f64s(e.iter().map(f));
    let columns = expectation::columns(names);
    schema::build(&columns, |col| match *col {
        Col::Point => D::u64s(0..starts.len() as u64),
        Col::State(c) => D::f64s(starts.iter().map(|s| s[c])),
        Col::Estimate => opt(&|e| e.value),
        Col::StdError => opt(&|e| e.std_error),
        Col::LogEstimate => opt(&|e| e.log_value),
        Col::ClosedForm => D::opt_f64s(closed_form.iter().copied()),
        Col::Ess => D::f64s(e.iter().map(|e| e.ess)),
        Col::NKilled => D::u64s(e.iter().map(|e| e.n_killed)),
        Col::NFailed => D::u64s(e.iter().map(|e| e.n_failed)),
        Col::Degenerate => D::bools(e.iter().map(|e| e.ess < ESS_WARNING)),
    })
    .expect("the expectation table follows its schema")
}

/// A shard's partial table: one row per start point it touches and piece.
fn partial_table(
    partial: &ExpectPartial,
    starts: &[Option<Vec<f64>>],
    closed_form: &[Option<f64>],
    m: usize,
) -> cito_io::Table {
    use schema::partial::ExpectCol as E;
    let rows: Vec<(usize, &cito_engine::Piece<cito_engine::ExpectMoments>)> = partial
        .pieces
        .iter()
        .flat_map(|(j, ps)| ps.iter().map(move |p| (*j, p)))
        .collect();
    let log = |v: f64| (v != f64::NEG_INFINITY).then_some(v);
    schema::build(&schema::partial::expectation_columns(m), |col| match *col {
        E::Start => D::u64s(rows.iter().map(|r| r.0 as u64)),
        E::StartX(c) => D::f64s(
            rows.iter()
                .map(|r| starts[r.0].as_ref().expect("explicit")[c]),
        ),
        E::ClosedForm => D::opt_f64s(rows.iter().map(|r| closed_form[r.0])),
        E::Piece => D::strs(
            rows.iter()
                .map(|r| crate::partial::piece_fields(r.1.kind).0),
        ),
        E::PieceA => D::u64s(
            rows.iter()
                .map(|r| crate::partial::piece_fields(r.1.kind).1),
        ),
        E::PieceB => D::u64s(
            rows.iter()
                .map(|r| crate::partial::piece_fields(r.1.kind).2),
        ),
        E::N => D::u64s(rows.iter().map(|r| r.1.value.n)),
        E::NFailed => D::u64s(rows.iter().map(|r| r.1.value.n_failed)),
        E::NKilled => D::u64s(rows.iter().map(|r| r.1.value.n_killed)),
        E::Field(i) => D::opt_f64s(rows.iter().map(|r| {
            let v = r.1.value.raw_fields()[i];
            if i == 1 || i == 2 { Some(v) } else { log(v) }
        })),
    })
    .expect("the partial table follows its schema")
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
