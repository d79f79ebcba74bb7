//! The particle loop across ranks ([`Ranks`]): each rank owns a contiguous range of
//! the run's blocks (those of [`crate::Shard`] `rank/size`), and the run gives the
//! bits of the one-process loop ([`crate::particles`]) for every number of ranks.
//!
//! Per step, each rank steps its own blocks and encodes their statistics together
//! with each block's largest log-weight and total linear weight; one `all_gather`
//! gives every rank every block's, and every rank merges the statistics in block
//! order — the fold of the one-process loop — so all hold the same summary and take
//! the same decision to resample.
//!
//! Resampling (the systematic scheme) needs two more collectives. The last particle
//! of positive weight: one number per rank (`all_gather`). The particles that move:
//! with the block offsets and scales every rank now knows, each rank computes the
//! first slots `a_i` of its own particles ([`first_slots`], the one-process
//! formula), so particle `i` fills the slots `[a_{i−1}, a_i)` (and the last
//! particle of positive weight also `[a_{N−1}, N)`: the one-process clamp); it is
//! sent as records `(first slot, count, state)` to the ranks owning those slots
//! (`all_to_all`), which copy it into their blocks' spare buffers. Copies move bits
//! unchanged, so the new states are the one-process run's.

use crate::collect::moments::{decode_stats, encode_stats};
use crate::particles::{
    Pending, first_slots, merge_in_order, particles, step_all, step_summary, weights,
};
use crate::ranks::{Ranks, gather_or_stop};
use crate::{
    Collector, EngineError, Moments, Progress, RunConfig, RunOutput, Shard, StepStats, StepSummary,
    block_ranges, moments_of,
};
use cito_model::Model;
use cito_paths::{DOMAIN_RESAMPLE, scalar_stream};
use cito_samplers::{BlockReport, SampleError, Sampler};
use cito_stats::Resampler;
use cito_stats::resample::{chunk_offsets, uniform01};
use rayon::prelude::*;
use std::ops::Range;

/// Which rank owns which blocks: rank `r` the blocks `starts[r]..starts[r + 1]`.
pub(crate) struct Owners {
    starts: Vec<usize>,
}

impl Owners {
    pub(crate) fn new(n_blocks: usize, size: usize) -> Self {
        let starts = (0..=size as u64)
            .map(|r| {
                if r == size as u64 {
                    n_blocks
                } else {
                    Shard {
                        index: r,
                        count: size as u64,
                    }
                    .blocks(n_blocks as u64)
                    .start as usize
                }
            })
            .collect();
        Owners { starts }
    }

    pub(crate) fn blocks(&self, rank: usize) -> Range<usize> {
        self.starts[rank]..self.starts[rank + 1]
    }

    /// The rank owning block `block` (the one whose range holds it).
    fn owner(&self, block: usize) -> usize {
        self.starts.partition_point(|&s| s <= block) - 1
    }
}

/// What every rank knows of every block after a step's `all_gather`.
struct Gathered {
    /// The blocks' statistics, in block order.
    stats: Vec<StepStats>,
    /// Each block's largest log-weight.
    log_max: Vec<f64>,
    /// Each block's total linear weight (relative to its largest).
    total_linear: Vec<f64>,
}

/// One step's `all_gather`: this rank's blocks' statistics (or its failure) in, every
/// block's out; a failure on any rank stops every rank at the same step.
#[allow(clippy::too_many_arguments)]
fn gather_step<M: Model, S: Sampler<M>>(
    sampler: &S,
    blocks: &[S::Block],
    local: Result<Vec<StepStats>, SampleError>,
    moments: &Moments,
    owners: &Owners,
    ranks: &dyn Ranks,
    k: usize,
) -> Result<Gathered, EngineError> {
    let (_, all) = gather_or_stop(ranks, local, |stats, out| {
        for (s, b) in stats.iter().zip(blocks) {
            encode_stats(s, out);
            let w = weights(&sampler.report(b, k));
            out.extend([w.log_max, w.cumulative.last().copied().unwrap_or(0.0)]);
        }
    })?;
    let n_blocks = owners.starts[owners.starts.len() - 1];
    let mut g = Gathered {
        stats: Vec::with_capacity(n_blocks),
        log_max: Vec::with_capacity(n_blocks),
        total_linear: Vec::with_capacity(n_blocks),
    };
    for (rank, values) in all.iter().enumerate() {
        let mut rest = &values[1..];
        for _ in owners.blocks(rank) {
            let bad = |e: String| EngineError::Config(format!("rank {rank}, step {k}: {e}"));
            g.stats.push(decode_stats(moments, &mut rest).map_err(bad)?);
            if rest.len() < 2 {
                return Err(bad("a block's weight record ends early".into()));
            }
            g.log_max.push(rest[0]);
            g.total_linear.push(rest[1]);
            rest = &rest[2..];
        }
    }
    Ok(g)
}

