//! `cito figures`: runs the paper's four scenarios and writes its seven figures plus
//! a moments-band figure per scenario (and one for a weighted run).
//!
//! The scenarios are the bundled `data/scenarios/paper-*.toml`, compiled in, so the
//! command works from any directory. Each scenario is run once, with a fixed seed:
//! the ensemble gives the moment bands and its first 20 paths the path figures. The
//! tables are built exactly as `cito run --out/--paths-out` and `cito moments` write
//! them and are drawn by the same code as `cito plot`, so
//! `cito run … && cito plot …` on the same arguments gives the same figures
//! (`--keep-data` writes those tables next to the figures).

use crate::plot_cmd::{self, Input, View};
use crate::run_cmd::paths_table;
use anyhow::{Context, Result};
use cito_engine::RunConfig;
use cito_engine::SamplerInfo;
use cito_engine::registry::{CLOSED_LOOP, FREE, WEIGHTED};
use cito_io::ReadTable;
use cito_io::schema::{self, TableKind};
use cito_model::{LoadOptions, Model, ModelVisitor, Scenario};
use cito_moments::{MomentError, StepMoments, UpdateForm};
use cito_plot::{Canvas, Format};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// Arguments of `cito figures`.
#[derive(Debug, clap::Args)]
pub(crate) struct FiguresArgs {
    /// Output directory (created if missing).
    #[arg(long)]
    out_dir: PathBuf,
    /// png | svg.
    #[arg(long, default_value = "png")]
    format: Format,
    /// Width of each figure in pixels.
    #[arg(long, default_value_t = 1000)]
    width: u32,
    /// Height of each figure in pixels.
    #[arg(long, default_value_t = 650)]
    height: u32,
    /// Worker threads (default: one per core). Never changes the figures.
    #[arg(long)]
    threads: Option<usize>,
    /// Ensemble size of every scenario, instead of the gallery's (for a quick look).
    #[arg(long, allow_hyphen_values = true, value_parser = crate::positive_count)]
    paths: Option<u64>,
    /// Number of steps of every scenario, instead of the scenario's (for a quick look).
    #[arg(long)]
    steps: Option<usize>,
    /// Also write the tables behind the figures to OUT/data/ (Parquet).
    #[arg(long)]
    keep_data: bool,
}

/// One scenario run and the figures drawn from it.
struct Job {
    /// Bundled scenario file name.
    file: &'static str,
    /// Its text.
    text: &'static str,
    /// Short name used in the figure file names.
    slug: &'static str,
    sampler: &'static SamplerInfo,
    paths: u64,
    seed: u64,
    every: usize,
    /// The paper's figure numbers of the paths and of the control inputs.
    paths_fig: Option<u32>,
    control_fig: Option<u32>,
    /// Start of the time window of the moments-band figure (None: t₀).
    band_t_min: Option<f64>,
    /// Height of the moments-band figure relative to the others.
    band_height: f64,
}

/// Paths kept for the path figures.
const KEEP: u64 = 20;

const JOBS: [Job; 5] = [
    Job {
        file: "paper-free.toml",
        text: include_str!("../../../data/scenarios/paper-free.toml"),
        slug: "free",
        sampler: FREE,
        paths: 10_000,
        seed: 1,
        every: 1,
        paths_fig: Some(1),
        control_fig: None,
        band_t_min: None,
        band_height: 1.0,
    },
    Job {
        file: "paper-quadratic-target.toml",
        text: include_str!("../../../data/scenarios/paper-quadratic-target.toml"),
        slug: "quadratic-target",
        sampler: CLOSED_LOOP,
        paths: 10_000,
        seed: 2,
        every: 1,
        paths_fig: Some(2),
        control_fig: Some(3),
        band_t_min: Some(1.0),
        band_height: 1.0,
    },
    Job {
        file: "paper-log-barrier.toml",
        text: include_str!("../../../data/scenarios/paper-log-barrier.toml"),
        slug: "log-barrier",
        sampler: CLOSED_LOOP,
        paths: 10_000,
        seed: 3,
        every: 1,
        paths_fig: Some(4),
        control_fig: Some(5),
        band_t_min: None,
        band_height: 1.0,
    },
    Job {
        file: "paper-double-well.toml",
        text: include_str!("../../../data/scenarios/paper-double-well.toml"),
        slug: "double-well",
        sampler: CLOSED_LOOP,
        paths: 10_000,
        seed: 4,
        every: 1,
        paths_fig: Some(6),
        control_fig: Some(7),
        band_t_min: None,
        band_height: 1.0,
    },
    Job {
        file: "paper-quadratic-target.toml",
        text: include_str!("../../../data/scenarios/paper-quadratic-target.toml"),
        slug: "quadratic-target-weighted",
        sampler: WEIGHTED,
        paths: 10_000,
        seed: 5,
        every: 1,
        paths_fig: None,
        control_fig: None,
        band_t_min: Some(1.0),
        band_height: 1.4,
    },
];

