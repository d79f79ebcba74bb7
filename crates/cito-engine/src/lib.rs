//! # cito-engine
//!
//! The one executor: it splits `N` paths into fixed blocks of `block` paths, runs
//! the blocks in parallel on the ambient rayon pool (the only rayon user of the
//! workspace), and merges their per-step statistics **in block order**, so the result
//! is the same bits for any thread count. The noise of path `i` depends only on
//! `(seed, i)`, and resampling draws on its own `(seed, step)` streams.
//!
//! The engine drives any [`Sampler`] (`cito-samplers`): [`run_sampler`] runs one
//! given as a value, [`run`] one registered by name ([`registry`]). Per-step
//! statistics are [`Collector`]s: the default [`Moments`] always, plus any collector
//! the caller adds ([`Quantiles`], a tuple of several, or its own).
//!
//! * Free and closed-loop paths are independent: each block runs all `K` steps on its
//!   own (its data stays in cache), and the blocks' statistics are merged in waves, in
//!   order, so memory does not grow with `N`.
//! * Weighted particles interact through resampling, so all blocks advance one step
//!   at a time; after each step the engine merges the statistics, computes the ESS
//!   and, when `ESS < threshold · N`, resamples globally (cumulative weights per block,
//!   block offsets in order, ancestors per output block in parallel). Memory is
//!   `O(N·m)`.
//!
//! * Backward expectations (`cito expect`, the paper's §2.3) run free paths from given
//!   start points with a log-scale discount ([`expect`]); the weighted side of the
//!   identity eq:d_01 is [`weighted_terminal_mean`].
//!
//! Blocks are the unit of a sharded run ([`run_shard`]): a shard runs a contiguous
//! range of blocks of a free or closed-loop run, and its partial statistics
//! ([`PartialRun`]) merge ([`merge_partials`]) to the same bits as the whole run in one
//! process, for any number of shards: the merge order ([`merge_order`]) is fixed by
//! `(paths, block)` alone.
#![warn(missing_docs)]

mod across;
mod collect;
mod expect;
mod independent;
pub mod merge_order;
mod particles;
mod particles_ranks;
mod paths;
pub mod ranks;
pub mod registry;
mod shard;
mod summary;
mod tempered;

pub use across::{run_across, run_sampler_across};
pub use cito_samplers::backward::Estimate;
pub use cito_samplers::backward::ExpectMoments;
pub use cito_samplers::closed_loop::Covariance;
pub use cito_samplers::weighted::Proposal;
pub use cito_samplers::{BlockRange, BlockReport, Reference, Sampler, SamplerInfo};
pub use collect::{Collector, Moments, QUANTILE_LEVELS, QuantileRanges, Quantiles, StepStats};
pub use expect::{
    DRAWN_START, ExpectConfig, ExpectPartial, StartPieces, expect, expect_shard, expect_with,
    merge_expect_pieces, weighted_terminal_mean, weighted_terminal_mean_with,
};
pub use merge_order::{AssembleError, CHUNK_BLOCKS, Piece, PieceKind};
pub use paths::PathRecord;
pub use ranks::{OneRank, Ranks, ThreadRanks};
pub use shard::{
    PartialRun, Shard, ShardPieces, ShardStats, merge_partials, run_shard, run_shard_collecting,
};
pub use summary::{StepSummary, TemperingStep};

use cito_model::Model;
use cito_samplers::SampleError;
use cito_stats::Resampler;
pub use cito_stats::StatsLevel;

/// What to run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunConfig {
    /// The sampler (a registered one, see [`registry`], or the `info` of the sampler
    /// given to [`run_sampler`]).
    pub sampler: &'static SamplerInfo,
    /// Number of paths `N ≥ 1`.
    pub paths: u64,
    /// The seed.
    pub seed: u64,
    /// Paths per block (fixes the merge order; part of the reproducibility key).
    pub block: usize,
    /// Particle samplers: resample when `ESS < threshold · N` (0 never, 1 every step).
    pub resample_threshold: f64,
    /// Particle samplers: the resampling scheme.
    pub resampler: Resampler,
    /// Particle samplers: the proposal (bootstrap or guided).
    pub proposal: Proposal,
    /// The guided proposal: the defensive mixture's weight `β` of the bootstrap move,
    /// `0 ≤ β < 1` (0: the pure guided proposal; see `cito_samplers::weighted::guided`).
    pub defensive: f64,
    /// Particle samplers: adaptive tempering with resample-move (`--tempering α`;
    /// `None`: the step's factor at once). See `cito_samplers::weighted::tempered`.
    pub tempering: Option<Tempering>,
    /// Stop at the first failed path instead of counting and dropping it.
    pub strict: bool,
    /// Closed-loop: draw `x₀ ~ N(x̂₀, P₀)` instead of starting at `x̂₀`.
    pub closed_loop_drawn: bool,
    /// Closed-loop: a covariance per path (the default) or one shared covariance.
    pub closed_loop_covariance: Covariance,
    /// Record the first `keep_paths` paths…
    pub keep_paths: u64,
    /// …every `every` steps (and the last step).
    pub every: usize,
    /// The second moments of the states kept per step: full covariances, their
    /// diagonals or none ([`StatsLevel`]). A lower level skips the work of the entries
    /// it drops; the values it keeps are the full level's bits. `cito run` defaults to
    /// [`StatsLevel::default_for`] the state dimension (full up to 40, diag above).
    pub stats: StatsLevel,
    /// The same for the control inputs (closed-loop); `cito run` defaults to
    /// [`StatsLevel::default_for`] the control dimension.
    pub control_stats: StatsLevel,
}

