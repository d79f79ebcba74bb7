//! The loop of samplers whose paths are independent (free, closed-loop): each block
//! runs all `K` steps on its own (its data stays in cache); the blocks' statistics
//! are merged in waves, strictly in block order, so memory does not grow with `N` and
//! the result does not depend on the thread count.

use crate::paths::PathRecord;
use crate::{
    Collector, EngineError, Progress, RunConfig, RunOutput, StepSummary, block_ranges, moments_of,
};
use cito_model::Model;
use cito_samplers::{BlockRange, SampleError, Sampler};
use rayon::prelude::*;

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
            r.push(k, spec.time(k), &report, steps);
        }
        accs.push(acc);
    }
    Ok(BlockResult {
        accs,
        paths: record,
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
    let steps = spec.steps;
    let ranges = block_ranges(cfg);
    let both = (moments_of(model, sampler.info(), cfg), collector);
    let mut total: Vec<_> = (0..=steps).map(|k| both.empty(k)).collect();
    let mut paths: Option<PathRecord> = None;
    // Waves of blocks: results are merged strictly in block order, so the wave size
    // (which follows the thread count) changes the memory in flight, never the result.
    // Eight blocks per thread: the wave's end is a barrier, and with only two blocks
    // per thread a thread slowed down (a shared machine) leaves the other idle.
    let wave = 8 * rayon::current_num_threads().max(1);
    for chunk in ranges.chunks(wave) {
        let results: Vec<Result<BlockResult<_>, SampleError>> = chunk
            .par_iter()
            .map(|r| {
                let out = run_block(model, sampler, &both, cfg, *r);
                progress.advance(r.n as u64 * steps as u64);
                out
            })
            .collect();
        for r in results {
            let r = r?;
            for (t, s) in total.iter_mut().zip(r.accs) {
                both.merge(t, s);
            }
            if let Some(p) = r.paths {
                paths
                    .get_or_insert_with(|| PathRecord::empty(p.dim(), p.control_dim(), false))
                    .append(p);
            }
        }
    }
    let (stats, collected): (Vec<_>, Vec<_>) = total.into_iter().unzip();
    let steps = stats
        .iter()
        .enumerate()
        .map(|(k, s)| StepSummary::from_stats(k, spec.time(k), s, None, None, None))
        .collect();
    Ok(RunOutput {
        steps,
        collected,
        paths,
    })
}
