//! The guided proposal of the weighted sampler (`--proposal guided`): optimal in the
//! Kalman case, `Ẑ` unbiased for `Z`, and its command-line surface. Each statistical
//! test states α, N, R and the seeds, and has a twin that must be rejected.

mod common;
use cito::engine::{RunConfig, RunOutput, Silent, run_sampler};
use cito::model::{Model, ModelVisitor, Scenario};
use cito::moments::{Gaussian, UpdateForm, predict, trajectory, update};
use cito::samplers::weighted::guided::Guided;
use cito::samplers::weighted::{Weighted, WeightedBlock};
use cito::samplers::{BlockRange, Sampler};
use cito_engine::registry::WEIGHTED;
use common::*;

/// `n` fixed, spread-out states of dimension `m` (coordinate-major), the same for
/// every call.
fn fixed_states(m: usize, n: usize) -> Vec<f64> {
    (0..m * n)
        .map(|j| ((j * 37 + 11) % 101) as f64 / 40.0 - 1.2)
        .collect()
}

/// One step `k → k + 1` from [`fixed_states`] with the particles' noise of `seed`:
/// the log-weights and the new states.
fn one_step<M: Model, S: Sampler<M, Block = WeightedBlock>>(
    model: &M,
    sampler: &S,
    seed: u64,
    k: usize,
) -> (Vec<f64>, Vec<f64>) {
    let (m, n) = (model.spec().dim(), 64);
    let range = BlockRange {
        seed,
        first_path: 0,
        n,
    };
    let mut b = sampler.init(model, range);
    b.replace(&fixed_states(m, n));
    sampler.step(model, &mut b, k, false).unwrap();
    (b.log_weights().to_vec(), b.states().to_vec())
}

/// `ln Z(x) = ln ∫ N(x'; x + f Δt, Q Δt) exp(−V(x') Δt) dx'` of each fixed state, from
/// the difference equations (exact in the Kalman case): the prediction from
/// `N(x, 0)`, then the update's `log Z`.
fn exact_log_z<M: Model>(model: &M, k: usize) -> Vec<f64> {
    let (m, n) = (model.spec().dim(), 64);
    let x = fixed_states(m, n);
    (0..n)
        .map(|i| {
            let prior = Gaussian {
                mean: (0..m).map(|c| x[c * n + i]).collect(),
                cov: faer::Mat::zeros(m, m),
            };
            let pred = predict(model, k, &prior).unwrap();
            update(model, k + 1, &pred.state, UpdateForm::CounterTerm)
                .unwrap()
                .log_z
                .unwrap()
        })
        .collect()
}

struct Optimality;
impl ModelVisitor for Optimality {
    /// Largest |log-weight − ln Z(x)| of the guided step and of the bootstrap step,
    /// each over two noise seeds; and whether the guided step's states depend on the
    /// seed (the noise is used).
    type Output = (f64, f64, bool);
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        let k = 3;
        let reference = exact_log_z(model, k);
        let worst = |lw: &[f64]| {
            lw.iter()
                .zip(&reference)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f64, f64::max)
        };
        let guided = Guided::new(model).unwrap();
        let (g1, x1) = one_step(model, &guided, 1, k);
        let (g2, x2) = one_step(model, &guided, 2, k);
        let (b1, _) = one_step(model, &Weighted, 1, k);
        let (b2, _) = one_step(model, &Weighted, 2, k);
        (
            worst(&g1).max(worst(&g2)),
            worst(&b1).max(worst(&b2)),
            x1 != x2,
        )
    }
}

/// In the Kalman case (`linear-target`: affine drift, linear residual, quadratic
/// potential) the guided proposal is the weighted one-step distribution itself, so
/// a particle's weight is `Z(x)`, whatever its noise: from 64 fixed states and two
/// noise seeds (1, 2) every log-weight equals `ln Z(x)` of the difference equations
/// to 1e-9. Not statistical. Twin: the bootstrap proposal's log-weights, from the
/// same states and seeds, miss `ln Z(x)` by more than 0.01 (they depend on the noise).
#[test]
fn guided_weights_are_the_exact_one_step_normaliser_in_the_kalman_case() {
    let s = load("linear-target.toml", Some(10));
    let (guided, bootstrap, noisy) = s.visit(Optimality);
    assert!(noisy, "the guided states must depend on the noise seed");
    assert!(guided < 1e-9, "guided: max |log w − ln Z(x)| = {guided:e}");
    assert!(
        bootstrap > 0.01,
        "twin: bootstrap max |log w − ln Z(x)| = {bootstrap:e} should be large"
    );
}

