//! Finished per-step statistics.

use crate::StepStats;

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
    /// (Weighted) covariance, `m × m` row-major.
    pub cov: Option<Vec<f64>>,
    /// Live paths (positive weight).
    pub n_paths: u64,
    /// Failed paths (see the samplers).
    pub n_failed: u64,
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
    /// Closed-loop: its covariance (`p × p`).
    pub u_cov: Option<Vec<f64>>,
}

fn finite(v: Option<Vec<f64>>) -> Option<Vec<f64>> {
    v.filter(|v| v.iter().all(|x| x.is_finite()))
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
        let (u_mean, u_cov) = match &s.u {
            Some(u) if u.count() > 0 => (finite(Some(u.mean())), finite(u.covariance())),
            _ => (None, None),
        };
        StepSummary {
            step,
            t,
            mean: finite(mean),
            cov: finite(s.x.covariance()),
            n_paths,
            n_failed: s.n_failed,
            ess: if n_paths > 0 { s.x.ess() } else { 0.0 },
            resampled,
            log_z_step: log_z_step.filter(|v| v.is_finite()),
            log_z: log_z.filter(|v| v.is_finite()),
            u_mean,
            u_cov,
        }
    }
}
