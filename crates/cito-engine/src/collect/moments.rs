//! The default collector: weighted moments of the states (and of the control inputs),
//! the failed count and the incoming log-weight sum of every step.
//!
//! The second moments kept are a [`StatsLevel`] each for the states and the controls
//! (`RunConfig::stats`, `RunConfig::control_stats`): a lower level skips the work of
//! the entries it drops, and the values it keeps are the full level's bits.

use super::Collector;
use cito_samplers::{BlockReport, log_add_exp};
use cito_stats::{RawMoments, StatsLevel, WeightedMoments};

/// The statistics of one step of one block (or of several, merged).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StepStats {
    /// (Weighted) moments of the live paths' states.
    pub x: WeightedMoments,
    /// Moments of the control inputs (samplers that report them).
    pub u: Option<WeightedMoments>,
    /// Paths failed (free, closed-loop: so far; weighted: of weight zero at this step).
    pub n_failed: u64,
    /// Particles whose proposal fell back to the bootstrap one at this step (the
    /// guided weighted proposal; 0 otherwise).
    pub n_fallback: u64,
    /// `ln Σ wᵢ` of the incoming weights (weighted only; `−∞` otherwise).
    pub log_w_in: f64,
}

impl StepStats {
    /// An empty accumulator for dimension `m` (with control statistics of dimension `p`),
    /// keeping full covariances.
    pub fn new(m: usize, p: Option<usize>) -> Self {
        Self::with_levels(m, p, StatsLevel::Full, StatsLevel::Full)
    }

    /// An empty accumulator for dimension `m` keeping the second moments of `stats`
    /// (with control statistics of dimension `p` keeping those of `control_stats`).
    pub fn with_levels(
        m: usize,
        p: Option<usize>,
        stats: StatsLevel,
        control_stats: StatsLevel,
    ) -> Self {
        StepStats {
            x: WeightedMoments::with_level(m, stats),
            u: p.map(|p| WeightedMoments::with_level(p, control_stats)),
            n_failed: 0,
            n_fallback: 0,
            log_w_in: f64::NEG_INFINITY,
        }
    }

    /// Adds `other` (the next block in order) to `self`.
    pub fn merge(&mut self, other: &StepStats) {
        self.x.merge(&other.x);
        if let (Some(a), Some(b)) = (&mut self.u, &other.u) {
            a.merge(b);
        }
        self.n_failed += other.n_failed;
        self.n_fallback += other.n_fallback;
        self.log_w_in = log_add_exp(self.log_w_in, other.log_w_in);
    }

    /// Adds one block's report.
    pub fn push(&mut self, r: &BlockReport<'_>) {
        let n = r.n();
        match &r.weights {
            None => {
                self.x.push_block(r.x, n, None, r.live);
                if let (Some(u), Some(c)) = (&mut self.u, r.control) {
                    u.push_block(c, n, None, r.live);
                }
            }
            Some(w) => {
                if w.log_max.is_finite() {
                    self.x.push_block_scaled(r.x, n, w.linear, w.log_max);
                }
                self.log_w_in = log_add_exp(self.log_w_in, w.log_sum_in);
            }
        }
        self.n_failed += r.n_failed;
        self.n_fallback += r.n_fallback;
    }
}

/// The default collector ([`StepStats`] per step).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Moments {
    /// State dimension.
    pub m: usize,
    /// Control dimension, for samplers that report controls.
    pub control: Option<usize>,
    /// The second moments kept of the states.
    pub stats: StatsLevel,
    /// The second moments kept of the controls.
    pub control_stats: StatsLevel,
}

impl Collector for Moments {
    type Acc = StepStats;
    fn empty(&self, _: usize) -> StepStats {
        StepStats::with_levels(self.m, self.control, self.stats, self.control_stats)
    }
    fn observe(&self, acc: &mut StepStats, _: usize, report: &BlockReport<'_>) {
        acc.push(report);
    }
    fn merge(&self, acc: &mut StepStats, next: StepStats) {
        acc.merge(&next);
    }
}

/// A step's statistics as numbers, for the collectives of a run across ranks (bits
/// kept: counts travel as `f64::from_bits`).
pub(crate) fn encode_stats(s: &StepStats, out: &mut Vec<f64>) {
    for x in std::iter::once(&s.x).chain(&s.u) {
        let raw = x.to_raw();
        out.extend([
            raw.m as f64,
            raw.log_shift,
            raw.sum_w,
            raw.sum_w2,
            f64::from_bits(raw.count),
        ]);
        out.extend(raw.pivot);
        out.extend(raw.mean);
        out.extend(raw.com);
    }
    out.extend([
        f64::from_bits(s.n_failed),
        f64::from_bits(s.n_fallback),
        s.log_w_in,
    ]);
}

/// Reads one [`encode_stats`] record of the statistics `moments` keeps from the front
/// of `values`, advancing it.
pub(crate) fn decode_stats(moments: &Moments, values: &mut &[f64]) -> Result<StepStats, String> {
    let mut take = |n: usize| -> Result<&[f64], String> {
        if values.len() < n {
            return Err(format!(
                "a statistics record ends early: {} values left, {n} needed",
                values.len()
            ));
        }
        let (head, rest) = values.split_at(n);
        *values = rest;
        Ok(head)
    };
    let mut moments_of = |level: StatsLevel| -> Result<WeightedMoments, String> {
        let head = take(5)?;
        let m = head[0] as usize;
        let (log_shift, sum_w, sum_w2, count) = (head[1], head[2], head[3], head[4].to_bits());
        let pivot = take(m)?.to_vec();
        let mean = take(m)?.to_vec();
        let com = take(level.com_len(m))?.to_vec();
        WeightedMoments::from_raw(RawMoments {
            m,
            level,
            log_shift,
            sum_w,
            sum_w2,
            count,
            pivot,
            mean,
            com,
        })
    };
    let x = moments_of(moments.stats)?;
    let u = match moments.control {
        Some(_) => Some(moments_of(moments.control_stats)?),
        None => None,
    };
    let tail = take(3)?;
    Ok(StepStats {
        x,
        u,
        n_failed: tail[0].to_bits(),
        n_fallback: tail[1].to_bits(),
        log_w_in: tail[2],
    })
}
