//! Why the weighted sampler needs replicates: after resampling the particles share
//! ancestors, so the variance of the weighted mean is not `Σ/N` (nor `Σ/ESS`), and the
//! independent-path χ² statistic is miscalibrated on a correct model.

mod common;

use cito_engine::Silent;
use cito_engine::registry::WEIGHTED;
use cito_validate::holm;
use cito_validate::stats::mean_chi2;
use cito_validate::{reference, run_ensembles};
use common::{scenario, spec};

/// α = 0.01, N = 500 particles, K = 100 steps, 100 independent ensembles (replicate
/// seeds of seed 0) of `linear-target`, a correct model. The naive statistic
/// `N (m̂ − μ)ᵀ Σ⁻¹ (m̂ − μ)` should be χ²₂ (mean 2, P(p ≤ α) = α); it has a mean near
/// 3 (the variance inflation κ ≈ 1.5 of resampled particles) and rejects far more
/// often than α, per test and per run (Holm over the 100 steps). With `ESS` for `N`
/// it is wrong both ways: too large just after a resampling (duplicated ancestors
/// that the ESS does not see), too small before. The replicate tests on the same
/// model are calibrated (`tests/calibration.rs`, `weighted_is_calibrated`).
#[test]
fn naive_iid_statistic_is_miscalibrated() {
    let steps = 100;
    let s = scenario("linear-target.toml", steps);
    let refs = reference(&s, WEIGHTED, false).unwrap();
    let mut c = spec(WEIGHTED, 500, None);
    c.replicates = 100;
    let ensembles = run_ensembles(&s, &c, &Silent).unwrap();
    let n = c.paths as f64;
    let (mut sum, mut count, mut raw_rej) = (0.0, 0.0, 0.0);
    let (mut after, mut before) = ((0.0, 0.0), (0.0, 0.0));
    let mut run_rej = 0;
    for e in &ensembles {
        let mut p = Vec::new();
        for k in 1..=steps {
            let st = &e[k];
            let m = st.mean.as_ref().unwrap();
            let naive = mean_chi2(n, m, &refs[k].mean, &refs[k].cov).unwrap();
            sum += naive.value;
            count += 1.0;
            if naive.p <= 0.01 {
                raw_rej += 1.0;
            }
            p.push(naive.p);
            let with_ess = mean_chi2(st.ess, m, &refs[k].mean, &refs[k].cov).unwrap();
            let bin = if e[k - 1].resampled == Some(true) {
                &mut after
            } else {
                &mut before
            };
            bin.0 += with_ess.value;
            bin.1 += 1.0;
        }
        if holm(&p).iter().any(|&q| q <= 0.01) {
            run_rej += 1;
        }
    }
    let mean = sum / count;
    let raw = raw_rej / count;
    let (after, before) = (after.0 / after.1, before.0 / before.1);
    eprintln!(
        "naive mean {mean:.3}, raw rate {raw:.4}, runs rejected {run_rej}/100; \
         ESS version: after resampling {after:.3}, otherwise {before:.3}"
    );
    assert!(mean > 2.6, "naive mean {mean}");
    assert!(raw > 0.03, "naive raw rejection rate {raw}");
    assert!(run_rej >= 20, "naive run-level rejections {run_rej} of 100");
    assert!(after > 2.3 && before < 1.8, "{after} {before}");
}
