//! One validation case: a scenario, a sampler, an ensemble size and a seed. Runs the
//! Monte Carlo (on the perturbed model, if asked), computes the reference of the
//! unperturbed model and turns each checked step into test statistics and closure
//! errors.

use crate::ValidateError;
use crate::linalg::{Whitening, mean_and_cov, vech};
use crate::perturb::Perturbation;
use crate::reference::{RefStep, inexact_reason, reference};
use crate::stats::{
    Closure, TestValue, closure_cov, closure_mean, componentwise_t, cov_lr, gaussian_cov_se,
    hotelling, mean_chi2, t_test,
};
use cito_engine::SamplerInfo;
use cito_engine::{EngineError, Progress, RunConfig, RunOutput, Silent, StepSummary};
use cito_model::{Model, ModelSpec, ModelVisitor, Scenario};
/// SplitMix64 (a bijection of `u64`), re-exported from its home in `cito-paths`.
pub use cito_paths::splitmix64;
use cito_stats::Resampler;

/// Default number of replicate ensembles of the weighted sampler.
pub const DEFAULT_REPLICATES: usize = 20;

/// Default family-wise error rate.
pub const DEFAULT_ALPHA: f64 = 0.01;

/// What to run.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseSpec {
    /// A label, e.g. `linear-target/weighted`.
    pub name: String,
    /// The sampler.
    pub sampler: &'static SamplerInfo,
    /// Paths per ensemble (per replicate for the weighted sampler).
    pub paths: u64,
    /// The seed (the weighted sampler's replicates derive theirs from it).
    pub seed: u64,
    /// Weighted: the number of replicate ensembles `R`.
    pub replicates: usize,
    /// Check every `every`-th step (and the last).
    pub every: usize,
    /// The Monte Carlo runs this scaled model against the unperturbed reference.
    pub perturb: Perturbation,
    /// Test (pass/fail) even where the reference is only approximate.
    pub expect_exact: bool,
    /// Closed-loop: paths drawn from `N(x̂₀, P₀)` (reference `C₀ = P₀`).
    pub closed_loop_drawn: bool,
    /// Closed-loop: per-path or shared covariance (the reference is the same).
    pub closed_loop_covariance: cito_engine::Covariance,
    /// Engine block size.
    pub block: usize,
    /// Weighted: resampling threshold.
    pub resample_threshold: f64,
    /// Weighted: resampling scheme.
    pub resampler: Resampler,
    /// Weighted: the proposal (the target and so the reference are the same).
    pub proposal: cito_engine::Proposal,
    /// Weighted, guided: the defensive mixture's weight (the target is the same).
    pub defensive: f64,
    /// Weighted, bootstrap: adaptive tempering (the target is the same).
    pub tempering: Option<cito_engine::Tempering>,
}

impl CaseSpec {
    /// A case with the defaults: `R = 20`, every step, no perturbation, the engine's
    /// block size and resampling settings.
    pub fn new(
        name: impl Into<String>,
        sampler: &'static SamplerInfo,
        paths: u64,
        seed: u64,
    ) -> Self {
        let d = RunConfig::new(sampler, paths, seed);
        CaseSpec {
            name: name.into(),
            sampler,
            paths,
            seed,
            replicates: DEFAULT_REPLICATES,
            every: 1,
            perturb: Perturbation::none(),
            expect_exact: false,
            closed_loop_drawn: false,
            closed_loop_covariance: d.closed_loop_covariance,
            block: d.block,
            resample_threshold: d.resample_threshold,
            resampler: d.resampler,
            proposal: d.proposal,
            defensive: d.defensive,
            tempering: d.tempering,
        }
    }

    /// The number of independent ensembles this case runs.
    pub fn ensembles(&self) -> usize {
        if self.sampler.interacting {
            self.replicates
        } else {
            1
        }
    }

    /// The engine configuration of ensemble `r`.
    pub fn run_config(&self, r: usize) -> RunConfig {
        let seed = if self.sampler.interacting {
            replicate_seed(self.seed, r)
        } else {
            self.seed
        };
        RunConfig {
            block: self.block,
            resample_threshold: self.resample_threshold,
            resampler: self.resampler,
            proposal: self.proposal,
            defensive: self.defensive,
            tempering: self.tempering,
            closed_loop_drawn: self.closed_loop_drawn,
            closed_loop_covariance: self.closed_loop_covariance,
            ..RunConfig::new(self.sampler, self.paths, seed)
        }
    }
}

