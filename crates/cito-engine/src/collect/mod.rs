//! Per-step statistics as mergeable accumulators.
//!
//! A [`Collector`] makes one accumulator per step (`empty`), adds the [`BlockReport`]
//! of one block to it (`observe`), and merges the accumulators of consecutive blocks
//! (`merge`, SciML's `reduction`, particles' `collect=`). The engine merges them in
//! block order, so the result is the same bits for any thread count; a collector need
//! only make `observe` of one block and `merge` in a fixed order deterministic.
//!
//! * [`Moments`] — the default: weighted means, covariances (or only their diagonals,
//!   or neither: `RunConfig::stats`), ESS, `ln Σ w` and the control statistics
//!   ([`StepStats`]); the engine always runs it (the weighted sampler's resampling and
//!   `log Ẑ` are computed from it, from counts and weight sums that every level keeps).
//! * [`Quantiles`] — per-step marginal histograms on fixed bins, from which the
//!   5/25/50/75/95 % quantiles are read.
//! * `()` collects nothing; `(A, B)` and `Option<C>` combine collectors.
//!
//! ```
//! use cito_engine::Collector;
//! use cito_samplers::BlockReport;
//!
//! /// The largest first coordinate over the live paths of each step.
//! struct MaxX1;
//! impl Collector for MaxX1 {
//!     type Acc = f64;
//!     fn empty(&self, _k: usize) -> f64 { f64::NEG_INFINITY }
//!     fn observe(&self, acc: &mut f64, _k: usize, r: &BlockReport<'_>) {
//!         for i in 0..r.n() {
//!             if r.live.is_none_or(|l| l[i]) {
//!                 *acc = acc.max(r.x[i]);
//!             }
//!         }
//!     }
//!     fn merge(&self, acc: &mut f64, next: f64) { *acc = acc.max(next) }
//! }
//! ```

pub(crate) mod moments;
mod quantiles;

pub use moments::{Moments, StepStats};
pub use quantiles::{QUANTILE_LEVELS, QuantileRanges, Quantiles};

use cito_samplers::BlockReport;

/// Per-step statistics as a monoid over blocks (see the module docs).
pub trait Collector: Sync {
    /// The accumulator of one step.
    type Acc: Send;
    /// An empty accumulator for step `k`.
    fn empty(&self, k: usize) -> Self::Acc;
    /// Adds one block's report at step `k`.
    fn observe(&self, acc: &mut Self::Acc, k: usize, report: &BlockReport<'_>);
    /// Adds `next`, the accumulator of the blocks that follow `acc`'s in block order.
    fn merge(&self, acc: &mut Self::Acc, next: Self::Acc);
}

impl Collector for () {
    type Acc = ();
    fn empty(&self, _: usize) {}
    fn observe(&self, _: &mut (), _: usize, _: &BlockReport<'_>) {}
    fn merge(&self, _: &mut (), _: ()) {}
}

impl<C: Collector + ?Sized> Collector for &C {
    type Acc = C::Acc;
    fn empty(&self, k: usize) -> Self::Acc {
        (**self).empty(k)
    }
    fn observe(&self, acc: &mut Self::Acc, k: usize, report: &BlockReport<'_>) {
        (**self).observe(acc, k, report)
    }
    fn merge(&self, acc: &mut Self::Acc, next: Self::Acc) {
        (**self).merge(acc, next)
    }
}

impl<A: Collector, B: Collector> Collector for (A, B) {
    type Acc = (A::Acc, B::Acc);
    fn empty(&self, k: usize) -> Self::Acc {
        (self.0.empty(k), self.1.empty(k))
    }
    fn observe(&self, acc: &mut Self::Acc, k: usize, report: &BlockReport<'_>) {
        self.0.observe(&mut acc.0, k, report);
        self.1.observe(&mut acc.1, k, report);
    }
    fn merge(&self, acc: &mut Self::Acc, next: Self::Acc) {
        self.0.merge(&mut acc.0, next.0);
        self.1.merge(&mut acc.1, next.1);
    }
}

impl<C: Collector> Collector for Option<C> {
    type Acc = Option<C::Acc>;
    fn empty(&self, k: usize) -> Self::Acc {
        self.as_ref().map(|c| c.empty(k))
    }
    fn observe(&self, acc: &mut Self::Acc, k: usize, report: &BlockReport<'_>) {
        if let (Some(c), Some(a)) = (self, acc) {
            c.observe(a, k, report);
        }
    }
    fn merge(&self, acc: &mut Self::Acc, next: Self::Acc) {
        if let (Some(c), Some(a), Some(b)) = (self, acc, next) {
            c.merge(a, b);
        }
    }
}
