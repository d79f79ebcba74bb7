//! `mpirun -n R cito run …`: the run across MPI ranks (the `mpi` build). Every rank
//! computes the whole run's statistics (`cito_engine::run_across`); rank 0 writes
//! `--out`, the bytes of the same `cito run` in one process. The weighted sampler
//! exchanges statistics and particles every step; free and closed-loop runs are
//! shards `rank/R` merged in the order of `cito merge`.

use crate::run_cmd::RunArgs;
use anyhow::{Result, bail};
#[cfg(feature = "mpi")]
use {cito_engine::RunConfig, cito_model::Scenario, std::process::ExitCode};

/// The flags a run across ranks refuses, before any work (`size` processes, as the
/// launcher's variable `var` says).
pub(crate) fn check_flags(args: &RunArgs, size: usize, var: &str) -> Result<()> {
    if !cfg!(feature = "mpi") {
        return crate::mpi_ranks::refuse_multi_process("cito run");
    }
    let launch = format!("started as one of {size} MPI processes ({var} = {size})");
    if args.shard.is_some() {
        bail!(
            "--shard: {launch}; a run under mpirun splits its blocks over the ranks itself: \
             drop --shard (or drop mpirun and run the shards as separate jobs)"
        );
    }
    if args.quantiles {
        bail!(
            "--quantiles: {launch}; a run across ranks does not merge quantile histograms yet: run --quantiles in one process"
        );
    }
    if args.options.tempering.is_some() {
        bail!(
            "--tempering: {launch}; a run across ranks does not temper yet (its increments \
             need the global ESS many times per step): run --tempering in one process"
        );
    }
    if args.paths_out.is_some() {
        bail!(
            "--paths-out: {launch}; a run across ranks records no paths: record them with a \
             separate small run in one process (path i is the same path in every run of the \
             same seed)"
        );
    }
    Ok(())
}

#[cfg(feature = "mpi")]
pub(crate) fn run(
    args: &RunArgs,
    scenario: &Scenario,
    cfg: &RunConfig,
    _size: usize,
) -> Result<ExitCode> {
    use anyhow::Context;
    use cito_engine::{Progress, Ranks, Silent};
    use std::time::Instant;

    // The collectives are called from this thread only (MPI_THREAD_FUNNELED); rayon's
    // workers step the blocks (a global pool of --threads, so that this thread stays
    // the one calling MPI).
    if let Some(t) = args.engine.threads {
        cito_engine::set_global_threads(t)?;
    }
    let Some((universe, level)) = mpi::initialize_with_threading(mpi::Threading::Funneled) else {
        bail!("cito run: MPI was initialised already");
    };
    if level < mpi::Threading::Funneled {
        bail!("cito run: the MPI library gives thread level {level:?}, cito needs Funneled");
    }
    let ranks = crate::mpi_ranks::MpiRanks::new(universe.world());
    let (rank, size) = (ranks.rank(), ranks.size());
    let steps = scenario.spec.steps as u64;
    let n_blocks = cito_engine::block_ranges(cfg).len() as u64;
    let shard = cito_engine::Shard::new(rank as u64, size as u64).map_err(anyhow::Error::msg)?;
    let own_paths = crate::run_cmd::shard_paths(cfg, shard, n_blocks);
    let bar = (rank == 0)
        .then(|| crate::progress::Bar::new(own_paths.saturating_mul(steps), "cito run (rank 0)"));
    let progress: &dyn Progress = match &bar {
        Some(bar) => bar,
        None => &Silent,
    };
    struct Across<'a> {
        cfg: &'a RunConfig,
        ranks: &'a crate::mpi_ranks::MpiRanks,
        progress: &'a dyn Progress,
    }
    impl cito_model::ModelVisitor for Across<'_> {
        type Output = Result<cito_engine::RunOutput, cito_engine::EngineError>;
        fn visit<M: cito_model::Model>(self, model: &M) -> Self::Output {
            cito_engine::run_across(model, self.cfg, self.ranks, self.progress)
        }
    }
    let start = Instant::now();
    let visitor = Across {
        cfg,
        ranks: &ranks,
        progress,
    };
    let out = scenario.visit(visitor).with_context(|| {
        format!(
            "{}: rank {rank} of {size}: the {} run failed",
            args.scenario.display(),
            args.sampler.name
        )
    })?;
    let wall = start.elapsed().as_secs_f64();
    let exchanged = ranks.sum(ranks.bytes_sent());
    if let Some(bar) = &bar {
        bar.finish();
    }
    if rank == 0 {
        let out = cito_engine::RunOutput {
            steps: out.steps,
            collected: (0..=steps).map(|_| None).collect(),
            paths: None,
        };
        crate::run_cmd::write_ensemble(args, scenario, cfg, &out)?;
        if !crate::progress::quiet() {
            let path_steps = args.paths as f64 * steps as f64;
            eprintln!(
                "cito run: {} × {} steps, {} sampler, {size} MPI ranks, {:.3} s wall, {:.3e} \
                 path-steps/s, {exchanged} bytes sent between ranks ({:.0} per step)",
                args.paths,
                steps,
                args.sampler.name,
                wall,
                path_steps / wall,
                exchanged as f64 / steps as f64
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