/// The seed of replicate `r` of a weighted case with seed `seed`:
/// `splitmix64(seed ⊕ splitmix64(r))`. Both maps are bijections, so the `R` seeds of
/// one case are distinct, and each seeds the engine's own `(seed, path)` streams.
pub fn replicate_seed(seed: u64, r: usize) -> u64 {
    splitmix64(seed ^ splitmix64(r as u64))
}

/// The statistics a case reports. The code is the `statistic` column of the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Statistic {
    /// Independent paths: `N (m̂ − μ)ᵀ Σ⁻¹ (m̂ − μ)`, χ².
    MeanChi2,
    /// Independent paths: Bartlett-corrected LR statistic of the covariance, χ².
    CovLr,
    /// Closed-loop: the χ² statistic of the control input's mean.
    ControlMeanChi2,
    /// Weighted: Hotelling's T² (as F) of the replicate means.
    MeanHotelling,
    /// Weighted: Hotelling's T² (as F) of the replicate covariances.
    CovHotelling,
    /// Weighted: Student's t of the replicate `log Ẑ_k`.
    LogZT,
    /// Closure: `max_j |m̂_j − μ_j| / σ̂_j`.
    ClosureMean,
    /// Closure: `‖Σ − Ŝ‖_F / ‖Ŝ‖_F`.
    ClosureCov,
    /// Closure (weighted): `mean_r log Ẑ_k − log Z_k`.
    ClosureLogZ,
}

impl Statistic {
    /// All statistics, in code order.
    pub const ALL: [Statistic; 9] = [
        Statistic::MeanChi2,
        Statistic::CovLr,
        Statistic::ControlMeanChi2,
        Statistic::MeanHotelling,
        Statistic::CovHotelling,
        Statistic::LogZT,
        Statistic::ClosureMean,
        Statistic::ClosureCov,
        Statistic::ClosureLogZ,
    ];

    /// The report code (1..=9).
    pub fn code(self) -> u64 {
        Statistic::ALL
            .iter()
            .position(|s| *s == self)
            .expect("listed") as u64
            + 1
    }

    /// The printed name.
    pub fn name(self) -> &'static str {
        match self {
            Statistic::MeanChi2 => "mean-chi2",
            Statistic::CovLr => "cov-lr",
            Statistic::ControlMeanChi2 => "u-mean-chi2",
            Statistic::MeanHotelling => "mean-hotelling",
            Statistic::CovHotelling => "cov-hotelling",
            Statistic::LogZT => "logz-t",
            Statistic::ClosureMean => "closure-mean",
            Statistic::ClosureCov => "closure-cov",
            Statistic::ClosureLogZ => "closure-logz",
        }
    }

    /// Whether it is a hypothesis test (has a p-value) rather than a closure error.
    pub fn is_test(self) -> bool {
        !matches!(
            self,
            Statistic::ClosureMean | Statistic::ClosureCov | Statistic::ClosureLogZ
        )
    }
}

/// One statistic at one step.
#[derive(Debug, Clone, PartialEq)]
pub struct StatRecord {
    /// Which statistic.
    pub statistic: Statistic,
    /// `k`.
    pub step: usize,
    /// `t_k`.
    pub t: f64,
    /// The statistic's value.
    pub value: f64,
    /// Degrees of freedom (tests).
    pub df1: Option<f64>,
    /// Denominator degrees of freedom (F tests).
    pub df2: Option<f64>,
    /// Raw p-value (tests).
    pub p_raw: Option<f64>,
    /// Holm-adjusted p-value over the run's family (set by [`crate::finish`]).
    pub p_adjusted: Option<f64>,
    /// Monte Carlo standard error (closure errors).
    pub se: Option<f64>,
    /// Live paths at the step (summed over replicates).
    pub n_paths: u64,
    /// Effective sample size (mean over replicates).
    pub ess: f64,
}

/// The statistics of one case.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseResult {
    /// What was run.
    pub spec: CaseSpec,
    /// The scenario's name.
    pub scenario_name: String,
    /// `K`.
    pub steps: usize,
    /// Why the reference is only approximate (`None`: exact).
    pub inexact: Option<String>,
    /// Whether the tests count (exact, or `expect_exact`).
    pub tested: bool,
    /// Every statistic at every checked step.
    pub records: Vec<StatRecord>,
}

