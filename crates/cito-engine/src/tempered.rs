//! Adaptive tempering with resample-move inside each step of a particle system
//! (`cito run --tempering α`; the sampler's side is
//! `cito_samplers::weighted::tempered`).
//!
//! After the sampler's proposal of step `k → k + 1` the step's factor is applied in
//! increments: each `Δλ` is the largest for which the ESS of the whole population is
//! still at least `α N` (the rest of the step when that is so, else found by
//! bisection on the global ESS), and after each increment short of `λ = 1` the
//! particles are resampled (systematic, one uniform of `(seed, DOMAIN_TEMPER,
//! (k + 1) << 32 | r)` for the step's `r`-th resampling) and moved by `moves`
//! Metropolis–Hastings sweeps at the temperature reached. `ln Ẑ_k` is the sum of the
//! increments' `ln(Σ wᵢ Gᵢ^{Δλ} / Σ wᵢ)`: each block reports its last increment's
//! incoming sum less the earlier increments' sum, so the engine's usual
//! `ln Σ w_out − ln Σ w_in` of the step spans them all.
//!
//! Every global quantity (the ESS of a trial `Δλ`, `ln Σ w`, the spread of the
//! moved coordinates, the acceptance counts) is merged from per-block parts in block
//! order, so the result does not depend on the thread count.

use crate::particles::{Draw, Workspace, particles, resample_global};
use crate::paths::Origins;
use crate::{EngineError, RunConfig, Tempering, TemperingStep};
use cito_model::Model;
use cito_paths::DOMAIN_TEMPER;
use cito_samplers::{BlockRange, Sampler, Sweep, Tempered};
use cito_stats::Resampler;
use rayon::prelude::*;

/// The scales of the two kinds of sweep, adapted from their own acceptance rates and
/// carried from step to step.
#[derive(Debug, Clone, Copy)]
pub(crate) struct MoveScales {
    /// The head's random-walk scale `τ`, in units of the particles' spread.
    head: f64,
    /// The noises' Crank–Nicolson weight `β`.
    noise: f64,
}

impl MoveScales {
    /// A run's first scales: the random walk's `2.38/√m` for the `m` coordinates of
    /// the head, and `β = 0.5`.
    pub(crate) fn initial(m: usize) -> Self {
        MoveScales {
            head: 2.38 / (m as f64).sqrt(),
            noise: 0.5,
        }
    }
}

/// Bisection steps for `Δλ` (the interval shrinks to `2⁻⁵⁰` of the rest of the step).
const BISECTIONS: usize = 50;

/// Increments per step before the run stops with an error.
const MAX_INCREMENTS: u64 = 100_000;

/// The head's scale `τ` and the noises' weight `β` are kept within these bounds.
const HEAD_RANGE: (f64, f64) = (1e-4, 4.0);
const NOISE_RANGE: (f64, f64) = (1e-4, 0.99);

/// One step's tempering: the run and the step.
pub(crate) struct StepRun<'a, M: Model, S: Sampler<M>> {
    pub(crate) model: &'a M,
    pub(crate) sampler: &'a S,
    pub(crate) cfg: &'a RunConfig,
    pub(crate) tempering: &'a Tempering,
    pub(crate) k: usize,
    pub(crate) ranges: &'a [BlockRange],
    pub(crate) m: usize,
}

/// The handle of a block the engine checked to be tempered.
fn view<'b, M: Model, S: Sampler<M>>(sampler: &S, b: &'b S::Block) -> &'b dyn Tempered {
    sampler
        .tempering(b)
        .expect("run checked that the sampler tempers")
}

fn view_mut<'b, M: Model, S: Sampler<M>>(sampler: &S, b: &'b mut S::Block) -> &'b mut dyn Tempered {
    sampler
        .tempering_mut(b)
        .expect("run checked that the sampler tempers")
}

/// What the step's resample-move rounds add up to.
#[derive(Default)]
struct Tally {
    resamplings: u64,
    accepted: u64,
    proposed: u64,
    distinct: Option<u64>,
}

