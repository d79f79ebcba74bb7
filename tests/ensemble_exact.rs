//! Quick exact-case checks of the three samplers against the difference equations
//! (the full calibrated suite is `cito validate`). Each test states α, N and seed;
//! each has a twin on a deliberately wrong model that must be rejected.

mod common;
use cito::engine::{RunConfig, RunOutput, Silent};
use cito::model::{Model, ModelVisitor, Scenario};
use cito::moments::{StepMoments, UpdateForm, trajectory};
use cito_engine::SamplerInfo;
use cito_engine::registry::{CLOSED_LOOP, FREE, WEIGHTED};
use statrs::distribution::{ContinuousCDF, Normal, StudentsT};

struct Both(RunConfig);
impl ModelVisitor for Both {
    type Output = (RunOutput, Vec<StepMoments>);
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        let run = cito::engine::run(model, &self.0, &Silent).unwrap();
        (
            run,
            trajectory(model, UpdateForm::CounterTerm, false).unwrap(),
        )
    }
}

struct Reference;
impl ModelVisitor for Reference {
    type Output = Vec<StepMoments>;
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        trajectory(model, UpdateForm::CounterTerm, false).unwrap()
    }
}

/// The scenario text with `from` replaced by `to` (a deliberately wrong model).
fn perturbed(name: &str, steps: usize, from: &str, to: &str) -> Scenario {
    let text = std::fs::read_to_string(common::scenario_path(name)).unwrap();
    assert!(text.contains(from), "{from} not in {name}");
    let text = text.replace(from, to);
    Scenario::from_toml(
        &text,
        &common::scenario_path(name),
        &cito::model::LoadOptions {
            steps: Some(steps),
            observations: None,
            ..Default::default()
        },
    )
    .unwrap()
}

/// The reference moments of step k for a sampler: the state moments (free: the
/// prediction; weighted: the update) or the closed-loop ones.
fn reference(r: &StepMoments, sampler: &'static SamplerInfo) -> (Vec<f64>, Vec<f64>) {
    let to_vec = |c: &faer::Mat<f64>| {
        (0..2)
            .flat_map(|i| (0..2).map(move |j| (i, j)))
            .map(|(i, j)| c[(i, j)])
            .collect()
    };
    if sampler.reference == cito_engine::Reference::ClosedLoop {
        let c = r.closed_loop.as_ref().unwrap();
        (c.mean.clone(), to_vec(&c.cov))
    } else {
        (r.state.mean.clone(), to_vec(&r.state.cov))
    }
}

/// Largest |z| over the checked steps of the iid z statistics of the means,
/// variances and covariance of a 2-D ensemble of `n` independent paths.
fn worst_iid_z(
    run: &RunOutput,
    refs: &[StepMoments],
    sampler: &'static SamplerInfo,
    n: f64,
    every: usize,
) -> (f64, usize) {
    let mut worst = (0.0f64, 0);
    let mut count = 0;
    for (s, r) in run.steps.iter().zip(refs).skip(every).step_by(every) {
        let (mu, sig) = reference(r, sampler);
        let mean = s.mean.as_ref().unwrap();
        let cov = s.cov.as_ref().unwrap();
        let mut z = Vec::new();
        for c in 0..2 {
            z.push((mean[c] - mu[c]) / (sig[c * 3] / n).sqrt());
            z.push((cov[c * 3] - sig[c * 3]) / (sig[c * 3] * (2.0 / (n - 1.0)).sqrt()));
        }
        z.push((cov[1] - sig[1]) / ((sig[0] * sig[3] + sig[1] * sig[1]) / (n - 1.0)).sqrt());
        count += z.len();
        for v in z {
            worst.0 = worst.0.max(v.abs());
        }
    }
    worst.1 = count;
    worst
}

fn bonferroni_z(alpha: f64, tests: usize) -> f64 {
    Normal::standard().inverse_cdf(1.0 - alpha / (2.0 * tests as f64))
}

fn cfg(sampler: &'static SamplerInfo, paths: u64, seed: u64) -> RunConfig {
    RunConfig::new(sampler, paths, seed)
}

