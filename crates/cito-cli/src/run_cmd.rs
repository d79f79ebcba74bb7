//! `cito run`: a Monte Carlo ensemble, its per-step statistics to Parquet.

use anyhow::{Context, Result, bail};
use cito_engine::SamplerInfo;
use cito_engine::{
    EngineError, PartialRun, PathRecord, Progress, RunConfig, RunOutput, Shard, StatsLevel,
    StepSummary,
};
use cito_io::Table;
use cito_io::schema;
use cito_model::{Model, ModelVisitor, Scenario};
use cito_stats::MarginalHistogram;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// Arguments of `cito run`.
#[derive(Debug, clap::Args)]
pub(crate) struct RunArgs {
    /// Scenario file (TOML).
    pub(crate) scenario: PathBuf,
    /// free | weighted | closed-loop.
    #[arg(long, value_parser = cito_engine::registry::parse)]
    pub(crate) sampler: &'static SamplerInfo,
    /// Number of paths N.
    #[arg(long, allow_hyphen_values = true, value_parser = crate::positive_count)]
    pub(crate) paths: u64,
    /// Seed: path i draws its noise from the stream (seed, i).
    #[arg(long)]
    pub(crate) seed: u64,
    #[command(flatten)]
    pub(crate) engine: crate::engine_flags::EngineFlags,
    #[command(flatten)]
    pub(crate) options: crate::engine_flags::SamplerFlags,
    /// Stop with an error at the first path that fails (free, closed-loop) instead of
    /// counting and dropping it.
    #[arg(long)]
    pub(crate) strict: bool,
    /// Also write the 5/25/50/75/95 % marginal quantiles of every state per step
    /// (columns q05_<a> … q95_<a>; bins from a pilot of the first block).
    #[arg(long)]
    pub(crate) quantiles: bool,
    /// Bins per coordinate of --quantiles (a quantile is exact to 1.5·span/bins).
    #[arg(long, default_value_t = 100, requires = "quantiles")]
    pub(crate) quantile_bins: usize,
    /// Second moments per step: full (every cov_<a>_<b>), diag (only the variances
    /// cov_<a>_<a>) or mean (no cov_ column); the values kept are those of full.
    /// Default: full when the state dimension m ≤ 40, diag above; the control
    /// statistics (u_cov_) likewise by the control dimension.
    #[arg(long, value_name = "full|diag|mean")]
    pub(crate) stats: Option<StatsLevel>,
    /// Run only shard I of N (contiguous ranges of blocks; `auto/N` takes I from
    /// SLURM_ARRAY_TASK_ID, JOB_COMPLETION_INDEX or CITO_SHARD_INDEX) and write its
    /// partial statistics to --out; `cito merge` makes the run's file from all N.
    /// Free and closed-loop runs only.
    #[arg(long, value_name = "I/N|auto/N", value_parser = crate::partial::parse_shard)]
    pub(crate) shard: Option<crate::partial::ShardArg>,
    /// Output statistics (Parquet, written atomically); with --shard, the partial file.
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// Also write the first --paths-keep paths every --paths-every steps (long format).
    #[arg(long)]
    pub(crate) paths_out: Option<PathBuf>,
    /// Paths to keep for --paths-out.
    #[arg(long, default_value_t = 10, requires = "paths_out")]
    pub(crate) paths_keep: u64,
    /// Keep every E-th step for --paths-out (and the last).
    #[arg(long, default_value_t = 1, requires = "paths_out", value_parser = crate::positive_count)]
    pub(crate) paths_every: u64,
    /// The old names of --paths-keep and --paths-every: refused with a hint (here
    /// `--every` would mean something else than in `cito validate` and `cito plan`).
    #[arg(long, hide = true, allow_hyphen_values = true)]
    pub(crate) keep: Option<String>,
    #[arg(long, hide = true, allow_hyphen_values = true)]
    pub(crate) every: Option<String>,
}

struct Ensemble<'a> {
    cfg: &'a RunConfig,
    progress: &'a dyn Progress,
    /// With `Some(bins)`, also the per-step marginal histograms (`--quantiles`).
    quantile_bins: Option<usize>,
}

/// A run's output with the per-step histograms of `--quantiles` (else `None`s).
pub(crate) type EnsembleOutput = RunOutput<Option<MarginalHistogram>>;