impl RunConfig {
    /// Defaults: block 4096, threshold 0.5, systematic resampling, full statistics.
    pub fn new(sampler: &'static SamplerInfo, paths: u64, seed: u64) -> Self {
        RunConfig {
            sampler,
            paths,
            seed,
            block: 4096,
            resample_threshold: 0.5,
            resampler: Resampler::Systematic,
            proposal: Proposal::Bootstrap,
            defensive: 0.0,
            tempering: None,
            strict: false,
            closed_loop_drawn: false,
            closed_loop_covariance: Covariance::PerPath,
            keep_paths: 0,
            every: 1,
            stats: StatsLevel::Full,
            control_stats: StatsLevel::Full,
        }
    }

    /// Sets [`stats`](Self::stats) and [`control_stats`](Self::control_stats): both
    /// to `level` when one is asked for, else each to [`StatsLevel::default_for`] its
    /// dimension in `spec` (what `cito run` and `cito bench` do without `--stats`).
    pub fn with_stats(mut self, level: Option<StatsLevel>, spec: &cito_model::ModelSpec) -> Self {
        self.stats = level.unwrap_or_else(|| StatsLevel::default_for(spec.state_names.len()));
        self.control_stats =
            level.unwrap_or_else(|| StatsLevel::default_for(spec.control_names.len()));
        self
    }

    /// The arguments' ranges, checked before any work.
    fn check(&self) -> Result<(), EngineError> {
        if self.paths == 0 {
            return Err(EngineError::Config("--paths must be at least 1".into()));
        }
        if self.block == 0 {
            return Err(EngineError::Config("--block must be at least 1".into()));
        }
        if self.every == 0 {
            return Err(EngineError::Config("--every must be at least 1".into()));
        }
        if !(0.0..=1.0).contains(&self.resample_threshold) {
            return Err(EngineError::Config(format!(
                "--resample-threshold must be in [0, 1], found {}",
                self.resample_threshold
            )));
        }
        if let Some(t) = &self.tempering {
            if !(t.fraction > 0.0 && t.fraction < 1.0) {
                return Err(SampleError::TemperingFraction(t.fraction).into());
            }
            if t.lag == 0 {
                return Err(SampleError::TemperingLag.into());
            }
            if t.moves == 0 {
                return Err(EngineError::Config(
                    "--tempering-moves must be at least 1".into(),
                ));
            }
        }
        Ok(())
    }
}

/// Adaptive tempering of a particle sampler's steps (`cito run --tempering α
/// --tempering-moves M`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tempering {
    /// The ESS fraction `α ∈ (0, 1)` each increment is chosen to keep.
    pub fraction: f64,
    /// Metropolis–Hastings sweeps after each intermediate resampling.
    pub moves: usize,
    /// The transitions each move reaches back over (1: the pair `(x_k, x_{k+1})`).
    pub lag: usize,
}

/// The result of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOutput<A = ()> {
    /// One summary per step `k = 0..K` (the default collector's).
    pub steps: Vec<StepSummary>,
    /// The added collector's accumulators, one per step, merged in block order.
    pub collected: Vec<A>,
    /// The recorded paths, if any were asked for.
    pub paths: Option<PathRecord>,
}

/// Why a run stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineError {
    /// A sampler step failed (strict mode, or a model the sampler cannot run).
    #[error(transparent)]
    Sample(#[from] SampleError),
    /// Every weighted particle has weight zero.
    #[error(
        "step {step}: every particle has weight zero (all left the potential's domain or turned non-finite); nothing is left to resample"
    )]
    AllKilled {
        /// The step.
        step: usize,
    },
    /// An argument is out of range.
    #[error("{0}")]
    Config(String),
    /// Another rank of a run across ranks failed (its own error is on its standard
    /// error); every rank stops at the same collective.
    #[error("rank {rank} failed and stopped the run (its error is on its own standard error)")]
    Rank {
        /// The rank that failed.
        rank: usize,
    },
}

