//! Helpers of the statistical tests.
#![allow(dead_code)]

use cito_engine::SamplerInfo;
use cito_model::{LoadOptions, Scenario};
use cito_validate::{
    Calibration, CaseResult, CaseSpec, Perturbation, Statistic, ValidationRun, finish, run_case,
};
use std::path::Path;

/// A bundled scenario with `steps` steps.
pub fn scenario(name: &str, steps: usize) -> Scenario {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/scenarios")
        .join(name);
    Scenario::load(
        &p,
        &LoadOptions {
            steps: Some(steps),
            observations: None,
            ..Default::default()
        },
    )
    .unwrap()
}

/// A case with `paths` paths (per replicate), optionally perturbed.
pub fn spec(sampler: &'static SamplerInfo, paths: u64, perturb: Option<&str>) -> CaseSpec {
    let mut s = CaseSpec::new(sampler.name, sampler, paths, 0);
    if let Some(p) = perturb {
        s.perturb = p.parse::<Perturbation>().unwrap();
    }
    s
}

/// Runs the cases as one family for each seed; the runs.
pub fn runs(
    cases: &[(&Scenario, CaseSpec)],
    seeds: std::ops::Range<u64>,
    alpha: f64,
) -> Vec<ValidationRun> {
    seeds
        .map(|seed| {
            let results: Vec<CaseResult> = cases
                .iter()
                .map(|(s, c)| {
                    let mut c = c.clone();
                    c.seed = seed;
                    run_case(s, &c).unwrap()
                })
                .collect();
            finish(results, alpha)
        })
        .collect()
}

/// The run-level rejection rate and its 99 % Clopper–Pearson interval.
pub fn size(runs: &[ValidationRun]) -> Calibration {
    let rej = runs.iter().filter(|r| r.rejected()).count() as u64;
    Calibration::new(rej, runs.len() as u64, 0.99)
}

/// The raw p-values of `stat` at `step` of case `case`, one per run.
pub fn raw_p(runs: &[ValidationRun], case: usize, stat: Statistic, step: usize) -> Vec<f64> {
    runs.iter()
        .map(|r| {
            r.cases[case]
                .records
                .iter()
                .find(|x| x.statistic == stat && x.step == step)
                .and_then(|x| x.p_raw)
                .unwrap_or_else(|| panic!("no {} at step {step}", stat.name()))
        })
        .collect()
}

/// The asymptotic p-value of the one-sample Kolmogorov–Smirnov test of uniformity
/// (Stephens' small-sample correction).
pub fn ks_uniform_p(p: &[f64]) -> f64 {
    let mut x = p.to_vec();
    x.sort_by(f64::total_cmp);
    let n = x.len() as f64;
    let mut d = 0.0f64;
    for (i, v) in x.iter().enumerate() {
        let i = i as f64;
        d = d.max((i + 1.0) / n - v).max(v - i / n);
    }
    let l = (n.sqrt() + 0.12 + 0.11 / n.sqrt()) * d;
    let mut q = 0.0;
    for j in 1..=100 {
        let j = j as f64;
        q += 2.0 * (-1.0f64).powf(j - 1.0) * (-2.0 * j * j * l * l).exp();
    }
    q.clamp(0.0, 1.0)
}