/// Free sampler on `linear-free` (exact: affine drift), N = 20000, K = 200, seed 11,
/// every 10th step: the 5 z statistics (2 means, 2 variances, 1 covariance) per step
/// stay below the Bonferroni bound for α = 1e-3 over 100 tests. Twin: with Q scaled
/// by 1.3 in the simulated model the same check fails.
#[test]
fn free_sampler_matches_the_prediction_equations() {
    let s = common::load("linear-free.toml", Some(200));
    let (run, refs) = s.visit(Both(cfg(FREE, 20_000, 11)));
    let (z, tests) = worst_iid_z(&run, &refs, FREE, 20_000.0, 10);
    let crit = bonferroni_z(1e-3, tests);
    assert!(z < crit, "free: worst |z| = {z:.2} ≥ {crit:.2}");

    let wrong = perturbed(
        "linear-free.toml",
        200,
        "q = [[0.01, 0.002], [0.002, 0.02]]",
        "q = [[0.013, 0.0026], [0.0026, 0.026]]",
    );
    let run_wrong = wrong.visit(Both(cfg(FREE, 20_000, 11))).0;
    let (z_wrong, _) = worst_iid_z(&run_wrong, &refs, FREE, 20_000.0, 10);
    assert!(
        z_wrong > crit,
        "a 30 % larger Q went undetected: worst |z| = {z_wrong:.2}"
    );
}

/// Closed-loop sampler on `linear-target` (exact: affine drift and residual,
/// quadratic V, constant Σ_ν), N = 20000, K = 100, seed 12, every 10th step, the same
/// iid statistics against the closed-loop moment equations (C₀ = 0), α = 1e-3
/// Bonferroni. Twin: Q scaled by 1.3.
#[test]
fn closed_loop_sampler_matches_the_closed_loop_equations() {
    let s = common::load("linear-target.toml", Some(100));
    let (run, refs) = s.visit(Both(cfg(CLOSED_LOOP, 20_000, 12)));
    let (z, tests) = worst_iid_z(&run, &refs, CLOSED_LOOP, 20_000.0, 10);
    let crit = bonferroni_z(1e-3, tests);
    assert!(z < crit, "closed-loop: worst |z| = {z:.2} ≥ {crit:.2}");
    // The control inputs exist from step 1 on and their mean follows u(m_k).
    let u = run.steps[50].u_mean.as_ref().unwrap();
    let u_ref = &refs[50].closed_loop_control.as_ref().unwrap().0;
    let u_cov = &refs[50].closed_loop_control.as_ref().unwrap().1;
    for c in 0..2 {
        let zu = (u[c] - u_ref[c]) / (u_cov[(c, c)] / 20_000.0).sqrt();
        assert!(zu.abs() < crit, "control mean z = {zu:.2}");
    }

    let wrong = perturbed(
        "linear-target.toml",
        100,
        "q = [[0.01, 0.002], [0.002, 0.02]]",
        "q = [[0.013, 0.0026], [0.0026, 0.026]]",
    );
    let run_wrong = wrong.visit(Both(cfg(CLOSED_LOOP, 20_000, 12))).0;
    let (z_wrong, _) = worst_iid_z(&run_wrong, &refs, CLOSED_LOOP, 20_000.0, 10);
    assert!(
        z_wrong > crit,
        "a 30 % larger Q went undetected: worst |z| = {z_wrong:.2}"
    );
}

/// Replicate t statistics of the weighted sampler: R = 10 independent ensembles
/// (seeds 100..110) of N = 4000 particles. Resampled particles are not independent,
/// so the spread between replicates, not the iid formula, gives the standard error.
fn weighted_replicates(s: &Scenario) -> Vec<RunOutput> {
    (100..110)
        .map(|seed| s.visit(Both(cfg(WEIGHTED, 4_000, seed))).0)
        .collect()
}

fn replicate_t(values: &[f64], mu: f64) -> f64 {
    let r = values.len() as f64;
    let mean = values.iter().sum::<f64>() / r;
    let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (r - 1.0);
    (mean - mu) / (var / r).sqrt()
}

