//! Finished per-step statistics.

use crate::StepStats;
use cito_stats::{StatsLevel, WeightedMoments};

/// The ensemble statistics of one step, ready to be written. Every value that could
/// not be estimated (no live path, fewer than two, `ESS ≤ 1`) is `None`, never NaN.
#[derive(Debug, Clone, PartialEq)]
pub struct StepSummary {
    /// `k`.
    pub step: usize,
    /// `t_k`.
    pub t: f64,
    /// (Weighted) mean of the live paths.
    pub mean: Option<Vec<f64>>,
    /// (Weighted) covariance, `m × m` row-major (`None` unless the run kept full
    /// statistics, `RunConfig::stats`).
    pub cov: Option<Vec<f64>>,
    /// The variances (the covariance's diagonal): at level full `cov`'s diagonal
    /// (`None` exactly when `cov` is), at level diag the variances kept, at level mean
    /// `None`.
    pub var: Option<Vec<f64>>,
    /// Live paths (positive weight).
    pub n_paths: u64,
    /// Failed paths (see the samplers).
    pub n_failed: u64,
    /// Weighted with the guided proposal: particles that took the bootstrap move at
    /// this step (their update failed); 0 otherwise.
    pub n_fallback: u64,
    /// Kish effective sample size.
    pub ess: f64,
    /// Weighted: whether the particles were resampled after this step's statistics.
    pub resampled: Option<bool>,
    /// Weighted: `log Ẑ_k`.
    pub log_z_step: Option<f64>,
    /// Weighted: `Σ_{j ≤ k} log Ẑ_j`.
    pub log_z: Option<f64>,
    /// Closed-loop: mean of the control input of the step into `k`.
    pub u_mean: Option<Vec<f64>>,
    /// Closed-loop: its covariance (`p × p`; `None` unless the run kept full control
    /// statistics, `RunConfig::control_stats`).
    pub u_cov: Option<Vec<f64>>,
    /// Closed-loop: its variances, as [`var`](Self::var) is to `cov`.
    pub u_var: Option<Vec<f64>>,
    /// Weighted with `--tempering`: how the step was tempered (`None` otherwise).
    pub tempering: Option<TemperingStep>,
}

/// How one step of a tempered run went (`cito run --tempering`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TemperingStep {
    /// The increments `Δλ` the step's factor was split into (1: at once).
    pub increments: u64,
    /// Accepted moves over proposed moves of the step's sweeps (`None` without a
    /// move: a step of one increment).
    pub acceptance: Option<f64>,
    /// The fewest distinct ancestors of the step's resamplings between increments
    /// (`None` without one).
    pub distinct: Option<u64>,
}

fn finite(v: Option<Vec<f64>>) -> Option<Vec<f64>> {
    v.filter(|v| v.iter().all(|x| x.is_finite()))
}

/// The finite covariance (full level) and the finite variances (full and diag levels)
/// of `w`.
fn second_moments(w: &WeightedMoments) -> (Option<Vec<f64>>, Option<Vec<f64>>) {
    match w.level() {
        StatsLevel::Full => {
            let cov = finite(w.covariance());
            let m = w.dim();
            let var = cov.as_ref().map(|c| (0..m).map(|i| c[i * m + i]).collect());
            (cov, var)
        }
        StatsLevel::Diag => (None, finite(w.variance())),
        StatsLevel::Mean => (None, None),
    }
}

impl StepSummary {
    /// Summarises merged statistics.
    pub fn from_stats(
        step: usize,
        t: f64,
        s: &StepStats,
        resampled: Option<bool>,
        log_z_step: Option<f64>,
        log_z: Option<f64>,
    ) -> Self {
        let n_paths = s.x.count();
        let mean = (n_paths > 0).then(|| s.x.mean());
        let (u_mean, (u_cov, u_var)) = match &s.u {
            Some(u) if u.count() > 0 => (finite(Some(u.mean())), second_moments(u)),
            _ => (None, (None, None)),
        };
        let (cov, var) = second_moments(&s.x);
        StepSummary {
            step,
            t,
            mean: finite(mean),
            cov,
            var,
            n_paths,
            n_failed: s.n_failed,
            n_fallback: s.n_fallback,
            ess: if n_paths > 0 { s.x.ess() } else { 0.0 },
            resampled,
            log_z_step: log_z_step.filter(|v| v.is_finite()),
            log_z: log_z.filter(|v| v.is_finite()),
            u_mean,
            u_cov,
            u_var,
            tempering: None,
        }
    }
}
