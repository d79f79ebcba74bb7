//! The loop of particle samplers (weighted): all blocks step together; statistics are
//! merged in block order after every step; resampling is global and deterministic.
//! The sampler is any [`Sampler`] that reports [`cito_samplers::Weights`] and hands
//! out its blocks through [`Sampler::particles_mut`].
//!
//! Per step, one parallel pass runs every block's step and its statistics (and first
//! applies what the previous step left: the normalisation of the log-weights, or the
//! resampled states); the statistics are then merged in block order.
//!
//! Resampling at step `k` (when `ESS < threshold · N`): the linear weights are the
//! blocks' own `exp(log wᵢ − max_b)` (computed once in their step) times one factor
//! `e^{max_b − max}` per block; cumulative sums per block (each block's step already
//! holds its prefix sums), block offsets in block order (sequential), then the
//! ancestors of each output block (parallel). The systematic scheme (the default) is
//! particle-parallel and search-free (see [`systematic`]); the others search the
//! global cumulative weights (`cito_stats::resample`). The new states are gathered into
//! each block's spare buffer and swapped in (no allocation per step). The systematic
//! scheme uses one uniform of the stream `(seed, RESAMPLE, k·2³² + 2³² − 1)`; the
//! stratified and multinomial schemes one stream per output block
//! `(seed, RESAMPLE, k·2³² + block)`; the residual scheme its deterministic copies
//! and then multinomial draws on the residual weights with the same per-block streams.
//! Every slot keeps its own noise stream, whatever state it receives.

use crate::paths::{Origins, PathRecord};
use crate::{
    Collector, EngineError, Progress, RunConfig, RunOutput, StepStats, StepSummary, block_ranges,
    moments_of,
};
use cito_model::Model;
use cito_paths::{DOMAIN_RESAMPLE, scalar_stream};
use cito_samplers::{BlockRange, BlockReport, Particles, SampleError, Sampler, Weights};
use cito_stats::Resampler;
use cito_stats::resample::{
    ancestors_chunk, apply_count_offset, apply_offset, chunk_cumulative, chunk_offsets,
    count_offsets, residual_ancestors_chunk, residual_chunk, uniform01,
};
use rayon::prelude::*;

/// Buffers of the global resampling step, allocated once per run.
pub(crate) struct Workspace {
    w: Vec<f64>,
    cum: Vec<f64>,
    counts: Vec<u64>,
    pub(crate) ancestors: Vec<u32>,
    /// Systematic scheme: the first output slot whose position reaches each
    /// particle's cumulative weight.
    first_slot: Vec<u32>,
    /// The blocks' spare state buffers while the resampled states are gathered.
    pub(crate) spares: Vec<Vec<f64>>,
}

/// The accumulators of one step, merged in block order.
pub(crate) fn merge_in_order<C: Collector>(collector: &C, parts: Vec<C::Acc>, k: usize) -> C::Acc {
    let mut total = collector.empty(k);
    for p in parts {
        collector.merge(&mut total, p);
    }
    total
}

/// The weights of a particle block's report.
pub(crate) fn weights<'r>(r: &BlockReport<'r>) -> Weights<'r> {
    r.weights.expect("a particle sampler reports weights")
}

/// The block as a particle system.
pub(crate) fn particles<'a, M: Model, S: Sampler<M>>(
    sampler: &S,
    b: &'a mut S::Block,
) -> &'a mut dyn Particles {
    sampler
        .particles_mut(b)
        .expect("run checked that the sampler is a particle system")
}

fn record_paths<M: Model, S: Sampler<M>>(
    sampler: &S,
    records: &mut [Option<PathRecord>],
    blocks: &[S::Block],
    k: usize,
    t: f64,
    last: usize,
    origins: Option<&Origins>,
) {
    for (r, b) in records.iter_mut().zip(blocks) {
        if let Some(r) = r {
            r.push(k, t, &sampler.report(b, k), last, origins.map(Origins::get));
        }
    }
}

/// A run's output and its blocks at the last step.
pub(crate) type RunWithBlocks<A, B> = (RunOutput<A>, Vec<B>);