impl ModelVisitor for Ensemble<'_> {
    type Output = Result<EnsembleOutput, EngineError>;
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        let quantiles = match self.quantile_bins {
            Some(bins) => Some(cito_engine::quantile_collector(model, self.cfg, bins)?),
            None => None,
        };
        cito_engine::run_collecting(model, self.cfg, &quantiles, self.progress)
    }
}

/// Runs the ensemble of `cfg` on `scenario` with `threads` threads.
pub(crate) fn run_ensemble(
    scenario: &Scenario,
    cfg: &RunConfig,
    threads: Option<usize>,
    progress: &dyn Progress,
) -> Result<EnsembleOutput> {
    run_ensemble_with(scenario, cfg, threads, None, progress)
}

/// [`run_ensemble`], with the quantile collector when `quantile_bins` is given.
pub(crate) fn run_ensemble_with(
    scenario: &Scenario,
    cfg: &RunConfig,
    threads: Option<usize>,
    quantile_bins: Option<usize>,
    progress: &dyn Progress,
) -> Result<EnsembleOutput> {
    let visitor = Ensemble {
        cfg,
        progress,
        quantile_bins,
    };
    let out = cito_engine::with_threads(threads, || scenario.visit(visitor))??;
    Ok(out)
}

pub(crate) fn run(args: &RunArgs) -> Result<ExitCode> {
    if args.keep.is_some() || args.every.is_some() {
        bail!(
            "--keep and --every of `cito run` are now --paths-keep and --paths-every (they \
             apply to --paths-out only; --every is the checked-step stride of `cito validate` \
             and `cito plan`)"
        );
    }
    crate::check_output_path(&args.out, "--out")?;
    if let Some(p) = &args.paths_out {
        crate::check_output_path(p, "--paths-out")?;
        if p == &args.out {
            bail!("--paths-out and --out name the same file {}", p.display());
        }
    }
    let launched = crate::mpi_ranks::launcher_size();
    if let Some((size, var)) = launched {
        crate::run_across::check_flags(args, size, var)?;
    }
    if args.shard.is_some() {
        if args.sampler.interacting {
            bail!(
                "--shard: the {} sampler's particles interact (global resampling at every \
                 step), so its ensemble does not split into independent shards; run it in \
                 one process, or across processes with the MPI build (`cargo build \
                 --release --features mpi`, then `mpirun -n R cito run …` without --shard)",
                args.sampler.name
            );
        }
        if args.quantiles {
            bail!(
                "--shard and --quantiles: a sharded run does not yet merge quantile \
                 histograms; run --quantiles in one process"
            );
        }
        if args.paths_out.is_some() {
            bail!(
                "--shard and --paths-out: a shard records no paths; record them with a \
                 separate small run (path i is the same path in every run of the same seed)"
            );
        }
    }
    let scenario = crate::load_scenario(&args.scenario, args.engine.steps)?;
    let cfg = RunConfig {
        block: args.engine.block,
        resample_threshold: args.options.resample_threshold,
        resampler: args.options.resampler,
        proposal: args.options.proposal,
        defensive: args.options.defensive,
        tempering: args.options.tempering(),
        strict: args.strict,
        closed_loop_drawn: args.options.closed_loop_drawn,
        closed_loop_covariance: args.options.covariance,
        keep_paths: if args.paths_out.is_some() {
            args.paths_keep
        } else {
            0
        },
        every: usize::try_from(args.paths_every).unwrap_or(usize::MAX),
        ..RunConfig::new(args.sampler, args.paths, args.seed)
    }
    .with_stats(args.stats, &scenario.spec);
    #[cfg(feature = "mpi")]
    if let Some((size, _)) = launched {
        return crate::run_across::run(args, &scenario, &cfg, size);
    }
    if let Some(arg) = args.shard {
        let shard = arg.resolve(|v| std::env::var(v).ok())?;
        return run_shard(args, &scenario, &cfg, shard);
    }
    let steps = scenario.spec.steps as u64;
    let bar = crate::progress::Bar::new(args.paths.saturating_mul(steps), "cito run");
    let start = Instant::now();
    let bins = args.quantiles.then_some(args.quantile_bins);
    let out =
        run_ensemble_with(&scenario, &cfg, args.engine.threads, bins, &bar).with_context(|| {
            format!(
                "{}: the {} run failed",
                args.scenario.display(),
                args.sampler.name
            )
        })?;
    let wall = start.elapsed().as_secs_f64();
    bar.finish();
    write_ensemble(args, &scenario, &cfg, &out)?;
    if !crate::progress::quiet() {
        let path_steps = args.paths as f64 * steps as f64;
        eprintln!(
            "cito run: {} × {} steps, {} sampler, {:.3} s wall, {:.3e} path-steps/s",
            args.paths,
            steps,
            args.sampler.name,
            wall,
            path_steps / wall
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Writes a run's statistics to `--out` (and its paths to `--paths-out`): all or none.
pub(crate) fn write_ensemble(
    args: &RunArgs,
    scenario: &Scenario,
    cfg: &RunConfig,
    out: &EnsembleOutput,
) -> Result<()> {
    let bins = args.quantiles.then_some(args.quantile_bins);
    let mut meta = ensemble_metadata(scenario, cfg);
    let quantiles = args.quantiles.then(|| quantile_rows(&out.collected));
    if let Some(bins) = bins {
        meta.push((
            cito_io::schema::meta::QUANTILE_BINS.into(),
            bins.to_string(),
        ));
    }
    if cfg.sampler.interacting && cfg.proposal != cito_engine::Proposal::Bootstrap {
        let fallbacks: u64 = out.steps.iter().map(|s| s.n_fallback).sum();
        meta.push((
            cito_io::schema::meta::PROPOSAL_FALLBACKS.into(),
            fallbacks.to_string(),
        ));
    }
    let table = stats_table(scenario, cfg, &out.steps, quantiles.as_deref());
    match (&args.paths_out, &out.paths) {
        (Some(path), Some(rec)) => {
            let mut paths_meta = crate::with_kind(meta.clone(), schema::TableKind::Paths);
            paths_meta.push((schema::paths::KEEP.into(), args.paths_keep.to_string()));
            paths_meta.push((schema::paths::EVERY.into(), args.paths_every.to_string()));
            let paths = paths_table(scenario, rec);
            crate::write_tables(&[(&args.out, &table, &meta), (path, &paths, &paths_meta)])
        }
        _ => crate::write_tables(&[(&args.out, &table, &meta)]),
    }
}

struct ShardRun<'a> {
    cfg: &'a RunConfig,
    shard: Shard,
    progress: &'a dyn Progress,
}

impl ModelVisitor for ShardRun<'_> {
    type Output = Result<PartialRun, EngineError>;
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        cito_engine::run_shard(model, self.cfg, self.shard, self.progress)
    }
}