/// Told how many path-steps are done, as blocks finish (for a progress bar).
pub trait Progress: Sync {
    /// `path_steps` more path-steps are done.
    fn advance(&self, path_steps: u64);
}

/// No progress reporting.
#[derive(Debug, Clone, Copy)]
pub struct Silent;

impl Progress for Silent {
    fn advance(&self, _: u64) {}
}

/// The block ranges of a run.
pub fn block_ranges(cfg: &RunConfig) -> Vec<BlockRange> {
    let b = cfg.block as u64;
    (0..cfg.paths.div_ceil(b))
        .map(|i| BlockRange {
            seed: cfg.seed,
            first_path: i * b,
            n: (cfg.paths - i * b).min(b) as usize,
        })
        .collect()
}

/// Runs the registered sampler `cfg.sampler` with the default statistics only.
pub fn run<M: Model>(
    model: &M,
    cfg: &RunConfig,
    progress: &dyn Progress,
) -> Result<RunOutput, EngineError> {
    run_collecting(model, cfg, &(), progress)
}

/// Runs the registered sampler `cfg.sampler`, with `collector` next to the default
/// statistics.
pub fn run_collecting<M: Model, C: Collector>(
    model: &M,
    cfg: &RunConfig,
    collector: &C,
    progress: &dyn Progress,
) -> Result<RunOutput<C::Acc>, EngineError> {
    cfg.check()?;
    registry::run(model, cfg, collector, progress)
}

/// Runs any sampler: independent paths block by block, a particle system
/// ([`SamplerInfo::interacting`]) all blocks a step at a time with global resampling.
/// `cfg.sampler` is ignored in favour of `sampler.info()`.
pub fn run_sampler<M: Model, S: Sampler<M>, C: Collector>(
    model: &M,
    sampler: &S,
    cfg: &RunConfig,
    collector: &C,
    progress: &dyn Progress,
) -> Result<RunOutput<C::Acc>, EngineError> {
    cfg.check()?;
    if sampler.info().interacting {
        particles::run(model, sampler, cfg, collector, progress).map(|(out, _)| out)
    } else {
        independent::run(model, sampler, cfg, collector, progress)
    }
}

/// The quantile collector of a run: its bins from a pilot of the run's first block
/// (see [`Quantiles`]).
pub fn quantile_collector<M: Model>(
    model: &M,
    cfg: &RunConfig,
    bins: usize,
) -> Result<Quantiles, EngineError> {
    let pilot = RunConfig {
        paths: cfg.paths.min(cfg.block as u64),
        keep_paths: 0,
        ..cfg.clone()
    };
    let ranges = QuantileRanges {
        m: model.spec().dim(),
    };
    let out = run_collecting(model, &pilot, &ranges, &Silent)?;
    Quantiles::from_pilot(&out.collected, bins).map_err(EngineError::Config)
}

/// The default collector of a sampler on a model, keeping the statistics of `cfg`.
pub(crate) fn moments_of<M: Model>(model: &M, info: &SamplerInfo, cfg: &RunConfig) -> Moments {
    let spec = model.spec();
    Moments {
        m: spec.dim(),
        control: info.control.then(|| spec.control_dim()),
        stats: cfg.stats,
        control_stats: cfg.control_stats,
    }
}

/// Makes rayon's global pool `threads` threads, for callers that must stay on their
/// own thread (the MPI collectives of a run across ranks); once per process.
pub fn set_global_threads(threads: usize) -> Result<(), EngineError> {
    if threads == 0 {
        return Err(EngineError::Config("--threads must be at least 1".into()));
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()
        .map_err(|e| EngineError::Config(format!("cannot start {threads} threads: {e}")))
}

/// Runs `f` on a rayon pool of `threads` threads (`None`: one per core). The result
/// does not depend on the thread count.
pub fn with_threads<R: Send>(
    threads: Option<usize>,
    f: impl FnOnce() -> R + Send,
) -> Result<R, EngineError> {
    match threads {
        None => Ok(f()),
        Some(0) => Err(EngineError::Config("--threads must be at least 1".into())),
        Some(t) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .map_err(|e| EngineError::Config(format!("cannot start {t} threads: {e}")))?;
            Ok(pool.install(f))
        }
    }
}
