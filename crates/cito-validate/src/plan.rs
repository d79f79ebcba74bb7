//! How many paths a validation needs (`cito plan`).
//!
//! * **Half-width.** A confidence interval of half-width `H σ` on every checked mean
//!   coordinate, simultaneously at confidence `1 − α` (Bonferroni over the `M_μ`
//!   coordinates × steps): independent paths need `N = ⌈(z_{α/(2M_μ)} / H)²⌉`; the
//!   weighted sampler's replicate interval `t_{R−1} s/√R` with `s² = κ σ²/N` needs
//!   `N = ⌈κ t² / (R H²)⌉` paths per replicate, where `κ` is the variance inflation of
//!   the weighted mean (1 for independent paths), measured by a pilot run.
//! * **Detection.** The Monte Carlo follows a perturbed model (`q=1.02`, …); the
//!   reference moments of both models give, per step, the noncentrality per path of
//!   each statistic (mean: `δᵀ Σ⁻¹ δ`; covariance: `tr(Σ⁻¹Σ') − ln|Σ⁻¹Σ'| − m` for the
//!   LR test, `‖W Σ' Wᵀ − I‖²_F / 2` for the replicate Hotelling test; the weighted
//!   ones scaled by `R/κ`). A run rejects when any test exceeds its Holm threshold,
//!   which is at least the Bonferroni threshold `α/M` (`M` the number of tests of the
//!   run): the power of the run is at least that of its best single test, and the
//!   planned `N` is the smallest with `P(noncentral χ² or F > critical) ≥ power` at
//!   the best step of some statistic. The other statistics and steps only add power,
//!   so the figure is sufficient (conservative). The noncentral approximations take
//!   `Σ' ≈ Σ` (small perturbations).

use crate::ValidateError;
use crate::case::{CaseSpec, Statistic, checked_steps, run_ensembles};
use crate::dist::{
    chi2_upper_quantile, f_upper_quantile, ncf_sf, ncx2_sf, normal_upper_quantile,
    t_two_sided_quantile,
};
use crate::linalg::{Whitening, sym_eigen};
use crate::perturb::Perturbation;
use crate::reference::{RefStep, reference};
use cito_engine::SamplerInfo;
use cito_engine::{Progress, Silent};
use cito_model::Scenario;

/// The variance inflation `κ = N Var(m̂) / σ²` of the weighted sampler's mean.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kappa {
    /// Measured from the spread of the pilot's replicate means (average over the
    /// checked steps and coordinates).
    pub replicate: f64,
    /// `N / min_k ESS_k`: the part the effective sample size accounts for.
    pub ess: f64,
}

impl Kappa {
    /// The value used: the larger of the two.
    pub fn used(&self) -> f64 {
        self.replicate.max(self.ess)
    }
}

/// Runs the pilot: `spec.replicates` weighted ensembles of `spec.paths` paths.
pub fn pilot_kappa(scenario: &Scenario, spec: &CaseSpec) -> Result<Kappa, ValidateError> {
    pilot_kappa_with(scenario, spec, &Silent)
}

/// [`pilot_kappa`], reporting the pilot's path-steps to `progress`.
pub fn pilot_kappa_with(
    scenario: &Scenario,
    spec: &CaseSpec,
    progress: &dyn Progress,
) -> Result<Kappa, ValidateError> {
    let runs = run_ensembles(scenario, spec, progress)?;
    let n = spec.paths as f64;
    let m = scenario.spec.dim();
    let (mut sum, mut count) = (0.0, 0usize);
    let mut min_ess = f64::INFINITY;
    for k in checked_steps(scenario.spec.steps, spec.every) {
        let means: Option<Vec<&Vec<f64>>> = runs.iter().map(|r| r[k].mean.as_ref()).collect();
        let covs: Option<Vec<&Vec<f64>>> = runs.iter().map(|r| r[k].cov.as_ref()).collect();
        let (Some(means), Some(covs)) = (means, covs) else {
            continue;
        };
        let ess = runs.iter().map(|r| r[k].ess).sum::<f64>() / runs.len() as f64;
        min_ess = min_ess.min(ess);
        let rr = means.len() as f64;
        for j in 0..m {
            let var_pop = covs.iter().map(|c| c[j * m + j]).sum::<f64>() / rr;
            let mu = means.iter().map(|v| v[j]).sum::<f64>() / rr;
            let var_mean = means.iter().map(|v| (v[j] - mu).powi(2)).sum::<f64>() / (rr - 1.0);
            if var_pop > 0.0 && var_mean.is_finite() {
                sum += n * var_mean / var_pop;
                count += 1;
            }
        }
    }
    if count == 0 || !min_ess.is_finite() || min_ess <= 0.0 {
        return Err(ValidateError::Config(
            "the pilot run gave no usable step (no live particles?)".into(),
        ));
    }
    Ok(Kappa {
        replicate: sum / count as f64,
        ess: n / min_ess,
    })
}

