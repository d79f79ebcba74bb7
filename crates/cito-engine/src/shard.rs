//! Sharded runs of independent paths: one shard's partial statistics
//! ([`run_shard_collecting`]), and the merge of every shard's ([`merge_partials`]) to
//! the bits of the whole run in one process.

use crate::independent::{StepAccs, assemble_output, run_pieces};
use crate::merge_order::{AssembleError, Piece};
use crate::registry::{SamplerJob, dispatch};
use crate::{
    Collector, EngineError, Moments, Progress, RunConfig, RunOutput, block_ranges, moments_of,
};
use cito_model::Model;
use cito_samplers::Sampler;
use std::ops::Range;

/// Shard `index` of `count`: the blocks `[⌊index·B/count⌋, ⌊(index+1)·B/count⌋)` of a
/// run of `B` blocks (empty when there are more shards than blocks).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Shard {
    /// Which shard, `0 ≤ index < count`.
    pub index: u64,
    /// How many shards.
    pub count: u64,
}

impl Shard {
    /// Shard `index` of `count`, checked.
    pub fn new(index: u64, count: u64) -> Result<Self, String> {
        if count == 0 {
            return Err("the number of shards must be at least 1".into());
        }
        if index >= count {
            return Err(format!(
                "shard index {index} is out of range for {count} shards (0..{})",
                count - 1
            ));
        }
        Ok(Shard { index, count })
    }

    /// The shard's blocks in a run of `n_blocks` blocks.
    pub fn blocks(self, n_blocks: u64) -> Range<u64> {
        let cut = |i: u64| (i as u128 * n_blocks as u128 / self.count as u128) as u64;
        cut(self.index)..cut(self.index + 1)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// One piece's per-step accumulators: the default statistics and the added
/// collector's.
pub type ShardStats<A> = StepAccs<A>;

/// A shard's pieces, in block order.
pub type ShardPieces<A> = Vec<Piece<ShardStats<A>>>;

/// The partial statistics of one shard.
#[derive(Debug, Clone, PartialEq)]
pub struct PartialRun<A = ()> {
    /// Which shard.
    pub shard: Shard,
    /// Blocks in the whole run.
    pub n_blocks: u64,
    /// The shard's blocks.
    pub blocks: Range<u64>,
    /// The shard's paths.
    pub paths: Range<u64>,
    /// `t_k` of every step `k = 0..K`.
    pub times: Vec<f64>,
    /// The default collector of the run (its dimensions and levels).
    pub moments: Moments,
    /// The shard's pieces of the merge order ([`crate::merge_order`]).
    pub pieces: ShardPieces<A>,
}

struct ShardJob<'a, M, C> {
    model: &'a M,
    cfg: &'a RunConfig,
    shard: Shard,
    collector: &'a C,
    progress: &'a dyn Progress,
}

impl<M: Model, C: Collector> SamplerJob<M> for ShardJob<'_, M, C> {
    type Output = Result<PartialRun<C::Acc>, EngineError>;
    fn with<S: Sampler<M>>(self, sampler: &S) -> Self::Output {
        shard_of(
            self.model,
            sampler,
            self.cfg,
            self.shard,
            self.collector,
            self.progress,
        )
    }
}

/// Runs shard `shard` of the registered sampler `cfg.sampler` with the default
/// statistics only.
pub fn run_shard<M: Model>(
    model: &M,
    cfg: &RunConfig,
    shard: Shard,
    progress: &dyn Progress,
) -> Result<PartialRun, EngineError> {
    run_shard_collecting(model, cfg, shard, &(), progress)
}

/// Runs shard `shard` of the registered sampler `cfg.sampler`, with `collector` next to
/// the default statistics. Only samplers of independent paths shard: the weighted
/// sampler's particles interact at every resampling.
pub fn run_shard_collecting<M: Model, C: Collector>(
    model: &M,
    cfg: &RunConfig,
    shard: Shard,
    collector: &C,
    progress: &dyn Progress,
) -> Result<PartialRun<C::Acc>, EngineError> {
    cfg.check()?;
    let job = ShardJob {
        model,
        cfg,
        shard,
        collector,
        progress,
    };
    dispatch(model, cfg, job)?
}

pub(crate) fn shard_of<M: Model, S: Sampler<M>, C: Collector>(
    model: &M,
    sampler: &S,
    cfg: &RunConfig,
    shard: Shard,
    collector: &C,
    progress: &dyn Progress,
) -> Result<PartialRun<C::Acc>, EngineError> {
    let info = sampler.info();
    if info.interacting {
        return Err(EngineError::Config(format!(
            "--shard: the {} sampler's particles interact (global resampling at every \
             step), so its ensemble does not split into independent shards; run it in \
             one process, or across ranks (`run_across`; the command line's mpi build)",
            info.name
        )));
    }
    if cfg.keep_paths > 0 {
        return Err(EngineError::Config(
            "--shard: a shard records no paths; record them with a separate small run \
             (path i is the same path in every run of the same seed)"
                .into(),
        ));
    }
    let spec = model.spec();
    let ranges = block_ranges(cfg);
    let n_blocks = ranges.len() as u64;
    let blocks = shard.blocks(n_blocks);
    let paths = ranges
        .get(blocks.start as usize)
        .map_or(cfg.paths, |r| r.first_path)
        ..ranges
            .get(blocks.end as usize)
            .map_or(cfg.paths, |r| r.first_path);
    let (pieces, _) = run_pieces(model, sampler, cfg, collector, progress, blocks.clone())?;
    Ok(PartialRun {
        shard,
        n_blocks,
        blocks,
        paths,
        times: (0..=spec.steps).map(|k| spec.time(k)).collect(),
        moments: moments_of(model, info, cfg),
        pieces,
    })
}

/// The whole run's output from the pieces of every shard (in any order), merged in the
/// order of [`crate::merge_order`]: the bits of the run in one process. `times` and
/// `moments` are those of the shards ([`PartialRun`]); `n_blocks` the run's blocks.
pub fn merge_partials<C: Collector>(
    moments: &Moments,
    collector: &C,
    times: &[f64],
    pieces: ShardPieces<C::Acc>,
    n_blocks: u64,
) -> Result<RunOutput<C::Acc>, AssembleError> {
    assemble_output(moments, collector, times, pieces, n_blocks, None)
}