struct ZRatios {
    replicates: u64,
    paths: u64,
    drop_density_ratio: bool,
    /// The defensive mixture weight, and whether its draws get the mixture density.
    defensive: f64,
    mixture_density: bool,
}
impl ModelVisitor for ZRatios {
    /// `Ẑ_K / Z_K` of each replicate (seeds 1..=R).
    type Output = Vec<f64>;
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        let refs = trajectory(model, UpdateForm::CounterTerm, false).unwrap();
        let last = refs.len() - 1;
        let log_z = refs[last].log_z.unwrap();
        let mut sampler = Guided::new(model).unwrap();
        if self.drop_density_ratio {
            sampler = sampler.without_density_ratio();
        }
        sampler = sampler.with_defensive(self.defensive).unwrap();
        if !self.mixture_density {
            sampler = sampler.without_mixture_density();
        }
        (1..=self.replicates)
            .map(|seed| {
                let cfg = RunConfig::new(WEIGHTED, self.paths, seed);
                let out: RunOutput = run_sampler(model, &sampler, &cfg, &(), &Silent).unwrap();
                (out.steps[last].log_z.unwrap() - log_z).exp()
            })
            .collect()
    }
}

/// z statistic of `mean(r) = 1` over the replicates.
fn unbiasedness_z(r: &[f64]) -> f64 {
    let n = r.len() as f64;
    let mean = r.iter().sum::<f64>() / n;
    let var = r.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean - 1.0) / (var / n).sqrt()
}

/// `E[Ẑ_K] = Z_K` (not only `E[log Ẑ]`): on `linear-target` with K = 30, R = 400
/// replicates of N = 64 guided particles (seeds 1..=400, resampling at ESS < N/2),
/// the z statistic of `mean_r Ẑ_K/Z_K = 1` stays within ±3.29 (α = 0.001, two-sided;
/// R = 400 makes the mean's normal approximation good). Twin: the same guided moves
/// weighted without `p/q` (`Guided::without_density_ratio`) are rejected.
#[test]
fn guided_z_hat_is_unbiased_and_dropping_the_density_ratio_is_rejected() {
    let s: Scenario = load("linear-target.toml", Some(30));
    let run = |drop_density_ratio| {
        s.visit(ZRatios {
            replicates: 400,
            paths: 64,
            drop_density_ratio,
            defensive: 0.0,
            mixture_density: true,
        })
    };
    let z = unbiasedness_z(&run(false));
    assert!(z.abs() < 3.29, "guided: z = {z:.3} for E[Ẑ/Z] = 1");
    let z_wrong = unbiasedness_z(&run(true));
    eprintln!("E[Ẑ/Z] = 1: z = {z:.3}; without p/q: z = {z_wrong:.3}");
    assert!(
        z_wrong.abs() > 3.29,
        "twin: without p/q, z = {z_wrong:.3} should reject E[Ẑ/Z] = 1"
    );
}

/// The defensive mixture (β = 0.3) keeps `E[Ẑ_K] = Z_K`: the same case as above
/// (`linear-target`, K = 30, R = 400 replicates of N = 64, seeds 1..=400, α = 0.001,
/// |z| < 3.29). Twin: the mixture's draws weighted by the Gaussian's `p/g` alone
/// (`Guided::without_mixture_density`, as if every particle had moved by the
/// Gaussian) are rejected.
#[test]
fn the_defensive_mixture_keeps_z_hat_unbiased() {
    let s: Scenario = load("linear-target.toml", Some(30));
    let run = |mixture_density| {
        s.visit(ZRatios {
            replicates: 400,
            paths: 64,
            drop_density_ratio: false,
            defensive: 0.3,
            mixture_density,
        })
    };
    let z = unbiasedness_z(&run(true));
    let z_wrong = unbiasedness_z(&run(false));
    eprintln!("defensive β = 0.3: z = {z:.3}; weighted as pure guided: z = {z_wrong:.3}");
    assert!(z.abs() < 3.29, "defensive: z = {z:.3} for E[Ẑ/Z] = 1");
    assert!(
        z_wrong.abs() > 3.29,
        "twin: the mixture weighted as pure guided, z = {z_wrong:.3} should reject"
    );
}