impl CaseResult {
    /// The smallest Holm-adjusted p-value of the case (`None` without tests).
    pub fn min_adjusted_p(&self) -> Option<f64> {
        self.records
            .iter()
            .filter_map(|r| r.p_adjusted)
            .fold(None, |a: Option<f64>, p| Some(a.map_or(p, |a| a.min(p))))
    }

    /// Whether a test of this case rejected at `alpha`.
    pub fn rejected(&self, alpha: f64) -> bool {
        self.tested && self.min_adjusted_p().is_some_and(|p| p <= alpha)
    }

    /// The number of tests.
    pub fn n_tests(&self) -> usize {
        self.records.iter().filter(|r| r.p_raw.is_some()).count()
    }
}

struct EngineVisitor<'a> {
    cfg: &'a RunConfig,
    progress: &'a dyn Progress,
}

impl ModelVisitor for EngineVisitor<'_> {
    type Output = Result<RunOutput, EngineError>;
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        cito_engine::run(model, self.cfg, self.progress)
    }
}

/// The steps checked with `every`: `k = 0, E, 2E, …` and `K`.
pub fn checked_steps(steps: usize, every: usize) -> impl Iterator<Item = usize> {
    let every = every.max(1);
    (0..=steps).filter(move |k| k % every == 0 || *k == steps)
}

fn check_spec(spec: &CaseSpec) -> Result<(), ValidateError> {
    let bad = |m: String| Err(ValidateError::Config(format!("case `{}`: {m}", spec.name)));
    if spec.paths < 2 {
        return bad(format!("--paths must be at least 2, found {}", spec.paths));
    }
    if spec.every == 0 {
        return bad("--every must be at least 1".into());
    }
    if spec.sampler.interacting && spec.replicates < 2 {
        return bad(format!(
            "--replicates must be at least 2, found {}",
            spec.replicates
        ));
    }
    Ok(())
}

/// Runs the Monte Carlo ensembles of a case on its (perturbed) model: one ensemble
/// for the free and closed-loop samplers, `R` replicates for the weighted one.
pub fn run_ensembles(
    scenario: &Scenario,
    spec: &CaseSpec,
    progress: &dyn Progress,
) -> Result<Vec<Vec<StepSummary>>, ValidateError> {
    check_spec(spec)?;
    let model = spec.perturb.apply(scenario)?;
    (0..spec.ensembles())
        .map(|r| {
            let cfg = spec.run_config(r);
            model
                .visit(EngineVisitor {
                    cfg: &cfg,
                    progress,
                })
                .map(|o| o.steps)
                .map_err(|source| ValidateError::Engine {
                    case: spec.name.clone(),
                    error: source,
                })
        })
        .collect()
}

/// Runs a case: reference, ensembles, statistics.
pub fn run_case(scenario: &Scenario, spec: &CaseSpec) -> Result<CaseResult, ValidateError> {
    run_case_with(scenario, spec, &Silent)
}

/// [`run_case`] with progress reporting.
pub fn run_case_with(
    scenario: &Scenario,
    spec: &CaseSpec,
    progress: &dyn Progress,
) -> Result<CaseResult, ValidateError> {
    check_spec(spec)?;
    let refs = reference(scenario, spec.sampler, spec.closed_loop_drawn)?;
    let runs = run_ensembles(scenario, spec, progress)?;
    Ok(evaluate(scenario, spec, &refs, &runs))
}

