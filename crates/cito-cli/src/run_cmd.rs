//! `cito run`: a Monte Carlo ensemble, its per-step statistics to Parquet.

use anyhow::{Context, Result, bail};
use cito_engine::SamplerInfo;
use cito_engine::{EngineError, PathRecord, Progress, RunConfig, RunOutput, StepSummary};
use cito_io::Table;
use cito_model::{Model, ModelVisitor, Scenario};
use cito_stats::Resampler;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Arguments of `cito run`.
#[derive(Debug, clap::Args)]
pub(crate) struct RunArgs {
    /// Scenario file (TOML).
    scenario: PathBuf,
    /// free | weighted | closed-loop.
    #[arg(long, value_parser = cito_engine::registry::parse)]
    sampler: &'static SamplerInfo,
    /// Number of paths N.
    #[arg(long)]
    paths: u64,
    /// Seed: path i draws its noise from the stream (seed, i).
    #[arg(long)]
    seed: u64,
    /// Worker threads (default: one per core). Never changes the output.
    #[arg(long)]
    threads: Option<usize>,
    /// Number of steps K (overrides the scenario's `time.steps`).
    #[arg(long)]
    steps: Option<usize>,
    /// Paths per block: the unit of parallel work and of the statistics' merge order
    /// (recorded in the output; a different block size gives different rounding).
    #[arg(long, default_value_t = 4096)]
    block: usize,
    /// Weighted: resample when ESS < R·N (0 never, 1 every step).
    #[arg(long, default_value_t = 0.5)]
    resample_threshold: f64,
    /// Weighted: systematic | stratified | multinomial | residual.
    #[arg(long, default_value = "systematic")]
    resampler: Resampler,
    /// Closed-loop: draw x₀ ~ N(x̂₀, P₀) instead of starting every path at x̂₀.
    #[arg(long)]
    closed_loop_drawn: bool,
    /// Stop with an error at the first path that fails (free, closed-loop) instead of
    /// counting and dropping it.
    #[arg(long)]
    strict: bool,
    /// Output statistics (Parquet, written atomically).
    #[arg(long)]
    out: PathBuf,
    /// Also write the first --keep paths every --every steps (long format).
    #[arg(long)]
    paths_out: Option<PathBuf>,
    /// Paths to keep for --paths-out.
    #[arg(long, default_value_t = 10)]
    keep: u64,
    /// Keep every E-th step for --paths-out (and the last).
    #[arg(long, default_value_t = 1)]
    every: usize,
    /// No progress bar, no summary line.
    #[arg(long)]
    quiet: bool,
}

/// A progress bar on stderr that appears only when stderr is a terminal and the run
/// has taken more than a second.
struct Bar {
    bar: ProgressBar,
    start: Instant,
    done: AtomicU64,
    shown: Mutex<bool>,
    enabled: bool,
}

impl Bar {
    fn new(total: u64, quiet: bool) -> Self {
        let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::hidden());
        bar.set_style(
            ProgressStyle::with_template("{bar:40} {percent:>3}%  {elapsed} elapsed, {eta} left")
                .expect("valid template"),
        );
        Bar {
            bar,
            start: Instant::now(),
            done: AtomicU64::new(0),
            shown: Mutex::new(false),
            enabled: !quiet && std::io::stderr().is_terminal(),
        }
    }
}

impl Progress for Bar {
    fn advance(&self, path_steps: u64) {
        if !self.enabled {
            return;
        }
        let done = self.done.fetch_add(path_steps, Ordering::Relaxed) + path_steps;
        if self.start.elapsed() > Duration::from_secs(1) {
            let mut shown = self.shown.lock().expect("progress lock");
            if !*shown {
                self.bar.set_draw_target(ProgressDrawTarget::stderr());
                *shown = true;
            }
        }
        self.bar.set_position(done);
    }
}

struct Ensemble<'a> {
    cfg: &'a RunConfig,
    progress: &'a dyn Progress,
}

impl ModelVisitor for Ensemble<'_> {
    type Output = Result<RunOutput, EngineError>;
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        cito_engine::run(model, self.cfg, self.progress)
    }
}

/// Runs the ensemble of `cfg` on `scenario` with `threads` threads.
pub(crate) fn run_ensemble(
    scenario: &Scenario,
    cfg: &RunConfig,
    threads: Option<usize>,
    progress: &dyn Progress,
) -> Result<RunOutput> {
    let out = cito_engine::with_threads(threads, || scenario.visit(Ensemble { cfg, progress }))??;
    Ok(out)
}