/// The number of checked mean coordinates with a non-degenerate reference variance.
pub fn count_means(refs: &[RefStep], steps: usize, every: usize) -> usize {
    let mut n = 0;
    for k in checked_steps(steps, every) {
        let r = &refs[k];
        let m = r.mean.len();
        n += (0..m).filter(|&j| r.cov[j * m + j] > 0.0).count();
    }
    n
}

/// Paths for a simultaneous half-width `h σ` (independent paths).
pub fn half_width_independent(n_means: usize, h: f64, alpha: f64) -> (u64, f64) {
    let z = normal_upper_quantile(alpha / (2.0 * n_means.max(1) as f64));
    (((z / h) * (z / h)).ceil() as u64, z)
}

/// Paths per replicate for a simultaneous half-width `h σ` (weighted, `R` replicates,
/// inflation `kappa`).
pub fn half_width_weighted(
    n_means: usize,
    h: f64,
    alpha: f64,
    replicates: usize,
    kappa: f64,
) -> (u64, f64) {
    let t = t_two_sided_quantile(alpha / n_means.max(1) as f64, replicates as f64 - 1.0);
    (
        (kappa * t * t / (replicates as f64 * h * h)).ceil() as u64,
        t,
    )
}

/// The plan of one statistic.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectRow {
    /// Which statistic.
    pub statistic: Statistic,
    /// The step with the largest noncentrality.
    pub step: usize,
    /// Noncentrality per path (weighted: per path of one replicate, already × R/κ).
    pub per_path: f64,
    /// The critical value at the Bonferroni level `α/M`.
    pub critical: f64,
    /// Paths needed for the power, `None` when the statistic does not see the
    /// perturbation (noncentrality 0) or needs more than 10¹³.
    pub paths: Option<u64>,
}

/// The detection plan.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectPlan {
    /// Number of tests of the run (the Bonferroni divisor).
    pub n_tests: usize,
    /// Per statistic.
    pub rows: Vec<DetectRow>,
    /// The `N` at which `1 − Π_i (1 − power_i) ≥ power` over all tests: what the run
    /// would need if its tests were independent. The tests of neighbouring steps are
    /// positively correlated, so the truth lies between this and [`DetectPlan::paths`].
    pub paths_independent: Option<u64>,
}

impl DetectPlan {
    /// The smallest `N` over the statistics.
    pub fn paths(&self) -> Option<u64> {
        self.rows.iter().filter_map(|r| r.paths).min()
    }
}

fn mean_noncentrality(delta: &[f64], sigma: &[f64]) -> Option<(f64, usize)> {
    let w = Whitening::new(sigma, delta.len())?;
    if w.rank() == 0 {
        return None;
    }
    let z = w.apply(delta);
    Some((z.iter().map(|v| v * v).sum(), w.rank()))
}

/// `(tr B − ln|B| − m, ‖B − I‖²_F / 2)` of `B = W Σ' Wᵀ`.
fn cov_divergences(sigma0: &[f64], sigma1: &[f64], m: usize) -> Option<(f64, f64)> {
    let w = Whitening::new(sigma0, m).filter(Whitening::full_rank)?;
    let b = w.congruence(sigma1);
    let (e, _) = sym_eigen(&b, m)?;
    if e.iter().any(|&v| v <= 0.0) {
        return None;
    }
    let lr = e.iter().map(|&v| v - v.ln() - 1.0).sum();
    let fro = e.iter().map(|&v| (v - 1.0) * (v - 1.0)).sum::<f64>() / 2.0;
    Some((lr, fro))
}