/// Runs the particle sampler across `ranks` (see the module docs). Every rank returns
/// the whole run's output; its paths are not recorded.
pub(crate) fn run<M: Model, S: Sampler<M>>(
    model: &M,
    sampler: &S,
    cfg: &RunConfig,
    ranks: &dyn Ranks,
    progress: &dyn Progress,
) -> Result<RunOutput, EngineError> {
    let spec = model.spec();
    let (m, steps) = (spec.dim(), spec.steps);
    let name = sampler.info().name;
    if cfg.paths > u32::MAX as u64 {
        return Err(EngineError::Config(format!(
            "the {name} sampler holds at most {} particles",
            u32::MAX
        )));
    }
    if cfg.resampler != Resampler::Systematic {
        return Err(EngineError::Config(format!(
            "--resampler {}: a run across ranks resamples with the systematic scheme (the \
             default) only; the other schemes search the global cumulative weights: run \
             them in one process",
            cfg.resampler
        )));
    }
    if cfg.keep_paths > 0 {
        return Err(EngineError::Config(
            "--paths-out: a run across ranks records no paths; record them with a separate \
             small run in one process (path i is the same path in every run of the same seed)"
                .into(),
        ));
    }
    let ranges = block_ranges(cfg);
    let owners = Owners::new(ranges.len(), ranks.size());
    let mine = owners.blocks(ranks.rank());
    let own_paths: u64 = ranges[mine.clone()].iter().map(|r| r.n as u64).sum();
    let mut blocks: Vec<S::Block> = ranges[mine.clone()]
        .par_iter()
        .map(|r| sampler.init(model, *r))
        .collect();
    if let Some(b) = blocks.first_mut()
        && (sampler.particles_mut(b).is_none() || sampler.report(b, 0).weights.is_none())
    {
        return Err(EngineError::Config(format!(
            "sampler `{name}` says its particles interact but reports no weights or gives \
             no particle handle"
        )));
    }
    let moments = moments_of(model, sampler.info(), cfg);
    let observe = |b: &S::Block, k: usize| {
        let mut acc = moments.empty(k);
        moments.observe(&mut acc, k, &sampler.report(b, k));
        acc
    };
    let mut summaries = Vec::with_capacity(steps + 1);
    let local = blocks.par_iter().map(|b| observe(b, 0)).collect();
    let g = gather_step(sampler, &blocks, Ok(local), &moments, &owners, ranks, 0)?;
    let s0 = merge_in_order(&moments, g.stats, 0);
    summaries.push(StepSummary::from_stats(
        0,
        spec.time(0),
        &s0,
        Some(false),
        None,
        Some(0.0),
    ));
    let mut first = vec![0u32; own_paths as usize];
    let mut spares: Vec<Vec<f64>> = Vec::with_capacity(blocks.len());
    let mut log_z = 0.0;
    let mut pending = Pending::None;
    for k in 0..steps {
        let step_block = |b: &mut S::Block| {
            sampler.step(model, b, k, cfg.strict)?;
            Ok(observe(b, k + 1))
        };
        let local = step_all(sampler, &mut blocks, pending, &mut spares, step_block);
        let Gathered {
            stats,
            log_max,
            total_linear,
        } = gather_step(sampler, &blocks, local, &moments, &owners, ranks, k + 1)?;
        let s = merge_in_order(&moments, stats, k + 1);
        progress.advance(own_paths);
        if s.x.count() == 0 {
            return Err(EngineError::AllKilled { step: k + 1 });
        }
        let (log_out, resample, summary) =
            step_summary(&s, cfg, k + 1, spec.time(k + 1), &mut log_z);
        summaries.push(summary);
        pending = if resample {
            let across = Across {
                cfg,
                owners: &owners,
                mine: mine.clone(),
                ranks,
                m,
                step: k + 1,
            };
            spares = across.resample(sampler, &mut blocks, &log_max, &total_linear, &mut first);
            Pending::Install
        } else {
            Pending::Shift(log_out)
        };
    }
    Ok(RunOutput {
        steps: summaries,
        collected: vec![(); steps + 1],
        paths: None,
    })
}

/// One resampling across ranks.
struct Across<'a> {
    cfg: &'a RunConfig,
    owners: &'a Owners,
    /// This rank's blocks.
    mine: Range<usize>,
    ranks: &'a dyn Ranks,
    m: usize,
    step: usize,
}