/// The paths of shard `shard` of a run of `n_blocks` blocks.
pub(crate) fn shard_paths(cfg: &RunConfig, shard: Shard, n_blocks: u64) -> u64 {
    let blocks = shard.blocks(n_blocks);
    blocks.end.saturating_mul(cfg.block as u64).min(cfg.paths)
        - blocks.start.saturating_mul(cfg.block as u64).min(cfg.paths)
}

/// `cito run --shard`: one shard's partial statistics to `--out`, with the metadata
/// of the whole run's file (`cito merge` writes it) and the shard's keys.
fn run_shard(
    args: &RunArgs,
    scenario: &Scenario,
    cfg: &RunConfig,
    shard: Shard,
) -> Result<ExitCode> {
    let n_blocks = cito_engine::block_ranges(cfg).len() as u64;
    let shard_paths = shard_paths(cfg, shard, n_blocks);
    let steps = scenario.spec.steps as u64;
    let bar = crate::progress::Bar::new(shard_paths.saturating_mul(steps), "cito run");
    let start = Instant::now();
    let visitor = ShardRun {
        cfg,
        shard,
        progress: &bar,
    };
    let run = cito_engine::with_threads(args.engine.threads, || scenario.visit(visitor))?
        .with_context(|| {
            format!(
                "{}: shard {shard} of the {} run failed",
                args.scenario.display(),
                args.sampler.name
            )
        })?;
    let wall = start.elapsed().as_secs_f64();
    bar.finish();
    let mut meta = crate::with_kind(
        ensemble_metadata(scenario, cfg),
        cito_io::schema::TableKind::Partial,
    );
    let (table, added) = crate::partial::partial_table(
        &run,
        &scenario.spec.state_names,
        &scenario.spec.control_names,
    )?;
    meta.extend(added);
    crate::write_tables(&[(&args.out, &table, &meta)])?;
    if !crate::progress::quiet() {
        eprintln!(
            "cito run: shard {shard}: blocks {}..{} of {n_blocks}, {shard_paths} paths × {steps} \
             steps, {:.3} s wall, {:.3e} path-steps/s",
            run.blocks.start,
            run.blocks.end,
            wall,
            shard_paths as f64 * steps as f64 / wall
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The metadata of an ensemble: everything that determines the bytes, nothing else
/// (no clock, no thread count).
pub(crate) fn ensemble_metadata(scenario: &Scenario, cfg: &RunConfig) -> Vec<(String, String)> {
    use cito_io::schema::{TableKind, meta};
    let mut meta = crate::base_metadata(TableKind::Ensemble.name(), scenario);
    meta.extend([
        (meta::SAMPLER.into(), cfg.sampler.name.into()),
        (meta::SEED.into(), cfg.seed.to_string()),
        (meta::PATHS.into(), cfg.paths.to_string()),
        (meta::BLOCK.into(), cfg.block.to_string()),
        (meta::STRICT.into(), cfg.strict.to_string()),
    ]);
    meta.extend(cito_engine::registry::options_metadata(cfg));
    // Written only for reduced statistics, so a full run's file keeps its bytes; a
    // reader takes a missing key for `full`.
    if cfg.stats != StatsLevel::Full {
        meta.push((meta::STATS.into(), cfg.stats.name().into()));
    }
    if cfg.control_stats != cfg.stats {
        meta.push((meta::CONTROL_STATS.into(), cfg.control_stats.name().into()));
    }
    meta
}

/// The schema's name of a level of statistics (which `cov_` columns a table has).
fn schema_stats(level: StatsLevel) -> cito_io::schema::ensemble::Stats {
    use cito_io::schema::ensemble::Stats;
    match level {
        StatsLevel::Full => Stats::Full,
        StatsLevel::Diag => Stats::Diag,
        StatsLevel::Mean => Stats::Mean,
    }
}

/// Per step, per state, the quantiles at `cito_engine::QUANTILE_LEVELS`.
fn quantile_rows(collected: &[Option<MarginalHistogram>]) -> Vec<Vec<[Option<f64>; 5]>> {
    collected
        .iter()
        .map(|h| {
            let h = h.as_ref().expect("the quantile collector ran");
            cito_engine::Quantiles::read(h)
        })
        .collect()
}

/// The statistics table: the columns of `cito_io::schema::ensemble` (README,
/// "Ensemble statistics") that `cfg.stats` and `cfg.control_stats` keep, filled from
/// the per-step summaries (the variances from their `var`, which at the full level is
/// the covariance's diagonal).
pub(crate) fn stats_table(
    scenario: &Scenario,
    cfg: &RunConfig,
    steps: &[StepSummary],
    quantiles: Option<&[Vec<[Option<f64>; 5]>]>,
) -> Table {
    let shape = StatsShape {
        states: &scenario.spec.state_names,
        controls: &scenario.spec.control_names,
        control: cfg.sampler.control,
        stats: cfg.stats,
        control_stats: cfg.control_stats,
        tempering: cfg.tempering.is_some(),
    };
    stats_table_of(&shape, steps, quantiles)
}

/// What decides the columns of a statistics table.
pub(crate) struct StatsShape<'a> {
    /// The state names.
    pub(crate) states: &'a [String],
    /// The control names.
    pub(crate) controls: &'a [String],
    /// Whether the sampler reports controls (closed-loop).
    pub(crate) control: bool,
    /// The second moments kept of the states.
    pub(crate) stats: StatsLevel,
    /// The second moments kept of the controls.
    pub(crate) control_stats: StatsLevel,
    /// Whether the run tempered its steps (the `temper_` columns).
    pub(crate) tempering: bool,
}

/// [`stats_table`] of a run of that shape (also `cito merge`, which has no scenario
/// to load).
pub(crate) fn stats_table_of(
    shape: &StatsShape<'_>,
    steps: &[StepSummary],
    quantiles: Option<&[Vec<[Option<f64>; 5]>]>,
) -> Table {
    use cito_io::ColumnData as D;
    use cito_io::schema::ensemble::{self, Col};
    let (m, p) = (shape.states.len(), shape.controls.len());
    let closed = shape.control;
    let opt = |f: &dyn Fn(&StepSummary) -> Option<f64>| D::opt_f64s(steps.iter().map(f));
    let mut columns = ensemble::columns_with(
        shape.states,
        shape.controls,
        quantiles.is_some(),
        schema_stats(shape.stats),
        schema_stats(shape.control_stats),
    );
    if shape.tempering {
        columns.extend(ensemble::tempering_columns());
    }
    let tempered = |f: &dyn Fn(&cito_engine::TemperingStep) -> Option<f64>| {
        D::opt_f64s(steps.iter().map(|s| s.tempering.as_ref().and_then(f)))
    };
    cito_io::schema::build(&columns, |col| match *col {
        Col::Step => D::u64s(steps.iter().map(|s| s.step as u64)),
        Col::T => D::f64s(steps.iter().map(|s| s.t)),
        Col::Mean(c) => opt(&|s| s.mean.as_ref().map(|v| v[c])),
        Col::Cov(i, j) if i == j => opt(&|s| s.var.as_ref().map(|v| v[i])),
        Col::Cov(i, j) => opt(&|s| s.cov.as_ref().map(|v| v[i * m + j])),
        Col::NPaths => D::u64s(steps.iter().map(|s| s.n_paths)),
        Col::NFailed => D::u64s(steps.iter().map(|s| s.n_failed)),
        Col::Ess => D::f64s(steps.iter().map(|s| s.ess)),
        Col::Resampled => D::opt_bools(steps.iter().map(|s| s.resampled)),
        Col::LogZStep => opt(&|s| s.log_z_step),
        Col::LogZ => opt(&|s| s.log_z),
        Col::UMean(c) => opt(&|s| s.u_mean.as_ref().filter(|_| closed).map(|v| v[c])),
        Col::UCov(i, j) if i == j => opt(&|s| s.u_var.as_ref().map(|v| v[i])),
        Col::UCov(i, j) => opt(&|s| s.u_cov.as_ref().map(|v| v[i * p + j])),
        Col::Quantile(l, c) => {
            let q = quantiles.expect("quantile columns only with quantiles");
            D::opt_f64s(q.iter().map(|step| step[c][l]))
        }
        Col::TemperIncrements => D::u64s(
            steps
                .iter()
                .map(|s| s.tempering.as_ref().map_or(0, |t| t.increments)),
        ),
        Col::TemperAcceptance => tempered(&|t| t.acceptance),
        Col::TemperDistinct => tempered(&|t| t.distinct.map(|d| d as f64)),
    })
    .expect("the statistics table follows its schema")
}

/// The paths table: the columns of `cito_io::schema::paths`, `path, step, t, x_<a>…,
/// u_<u>…, log_w` and a weighted run's `ancestor` (also `cito figures --keep-data`).
pub(crate) fn paths_table(scenario: &Scenario, rec: &PathRecord) -> Table {
    use cito_io::ColumnData as D;
    use cito_io::schema::paths::{self, Col};
    let spec = &scenario.spec;
    let nulls = || vec![None; rec.len()];
    let columns = paths::columns(
        &spec.state_names,
        &spec.control_names,
        rec.ancestor.is_some(),
    );
    cito_io::schema::build(&columns, |col| match *col {
        Col::Path => D::u64s(rec.path.iter().copied()),
        Col::Step => D::u64s(rec.step.iter().copied()),
        Col::T => D::f64s(rec.t.iter().copied()),
        Col::State(c) => D::F64(rec.x[c].clone()),
        Col::Control(c) => D::F64(rec.u.as_ref().map_or_else(nulls, |u| u[c].clone())),
        Col::LogW => D::F64(rec.log_w.clone().unwrap_or_else(nulls)),
        Col::Ancestor => D::u64s(rec.ancestor.iter().flatten().copied()),
    })
    .expect("the paths table follows its schema")
}