/// Runs the particle sampler, also returning the blocks as they were at the last step:
/// their states and weights are those of the last step's statistics (a resampling of
/// the last step gathers into the spare buffers only).
pub(crate) fn run<M: Model, S: Sampler<M>, C: Collector>(
    model: &M,
    sampler: &S,
    cfg: &RunConfig,
    collector: &C,
    progress: &dyn Progress,
) -> Result<RunWithBlocks<C::Acc, S::Block>, EngineError> {
    let spec = model.spec();
    let (m, steps) = (spec.dim(), spec.steps);
    let n_total = cfg.paths as usize;
    if cfg.paths > u32::MAX as u64 {
        return Err(EngineError::Config(format!(
            "the {} sampler holds at most {} particles",
            sampler.info().name,
            u32::MAX
        )));
    }
    let ranges = block_ranges(cfg);
    let mut blocks: Vec<S::Block> = ranges.par_iter().map(|r| sampler.init(model, *r)).collect();
    if sampler.particles_mut(&mut blocks[0]).is_none()
        || sampler.report(&blocks[0], 0).weights.is_none()
    {
        return Err(EngineError::Config(format!(
            "sampler `{}` says its particles interact but reports no weights or gives no particle handle",
            sampler.info().name
        )));
    }
    let mut records: Vec<Option<PathRecord>> = ranges
        .iter()
        .map(|r| PathRecord::for_block(cfg, *r, m, None, true))
        .collect();
    let both = (moments_of(model, sampler.info(), cfg), collector);
    let systematic = cfg.resampler == Resampler::Systematic;
    let tempering = cfg.tempering.is_some();
    if tempering && sampler.tempering(&blocks[0]).is_none() {
        return Err(EngineError::Config(format!(
            "--tempering: the {} sampler with this proposal does not temper \
             (tempering is an option of the bootstrap proposal)",
            sampler.info().name
        )));
    }
    let mut scales = crate::tempered::MoveScales::initial(m);
    let mut ws = Workspace {
        w: vec![0.0; if systematic { 0 } else { n_total }],
        cum: vec![0.0; if systematic { 0 } else { n_total }],
        counts: vec![
            0;
            if cfg.resampler == Resampler::Residual {
                n_total
            } else {
                0
            }
        ],
        ancestors: vec![0; n_total],
        first_slot: vec![0; if systematic || tempering { n_total } else { 0 }],
        spares: Vec::with_capacity(ranges.len()),
    };

    let mut summaries = Vec::with_capacity(steps + 1);
    let mut collected = Vec::with_capacity(steps + 1);
    let parts: Vec<_> = blocks
        .par_iter()
        .map(|b| {
            let mut acc = both.empty(0);
            both.observe(&mut acc, 0, &sampler.report(b, 0));
            acc
        })
        .collect();
    let (s0, c0) = merge_in_order(&both, parts, 0);
    summaries.push(StepSummary::from_stats(
        0,
        spec.time(0),
        &s0,
        Some(false),
        None,
        Some(0.0),
    ));
    collected.push(c0);
    record_paths(sampler, &mut records, &blocks, 0, spec.time(0), steps, None);
    // The ancestry of the recorded particles, kept only while paths are recorded.
    let mut origins = (cfg.keep_paths > 0).then(|| Origins::new(n_total));
    let mut log_z = 0.0;
    // What the previous step left for the blocks, done in the same parallel pass as
    // the next step (the particles were recorded before it, as if in a pass of its
    // own): the normalisation of the log-weights, or the resampled states.
    let mut pending = Pending::None;
    for k in 0..steps {
        let observe = |b: &S::Block| {
            let mut acc = both.empty(k + 1);
            both.observe(&mut acc, k + 1, &sampler.report(b, k + 1));
            acc
        };
        let step_block = |b: &mut S::Block| {
            sampler.step(model, b, k, cfg.strict)?;
            Ok(observe(b))
        };
        let mut tempered = None;
        let parts = match &cfg.tempering {
            None => step_all(sampler, &mut blocks, pending, &mut ws.spares, step_block)?,
            Some(t) => {
                let propose = |b: &mut S::Block| sampler.step(model, b, k, cfg.strict);
                step_all(sampler, &mut blocks, pending, &mut ws.spares, propose)?;
                let run = crate::tempered::StepRun {
                    model,
                    sampler,
                    cfg,
                    tempering: t,
                    k,
                    ranges: &ranges,
                    m,
                };
                tempered = Some(run.temper(&mut blocks, &mut ws, &mut scales, origins.as_mut())?);
                blocks.par_iter().map(observe).collect()
            }
        };
        let (s, c) = merge_in_order(&both, parts, k + 1);
        progress.advance(cfg.paths);
        if s.x.count() == 0 {
            return Err(EngineError::AllKilled { step: k + 1 });
        }
        let (log_out, resample, mut summary) =
            step_summary(&s, cfg, k + 1, spec.time(k + 1), &mut log_z);
        summary.tempering = tempered;
        let t = spec.time(k + 1);
        summaries.push(summary);
        collected.push(c);
        record_paths(
            sampler,
            &mut records,
            &blocks,
            k + 1,
            t,
            steps,
            origins.as_ref(),
        );
        if let Some(o) = origins
            .as_mut()
            .filter(|_| PathRecord::records(cfg.every, k + 1, steps))
        {
            o.restart();
        }
        pending = if resample {
            let draw = Draw::after_step(cfg, k + 1);
            resample_global(sampler, &mut blocks, cfg, draw, &ranges, &mut ws, m);
            if let Some(o) = &mut origins {
                o.resampled(&ws.ancestors);
            }
            Pending::Install
        } else {
            // Normalise (Σ w = 1): ratios are unchanged, the log-weights stay bounded.
            Pending::Shift(log_out)
        };
    }
    let mut paths: Option<PathRecord> = None;
    for r in records.into_iter().flatten() {
        paths
            .get_or_insert_with(|| PathRecord::empty(m, None, true))
            .append(r);
    }
    Ok((
        RunOutput {
            steps: summaries,
            collected,
            paths,
        },
        blocks,
    ))
}