impl Across<'_> {
    /// Systematic resampling of every rank's particles; returns the new states of this
    /// rank's blocks (their spare buffers, in block order, for `Particles::install`).
    fn resample<M: Model, S: Sampler<M>>(
        &self,
        sampler: &S,
        blocks: &mut [S::Block],
        log_max: &[f64],
        total_linear: &[f64],
        first: &mut [u32],
    ) -> Vec<Vec<f64>> {
        let (b, m) = (self.cfg.block, self.m);
        let n_total = self.cfg.paths as usize;
        let mut spares: Vec<Vec<f64>> = blocks
            .iter_mut()
            .map(|blk| particles(sampler, blk).take_spare())
            .collect();
        let reports: Vec<BlockReport<'_>> = blocks
            .iter()
            .map(|blk| sampler.report(blk, self.step))
            .collect();
        // The one-process loop's scales, totals and offsets, from every block's numbers.
        let gmax = log_max.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let scale: Vec<f64> = log_max
            .iter()
            .map(|&l| {
                if l == f64::NEG_INFINITY {
                    0.0
                } else {
                    (l - gmax).exp()
                }
            })
            .collect();
        let totals: Vec<f64> = scale.iter().zip(total_linear).map(|(f, t)| f * t).collect();
        let mut offs = vec![0.0; totals.len()];
        let total = chunk_offsets(&totals, &mut offs);
        let local_last = (0..reports.len()).rev().find_map(|i| {
            let gb = self.mine.start + i;
            let w = weights(&reports[i]).linear;
            (scale[gb] > 0.0)
                .then(|| w.iter().rposition(|&v| v * scale[gb] > 0.0))
                .flatten()
                .map(|j| gb * b + j)
        });
        let last = self
            .ranks
            .all_gather(&[local_last.map_or(-1.0, |i| i as f64)])
            .iter()
            .map(|v| v[0])
            .fold(-1.0, f64::max);
        let last = (last >= 0.0).then_some(last as usize);
        let step = total / n_total as f64;
        let u = uniform01(&mut scalar_stream(
            self.cfg.seed,
            DOMAIN_RESAMPLE,
            ((self.step as u64) << 32) | u32::MAX as u64,
        ));
        // `a` of the last particle of block `gb`.
        let block_end_slot = |gb: usize| {
            let mut a = [0u32];
            first_slots(
                &[total_linear[gb]],
                scale[gb],
                offs[gb],
                u,
                step,
                n_total,
                &mut a,
            );
            a[0] as usize
        };
        let n_blocks = log_max.len();
        let a_end = block_end_slot(n_blocks - 1);
        let start = self.mine.start;
        first
            .par_chunks_mut(b)
            .zip(reports.par_iter())
            .enumerate()
            .for_each(|(i, (a, r))| {
                let gb = start + i;
                let cum = weights(r).cumulative;
                first_slots(cum, scale[gb], offs[gb], u, step, n_total, a);
            });
        // Records (first slot, count, state) to the ranks owning the slots.
        let mut send = vec![Vec::new(); self.ranks.size()];
        let mut put = |slot: usize, count: usize, r: &BlockReport<'_>, j: usize| {
            let (mut s, end) = (slot, slot + count);
            while s < end {
                let owner = self.owners.owner(s / b);
                let owner_end = (self.owners.blocks(owner).end * b).min(end);
                let rec = &mut send[owner];
                rec.extend([s as f64, (owner_end - s) as f64]);
                let n = r.n();
                rec.extend((0..m).map(|c| r.x[c * n + j]));
                s = owner_end;
            }
        };
        let mut a_prev = if self.mine.start == 0 {
            0
        } else {
            block_end_slot(self.mine.start - 1)
        };
        for (i, r) in reports.iter().enumerate() {
            let gb = self.mine.start + i;
            for (j, &a) in first[i * b..i * b + r.n()].iter().enumerate() {
                let a = a as usize;
                if a > a_prev {
                    put(a_prev, a - a_prev, r, j);
                }
                if last == Some(gb * b + j) && a_end < n_total {
                    put(a_end, n_total - a_end, r, j);
                }
                a_prev = a;
            }
        }
        // Copy what arrives into this rank's spare buffers.
        for rec in self.ranks.all_to_all(send) {
            for rec in rec.chunks_exact(m + 2) {
                let (mut s, end) = (rec[0] as usize, rec[0] as usize + rec[1] as usize);
                while s < end {
                    let gb = s / b;
                    let local = gb - self.mine.start;
                    let n = reports[local].n();
                    let block_end = ((gb + 1) * b).min(end);
                    let (j0, j1) = (s - gb * b, block_end - gb * b);
                    for c in 0..m {
                        spares[local][c * n + j0..c * n + j1].fill(rec[2 + c]);
                    }
                    s = block_end;
                }
            }
        }
        spares
    }
}
