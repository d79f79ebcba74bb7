//! # cito-samplers
//!
//! The three Monte Carlo samplers of MODEL.md §4, each an implementation of the one
//! [`Sampler`] trait (`init` + `step` + `report` over one block of paths in
//! structure-of-arrays layout, `x[c * n + i]` is coordinate `c` of path `i`). A
//! sampler knows nothing of threads or of other blocks: the engine (`cito-engine`)
//! owns the loop, runs blocks in parallel and merges their statistics in block order.
//! A new sampler is one file here implementing [`Sampler`], plus its registration in
//! `cito-engine`'s `registry.rs`.
//!
//! * [`free`] — the plain process (stnc_02), `x₀ ~ N(x̂₀, P₀)`.
//! * [`weighted`] — the weighted distribution as a Feynman–Kac particle system: the
//!   free propagation, then the weight `exp(−V(t_{k+1}, l(x_{k+1})) Δt)` on the log
//!   scale (the exact potential; `+∞` outside its domain, so the particle is killed).
//!   Resampling is global over all blocks and lives in the engine.
//! * [`closed_loop`] — every path carries its own covariance and runs prediction +
//!   update from its own state, records its control input, and is redrawn from
//!   `N(x̂⁺, P⁺)`.
//!
//! * [`backward`] — backward expectations (the paper's §2.3): free paths from given
//!   start points with the exact potential as a log-scale discount, for `cito expect`.
//!
//! The noise of path `i` is the stream of `(seed, i)` (`cito-paths`): its first draw
//! gives `x₀` (free, weighted, drawn closed-loop), then one draw per step. So the
//! result does not depend on the block size or on the thread count.
#![warn(missing_docs)]

pub mod backward;
pub mod closed_loop;
mod em;
pub mod free;
pub mod kernels;
mod sampler;
pub mod weighted;

pub use em::Start;
pub use sampler::{
    BlockReport, Particles, Reference, Sampler, SamplerInfo, Sweep, Tempered, Weights,
};

/// A contiguous range of paths `[first_path, first_path + n)` of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BlockRange {
    /// Seed of the run.
    pub seed: u64,
    /// Global index of the first path.
    pub first_path: u64,
    /// Number of paths.
    pub n: usize,
}

/// Why a path failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FailureKind {
    /// Its state (or a quantity derived from it) turned non-finite.
    NonFinite,
    /// Its predicted mean left the potential's domain.
    Domain,
    /// A matrix of its update was not positive definite.
    NotPositiveDefinite,
}

impl std::fmt::Display for FailureKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            FailureKind::NonFinite => "turned non-finite",
            FailureKind::Domain => "left the potential's domain",
            FailureKind::NotPositiveDefinite => {
                "had an update matrix that is not positive definite"
            }
        })
    }
}

/// Errors of a sampler step.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SampleError {
    /// With `strict`, the first failed path stops the run.
    #[error(
        "step {step}: path {path} {kind} (strict mode stops the run; without --strict it is counted and dropped)"
    )]
    PathFailed {
        /// The step being computed.
        step: usize,
        /// Global path index.
        path: u64,
        /// What happened.
        kind: FailureKind,
    },
    /// The closed-loop sampler was given a model without a potential.
    #[error(
        "the closed-loop sampler needs a potential: without one each path's covariance only grows and the paths blow up"
    )]
    NoPotential,
    /// The guided weighted proposal was given a model without a potential.
    #[error(
        "the guided proposal needs a potential to guide by: without one the weighted distribution is the free process (use --proposal bootstrap)"
    )]
    NothingToGuide,
    /// The defensive mixture weight of the guided proposal is not in `[0, 1)`.
    #[error("--defensive {0}: the defensive mixture weight must be at least 0 and below 1")]
    DefensiveWeight(f64),
    /// The engine asked a sampler that does not temper for tempering moves.
    #[error("the {0} sampler does not temper its particles (--tempering)")]
    NotTempered(&'static str),
    /// Adaptive tempering was asked of a model without a potential.
    #[error(
        "--tempering needs a potential to temper: without one the weighted distribution is the free process"
    )]
    NothingToTemper,
    /// The tempering ESS fraction is not in `(0, 1)`.
    #[error("--tempering {0}: the ESS fraction must be above 0 and below 1")]
    TemperingFraction(f64),
    /// The tempering moves' window has no transition.
    #[error("--tempering-lag 0: the moves' window needs at least one transition")]
    TemperingLag,
}

/// `ln(eᵃ + eᵇ)`, exact for `−∞` arguments.
pub fn log_add_exp(a: f64, b: f64) -> f64 {
    if a == f64::NEG_INFINITY {
        return b;
    }
    if b == f64::NEG_INFINITY {
        return a;
    }
    let m = a.max(b);
    m + ((a - m).exp() + (b - m).exp()).ln()
}

/// `ln Σ exp(vᵢ)`, shifted by the maximum (`−∞` for an empty or all-`−∞` slice).
pub fn log_sum_exp(v: &[f64]) -> f64 {
    let m = v.iter().fold(f64::NEG_INFINITY, |a, b| a.max(*b));
    if m == f64::NEG_INFINITY {
        return m;
    }
    m + v.iter().map(|x| (x - m).exp()).sum::<f64>().ln()
}