/// `cito run --proposal guided` writes the proposal and the fallback count into the
/// metadata (and a bootstrap run writes neither), `--defensive β` its weight (only
/// when β > 0); a model without a potential, `--defensive` without the guided
/// proposal and β outside [0, 1) are clear errors (exit 2, no file).
#[test]
fn the_guided_proposal_is_recorded_and_needs_a_potential() {
    let dir = tempfile::tempdir().unwrap();
    let out = |name: &str| dir.path().join(name).to_string_lossy().into_owned();
    let run_with = |scenario: &str, proposal: &str, file: &str, defensive: &str| {
        cito(&[
            "run",
            &scenario_path(scenario).to_string_lossy(),
            "--sampler",
            "weighted",
            "--proposal",
            proposal,
            "--defensive",
            defensive,
            "--paths",
            "500",
            "--steps",
            "5",
            "--seed",
            "3",
            "--out",
            &out(file),
            "--quiet",
        ])
    };
    let run = |scenario: &str, proposal: &str, file: &str| run_with(scenario, proposal, file, "0");
    let o = run("linear-target.toml", "guided", "g.parquet");
    assert!(o.status.success(), "{}", stderr(&o));
    let t = cito::io::ReadTable::open(std::path::Path::new(&out("g.parquet"))).unwrap();
    assert_eq!(t.meta("cito.proposal"), Some("guided"));
    assert_eq!(t.meta("cito.proposal_fallbacks"), Some("0"));
    assert_eq!(t.meta("cito.proposal_defensive"), None);
    let o = run_with("linear-target.toml", "guided", "d.parquet", "0.25");
    assert!(o.status.success(), "{}", stderr(&o));
    let t = cito::io::ReadTable::open(std::path::Path::new(&out("d.parquet"))).unwrap();
    assert_eq!(t.meta("cito.proposal_defensive"), Some("0.25"));
    for (proposal, beta, needle) in [
        ("bootstrap", "0.25", "option of the guided proposal"),
        ("guided", "1", "below 1"),
        ("guided", "-0.1", "at least 0"),
        ("guided", "NaN", "at least 0"),
    ] {
        let o = run_with("linear-target.toml", proposal, "bad-d.parquet", beta);
        assert_eq!(o.status.code(), Some(2), "{beta}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{beta}: {}", stderr(&o));
        assert!(stderr(&o).contains("--defensive"), "{beta}: {}", stderr(&o));
        assert!(!dir.path().join("bad-d.parquet").exists());
    }
    let o = run("linear-target.toml", "bootstrap", "b.parquet");
    assert!(o.status.success(), "{}", stderr(&o));
    let t = cito::io::ReadTable::open(std::path::Path::new(&out("b.parquet"))).unwrap();
    assert_eq!(t.meta("cito.proposal"), None);
    assert_eq!(t.meta("cito.proposal_fallbacks"), None);

    let o = run("linear-free.toml", "guided", "none.parquet");
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("guided proposal needs a potential"),
        "{}",
        stderr(&o)
    );
    assert!(!dir.path().join("none.parquet").exists());
    let o = run("linear-target.toml", "optimal", "bad.parquet");
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("bootstrap, guided"), "{}", stderr(&o));
}

/// `cito validate SCENARIO --sampler weighted --proposal guided` runs the guided
/// replicates against the exact equations: on `linear-target` (α = 0.01, N = 1000,
/// R = 20, K = 15, seed 1) it passes and names the case `…/weighted/guided`, also with
/// the defensive mixture `--defensive 0.3`. Twins: the same with the Monte Carlo
/// drift's `A` scaled by 1.5 fails (exit 1), with and without the mixture.
#[test]
fn validate_takes_the_proposal() {
    let sc = scenario_path("linear-target.toml");
    let run = |extra: &[&str]| {
        let mut a = vec![
            "validate",
            sc.to_str().unwrap(),
            "--sampler",
            "weighted",
            "--proposal",
            "guided",
            "--paths",
            "1000",
            "--steps",
            "15",
            "--seed",
            "1",
        ];
        a.extend_from_slice(extra);
        cito(&a)
    };
    let o = run(&[]);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
    assert!(out.contains("linear-target/weighted/guided"), "{out}");
    let o = run(&["--defensive", "0.3"]);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert_eq!(o.status.code(), Some(0), "defensive: {out}{}", stderr(&o));
    for extra in [&[][..], &["--defensive", "0.3"][..]] {
        let o = run(&[&["--perturb", "drift=1.5"], extra].concat());
        let out = String::from_utf8_lossy(&o.stdout).into_owned();
        assert_eq!(
            o.status.code(),
            Some(1),
            "twin {extra:?} must fail:\n{out}{}",
            stderr(&o)
        );
    }
}