pub(crate) fn run(args: &RunArgs) -> Result<ExitCode> {
    crate::check_output_path(&args.out, "--out")?;
    if let Some(p) = &args.paths_out {
        crate::check_output_path(p, "--paths-out")?;
        if p == &args.out {
            bail!("--paths-out and --out name the same file {}", p.display());
        }
    }
    let scenario = crate::load_scenario(&args.scenario, args.steps)?;
    let cfg = RunConfig {
        sampler: args.sampler,
        paths: args.paths,
        seed: args.seed,
        block: args.block,
        resample_threshold: args.resample_threshold,
        resampler: args.resampler,
        strict: args.strict,
        closed_loop_drawn: args.closed_loop_drawn,
        keep_paths: if args.paths_out.is_some() {
            args.keep
        } else {
            0
        },
        every: args.every,
    };
    let steps = scenario.spec.steps as u64;
    let bar = Bar::new(args.paths.saturating_mul(steps), args.quiet);
    let start = Instant::now();
    let out = run_ensemble(&scenario, &cfg, args.threads, &bar).with_context(|| {
        format!(
            "{}: the {} run failed",
            args.scenario.display(),
            args.sampler.name
        )
    })?;
    let wall = start.elapsed().as_secs_f64();
    bar.bar.finish_and_clear();
    let meta = ensemble_metadata(&scenario, &cfg);
    crate::write_table(&args.out, &stats_table(&scenario, &cfg, &out.steps), &meta)?;
    if let (Some(path), Some(rec)) = (&args.paths_out, &out.paths) {
        let mut meta = meta.clone();
        meta[1].1 = "paths".into();
        meta.push(("cito.keep".into(), args.keep.to_string()));
        meta.push(("cito.every".into(), args.every.to_string()));
        crate::write_table(path, &paths_table(&scenario, rec), &meta)?;
    }
    if !args.quiet {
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

/// The metadata of an ensemble: everything that determines the bytes, nothing else
/// (no clock, no thread count).
pub(crate) fn ensemble_metadata(scenario: &Scenario, cfg: &RunConfig) -> Vec<(String, String)> {
    let mut meta = crate::base_metadata("ensemble", scenario);
    meta.extend([
        ("cito.sampler".into(), cfg.sampler.name.into()),
        ("cito.seed".into(), cfg.seed.to_string()),
        ("cito.paths".into(), cfg.paths.to_string()),
        ("cito.block".into(), cfg.block.to_string()),
        ("cito.steps".into(), scenario.spec.steps.to_string()),
        ("cito.strict".into(), cfg.strict.to_string()),
    ]);
    meta.extend(cito_engine::registry::options_metadata(cfg));
    meta
}

/// The statistics table: the columns of `cito_io::schema::ensemble` (README,
/// "Ensemble statistics"), filled from the per-step summaries.
pub(crate) fn stats_table(scenario: &Scenario, cfg: &RunConfig, steps: &[StepSummary]) -> Table {
    use cito_io::ColumnData as D;
    use cito_io::schema::ensemble::{self, Col};
    let spec = &scenario.spec;
    let (m, p) = (spec.state_names.len(), spec.control_names.len());
    let closed = cfg.sampler.control;
    let opt = |f: &dyn Fn(&StepSummary) -> Option<f64>| D::opt_f64s(steps.iter().map(f));
    let columns = ensemble::columns(&spec.state_names, &spec.control_names, false);
    cito_io::schema::build(&columns, |col| match *col {
        Col::Step => D::u64s(steps.iter().map(|s| s.step as u64)),
        Col::T => D::f64s(steps.iter().map(|s| s.t)),
        Col::Mean(c) => opt(&|s| s.mean.as_ref().map(|v| v[c])),
        Col::Cov(i, j) => opt(&|s| s.cov.as_ref().map(|v| v[i * m + j])),
        Col::NPaths => D::u64s(steps.iter().map(|s| s.n_paths)),
        Col::NFailed => D::u64s(steps.iter().map(|s| s.n_failed)),
        Col::Ess => D::f64s(steps.iter().map(|s| s.ess)),
        Col::Resampled => D::opt_bools(steps.iter().map(|s| s.resampled)),
        Col::LogZStep => opt(&|s| s.log_z_step),
        Col::LogZ => opt(&|s| s.log_z),
        Col::UMean(c) => opt(&|s| s.u_mean.as_ref().filter(|_| closed).map(|v| v[c])),
        Col::UCov(i, j) => opt(&|s| s.u_cov.as_ref().map(|v| v[i * p + j])),
        // Not asked for: `columns(…, false)` has no quantile column.
        Col::Quantile(..) => D::opt_f64s(steps.iter().map(|_| None)),
    })
    .expect("the statistics table follows its schema")
}

/// The paths table: the columns of `cito_io::schema::paths`, `path, step, t, x_<a>…,
/// u_<u>…, log_w` (also `cito figures --keep-data`).
pub(crate) fn paths_table(scenario: &Scenario, rec: &PathRecord) -> Table {
    use cito_io::ColumnData as D;
    use cito_io::schema::paths::{self, Col};
    let spec = &scenario.spec;
    let nulls = || vec![None; rec.len()];
    let columns = paths::columns(&spec.state_names, &spec.control_names);
    cito_io::schema::build(&columns, |col| match *col {
        Col::Path => D::u64s(rec.path.iter().copied()),
        Col::Step => D::u64s(rec.step.iter().copied()),
        Col::T => D::f64s(rec.t.iter().copied()),
        Col::State(c) => D::F64(rec.x[c].clone()),
        Col::Control(c) => D::F64(rec.u.as_ref().map_or_else(nulls, |u| u[c].clone())),
        Col::LogW => D::F64(rec.log_w.clone().unwrap_or_else(nulls)),
    })
    .expect("the paths table follows its schema")
}