/// Runs `step_block` on every block, after what the previous step left (`pending`;
/// `spares` holds the resampled states of [`Pending::Install`], drained).
pub(crate) fn step_all<M: Model, S: Sampler<M>, A: Send>(
    sampler: &S,
    blocks: &mut [S::Block],
    pending: Pending,
    spares: &mut Vec<Vec<f64>>,
    step_block: impl Fn(&mut S::Block) -> Result<A, SampleError> + Sync + Send,
) -> Result<Vec<A>, SampleError> {
    match pending {
        Pending::None => blocks.par_iter_mut().map(step_block).collect(),
        Pending::Shift(shift) => blocks
            .par_iter_mut()
            .map(|b| {
                particles(sampler, b).shift_log_weights(shift);
                step_block(b)
            })
            .collect(),
        Pending::Install => blocks
            .par_iter_mut()
            .zip(spares.par_drain(..))
            .map(|(b, x)| {
                particles(sampler, b).install(x);
                step_block(b)
            })
            .collect(),
    }
}

/// Step `k`'s summary from its merged statistics `s`, adding its `ln Ẑ_k` to `log_z`;
/// also `ln Σ w` of the outgoing weights and whether to resample.
pub(crate) fn step_summary(
    s: &StepStats,
    cfg: &RunConfig,
    k: usize,
    t: f64,
    log_z: &mut f64,
) -> (f64, bool, StepSummary) {
    // Ẑ_k = Σ wᵢ Gᵢ / Σ wᵢ over the incoming weights.
    let log_out = s.x.sum_weights_log();
    let log_z_step = log_out - s.log_w_in;
    *log_z += log_z_step;
    let ess = s.x.ess();
    let resample = cfg.resample_threshold > 0.0
        && (cfg.resample_threshold >= 1.0 || ess < cfg.resample_threshold * cfg.paths as f64);
    let summary = StepSummary::from_stats(k, t, s, Some(resample), Some(log_z_step), Some(*log_z));
    (log_out, resample, summary)
}

/// What the blocks still have to do before their next step.
#[derive(Clone, Copy)]
pub(crate) enum Pending {
    None,
    /// Subtract this from every log-weight.
    Shift(f64),
    /// Take the resampled states gathered into `Workspace::spares`.
    Install,
}

