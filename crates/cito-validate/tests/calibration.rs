//! CI-sized calibration of the tests on the exact cases, each with a twin that shows
//! the same test rejecting a deliberately wrong model. The run-level size must have
//! its 99 % Clopper–Pearson interval containing α, and the raw p-values of the last
//! step, independent across seeds, must be uniform (Kolmogorov–Smirnov p > 0.001).

mod common;

use cito_engine::registry::{CLOSED_LOOP, FREE, WEIGHTED};
use cito_validate::Statistic;
use common::{ks_uniform_p, raw_p, runs, scenario, size, spec};

const ALPHA: f64 = 0.01;

/// Free sampler on `linear-free`: α = 0.01, N = 1000 paths, K = 30 steps (60 tests per
/// run), seeds 0..200. Size interval contains α; the χ² and LR p-values at k = 30 are
/// uniform.
#[test]
fn free_is_calibrated() {
    let s = scenario("linear-free.toml", 30);
    let r = runs(&[(&s, spec(FREE, 1000, None))], 0..200, ALPHA);
    let cal = size(&r);
    assert!(cal.contains(ALPHA), "{cal:?}");
    for stat in [Statistic::MeanChi2, Statistic::CovLr] {
        let ks = ks_uniform_p(&raw_p(&r, 0, stat, 30));
        assert!(ks > 1e-3, "{}: KS p = {ks}", stat.name());
    }
}

/// Twin of [`free_is_calibrated`]: α = 0.01, N = 1000, K = 30, seeds 0..20, the Monte
/// Carlo run with the drift's `A` scaled by 1.2: every run rejects.
#[test]
fn free_rejects_a_wrong_drift() {
    let s = scenario("linear-free.toml", 30);
    let r = runs(&[(&s, spec(FREE, 1000, Some("drift=1.2")))], 0..20, ALPHA);
    assert_eq!(size(&r).rejections, 20);
}

/// Weighted sampler on `linear-target`: α = 0.01, R = 20 replicates × N = 500
/// particles, K = 20 steps (Hotelling on means and covariances, t on log Ẑ: 62 tests),
/// seeds 0..100. Size interval contains α; the p-values at k = 20 are uniform.
#[test]
fn weighted_is_calibrated() {
    let s = scenario("linear-target.toml", 20);
    let r = runs(&[(&s, spec(WEIGHTED, 500, None))], 0..100, ALPHA);
    let cal = size(&r);
    assert!(cal.contains(ALPHA), "{cal:?}");
    for stat in [
        Statistic::MeanHotelling,
        Statistic::CovHotelling,
        Statistic::LogZT,
    ] {
        let ks = ks_uniform_p(&raw_p(&r, 0, stat, 20));
        assert!(ks > 1e-3, "{}: KS p = {ks}", stat.name());
    }
}

/// Twin of [`weighted_is_calibrated`]: α = 0.01, R = 20 × N = 500, K = 20, seeds
/// 0..10, `Q` scaled by 1.5: every run rejects.
#[test]
fn weighted_rejects_a_wrong_q() {
    let s = scenario("linear-target.toml", 20);
    let r = runs(&[(&s, spec(WEIGHTED, 500, Some("q=1.5")))], 0..10, ALPHA);
    assert_eq!(size(&r).rejections, 10);
}

/// Closed-loop sampler on `linear-target` (paths start at x̂₀, so step 0 and the
/// control into step 1 are degenerate and skipped): α = 0.01, N = 1000, K = 30,
/// seeds 0..200. Size interval contains α; the state and control p-values at k = 30
/// are uniform.
#[test]
fn closed_loop_is_calibrated() {
    let s = scenario("linear-target.toml", 30);
    let r = runs(&[(&s, spec(CLOSED_LOOP, 1000, None))], 0..200, ALPHA);
    let cal = size(&r);
    assert!(cal.contains(ALPHA), "{cal:?}");
    for stat in [
        Statistic::MeanChi2,
        Statistic::CovLr,
        Statistic::ControlMeanChi2,
    ] {
        let ks = ks_uniform_p(&raw_p(&r, 0, stat, 30));
        assert!(ks > 1e-3, "{}: KS p = {ks}", stat.name());
    }
}

/// Twin of [`closed_loop_is_calibrated`]: α = 0.01, N = 1000, K = 30, seeds 0..10,
/// the target `d` scaled by 1.3: every run rejects.
#[test]
fn closed_loop_rejects_a_wrong_target() {
    let s = scenario("linear-target.toml", 30);
    let r = runs(
        &[(&s, spec(CLOSED_LOOP, 1000, Some("target=1.3")))],
        0..10,
        ALPHA,
    );
    assert_eq!(size(&r).rejections, 10);
}

/// The 4-D Kalman case, all three samplers as one family: α = 0.01, N = 1000 (the
/// weighted sampler R = 20 × 500), K = 20, seeds 0..50. Size interval contains α.
#[test]
fn four_d_family_is_calibrated() {
    let s = scenario("linear-4d-target.toml", 20);
    let cases = [
        (&s, spec(FREE, 1000, None)),
        (&s, spec(WEIGHTED, 500, None)),
        (&s, spec(CLOSED_LOOP, 1000, None)),
    ];
    let r = runs(&cases, 0..50, ALPHA);
    let cal = size(&r);
    assert!(cal.contains(ALPHA), "{cal:?}");
    // Holm over the whole family: one adjusted p per test of every case.
    let n: usize = r[0].cases.iter().map(|c| c.n_tests()).sum();
    assert_eq!(r[0].n_tests, n);
    assert!(r[0].cases.iter().all(|c| c.tested && c.inexact.is_none()));
}

/// Twin of [`four_d_family_is_calibrated`]: α = 0.01, the same sizes, seeds 0..10,
/// the free drift scaled by 1.3 and the target by 2: every run rejects, and each of
/// the three cases does (the 4-D target is weak, so a 30 % change hides at N = 1000).
#[test]
fn four_d_family_rejects_a_wrong_target() {
    let s = scenario("linear-4d-target.toml", 20);
    let p = Some("target=2");
    let cases = [
        (&s, spec(FREE, 1000, Some("drift=1.3"))),
        (&s, spec(WEIGHTED, 500, p)),
        (&s, spec(CLOSED_LOOP, 1000, p)),
    ];
    let r = runs(&cases, 0..10, ALPHA);
    assert_eq!(size(&r).rejections, 10);
    for (i, c) in cases.iter().enumerate() {
        let n = r.iter().filter(|x| x.cases[i].rejected(ALPHA)).count();
        assert!(n >= 9, "{}: {n} of 10", c.1.name);
    }
}
