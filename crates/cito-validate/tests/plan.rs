//! `cito plan`'s sizes against measured coverage and power.

mod common;

use cito_engine::registry::FREE;
use cito_validate::plan::{count_means, detect, half_width_independent};
use cito_validate::{Perturbation, checked_steps, reference, run_ensembles};
use common::{runs, scenario, size, spec};

/// Coverage of the half-width plan: α = 0.01, H = 0.05 σ on every mean of
/// `linear-free` (K = 100, 202 coordinates), N from the plan, seeds 0..20. The
/// simultaneous interval must cover all means in at least 19 of 20 runs (the planned
/// coverage is 0.99).
#[test]
fn half_width_plan_covers() {
    let s = scenario("linear-free.toml", 100);
    let refs = reference(&s, FREE, false).unwrap();
    let n_means = count_means(&refs, 100, 1);
    assert_eq!(n_means, 202);
    let (n, z) = half_width_independent(n_means, 0.05, 0.01);
    assert_eq!(n, ((z / 0.05) * (z / 0.05)).ceil() as u64);
    let mut covered = 0;
    for seed in 0..20 {
        let mut c = spec(FREE, n, None);
        c.seed = seed;
        let e = run_ensembles(&s, &c, &cito_engine::Silent).unwrap();
        let ok = checked_steps(100, 1).all(|k| {
            let st = &e[0][k];
            let m = st.mean.as_ref().unwrap();
            (0..2).all(|j| {
                let sd = refs[k].cov[j * 2 + j].sqrt();
                (m[j] - refs[k].mean[j]).abs() <= 0.05 * sd
            })
        });
        covered += ok as u32;
    }
    assert!(covered >= 19, "covered in {covered} of 20");
}

/// Power of the detection plan: α = 0.01, `linear-free` at K = 1000, the drift scaled
/// by 1.05, N from the plan (power 0.99; sufficient by construction), seeds 0..20:
/// at least 19 of the 20 runs reject. Its twin is the size: at the same N the
/// unperturbed model is rejected in at most 2 of the 20 runs.
#[test]
fn detection_plan_has_its_power() {
    let s = scenario("linear-free.toml", 1000);
    let p: Perturbation = "drift=1.05".parse().unwrap();
    let plan = detect(&s, FREE, false, &p, 0.99, 0.01, 1, 20, 1.0).unwrap();
    let n = plan.paths().unwrap();
    assert!(
        plan.paths_independent.unwrap() <= n,
        "{:?}",
        plan.paths_independent
    );
    assert!((1000..100_000).contains(&n), "N = {n}");
    let r = runs(&[(&s, spec(FREE, n, Some("drift=1.05")))], 0..20, 0.01);
    assert!(size(&r).rejections >= 19, "{:?}", size(&r));
    let r0 = runs(&[(&s, spec(FREE, n, None))], 0..20, 0.01);
    assert!(size(&r0).rejections <= 2, "{:?}", size(&r0));
}