/// Runs a case on any model (a user's own [`Model`] implementation): the reference
/// from [`crate::reference_of`], exactness from [`crate::inexact_reason_of`], the
/// ensembles through the engine. The model is run as given: `spec.perturb` must be
/// the identity (perturbations rebuild built-in scenarios).
pub fn run_case_of<M: Model>(
    model: &M,
    name: &str,
    spec: &CaseSpec,
    progress: &dyn Progress,
) -> Result<CaseResult, ValidateError> {
    check_spec(spec)?;
    if spec.perturb != Perturbation::none() {
        return Err(ValidateError::Config(format!(
            "case `{}`: perturbations apply to scenarios; build the perturbed model yourself",
            spec.name
        )));
    }
    let refs =
        crate::reference_of(model, spec.sampler, spec.closed_loop_drawn).map_err(|error| {
            ValidateError::Moments {
                scenario: name.to_string(),
                error,
            }
        })?;
    let runs = (0..spec.ensembles())
        .map(|r| {
            cito_engine::run(model, &spec.run_config(r), progress)
                .map(|o| o.steps)
                .map_err(|error| ValidateError::Engine {
                    case: spec.name.clone(),
                    error,
                })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let inexact = crate::inexact_reason_of(model, spec.sampler, "user");
    Ok(evaluate_with(
        name,
        model.spec(),
        inexact,
        spec,
        &refs,
        &runs,
    ))
}

fn record(
    statistic: Statistic,
    s: &StepSummary,
    t: TestValue,
    n_paths: u64,
    ess: f64,
) -> StatRecord {
    StatRecord {
        statistic,
        step: s.step,
        t: s.t,
        value: t.value,
        df1: Some(t.df1),
        df2: t.df2,
        p_raw: Some(t.p),
        p_adjusted: None,
        se: None,
        n_paths,
        ess,
    }
}

fn closure_record(
    statistic: Statistic,
    s: &StepSummary,
    c: Closure,
    n_paths: u64,
    ess: f64,
) -> StatRecord {
    StatRecord {
        statistic,
        step: s.step,
        t: s.t,
        value: c.value,
        df1: None,
        df2: None,
        p_raw: None,
        p_adjusted: None,
        se: c.se,
        n_paths,
        ess,
    }
}

/// Turns the ensembles of a case into statistics (the adjusted p-values are set
/// later, over the whole family, by [`crate::finish`]).
pub fn evaluate(
    scenario: &Scenario,
    spec: &CaseSpec,
    refs: &[RefStep],
    runs: &[Vec<StepSummary>],
) -> CaseResult {
    let inexact = inexact_reason(scenario, spec.sampler);
    evaluate_with(&scenario.name, &scenario.spec, inexact, spec, refs, runs)
}

/// [`evaluate`] for any model: its name, its spec and why its reference is inexact
/// (`None`: exact; see [`crate::inexact_reason_of`]).
pub fn evaluate_with(
    name: &str,
    model_spec: &ModelSpec,
    inexact: Option<String>,
    spec: &CaseSpec,
    refs: &[RefStep],
    runs: &[Vec<StepSummary>],
) -> CaseResult {
    let tested = inexact.is_none() || spec.expect_exact;
    let steps = model_spec.steps;
    let m = model_spec.dim();
    let mut records = Vec::new();
    for k in checked_steps(steps, spec.every) {
        let r = &refs[k];
        if spec.sampler.interacting {
            weighted_step(k, m, r, runs, tested, &mut records);
        } else {
            independent_step(&runs[0][k], m, r, spec.sampler, tested, &mut records);
        }
    }
    CaseResult {
        spec: spec.clone(),
        scenario_name: name.to_string(),
        steps,
        inexact,
        tested,
        records,
    }
}

fn independent_step(
    s: &StepSummary,
    m: usize,
    r: &RefStep,
    sampler: &'static SamplerInfo,
    tested: bool,
    out: &mut Vec<StatRecord>,
) {
    let (Some(mean), Some(cov)) = (&s.mean, &s.cov) else {
        return;
    };
    let n = s.n_paths as f64;
    let (np, ess) = (s.n_paths, s.ess);
    if tested {
        if let Some(t) = mean_chi2(n, mean, &r.mean, &r.cov) {
            out.push(record(Statistic::MeanChi2, s, t, np, ess));
        }
        if let Some(t) = cov_lr(n, cov, &r.cov, m) {
            out.push(record(Statistic::CovLr, s, t, np, ess));
        }
        if sampler.control
            && let (Some(um), Some(rum), Some(ruc)) = (&s.u_mean, &r.u_mean, &r.u_cov)
            && let Some(t) = mean_chi2(n, um, rum, ruc)
        {
            out.push(record(Statistic::ControlMeanChi2, s, t, np, ess));
        }
    }
    let sd: Vec<f64> = (0..m).map(|j| cov[j * m + j].max(0.0).sqrt()).collect();
    let se: Vec<f64> = sd.iter().map(|v| v / n.sqrt()).collect();
    if let Some(c) = closure_mean(mean, &r.mean, &sd, &se) {
        out.push(closure_record(Statistic::ClosureMean, s, c, np, ess));
    }
    if let Some((value, grad)) = closure_cov(cov, &r.cov) {
        let se = gaussian_cov_se(&grad, cov, m, n);
        out.push(closure_record(
            Statistic::ClosureCov,
            s,
            Closure { value, se },
            np,
            ess,
        ));
    }
}

fn sd_over(xs: &[f64]) -> Option<f64> {
    let r = xs.len() as f64;
    if r < 2.0 {
        return None;
    }
    let mean = xs.iter().sum::<f64>() / r;
    let v = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (r - 1.0);
    v.is_finite().then(|| v.sqrt())
}

fn weighted_step(
    k: usize,
    m: usize,
    r: &RefStep,
    runs: &[Vec<StepSummary>],
    tested: bool,
    out: &mut Vec<StatRecord>,
) {
    let reps: Vec<&StepSummary> = runs.iter().map(|run| &run[k]).collect();
    let means: Option<Vec<&Vec<f64>>> = reps.iter().map(|s| s.mean.as_ref()).collect();
    let covs: Option<Vec<&Vec<f64>>> = reps.iter().map(|s| s.cov.as_ref()).collect();
    let (Some(means), Some(covs)) = (means, covs) else {
        return;
    };
    let s0 = reps[0];
    let rr = reps.len();
    let np: u64 = reps.iter().map(|s| s.n_paths).sum();
    let ess = reps.iter().map(|s| s.ess).sum::<f64>() / rr as f64;
    let log_z: Option<Vec<f64>> = reps.iter().map(|s| s.log_z_step).collect();
    if tested && let Some(w) = Whitening::new(&r.cov, m).filter(Whitening::full_rank) {
        let xm: Vec<Vec<f64>> = means
            .iter()
            .map(|mu| {
                let d: Vec<f64> = mu.iter().zip(&r.mean).map(|(a, b)| a - b).collect();
                w.apply(&d)
            })
            .collect();
        let xc: Vec<Vec<f64>> = covs
            .iter()
            .map(|c| {
                let mut b = w.congruence(c);
                for i in 0..m {
                    b[i * m + i] -= 1.0;
                }
                vech(&b, m)
            })
            .collect();
        let replicate_test = |xs: &[Vec<f64>]| hotelling(xs).or_else(|| componentwise_t(xs));
        if let Some(t) = replicate_test(&xm) {
            out.push(record(Statistic::MeanHotelling, s0, t, np, ess));
        }
        if let Some(t) = replicate_test(&xc) {
            out.push(record(Statistic::CovHotelling, s0, t, np, ess));
        }
        if let (Some(lz), Some(rz)) = (&log_z, r.log_z_step) {
            let d: Vec<f64> = lz.iter().map(|z| z - rz).collect();
            if let Some(t) = t_test(&d) {
                out.push(record(Statistic::LogZT, s0, t, np, ess));
            }
        }
    }
    // Closure errors of the pooled ensemble, standard errors from the replicates.
    let mv: Vec<Vec<f64>> = means.iter().map(|v| v.to_vec()).collect();
    let (mean_bar, _) = mean_and_cov(&mv);
    let mut cov_bar = vec![0.0; m * m];
    for c in &covs {
        for (a, b) in cov_bar.iter_mut().zip(c.iter()) {
            *a += b / rr as f64;
        }
    }
    let sd: Vec<f64> = (0..m).map(|j| cov_bar[j * m + j].max(0.0).sqrt()).collect();
    let se: Vec<f64> = (0..m)
        .map(|j| {
            let col: Vec<f64> = mv.iter().map(|v| v[j]).collect();
            sd_over(&col).map_or(f64::NAN, |s| s / (rr as f64).sqrt())
        })
        .collect();
    if let Some(c) = closure_mean(&mean_bar, &r.mean, &sd, &se) {
        out.push(closure_record(Statistic::ClosureMean, s0, c, np, ess));
    }
    if let Some((value, grad)) = closure_cov(&cov_bar, &r.cov) {
        let lin: Vec<f64> = covs
            .iter()
            .map(|c| grad.iter().zip(c.iter()).map(|(g, v)| g * v).sum())
            .collect();
        let se = sd_over(&lin).map(|s| s / (rr as f64).sqrt());
        out.push(closure_record(
            Statistic::ClosureCov,
            s0,
            Closure { value, se },
            np,
            ess,
        ));
    }
    if let (Some(lz), Some(rz)) = (&log_z, r.log_z_step) {
        let mean = lz.iter().sum::<f64>() / rr as f64;
        let c = Closure {
            value: mean - rz,
            se: sd_over(lz).map(|s| s / (rr as f64).sqrt()),
        };
        out.push(closure_record(Statistic::ClosureLogZ, s0, c, np, ess));
    }
}
