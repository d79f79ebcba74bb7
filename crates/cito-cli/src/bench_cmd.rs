//! `cito bench`: path-steps per second of each sampler on the paper's 2-D scenarios,
//! with 1 and 2 threads (or the given list). The scenarios are compiled in, so the
//! command runs from any directory; `--scenario FILE` (repeatable) benchmarks the
//! given files instead, with every sampler they support (or `--sampler`);
//! `--covariance per-path,shared` runs each closed-loop case with both covariances.
//!
//! Shared machines drift in speed, so every case and thread count is run in turn
//! (A1, A2, B1, B2, A1, A2, …, after one warm-up run of each): a figure is the median of
//! its `--repeats` runs, the scaling the median of the ratios to the first thread
//! count taken round by round, and "vs first" the median of the round-by-round ratios
//! to the first case of the same sampler at the same thread count, which hold when
//! the machine's speed changes between rounds.

use anyhow::Result;
use cito_engine::SamplerInfo;
use cito_engine::registry::{CLOSED_LOOP, FREE, WEIGHTED};
use cito_engine::{Covariance, RunConfig, StatsLevel};
use cito_model::{LoadOptions, Scenario};
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

/// Arguments of `cito bench`.
#[derive(Debug, clap::Args)]
pub(crate) struct BenchArgs {
    /// Paths per run.
    #[arg(long, allow_hyphen_values = true, value_parser = crate::positive_count, default_value_t = 100_000)]
    paths: u64,
    /// Steps per run.
    #[arg(long, default_value_t = 1000)]
    steps: usize,
    /// Thread counts to measure, comma separated.
    #[arg(long, value_delimiter = ',', default_values_t = [1usize, 2])]
    threads: Vec<usize>,
    /// Runs per figure (the median is reported).
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    /// Paths per block.
    #[arg(long, default_value_t = 4096)]
    block: usize,
    /// Only this sampler.
    #[arg(long, value_parser = cito_engine::registry::parse)]
    sampler: Option<&'static SamplerInfo>,
    /// Benchmark this scenario file instead of the built-in cases (repeatable; each
    /// with every sampler it supports, or only `--sampler`).
    #[arg(long)]
    scenario: Vec<std::path::PathBuf>,
    /// Closed-loop covariances to measure, comma separated (`per-path`, `shared`):
    /// each closed-loop case runs once per entry, side by side in the same rounds.
    #[arg(long, value_delimiter = ',', default_value = "per-path")]
    covariance: Vec<Covariance>,
    /// Second moments gathered (as `cito run --stats`; default by the dimension).
    #[arg(long, value_name = "full|diag|mean")]
    stats: Option<StatsLevel>,
}

/// One benchmark case: a sampler (with its closed-loop covariance) on a scenario.
struct Case {
    sampler: &'static SamplerInfo,
    covariance: Covariance,
    name: String,
    scenario: Scenario,
}

impl Case {
    /// The sampler's name, with the covariance of a shared closed-loop case.
    fn label(&self) -> String {
        match (self.sampler.control, self.covariance) {
            (true, Covariance::Shared) => format!("{}/shared", self.sampler.name),
            _ => self.sampler.name.to_string(),
        }
    }
}

const CASES: [(&SamplerInfo, &str, &str); 3] = [
    (
        FREE,
        "paper-free",
        include_str!("../../../data/scenarios/paper-free.toml"),
    ),
    (
        WEIGHTED,
        "paper-quadratic-target",
        include_str!("../../../data/scenarios/paper-quadratic-target.toml"),
    ),
    (
        CLOSED_LOOP,
        "paper-quadratic-target",
        include_str!("../../../data/scenarios/paper-quadratic-target.toml"),
    ),
];