/// The smallest `N ≥ 2` with `power(N) ≥ target`, `power` increasing in `N`.
fn smallest_n(target: f64, power: impl Fn(f64) -> f64) -> Option<u64> {
    const CAP: u64 = 10_000_000_000_000;
    if power(2.0) >= target {
        return Some(2);
    }
    let (mut lo, mut hi) = (2u64, 4u64);
    while power(hi as f64) < target {
        lo = hi;
        hi = hi.checked_mul(2)?;
        if hi > CAP {
            return None;
        }
    }
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if power(mid as f64) >= target {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Some(hi)
}

/// Plans the detection of `perturb` with probability `power` at family-wise level
/// `alpha`. `kappa` is the weighted sampler's variance inflation (ignored otherwise).
pub fn detect(
    scenario: &Scenario,
    sampler: &'static SamplerInfo,
    closed_loop_drawn: bool,
    perturb: &Perturbation,
    power: f64,
    alpha: f64,
    every: usize,
    replicates: usize,
    kappa: f64,
) -> Result<DetectPlan, ValidateError> {
    let r0 = reference(scenario, sampler, closed_loop_drawn)?;
    let r1 = reference(&perturb.apply(scenario)?, sampler, closed_loop_drawn)?;
    let m = scenario.spec.dim();
    let steps = scenario.spec.steps;
    let weighted = sampler.interacting;
    let rf = replicates as f64;
    // Per statistic: (max per-path noncentrality, its step, df1, df2).
    let mut best: Vec<(Statistic, f64, usize, f64, Option<f64>)> = Vec::new();
    // Every modelled test: (statistic, noncentrality per path).
    let mut all: Vec<(Statistic, f64)> = Vec::new();
    let mut note = |stat: Statistic, l: f64, k: usize, df1: f64, df2: Option<f64>| {
        all.push((stat, l));
        match best.iter_mut().find(|b| b.0 == stat) {
            Some(b) if l > b.1 => *b = (stat, l, k, df1, df2),
            Some(_) => {}
            None => best.push((stat, l, k, df1, df2)),
        }
    };
    let mut n_tests = 0usize;
    let dcov = (m * (m + 1) / 2) as f64;
    for k in checked_steps(steps, every) {
        let (a, b) = (&r0[k], &r1[k]);
        let delta: Vec<f64> = b.mean.iter().zip(&a.mean).map(|(x, y)| x - y).collect();
        let mean_nc = mean_noncentrality(&delta, &a.cov);
        let cov_nc = cov_divergences(&a.cov, &b.cov, m);
        if weighted {
            if let Some((l, _)) = mean_nc {
                n_tests += 1;
                if replicates > m {
                    note(
                        Statistic::MeanHotelling,
                        rf * l / kappa,
                        k,
                        m as f64,
                        Some(rf - m as f64),
                    );
                }
            }
            if let Some((_, fro)) = cov_nc {
                n_tests += 1;
                if rf > dcov {
                    note(
                        Statistic::CovHotelling,
                        rf * fro / kappa,
                        k,
                        dcov,
                        Some(rf - dcov),
                    );
                }
            }
            if a.log_z_step.is_some() {
                n_tests += 1;
            }
        } else {
            if let Some((l, r)) = mean_nc {
                n_tests += 1;
                note(Statistic::MeanChi2, l, k, r as f64, None);
            }
            if let Some((lr, _)) = cov_nc {
                n_tests += 1;
                note(Statistic::CovLr, lr, k, dcov, None);
            }
            if sampler.control
                && let (Some(um0), Some(uc0), Some(um1)) = (&a.u_mean, &a.u_cov, &b.u_mean)
            {
                let du: Vec<f64> = um1.iter().zip(um0).map(|(x, y)| x - y).collect();
                if let Some((l, r)) = mean_noncentrality(&du, uc0) {
                    n_tests += 1;
                    note(Statistic::ControlMeanChi2, l, k, r as f64, None);
                }
            }
        }
    }
    let level = alpha / n_tests.max(1) as f64;
    let critical_of = |df1: f64, df2: Option<f64>| match df2 {
        None => chi2_upper_quantile(level, df1),
        Some(d2) => f_upper_quantile(level, df1, d2),
    };
    let power_of = |critical: f64, df1: f64, df2: Option<f64>, lam: f64| match df2 {
        None => ncx2_sf(critical, df1, lam),
        Some(d2) => ncf_sf(critical, df1, d2, lam),
    };
    // The independent-tests approximation, over the tests within a factor 20 of their
    // statistic's best noncentrality (the others add no visible power).
    let strong: Vec<(f64, f64, Option<f64>, f64)> = best
        .iter()
        .flat_map(|&(stat, lmax, _, df1, df2)| {
            let c = critical_of(df1, df2);
            all.iter()
                .filter(move |(s, l)| *s == stat && *l > 0.0 && *l >= lmax / 20.0)
                .map(move |&(_, l)| (c, df1, df2, l))
        })
        .collect();
    let paths_independent = if strong.is_empty() {
        None
    } else {
        smallest_n(power, |n| {
            let log_miss: f64 = strong
                .iter()
                .map(|&(c, d1, d2, l)| (1.0 - power_of(c, d1, d2, n * l)).max(0.0).ln())
                .sum();
            1.0 - log_miss.exp()
        })
    };
    let rows = best
        .into_iter()
        .map(|(stat, l, k, df1, df2)| {
            let critical = match df2 {
                None => chi2_upper_quantile(level, df1),
                Some(d2) => f_upper_quantile(level, df1, d2),
            };
            let paths = if l > 0.0 && l.is_finite() {
                smallest_n(power, |n| {
                    let lam = n * l;
                    match df2 {
                        None => ncx2_sf(critical, df1, lam),
                        Some(d2) => ncf_sf(critical, df1, d2, lam),
                    }
                })
            } else {
                None
            };
            DetectRow {
                statistic: stat,
                step: k,
                per_path: l,
                critical,
                paths,
            }
        })
        .collect();
    Ok(DetectPlan {
        n_tests,
        rows,
        paths_independent,
    })
}
