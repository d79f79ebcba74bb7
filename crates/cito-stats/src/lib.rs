//! cito-stats: mergeable ensemble statistics and resampling for the cito Monte Carlo
//! engine.
//!
//! * [`moments`]: [`WeightedMoments`], a mergeable,
//!   numerically stable (Welford / Chan et al.) accumulator of weighted means and
//!   covariances (or only their diagonals, or neither: [`StatsLevel`]) of
//!   `m`-dimensional states, with log-scale weights.
//! * [`quantiles`]: [`MarginalHistogram`], mergeable per-coordinate histograms on fixed
//!   ranges (with underflow and overflow mass) for marginal quantiles.
//! * [`logscale`]: the branch-free `exp` of non-positive arguments
//!   ([`exp_nonpos`], [`exp_nonpos_deg12`]) that turns log-weights into linear weights.
//! * [`resample`]: systematic, stratified, multinomial and residual resampling written
//!   as chunk-wise pure functions, so that a parallel caller gets the same ancestors
//!   whatever the thread count.
//!
//! The crate is deterministic: the same inputs, in the same push/merge order and with
//! the same per-chunk generators, give bit-identical results.
#![warn(missing_docs)]

pub mod logscale;
pub mod moments;
pub mod quantiles;
pub mod resample;

pub use logscale::{exp_nonpos, exp_nonpos_deg12};
pub use moments::{BlockWeights, ParseStatsLevelError, RawMoments, StatsLevel, WeightedMoments};
pub use quantiles::{HistogramError, MarginalHistogram};
pub use resample::Resampler;