impl<M: Model, S: Sampler<M>> StepRun<'_, M, S> {
    /// Tempers step `k` of `blocks` (their proposals made, their log-weights those
    /// the step came with); `scales` carries the moves' scales from step to step.
    pub(crate) fn temper(
        &self,
        blocks: &mut [S::Block],
        ws: &mut Workspace,
        scales: &mut MoveScales,
        mut origins: Option<&mut Origins>,
    ) -> Result<TemperingStep, EngineError> {
        let target = self.tempering.fraction * self.cfg.paths as f64;
        let (mut lambda, mut before, mut increments) = (0.0, 0.0, 0u64);
        let mut tally = Tally::default();
        // Resample and move before the next increment: after every increment short of
        // λ = 1, and first if the weights the step came with are already below α N.
        let mut partial = false;
        loop {
            let rest = 1.0 - lambda;
            if partial || self.ess_and_log_sum(blocks, 0.0).0 < target {
                let origins = origins.as_deref_mut();
                self.resample_move(blocks, ws, lambda, scales, &mut tally, origins)?;
            }
            let delta = if self.ess_and_log_sum(blocks, rest).0 >= target {
                rest
            } else {
                self.bisect(blocks, rest, target)
            };
            let log_in = self.ess_and_log_sum(blocks, 0.0).1;
            blocks
                .par_iter_mut()
                .for_each(|b| view_mut(self.sampler, b).temper(delta, before));
            increments += 1;
            let log_out = self.ess_and_log_sum(blocks, 0.0).1;
            if log_out == f64::NEG_INFINITY {
                return Err(EngineError::AllKilled { step: self.k + 1 });
            }
            if delta >= rest {
                break;
            }
            if increments >= MAX_INCREMENTS {
                return Err(EngineError::Config(format!(
                    "step {}: --tempering {} did not reach the step's full weight in {} \
                     increments (λ = {lambda}); lower the ESS fraction",
                    self.k + 1,
                    self.tempering.fraction,
                    MAX_INCREMENTS
                )));
            }
            lambda += delta;
            before += log_out - log_in;
            partial = true;
        }
        Ok(TemperingStep {
            increments,
            acceptance: (tally.proposed > 0).then(|| tally.accepted as f64 / tally.proposed as f64),
            distinct: tally.distinct,
        })
    }

    /// The global ESS and `ln Σ w` after a trial increment `delta` (the log-weights
    /// are not changed).
    fn ess_and_log_sum(&self, blocks: &[S::Block], delta: f64) -> (f64, f64) {
        let parts: Vec<[f64; 3]> = blocks
            .par_iter()
            .map(|b| view(self.sampler, b).ess_parts(delta))
            .collect();
        let max = parts.iter().fold(f64::NEG_INFINITY, |a, p| a.max(p[0]));
        if max == f64::NEG_INFINITY {
            return (0.0, f64::NEG_INFINITY);
        }
        let (mut s1, mut s2) = (0.0, 0.0);
        for p in &parts {
            if p[0] > f64::NEG_INFINITY {
                let f = (p[0] - max).exp();
                s1 += f * p[1];
                s2 += f * f * p[2];
            }
        }
        (s1 * s1 / s2, max + s1.ln())
    }

    /// The `Δλ ∈ (0, rest)` whose ESS is `target`: the largest point found with an
    /// ESS at least `target`, or, if the ESS falls below it at once (killed
    /// particles), the smallest point found below it.
    fn bisect(&self, blocks: &[S::Block], rest: f64, target: f64) -> f64 {
        let (mut lo, mut hi) = (0.0, rest);
        for _ in 0..BISECTIONS {
            let mid = 0.5 * (lo + hi);
            if self.ess_and_log_sum(blocks, mid).0 >= target {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        if lo > 0.0 { lo } else { hi }
    }

    /// Resamples every particle with its history, then moves them by the sweeps at
    /// temperature `lambda`: sweeps of head moves and of noise moves in turn (starting
    /// with the head), each kind's scale adapted after each of its sweeps.
    fn resample_move(
        &self,
        blocks: &mut [S::Block],
        ws: &mut Workspace,
        lambda: f64,
        scales: &mut MoveScales,
        tally: &mut Tally,
        origins: Option<&mut Origins>,
    ) -> Result<(), EngineError> {
        let (sampler, m, b) = (self.sampler, self.m, self.cfg.block);
        let draw = Draw {
            scheme: Resampler::Systematic,
            domain: DOMAIN_TEMPER,
            key: (self.k + 1) as u64,
            uniform_index: tally.resamplings,
        };
        tally.resamplings += 1;
        resample_global(sampler, blocks, self.cfg, draw, self.ranges, ws, m);
        let anc = &ws.ancestors;
        let mut spares: Vec<Vec<f64>> = blocks
            .iter_mut()
            .map(|blk| view_mut(sampler, blk).take_history_spare())
            .collect();
        {
            let old: Vec<(usize, &[f64])> = blocks
                .iter()
                .map(|blk| view(sampler, blk).history())
                .collect();
            spares
                .par_iter_mut()
                .zip(self.ranges.par_iter())
                .for_each(|(h, r)| gather_history(h, r, anc, b, &old));
        }
        blocks
            .par_iter_mut()
            .zip(ws.spares.par_drain(..))
            .zip(spares.into_par_iter())
            .for_each(|((blk, x), h)| {
                particles(sampler, blk).install(x);
                view_mut(sampler, blk).install_history(h);
            });
        let distinct = 1 + anc.windows(2).filter(|w| w[0] != w[1]).count() as u64;
        tally.distinct = Some(tally.distinct.map_or(distinct, |d| d.min(distinct)));
        if let Some(o) = origins {
            o.resampled(anc);
        }
        // The spread of the windows' heads, over the resampled particles.
        let parts: Vec<Vec<f64>> = blocks
            .par_iter()
            .map(|blk| view(sampler, blk).spread_parts())
            .collect();
        let mut sums = vec![0.0; 2 * m];
        for p in &parts {
            for (s, v) in sums.iter_mut().zip(p) {
                *s += v;
            }
        }
        let n = self.cfg.paths as f64;
        let spread: Vec<f64> = (0..m)
            .map(|c| {
                let mean = sums[c] / n;
                (sums[m + c] / n - mean * mean).max(0.0).sqrt()
            })
            .collect();
        for s in 0..self.tempering.moves {
            let head = s % 2 == 0;
            let sweep = Sweep {
                k: self.k,
                lambda,
                head_scale: if head { scales.head } else { 0.0 },
                noise_beta: if head { 0.0 } else { scales.noise },
                spread: &spread,
            };
            let counts: Vec<(u64, u64)> = blocks
                .par_iter_mut()
                .map(|blk| sampler.rejuvenate(self.model, blk, &sweep))
                .collect::<Result<_, _>>()?;
            let (a, p) = counts.iter().fold((0, 0), |(a, p), (x, y)| (a + x, p + y));
            tally.accepted += a;
            tally.proposed += p;
            let rate = if p > 0 { a as f64 / p as f64 } else { 0.0 };
            if head {
                scales.head = adapt(scales.head, rate, HEAD_RANGE);
            } else {
                scales.noise = adapt(scales.noise, rate, NOISE_RANGE);
            }
        }
        Ok(())
    }
}

/// The next sweep's scale from this sweep's acceptance rate: halved below 15 %,
/// × 1.5 above 45 % (the random walk's efficient range), within `range`.
fn adapt(scale: f64, rate: f64, range: (f64, f64)) -> f64 {
    let t = if rate < 0.15 {
        scale * 0.5
    } else if rate > 0.45 {
        scale * 1.5
    } else {
        scale
    };
    t.clamp(range.0, range.1)
}

/// The history of output block `r` from its ancestors (global indices into the old
/// blocks of `b`, each `(columns, values)`).
fn gather_history(h: &mut [f64], r: &BlockRange, anc: &[u32], b: usize, old: &[(usize, &[f64])]) {
    let s0 = r.first_path as usize;
    let n = r.n;
    for (j, &a) in anc[s0..s0 + n].iter().enumerate() {
        let (bi, i) = (a as usize / b, a as usize % b);
        let (cols, src) = old[bi];
        let ns = src.len() / cols;
        for c in 0..cols {
            h[c * n + j] = src[c * ns + i];
        }
    }
}