/// Worst |t| (9 degrees of freedom) over the means and variances at the checked steps
/// and over the cumulative log Ẑ at the last step.
fn worst_replicate_t(runs: &[RunOutput], refs: &[StepMoments], checked: &[usize]) -> (f64, usize) {
    let mut worst = 0.0f64;
    let mut tests = 0;
    for &k in checked {
        let (mu, sig) = reference(&refs[k], WEIGHTED);
        for c in 0..2 {
            let means: Vec<f64> = runs
                .iter()
                .map(|r| r.steps[k].mean.as_ref().unwrap()[c])
                .collect();
            let vars: Vec<f64> = runs
                .iter()
                .map(|r| r.steps[k].cov.as_ref().unwrap()[c * 3])
                .collect();
            worst = worst
                .max(replicate_t(&means, mu[c]).abs())
                .max(replicate_t(&vars, sig[c * 3]).abs());
            tests += 2;
        }
    }
    let last = *checked.last().unwrap();
    let log_z: Vec<f64> = runs.iter().map(|r| r.steps[last].log_z.unwrap()).collect();
    worst = worst.max(replicate_t(&log_z, refs[last].log_z.unwrap()).abs());
    (worst, tests + 1)
}

/// Weighted sampler on `linear-target` (the Kalman case, exact): R = 10 replicates of
/// N = 4000, K = 60, seeds 100..110; replicate t tests (9 df) of the means and
/// variances at steps 1, 5, 20, 60 and of log Ẑ_K against the analytic log Z, α = 1e-3
/// Bonferroni over 17 tests. Twin: a target moved from (0.2, −0.1) to (0.3, −0.1) in the
/// simulated model is rejected.
#[test]
fn weighted_sampler_matches_the_kalman_equations_and_log_z() {
    let checked = [1, 5, 20, 60];
    let s = common::load("linear-target.toml", Some(60));
    let refs = s.visit(Reference);
    let runs = weighted_replicates(&s);
    let (t, tests) = worst_replicate_t(&runs, &refs, &checked);
    let crit = StudentsT::new(0.0, 1.0, 9.0)
        .unwrap()
        .inverse_cdf(1.0 - 1e-3 / (2.0 * tests as f64));
    assert!(t < crit, "weighted: worst |t| = {t:.2} ≥ {crit:.2}");
    for r in &runs {
        assert!(
            r.steps.iter().skip(1).any(|s| s.resampled == Some(true)),
            "resampling never happened"
        );
        assert!(
            r.steps
                .iter()
                .all(|s| s.ess > 0.0 && s.ess <= 4000.0 + 1e-9)
        );
    }

    let wrong = perturbed(
        "linear-target.toml",
        60,
        "value = [0.2, -0.1]",
        "value = [0.3, -0.1]",
    );
    let runs_wrong = weighted_replicates(&wrong);
    let (t_wrong, _) = worst_replicate_t(&runs_wrong, &refs, &checked);
    assert!(
        t_wrong > crit,
        "a moved target went undetected: worst |t| = {t_wrong:.2}"
    );
}

/// Each resampling scheme gives a consistent weighted ensemble: on `linear-target`
/// (N = 20000, K = 30, seed 5, threshold 1 = resample every step) the mean at the last
/// step agrees with the Kalman mean within 6 iid standard errors for every scheme
/// (a loose bound: resampling adds variance), and the schemes give different samples.
#[test]
fn every_resampler_runs_and_agrees() {
    use cito::engine::RunConfig;
    let s = common::load("linear-target.toml", Some(30));
    let refs = s.visit(Reference);
    let (mu, sig) = reference(&refs[30], WEIGHTED);
    let mut means = Vec::new();
    for scheme in ["systematic", "stratified", "multinomial", "residual"] {
        let mut c = RunConfig::new(WEIGHTED, 20_000, 5);
        c.resampler = scheme.parse().unwrap();
        c.resample_threshold = 1.0;
        let run = s.visit(Both(c)).0;
        assert!(
            run.steps[1..].iter().all(|s| s.resampled == Some(true)),
            "{scheme}"
        );
        let m = run.steps[30].mean.clone().unwrap();
        for i in 0..2 {
            let z = (m[i] - mu[i]) / (sig[i * 3] / 20_000.0).sqrt();
            assert!(z.abs() < 6.0, "{scheme}: z = {z:.2}");
        }
        means.push(m);
    }
    for i in 1..means.len() {
        assert_ne!(means[0], means[i], "two schemes gave identical samples");
    }
}