/// Where a resampling's draws come from: its scheme and the streams
/// `(seed, domain, (key << 32) | index)`, the one uniform of the systematic and
/// stratified schemes at `index = uniform_index`, the per-block streams at the block.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Draw {
    pub(crate) scheme: Resampler,
    pub(crate) domain: u64,
    pub(crate) key: u64,
    pub(crate) uniform_index: u64,
}

impl Draw {
    /// The resampling after the statistics of step `k` (the run's scheme).
    fn after_step(cfg: &RunConfig, k: usize) -> Self {
        Draw {
            scheme: cfg.resampler,
            domain: DOMAIN_RESAMPLE,
            key: k as u64,
            uniform_index: u32::MAX as u64,
        }
    }
}

/// Resamples all particles: gathers the states of the ancestors into the blocks'
/// spare buffers (left in `ws.spares`, in block order, for [`Particles::install`]).
pub(crate) fn resample_global<M: Model, S: Sampler<M>>(
    sampler: &S,
    blocks: &mut [S::Block],
    cfg: &RunConfig,
    draw: Draw,
    ranges: &[BlockRange],
    ws: &mut Workspace,
    m: usize,
) {
    let b = cfg.block;
    // The new states are gathered into the blocks' spare buffers.
    ws.spares.clear();
    ws.spares.extend(
        blocks
            .iter_mut()
            .map(|blk| particles(sampler, blk).take_spare()),
    );
    let blocks: Vec<BlockReport<'_>> = blocks
        .iter()
        .map(|b| sampler.report(b, draw.key as usize))
        .collect();
    let blocks = &blocks[..];
    // Linear weights relative to the global maximum, from each block's linear weights
    // (relative to its own maximum) and one factor per block: no `exp` per particle.
    let gmax = blocks
        .iter()
        .map(|blk| weights(blk).log_max)
        .fold(f64::NEG_INFINITY, f64::max);
    let factor = |lmax: f64| {
        if lmax == f64::NEG_INFINITY {
            0.0
        } else {
            (lmax - gmax).exp()
        }
    };
    let stream = |index: u64| scalar_stream(cfg.seed, draw.domain, (draw.key << 32) | index);
    let n_total = ws.ancestors.len();
    if draw.scheme == Resampler::Systematic {
        let u = uniform01(&mut stream(draw.uniform_index));
        systematic(blocks, ranges, ws, m, b, factor, u);
        return;
    }
    ws.w.par_chunks_mut(b)
        .zip(blocks.par_iter())
        .for_each(|(w, blk)| {
            let wb = weights(blk);
            let (lw, lmax) = (wb.linear, wb.log_max);
            let f = factor(lmax);
            for (w, l) in w.iter_mut().zip(lw) {
                *w = l * f;
            }
        });
    match draw.scheme {
        Resampler::Residual => {
            let totals: Vec<f64> =
                ws.w.par_chunks(b)
                    .map(cito_stats::resample::chunk_sum)
                    .collect();
            let mut offs = vec![0.0; totals.len()];
            let total = chunk_offsets(&totals, &mut offs);
            let parts: Vec<(u64, f64)> =
                ws.w.par_chunks(b)
                    .zip(ws.counts.par_chunks_mut(b))
                    .zip(ws.cum.par_chunks_mut(b))
                    .map(|((w, c), r)| residual_chunk(w, n_total, total, c, r))
                    .collect();
            let (ct, rt): (Vec<u64>, Vec<f64>) = parts.into_iter().unzip();
            let mut c_offs = vec![0u64; ct.len()];
            count_offsets(&ct, &mut c_offs);
            let mut r_offs = vec![0.0; rt.len()];
            chunk_offsets(&rt, &mut r_offs);
            ws.counts
                .par_chunks_mut(b)
                .zip(c_offs)
                .for_each(|(c, o)| apply_count_offset(c, o));
            ws.cum
                .par_chunks_mut(b)
                .zip(r_offs)
                .for_each(|(c, o)| apply_offset(c, o));
            let (counts, cum) = (&ws.counts, &ws.cum);
            ws.ancestors
                .par_chunks_mut(b)
                .enumerate()
                .for_each(|(i, a)| {
                    residual_ancestors_chunk(counts, cum, i * b, a, &mut stream(i as u64));
                });
        }
        scheme => {
            let totals: Vec<f64> =
                ws.w.par_chunks(b)
                    .zip(ws.cum.par_chunks_mut(b))
                    .map(|(w, c)| chunk_cumulative(w, c))
                    .collect();
            let mut offs = vec![0.0; totals.len()];
            chunk_offsets(&totals, &mut offs);
            ws.cum
                .par_chunks_mut(b)
                .zip(offs)
                .for_each(|(c, o)| apply_offset(c, o));
            let u = uniform01(&mut stream(draw.uniform_index));
            let cum = &ws.cum;
            ws.ancestors
                .par_chunks_mut(b)
                .enumerate()
                .for_each(|(i, a)| {
                    ancestors_chunk(scheme, cum, i * b, a, u, &mut stream(i as u64));
                });
        }
    }
    // Gather the new states from the old population into the blocks' spare buffers.
    let old = blocks;
    let anc = &ws.ancestors;
    ws.spares
        .par_iter_mut()
        .zip(ranges.par_iter())
        .for_each(|(x, r)| {
            let start = r.first_path as usize;
            let anc = &anc[start..start + r.n];
            let mut dst = Dest::new(x, r.n, m, b, old);
            for &a in anc {
                dst.push(a as usize);
            }
        });
}

