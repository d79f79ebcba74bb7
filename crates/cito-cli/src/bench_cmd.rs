//! `cito bench`: path-steps per second of each sampler on the paper's 2-D scenarios,
//! with 1 and 2 threads (or the given list). The scenarios are compiled in, so the
//! command runs from any directory.
//!
//! Shared machines drift in speed, so the thread counts are run in turn (1, 2, 1, 2, …,
//! after one warm-up run of each): a figure is the median of its `--repeats` runs, and
//! the scaling the median of the ratios taken round by round, which holds when the
//! machine's speed changes between rounds.

use anyhow::Result;
use cito_engine::RunConfig;
use cito_engine::SamplerInfo;
use cito_engine::registry::{CLOSED_LOOP, FREE, WEIGHTED};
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
    println!(
        "cito bench: N = {} paths, K = {} steps, block {}, median of {} rounds (thread counts in turn; scaling: median ratio to the first)",
        args.paths, args.steps, args.block, args.repeats
    );
    println!(
        "{:<12} {:<24} {:>7} {:>10} {:>16} {:>8}",
        "sampler", "scenario", "threads", "wall s", "path-steps/s", "scaling"
    );
    let selected: Vec<_> = CASES
        .iter()
        .filter(|(sampler, _, _)| args.sampler.is_none_or(|s| s == *sampler))
        .collect();
    let runs = (selected.len() * args.threads.len()) as u64 * (args.repeats as u64 + 1);
    let bar = crate::progress::Bar::new(
        runs.saturating_mul(args.paths)
            .saturating_mul(args.steps as u64),
        "cito bench",
    );
    for &&(sampler, name, text) in &selected {
        let path = Path::new("data/scenarios").join(format!("{name}.toml"));
        let scenario = Scenario::from_toml(
            text,
            &path,
            &LoadOptions {
                steps: Some(args.steps),
                observations: None,
            },
        )?;
        let mut cfg = RunConfig::new(sampler, args.paths, 1);
        cfg.block = args.block;
        let run_once = |threads: usize| -> Result<f64> {
            let start = Instant::now();
            crate::run_cmd::run_ensemble(&scenario, &cfg, Some(threads), &bar)?;
            Ok(start.elapsed().as_secs_f64())
        };
        for &threads in &args.threads {
            run_once(threads)?; // warm-up, not counted
        }
        // walls[t][r]: thread count `t`, round `r`.
        let mut walls = vec![Vec::with_capacity(args.repeats); args.threads.len()];
        for _ in 0..args.repeats {
            for (t, &threads) in args.threads.iter().enumerate() {
                walls[t].push(run_once(threads)?);
            }
        }
        for (t, &threads) in args.threads.iter().enumerate() {
            let wall = median(walls[t].clone());
            let rate = args.paths as f64 * args.steps as f64 / wall;
            let ratios = walls[0].iter().zip(&walls[t]).map(|(b, w)| b / w).collect();
            bar.suspend(|| {
                println!(
                    "{:<12} {:<24} {:>7} {:>10.3} {:>16.3e} {:>7.2}x",
                    sampler.name,
                    name,
                    threads,
                    wall,
                    rate,
                    median(ratios)
                );
            });
        }
    }
    bar.finish();
    Ok(ExitCode::SUCCESS)
}

/// The median (the upper one of an even count) of a non-empty list.
fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