struct Solve;

impl ModelVisitor for Solve {
    type Output = Result<Vec<StepMoments>, MomentError>;
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        cito_moments::trajectory(model, UpdateForm::CounterTerm, false)
    }
}

pub(crate) fn run(args: &FiguresArgs) -> Result<ExitCode> {
    if args.out_dir.is_file() {
        anyhow::bail!(
            "--out-dir {}: is a file, not a directory",
            args.out_dir.display()
        );
    }
    let ext = args.format.extension();
    let probe = plot_cmd::OutputArgs {
        out: args.out_dir.join(format!("probe.{ext}")),
        format: Some(args.format),
        width: args.width,
        height: Some(args.height),
        title: None,
        max_points: cito_plot::DEFAULT_MAX_POINTS,
        t_min: None,
        t_max: None,
    };
    let canvas: Canvas = plot_cmd::canvas(&probe)?;
    if args.paths == Some(0) {
        anyhow::bail!("--paths must be at least 1");
    }
    std::fs::create_dir_all(&args.out_dir)
        .with_context(|| format!("creating {}", args.out_dir.display()))?;
    let start = Instant::now();
    let mut written = 0;
    let mut jobs = Vec::with_capacity(JOBS.len());
    for job in &JOBS {
        let file = Path::new("data/scenarios").join(job.file);
        let scenario = Scenario::from_toml(
            job.text,
            &file,
            &LoadOptions {
                steps: args.steps,
                observations: None,
                ..Default::default()
            },
        )?;
        jobs.push((job, file, scenario));
    }
    let total = jobs
        .iter()
        .map(|(job, _, s)| args.paths.unwrap_or(job.paths) * s.spec.steps as u64)
        .fold(0u64, u64::saturating_add);
    let bar = crate::progress::Bar::new(total, "cito figures");
    let say = |line: String| {
        if !crate::progress::quiet() {
            bar.suspend(|| eprintln!("{line}"));
        }
    };
    for (job, file, scenario) in &jobs {
        let t0 = Instant::now();
        let mut cfg = RunConfig::new(job.sampler, args.paths.unwrap_or(job.paths), job.seed);
        cfg.keep_paths = KEEP.min(cfg.paths);
        cfg.every = job.every;
        let out = crate::run_cmd::run_ensemble(scenario, &cfg, args.threads, &bar)
            .with_context(|| format!("{}: the {} run failed", file.display(), job.sampler.name))?;
        let run_s = t0.elapsed().as_secs_f64();
        let rows = scenario
            .visit(Solve)
            .with_context(|| format!("{}: the difference equations failed", file.display()))?;

        let meta = crate::run_cmd::ensemble_metadata(scenario, &cfg);
        let stats = crate::run_cmd::stats_table(scenario, &cfg, &out.steps, None);
        let mut paths_meta = crate::with_kind(meta.clone(), TableKind::Paths);
        paths_meta.push((schema::paths::KEEP.into(), cfg.keep_paths.to_string()));
        paths_meta.push((schema::paths::EVERY.into(), cfg.every.to_string()));
        let paths = out
            .paths
            .as_ref()
            .map(|rec| paths_table(scenario, rec))
            .unwrap_or_default();
        let moments = crate::moments_cmd::moments_table(scenario, &rows);
        let mut moments_meta = crate::base_metadata(TableKind::Moments.name(), scenario);
        moments_meta.push((schema::moments::COUNTER_TERM.into(), "true".into()));
        moments_meta.push((schema::meta::CLOSED_LOOP_START.into(), "mean".into()));

        let data_dir = args.out_dir.join("data");
        let stats_path = data_dir.join(format!("{}-stats.parquet", job.slug));
        let paths_path = data_dir.join(format!("{}-paths.parquet", job.slug));
        let moments_path = data_dir.join(format!("{}-moments.parquet", job.slug));
        if args.keep_data {
            crate::write_table(&stats_path, &stats, &meta)?;
            if job.paths_fig.is_some() {
                crate::write_table(&paths_path, &paths, &paths_meta)?;
            }
            crate::write_table(&moments_path, &moments, &moments_meta)?;
        }
        let stats_read = ReadTable::from_table(&stats_path, &stats, &meta);
        let paths_read = ReadTable::from_table(&paths_path, &paths, &paths_meta);
        let moments_read = ReadTable::from_table(&moments_path, &moments, &moments_meta);
        let stats_in = Input::new(&stats_read);
        let paths_in = Input::new(&paths_read);
        let moments_in = Input::new(&moments_read);

        let mut figs = Vec::new();
        let sampler = job.sampler.name;
        let name = &scenario.name;
        if let Some(n) = job.paths_fig {
            let title = format!("Fig. {n} · {name} — {sampler} sample paths");
            let fig = plot_cmd::paths_figure(
                &paths_in,
                Some(&moments_in),
                false,
                KEEP as usize,
                false,
                &View {
                    title: Some(title),
                    ..View::default()
                },
            )?;
            figs.push((format!("fig{n}-{}-paths.{ext}", job.slug), fig));
        }
        if let Some(n) = job.control_fig {
            let title = format!("Fig. {n} · {name} — control inputs of the {sampler} paths");
            let fig = plot_cmd::paths_figure(
                &paths_in,
                Some(&moments_in),
                true,
                KEEP as usize,
                false,
                &View {
                    title: Some(title),
                    ..View::default()
                },
            )?;
            figs.push((format!("fig{n}-{}-controls.{ext}", job.slug), fig));
        }
        let title = format!("{name} — {sampler} ensemble vs difference equations: mean ± 2σ");
        let view = View {
            title: Some(title),
            t_min: job.band_t_min,
            t_max: None,
        };
        let fig = plot_cmd::moments_figure(&stats_in, Some(&moments_in), false, &view)?;
        figs.push((format!("moments-{}.{ext}", job.slug), fig));
        let n_figs = figs.len();
        for (i, (file_name, fig)) in figs.iter().enumerate() {
            let path = args.out_dir.join(file_name);
            let mut c = canvas;
            if i + 1 == n_figs {
                // The moments-band figure, last: taller when it has more panels.
                c.height = ((f64::from(c.height) * job.band_height).round() as u32)
                    .min(cito_plot::MAX_SIZE);
            }
            plot_cmd::draw(fig, &c, &path)?;
            written += 1;
        }
        say(format!(
            "cito figures: {name}, {sampler}, N = {} × {} steps, seed {}: run {run_s:.1} s, {} figure(s) in {:.1} s total",
            cfg.paths,
            scenario.spec.steps,
            cfg.seed,
            figs.len(),
            t0.elapsed().as_secs_f64()
        ));
        for (file_name, _) in &figs {
            say(format!("  {}", args.out_dir.join(file_name).display()));
        }
    }
    bar.finish();
    say(format!(
        "cito figures: {written} figures in {} ({:.1} s wall)",
        args.out_dir.display(),
        start.elapsed().as_secs_f64()
    ));
    Ok(ExitCode::SUCCESS)
}