/// Systematic resampling, particle-parallel. With the global cumulative weights
/// `S_i = off_b + f_b · cum_i` (block `b`'s prefix sums `cum` of its weights relative
/// to its own maximum, scaled by `f_b = e^{max_b − max}` and offset by the totals of
/// the blocks before it; total `W`) and the positions `p_j = (j + u) W/N`, the
/// ancestor of slot `j` is the first `i` with `S_i > p_j`, i.e.
/// `#{i : S_i ≤ p_j} = #{i : a_i ≤ j}`, where `a_i = #{j : p_j < S_i}` is the first
/// slot at or beyond `S_i` (the positions increase with `j`). So each block computes
/// its `a_i` in closed form (exact: checked against the positions themselves), and
/// each output block counts the `a_i` that fall on its slots and gathers its new
/// states along the running count: no search per slot and no data-dependent branch
/// but the loop ends. An ancestor past the last particle (rounding at the top end) is
/// clamped to the last particle of positive weight; a zero-weight particle
/// (`S_i = S_{i−1}`) is never drawn.
fn systematic(
    blocks: &[BlockReport<'_>],
    ranges: &[BlockRange],
    ws: &mut Workspace,
    m: usize,
    b: usize,
    factor: impl Fn(f64) -> f64 + Sync,
    u: f64,
) {
    let n_total = ws.ancestors.len();
    let scale: Vec<f64> = blocks
        .iter()
        .map(|blk| factor(weights(blk).log_max))
        .collect();
    let totals: Vec<f64> = blocks
        .iter()
        .zip(&scale)
        .map(|(blk, f)| f * weights(blk).cumulative.last().copied().unwrap_or(0.0))
        .collect();
    let mut offs = vec![0.0; totals.len()];
    let total = chunk_offsets(&totals, &mut offs);
    let last = (0..blocks.len())
        .rev()
        .find_map(|k| {
            let w = weights(&blocks[k]).linear;
            (scale[k] > 0.0)
                .then(|| w.iter().rposition(|&v| v * scale[k] > 0.0))
                .flatten()
                .map(|i| k * b + i)
        })
        .expect("the engine checked that some particle has weight");
    let step = total / n_total as f64;
    ws.first_slot
        .par_chunks_mut(b)
        .zip(blocks.par_iter())
        .zip(scale.par_iter().zip(offs.par_iter()))
        .for_each(|((a, blk), (&f, &off))| {
            first_slots(weights(blk).cumulative, f, off, u, step, n_total, a)
        });
    let first = &ws.first_slot;
    ws.spares
        .par_iter_mut()
        .zip(ws.ancestors.par_chunks_mut(b))
        .zip(ranges.par_iter())
        .for_each(|((x, counts), r)| {
            let s0 = r.first_path as usize;
            let s1 = s0 + r.n;
            // The ancestor of slot j is #{i : a_i ≤ j} = 1 + max{i : a_i ≤ j} (the a_i
            // increase): mark each slot with 1 + the last particle whose a_i is that
            // slot (plain stores, the later particle overwriting), then a running
            // maximum from #{i : a_i < s0}. The particles that mark this block's slots
            // are i0..i1, found by bisection, so the marking loop has no exit test of
            // its own.
            let i0 = first.partition_point(|&a| (a as usize) < s0);
            let i1 = i0 + first[i0..].partition_point(|&a| (a as usize) < s1);
            let marks = &mut counts[..r.n];
            marks.fill(0);
            for (i, &a) in (i0..i1).zip(&first[i0..i1]) {
                marks[a as usize - s0] = i as u32 + 1;
            }
            running_max_clamped(marks, i0 as u32, n_total as u32, last as u32);
            gather_sorted(x, r.n, m, marks, b, blocks);
        });
}

/// `a[j] = max(base, a[0], …, a[j])`, then `clamp` where that is `≥ limit`: the
/// running maximum of the systematic resampler's slot marks. A running maximum is one
/// dependent compare-and-move per entry, so it is taken in four quarters at once (four
/// independent chains, the first from `base`, the others from 0) and each quarter is
/// then raised to the maximum of everything before it in a second, vectorised pass:
/// `max` is associative, so the result is the plain scan's.
fn running_max_clamped(a: &mut [u32], base: u32, limit: u32, clamp: u32) {
    let q = a.len() / 4;
    let (q0, rest) = a.split_at_mut(q);
    let (q1, rest) = rest.split_at_mut(q);
    let (q2, q3) = rest.split_at_mut(q);
    let (mut r0, mut r1, mut r2, mut r3) = (base, 0u32, 0u32, 0u32);
    for j in 0..q {
        r0 = r0.max(q0[j]);
        q0[j] = r0;
        r1 = r1.max(q1[j]);
        q1[j] = r1;
        r2 = r2.max(q2[j]);
        q2[j] = r2;
        r3 = r3.max(q3[j]);
        q3[j] = r3;
    }
    // The last quarter takes the remainder of the length too.
    for v in &mut q3[q..] {
        r3 = r3.max(*v);
        *v = r3;
    }
    let c1 = r0;
    let c2 = c1.max(r1);
    let c3 = c2.max(r2);
    for (part, carry) in [(q0, base), (q1, c1), (q2, c2), (q3, c3)] {
        for v in part.iter_mut() {
            let run = (*v).max(carry);
            *v = if run >= limit { clamp } else { run };
        }
    }
}

/// `x[c * n + j] = ` coordinate `c` of particle `anc[j]` for non-decreasing ancestors:
/// the slots are taken in runs that come from one old block, each run a plain
/// indexed copy per coordinate.
fn gather_sorted(
    x: &mut [f64],
    n: usize,
    m: usize,
    anc: &[u32],
    b: usize,
    old: &[BlockReport<'_>],
) {
    let mut j0 = 0;
    while j0 < n {
        let bi = anc[j0] as usize / b;
        let (lo, hi) = (bi * b, (bi + 1) * b);
        let j1 = j0 + anc[j0..n].partition_point(|&a| (a as usize) < hi);
        let (src, ns) = (old[bi].x, old[bi].n());
        let anc = &anc[j0..j1];
        if m == 2 {
            // Both coordinates in one pass: one index load and check per slot.
            let (s0, s1) = src[..2 * ns].split_at(ns);
            let (d0, d1) = x[..2 * n].split_at_mut(n);
            let (d0, d1) = (&mut d0[j0..j1], &mut d1[j0..j1]);
            for ((d0, d1), &a) in d0.iter_mut().zip(d1.iter_mut()).zip(anc) {
                let i = a as usize - lo;
                (*d0, *d1) = (s0[i], s1[i]);
            }
        } else {
            for c in 0..m {
                let s = &src[c * ns..(c + 1) * ns];
                let d = &mut x[c * n + j0..c * n + j1];
                for (d, &a) in d.iter_mut().zip(anc) {
                    *d = s[a as usize - lo];
                }
            }
        }
        j0 = j1;
    }
}

cito_paths::multiversion! {
    /// `a[i] = #{j < N : (j + u) · step < off + f · cum[i]}` for one block (see
    /// [`systematic`]), in one vectorised pass: the closed form `⌈S/step − u⌉` clamped to
    /// `[0, N]`, moved by one slot where rounding put it on the wrong side of a position.
    ///
    /// One slot is enough: the closed form is within `3εN` of the real `S/step − u`, and
    /// each computed position within `2ε(j + 1)` slots of its real value, so the estimate
    /// and the exact count can only differ when both are within `~5εN ≪ 1` of the same
    /// integer, i.e. by at most one (`N < 2³²`). The correction compares against the
    /// computed positions themselves, so the result is the exact count. Compiled for both
    /// vector widths (`cito_paths::simd`).
    pub(crate) fn first_slots(
        cum: &[f64],
        f: f64,
        off: f64,
        u: f64,
        step: f64,
        n: usize,
        a: &mut [u32],
    ) {
        let nf = n as f64;
        let inv_step = 1.0 / step;
        let pos = |j: f64| (j + u) * step;
        // 2⁵²: `(v + 2⁵²).to_bits()` holds the integer `0 ≤ v < 2³²` in its low bits.
        const TWO52: f64 = 4_503_599_627_370_496.0;
        for (a, &c) in a[..cum.len()].iter_mut().zip(cum) {
            let s = off + f * c;
            let j = (s * inv_step - u).ceil().max(0.0).min(nf);
            let down = (j > 0.0) & (pos(j - 1.0) >= s);
            let up = (j < nf) & (pos(j) < s);
            let j = j - if down { 1.0 } else { 0.0 } + if up { 1.0 } else { 0.0 };
            *a = (j + TWO52).to_bits() as u32;
        }
    }
}

/// The output block being gathered: slot `j` of `x` (coordinate-major, `n` slots)
/// takes particle `a` of the old population (blocks of `b`) next. The ancestors of a
/// block mostly come from one or two old blocks, so the current source is cached.
struct Dest<'a, 'o, 'r> {
    x: &'a mut [f64],
    n: usize,
    j: usize,
    m: usize,
    b: usize,
    old: &'o [BlockReport<'r>],
    src_block: usize,
    src: &'o [f64],
    src_n: usize,
}

