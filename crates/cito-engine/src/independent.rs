//! The loop of samplers whose paths are independent (free, closed-loop): each block
//! runs all `K` steps on its own (its data stays in cache); the blocks' statistics
//! are merged in waves, in the fixed order of [`crate::merge_order`], so memory does
//! not grow with `N` and the result does not depend on the thread count or on the
//! split into shards.

use crate::merge_order::{AssembleError, Piece, PieceBuilder, assemble};
use crate::paths::PathRecord;
use crate::{
    Collector, EngineError, Moments, Progress, RunConfig, RunOutput, StepStats, StepSummary,
    block_ranges, moments_of,
};
use cito_model::Model;
use cito_samplers::{BlockRange, SampleError, Sampler};
use rayon::prelude::*;
use std::ops::Range;

/// The accumulators of one block at every step, and its recorded paths.
struct BlockResult<A> {
    accs: Vec<A>,
    paths: Option<PathRecord>,
}

fn run_block<M: Model, S: Sampler<M>, C: Collector>(
    model: &M,
    sampler: &S,
    collector: &C,
    cfg: &RunConfig,
    range: BlockRange,
) -> Result<BlockResult<C::Acc>, SampleError> {
    let spec = model.spec();
    let info = sampler.info();
    let steps = spec.steps;
    let mut block = sampler.init(model, range);
    let control = info.control.then(|| spec.control_dim());
    let mut record = PathRecord::for_block(cfg, range, spec.dim(), control, false);
    let mut accs = Vec::with_capacity(steps + 1);
    for k in 0..=steps {
        if k > 0 {
            sampler.step(model, &mut block, k - 1, cfg.strict)?;
        }
        let report = sampler.report(&block, k);
        let mut acc = collector.empty(k);
        collector.observe(&mut acc, k, &report);
        if let Some(r) = &mut record {
            r.push(k, spec.time(k), &report, steps, None);
        }
        accs.push(acc);
    }
    Ok(BlockResult {
        accs,
        paths: record,
    })
}

/// Per step, the default statistics and the added collector's accumulator.
pub(crate) type StepAccs<A> = Vec<(StepStats, A)>;

/// The pieces of a range of blocks, each holding its per-step accumulators.
pub(crate) type StepPieces<A> = Vec<Piece<StepAccs<A>>>;

/// The pieces of the blocks `blocks` (see [`crate::merge_order`]) and their recorded
/// paths.
pub(crate) fn run_pieces<M: Model, S: Sampler<M>, C: Collector>(
    model: &M,
    sampler: &S,
    cfg: &RunConfig,
    collector: &C,
    progress: &dyn Progress,
    blocks: Range<u64>,
) -> Result<(StepPieces<C::Acc>, Option<PathRecord>), EngineError> {
    let steps = model.spec().steps;
    let ranges = block_ranges(cfg);
    let both = (moments_of(model, sampler.info(), cfg), collector);
    let (empty, merge) = (step_empty(&both, steps), step_merge(&both));
    let mut pieces = PieceBuilder::new(ranges.len() as u64, empty, merge);
    let mut paths: Option<PathRecord> = None;
    let first = blocks.start as usize;
    let mine = &ranges[first..blocks.end as usize];
    // Waves of blocks: results are merged strictly in block order, so the wave size
    // (which follows the thread count) changes the memory in flight, never the result.
    // Eight blocks per thread: the wave's end is a barrier, and with only two blocks
    // per thread a thread slowed down (a shared machine) leaves the other idle.
    let wave = 8 * rayon::current_num_threads().max(1);
    for (w, chunk) in mine.chunks(wave).enumerate() {
        let results: Vec<Result<BlockResult<_>, SampleError>> = chunk
            .par_iter()
            .map(|r| {
                let out = run_block(model, sampler, &both, cfg, *r);
                progress.advance(r.n as u64 * steps as u64);
                out
            })
            .collect();
        for (j, r) in results.into_iter().enumerate() {
            let r = r?;
            pieces.push((first + w * wave + j) as u64, r.accs);
            if let Some(p) = r.paths {
                paths
                    .get_or_insert_with(|| PathRecord::empty(p.dim(), p.control_dim(), false))
                    .append(p);
            }
        }
    }
    Ok((pieces.finish(), paths))
}

/// The empty per-step accumulators of a block (steps `0..=steps`).
pub(crate) fn step_empty<C: Collector>(
    collector: &C,
    steps: usize,
) -> impl Fn() -> Vec<C::Acc> + '_ {
    move || (0..=steps).map(|k| collector.empty(k)).collect()
}

/// The merge of two blocks' per-step accumulators, step by step.
pub(crate) fn step_merge<C: Collector>(
    collector: &C,
) -> impl Fn(&mut Vec<C::Acc>, Vec<C::Acc>) + '_ {
    move |total: &mut Vec<C::Acc>, next: Vec<C::Acc>| {
        for (t, s) in total.iter_mut().zip(next) {
            collector.merge(t, s);
        }
    }
}

/// The run's output from pieces that tile its `n_blocks` blocks: merged in the one
/// order of [`crate::merge_order`], then summarised (times `t_k = times[k]`).
pub(crate) fn assemble_output<C: Collector>(
    moments: &Moments,
    collector: &C,
    times: &[f64],
    pieces: StepPieces<C::Acc>,
    n_blocks: u64,
    paths: Option<PathRecord>,
) -> Result<RunOutput<C::Acc>, AssembleError> {
    let both = (moments, collector);
    let steps = times.len() - 1;
    let (empty, merge) = (step_empty(&both, steps), step_merge(&both));
    let total = assemble(pieces, n_blocks, empty, merge)?;
    let (stats, collected): (Vec<_>, Vec<_>) = total.into_iter().unzip();
    let steps = stats
        .iter()
        .enumerate()
        .map(|(k, s)| StepSummary::from_stats(k, times[k], s, None, None, None))
        .collect();
    Ok(RunOutput {
        steps,
        collected,
        paths,
    })
}

pub(crate) fn run<M: Model, S: Sampler<M>, C: Collector>(
    model: &M,
    sampler: &S,
    cfg: &RunConfig,
    collector: &C,
    progress: &dyn Progress,
) -> Result<RunOutput<C::Acc>, EngineError> {
    let spec = model.spec();
    let n_blocks = block_ranges(cfg).len() as u64;
    let (pieces, paths) = run_pieces(model, sampler, cfg, collector, progress, 0..n_blocks)?;
    let times: Vec<f64> = (0..=spec.steps).map(|k| spec.time(k)).collect();
    let moments = moments_of(model, sampler.info(), cfg);
    Ok(
        assemble_output(&moments, collector, &times, pieces, n_blocks, paths)
            .expect("one shard of every block tiles the run"),
    )
}