pub(crate) fn run(args: &BenchArgs) -> Result<ExitCode> {
    if args.repeats == 0 {
        anyhow::bail!("--repeats must be at least 1");
    }
    if args.threads.is_empty() || args.threads.contains(&0) {
        anyhow::bail!("--threads: give thread counts of at least 1, e.g. --threads 1,2");
    }
    // The vector width of the hot loops (`CITO_SIMD`) moves every figure: say which.
    let width = if cito_paths::simd::wide() {
        "AVX-512"
    } else {
        "AVX2"
    };
    println!(
        "cito bench: N = {} paths, K = {} steps, block {}, median of {} rounds (thread counts in turn; scaling: median ratio to the first); hot loops {width} (CITO_SIMD)",
        args.paths, args.steps, args.block, args.repeats
    );
    let mut cases: Vec<Case> = Vec::new();
    let mut push = |sampler: &'static SamplerInfo, name: String, scenario: Scenario| {
        let covariances: &[Covariance] = if sampler.control {
            &args.covariance
        } else {
            &[Covariance::PerPath]
        };
        for &covariance in covariances {
            cases.push(Case {
                sampler,
                covariance,
                name: name.clone(),
                scenario: scenario.clone(),
            });
        }
    };
    if args.scenario.is_empty() {
        for &(sampler, name, text) in &CASES {
            if args.sampler.is_some_and(|s| s != sampler) {
                continue;
            }
            let path = Path::new("data/scenarios").join(format!("{name}.toml"));
            let scenario = Scenario::from_toml(
                text,
                &path,
                &LoadOptions {
                    steps: Some(args.steps),
                    ..Default::default()
                },
            )?;
            push(sampler, name.to_string(), scenario);
        }
    } else {
        for file in &args.scenario {
            let scenario = crate::load_scenario(file, Some(args.steps))?;
            let samplers: Vec<&SamplerInfo> = match args.sampler {
                Some(s) => vec![s],
                None => [FREE, WEIGHTED, CLOSED_LOOP]
                    .into_iter()
                    .filter(|s| scenario.has_potential() || *s == FREE)
                    .collect(),
            };
            for sampler in samplers {
                push(sampler, file.display().to_string(), scenario.clone());
            }
        }
    }
    let runs = (cases.len() * args.threads.len()) as u64 * (args.repeats as u64 + 1);
    let bar = crate::progress::Bar::new(
        runs.saturating_mul(args.paths)
            .saturating_mul(args.steps as u64),
        "cito bench",
    );
    let run_once = |case: &Case, threads: usize| -> Result<f64> {
        let mut cfg =
            RunConfig::new(case.sampler, args.paths, 1).with_stats(args.stats, &case.scenario.spec);
        cfg.block = args.block;
        cfg.closed_loop_covariance = case.covariance;
        let start = Instant::now();
        crate::run_cmd::run_ensemble(&case.scenario, &cfg, Some(threads), &bar)?;
        Ok(start.elapsed().as_secs_f64())
    };
    for case in &cases {
        for &threads in &args.threads {
            run_once(case, threads)?; // warm-up, not counted
        }
    }
    // walls[c][t][r]: case `c`, thread count `t`, round `r`.
    let mut walls = vec![vec![Vec::with_capacity(args.repeats); args.threads.len()]; cases.len()];
    for _ in 0..args.repeats {
        for (c, case) in cases.iter().enumerate() {
            for (t, &threads) in args.threads.iter().enumerate() {
                walls[c][t].push(run_once(case, threads)?);
            }
        }
    }
    bar.finish();
    println!(
        "{:<12} {:<40} {:>7} {:>10} {:>16} {:>8} {:>9}",
        "sampler", "scenario", "threads", "wall s", "path-steps/s", "scaling", "vs first"
    );
    for (c, case) in cases.iter().enumerate() {
        // The first case of the same sampler is the reference of "vs first".
        let first = cases
            .iter()
            .position(|o| o.sampler == case.sampler)
            .expect("the case itself");
        for (t, &threads) in args.threads.iter().enumerate() {
            let wall = median(walls[c][t].clone());
            let rate = args.paths as f64 * args.steps as f64 / wall;
            let ratio =
                |a: &[f64], b: &[f64]| median(a.iter().zip(b).map(|(a, b)| a / b).collect());
            println!(
                "{:<12} {:<40} {:>7} {:>10.3} {:>16.3e} {:>7.2}x {:>8.3}x",
                case.label(),
                case.name,
                threads,
                wall,
                rate,
                ratio(&walls[c][0], &walls[c][t]),
                ratio(&walls[first][t], &walls[c][t]),
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The median (the upper one of an even count) of a non-empty list.
fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