impl<'a, 'o, 'r: 'o> Dest<'a, 'o, 'r> {
    fn new(x: &'a mut [f64], n: usize, m: usize, b: usize, old: &'o [BlockReport<'r>]) -> Self {
        Dest {
            x,
            n,
            j: 0,
            m,
            b,
            old,
            src_block: usize::MAX,
            src: &[],
            src_n: 0,
        }
    }

    /// Copies particle `a` (global index) into the next slot.
    #[inline(always)]
    fn push(&mut self, a: usize) {
        let (bi, i) = if self.b.is_power_of_two() {
            (a >> self.b.trailing_zeros(), a & (self.b - 1))
        } else {
            (a / self.b, a % self.b)
        };
        if bi != self.src_block {
            self.src_block = bi;
            self.src = self.old[bi].x;
            self.src_n = self.old[bi].n();
        }
        for c in 0..self.m {
            self.x[c * self.n + self.j] = self.src[c * self.src_n + i];
        }
        self.j += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::{first_slots, gather_sorted, running_max_clamped};
    use cito_samplers::{BlockRange, BlockReport};

    /// `gather_sorted` copies coordinate `c` of particle `anc[j]` into slot `j`, for
    /// `m = 2` (the one-pass branch) and other `m`, across old blocks of `b = 4` with a
    /// short last block, ancestors repeated and skipped.
    #[test]
    fn gather_sorted_copies_each_ancestors_coordinates() {
        let (b, sizes) = (4usize, [4usize, 4, 3]);
        for m in [1usize, 2, 3] {
            // Old block k, particle i, coordinate c holds 100 k + 10 i + c.
            let olds: Vec<Vec<f64>> = sizes
                .iter()
                .enumerate()
                .map(|(k, &ns)| {
                    (0..m * ns)
                        .map(|e| (100 * k + 10 * (e % ns) + e / ns) as f64)
                        .collect()
                })
                .collect();
            let reports: Vec<BlockReport<'_>> = olds
                .iter()
                .enumerate()
                .map(|(k, x)| {
                    let range = BlockRange {
                        seed: 1,
                        first_path: (k * b) as u64,
                        n: sizes[k],
                    };
                    BlockReport::states(range, m, x)
                })
                .collect();
            let anc: [u32; 7] = [0, 0, 3, 4, 7, 9, 10];
            let n = anc.len();
            let mut x = vec![f64::NAN; m * n];
            gather_sorted(&mut x, n, m, &anc, b, &reports);
            for (j, &a) in anc.iter().enumerate() {
                let (k, i) = (a as usize / b, a as usize % b);
                for c in 0..m {
                    assert_eq!(
                        x[c * n + j],
                        (100 * k + 10 * i + c) as f64,
                        "m {m} slot {j}"
                    );
                }
            }
        }
    }

    /// The four-chain running maximum equals the plain scan, for every length up to 41
    /// (every remainder of the quarters), marks with gaps of zeros, a base above some
    /// marks, and values at and past the limit (clamped); the twin, another base,
    /// changes the result.
    #[test]
    fn running_max_clamped_is_the_plain_scan() {
        let plain = |a: &[u32], base: u32, limit: u32, clamp: u32| -> Vec<u32> {
            let mut run = base;
            a.iter()
                .map(|&v| {
                    run = run.max(v);
                    if run >= limit { clamp } else { run }
                })
                .collect()
        };
        let mut s = 0x2545_f491_4f6c_dd1du64;
        for n in 0..=41usize {
            let mut next = 0u32;
            let marks: Vec<u32> = (0..n)
                .map(|_| {
                    s ^= s << 13;
                    s ^= s >> 7;
                    s ^= s << 17;
                    if s.is_multiple_of(3) {
                        0
                    } else {
                        next += 1 + (s % 4) as u32;
                        next
                    }
                })
                .collect();
            for (base, limit) in [(0, u32::MAX), (3, 40), (7, 25), (0, 1)] {
                let mut a = marks.clone();
                running_max_clamped(&mut a, base, limit, 999);
                assert_eq!(a, plain(&marks, base, limit, 999), "n {n} base {base}");
            }
            if n > 0 && marks[0] < 50 {
                let mut a = marks.clone();
                running_max_clamped(&mut a, 50, u32::MAX, 0);
                assert_ne!(a, plain(&marks, 0, u32::MAX, 0), "n {n}: the base is seen");
            }
        }
    }

    /// The closed form with its one-slot correction equals the count by brute force,
    /// including totals that land exactly on (or one ulp around) positions, at both
    /// vector widths (`cito_paths::simd`; the wide one where the CPU has it).
    #[test]
    fn first_slots_are_exact_counts() {
        for wide in [false, true] {
            if cito_paths::simd::force_wide(wide) {
                first_slots_are_exact_counts_here();
            }
        }
    }

    fn first_slots_are_exact_counts_here() {
        let n = 1000usize;
        for (u, total) in [(0.0, 1.0), (0.5, 1.0), (0.999_999_9, 7.3), (0.123, 1e-3)] {
            let step = total / n as f64;
            let pos = |j: usize| (j as f64 + u) * step;
            let mut cum: Vec<f64> = (0..n)
                .flat_map(|j| {
                    let p = pos(j);
                    [p, p.next_down(), p.next_up()]
                })
                .collect();
            cum.extend([0.0, total, total * 0.5, total * 1.0000001]);
            cum.sort_by(f64::total_cmp);
            let mut a = vec![0u32; cum.len()];
            first_slots(&cum, 1.0, 0.0, u, step, n, &mut a);
            for (c, a) in cum.iter().zip(&a) {
                let exact = (0..n).filter(|&j| pos(j) < *c).count();
                assert_eq!(*a as usize, exact, "S = {c:e}, u = {u}");
            }
            // With a block offset and scale.
            let (f, off) = (0.25, total * 0.1);
            let scaled: Vec<f64> = cum.iter().map(|c| (c - off).max(0.0) / f).collect();
            first_slots(&scaled, f, off, u, step, n, &mut a);
            for (c, a) in scaled.iter().zip(&a) {
                let s = off + f * c;
                let exact = (0..n).filter(|&j| pos(j) < s).count();
                assert_eq!(*a as usize, exact, "S = {s:e}");
            }
        }
    }
}
