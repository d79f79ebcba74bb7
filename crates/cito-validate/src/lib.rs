//! # cito-validate
//!
//! Calibrated statistical tests of a Monte Carlo ensemble against the Gaussian
//! difference equations (MODEL.md §5), and the closure error where the equations are
//! only approximate.
//!
//! * **Independent paths** (free, closed-loop), per checked step: the mean by
//!   `N (m̂ − μ)ᵀ Σ⁻¹ (m̂ − μ) ~ χ²_m`, the covariance by the Bartlett-corrected
//!   likelihood-ratio statistic `ρ n [tr(Σ₀⁻¹S) − ln|Σ₀⁻¹S| − m] ~ χ²_{m(m+1)/2}`
//!   (`n = N − 1`), and for the closed-loop sampler the control input's mean by the
//!   same χ² statistic ([`stats`]).
//! * **Weighted particles** are not independent after resampling: `R` replicate
//!   ensembles (seeds [`replicate_seed`]) give `R` independent estimates per step, and
//!   Hotelling's `T²` (means, covariances) and Student's `t` (`log Ẑ_k`) test their
//!   average against the reference. The naive statistic `ESS (m̂ − μ)ᵀ Σ⁻¹ (m̂ − μ)`
//!   assumes the particles are independent draws; after resampling they share
//!   ancestors, so the variance of `m̂` exceeds `Σ/ESS` and the naive test rejects a
//!   correct model far more often than `α` (shown in `tests/weighted_naive.rs`).
//! * **Family-wise error**: every test of every tested case of a run forms one family;
//!   Holm's step-down adjustment ([`holm()`]) keeps the probability of any false
//!   rejection at most `α` under any dependence between steps ([`finish`]).
//! * **Closure error** (non-exact scenarios): per step the standardised mean
//!   difference `max_j |m̂_j − μ_j| / σ̂_j`, the relative covariance error
//!   `‖Σ − Ŝ‖_F / ‖Ŝ‖_F` and (weighted) `log Ẑ_k − log Z_k`, with Monte Carlo standard
//!   errors; no verdict unless the case asks for `expect_exact`.
//! * **Perturbations** ([`Perturbation`]) run a scaled model against the unperturbed
//!   reference, to measure power; [`plan`] sizes a run.
//! * **Agreement of runs** ([`agreement`], `cito compare`): independent runs checked
//!   against each other, with no reference: two runs by their own standard errors,
//!   `R` runs of one setting by their spread against those errors, two sets of runs
//!   by Welch's `t` with replicate-based errors.
#![warn(missing_docs)]

pub mod agreement;
pub mod case;
pub mod dist;
pub mod family;
pub mod holm;
pub mod linalg;
pub mod perturb;
pub mod plan;
pub mod reference;
pub mod stats;
pub mod suite;

pub use case::{
    CaseResult, CaseSpec, DEFAULT_ALPHA, DEFAULT_REPLICATES, StatRecord, Statistic, checked_steps,
    evaluate, evaluate_with, replicate_seed, run_case, run_case_of, run_case_with, run_ensembles,
};
pub use family::{StatSummary, ValidationRun, Verdict, finish, summarize};
pub use holm::holm;
pub use perturb::{Knob, Perturbation};
pub use reference::{RefStep, inexact_reason, inexact_reason_of, reference, reference_of};
pub use suite::{Suite, SuiteCase};

use std::path::PathBuf;

/// Why a validation could not run (as opposed to a validation that failed).
#[derive(Debug, thiserror::Error)]
pub enum ValidateError {
    /// The Monte Carlo run failed.
    #[error("case `{case}`: the Monte Carlo run failed: {error}")]
    Engine {
        /// The case.
        case: String,
        /// The engine's error.
        error: cito_engine::EngineError,
    },
    /// The reference moments could not be computed.
    #[error("scenario `{scenario}`: the reference moments failed: {error}")]
    Moments {
        /// The scenario.
        scenario: String,
        /// The moment equations' error.
        error: cito_moments::MomentError,
    },
    /// A suite file is unreadable or invalid.
    #[error("{}: {message}", file.display())]
    Suite {
        /// The suite file.
        file: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A perturbation does not apply to the scenario.
    #[error("{0}")]
    Perturb(String),
    /// An argument is out of range.
    #[error("{0}")]
    Config(String),
}

/// The observed rejection rate of a calibration and its Clopper–Pearson interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    /// Runs that rejected.
    pub rejections: u64,
    /// Runs.
    pub runs: u64,
    /// The interval's confidence (0.99).
    pub confidence: f64,
    /// Lower end.
    pub lower: f64,
    /// Upper end.
    pub upper: f64,
}

impl Calibration {
    /// The interval of `rejections` out of `runs` at `confidence`.
    pub fn new(rejections: u64, runs: u64, confidence: f64) -> Self {
        let (lower, upper) = dist::clopper_pearson(rejections, runs, confidence);
        Calibration {
            rejections,
            runs,
            confidence,
            lower,
            upper,
        }
    }

    /// The observed rate.
    pub fn rate(&self) -> f64 {
        self.rejections as f64 / self.runs as f64
    }

    /// Whether the interval contains `alpha`.
    pub fn contains(&self, alpha: f64) -> bool {
        self.lower <= alpha && alpha <= self.upper
    }
}
