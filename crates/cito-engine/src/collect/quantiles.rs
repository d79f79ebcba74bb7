//! The quantile collector: per step, a marginal histogram of every coordinate on fixed
//! bins ([`cito_stats::MarginalHistogram`]), from which the 5/25/50/75/95 % quantiles
//! are read. Mean ± 2σ bands mislead where the distribution is not Gaussian (two wells,
//! the barrier's survivors); quantile bands do not.
//!
//! The bins must be fixed before any block is pushed, so that blocks merge exactly.
//! They come from a **pilot**: the run's own first block (`min(N, block)` paths of the
//! same sampler, seed and options — for free and closed-loop runs exactly the paths of
//! block 0). Per step and coordinate the pilot's range `[min, max]` over its live
//! paths is widened by a quarter of its span on each side and cut into `bins` equal
//! bins; mass outside goes to an underflow or overflow, and a quantile that falls
//! there is reported as missing (`None`), never guessed. A quantile is exact to within
//! one bin width (`1.5 · span / bins`).
//!
//! Memory: a block in flight holds `(K + 1) · m · (bins + 2)` masses, so the default
//! 100 bins at `K = 5000`, `m = 2` cost 8 MB per block (16 blocks are in flight on
//! 2 threads).

use super::Collector;
use cito_samplers::BlockReport;
use cito_stats::MarginalHistogram;

/// The quantile levels written (`q05 … q95`).
pub const QUANTILE_LEVELS: [f64; 5] = [0.05, 0.25, 0.5, 0.75, 0.95];

/// Per step and coordinate, the smallest and largest value of the live paths of
/// positive weight (`(+∞, −∞)` when there is none): the pilot's collector.
#[derive(Debug, Clone, Copy)]
pub struct QuantileRanges {
    /// State dimension.
    pub m: usize,
}

impl Collector for QuantileRanges {
    type Acc = Vec<(f64, f64)>;
    fn empty(&self, _: usize) -> Self::Acc {
        vec![(f64::INFINITY, f64::NEG_INFINITY); self.m]
    }
    fn observe(&self, acc: &mut Self::Acc, _: usize, r: &BlockReport<'_>) {
        let n = r.n();
        for (c, (lo, hi)) in acc.iter_mut().enumerate() {
            for (i, &v) in r.x[c * n..(c + 1) * n].iter().enumerate() {
                let live = r.live.is_none_or(|l| l[i]);
                let weighted = r
                    .weights
                    .is_none_or(|w| w.linear[i] > 0.0 && w.log_max.is_finite());
                if live && weighted && v.is_finite() {
                    *lo = lo.min(v);
                    *hi = hi.max(v);
                }
            }
        }
    }
    fn merge(&self, acc: &mut Self::Acc, next: Self::Acc) {
        for ((lo, hi), (l, h)) in acc.iter_mut().zip(next) {
            *lo = lo.min(l);
            *hi = hi.max(h);
        }
    }
}

/// The quantile collector (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Quantiles {
    /// Per step, per coordinate, the histogram's range.
    ranges: Vec<Vec<(f64, f64)>>,
    bins: usize,
}

impl Quantiles {
    /// Bins from the pilot's ranges (one entry per step `k = 0..K`), widened by a
    /// quarter of the span on each side. A step where the pilot saw no value gets
    /// `[0, 1)`, so every quantile there is reported missing unless it falls inside.
    pub fn from_pilot(pilot: &[Vec<(f64, f64)>], bins: usize) -> Result<Self, String> {
        if bins == 0 {
            return Err("--quantile-bins must be at least 1".into());
        }
        let ranges = pilot
            .iter()
            .map(|step| {
                step.iter()
                    .map(|&(lo, hi)| {
                        if lo > hi {
                            return (0.0, 1.0);
                        }
                        let span = hi - lo;
                        // A point mass (every path at x̂₀) still needs a bin around it.
                        let pad = (0.25 * span).max(1e-9 * lo.abs().max(hi.abs()).max(1.0));
                        (lo - pad, hi + pad)
                    })
                    .collect()
            })
            .collect();
        Ok(Quantiles { ranges, bins })
    }

    /// Bins per coordinate.
    pub fn bins(&self) -> usize {
        self.bins
    }

    /// The quantiles at [`QUANTILE_LEVELS`] of every coordinate of one step's
    /// histogram: `out[c][l]`.
    pub fn read(h: &MarginalHistogram) -> Vec<[Option<f64>; 5]> {
        (0..h.dim())
            .map(|c| QUANTILE_LEVELS.map(|p| h.quantile(c, p)))
            .collect()
    }
}

impl Collector for Quantiles {
    type Acc = MarginalHistogram;
    fn empty(&self, k: usize) -> MarginalHistogram {
        MarginalHistogram::new(&self.ranges[k], self.bins)
            .expect("from_pilot made finite, increasing ranges and at least one bin")
    }
    fn observe(&self, acc: &mut MarginalHistogram, _: usize, r: &BlockReport<'_>) {
        let weights = r.weights.map(|w| (w.linear, w.log_max));
        acc.push_block(r.x, r.n(), weights, r.live);
    }
    fn merge(&self, acc: &mut MarginalHistogram, next: MarginalHistogram) {
        acc.merge(&next)
            .expect("histograms of one step share their bins");
    }
}
