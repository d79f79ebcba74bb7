//! Adaptive tempering with resample-move (`--tempering α`): `Ẑ` unbiased for `Z`, the
//! weighted moments exact in the Kalman case, the bits independent of the thread
//! count, and the command-line surface. Each statistical test states α, N, R and the
//! seeds, and has a twin that must be rejected.

mod common;
use cito::engine::{RunConfig, RunOutput, Silent, Tempering, run_sampler};
use cito::model::{Model, ModelVisitor, Scenario};
use cito::moments::{UpdateForm, trajectory};
use cito::samplers::weighted::tempered::AdaptiveTempering;
use cito_engine::registry::WEIGHTED;
use common::*;

/// ESS fraction 0.9 splits almost every step of `linear-target`, so the moves run.
const TEMPERING: Tempering = Tempering {
    fraction: 0.9,
    moves: 2,
    lag: 4,
};

struct Replicates {
    replicates: u64,
    paths: u64,
    head_density: bool,
}

/// Per replicate (seeds 1..=R): `Ẑ_K / Z_K`, and the weighted means at step K minus
/// the exact ones.
type ReplicateOutput = Vec<(f64, Vec<f64>)>;

impl ModelVisitor for Replicates {
    type Output = ReplicateOutput;
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        let refs = trajectory(model, UpdateForm::CounterTerm, false).unwrap();
        let last = refs.len() - 1;
        let log_z = refs[last].log_z.unwrap();
        let exact = refs[last].state.mean.clone();
        let mut sampler = AdaptiveTempering::new(model, TEMPERING.fraction, TEMPERING.lag).unwrap();
        if !self.head_density {
            sampler = sampler.without_head_density();
        }
        (1..=self.replicates)
            .map(|seed| {
                let cfg = RunConfig {
                    tempering: Some(TEMPERING),
                    ..RunConfig::new(WEIGHTED, self.paths, seed)
                };
                let out: RunOutput = run_sampler(model, &sampler, &cfg, &(), &Silent).unwrap();
                let s = &out.steps[last];
                let t = s.tempering.expect("a tempered run reports its steps");
                assert!(t.increments >= 1);
                let mean = s.mean.as_ref().unwrap();
                let d = mean.iter().zip(&exact).map(|(a, b)| a - b).collect();
                ((s.log_z.unwrap() - log_z).exp(), d)
            })
            .collect()
    }
}

/// z statistic of `mean(r) = target` over the replicates.
fn replicate_z(r: &[f64], target: f64) -> f64 {
    let n = r.len() as f64;
    let mean = r.iter().sum::<f64>() / n;
    let var = r.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean - target) / (var / n).sqrt()
}

/// The largest |z| of the replicates' `Ẑ/Z = 1` and of each coordinate's
/// `mean − exact = 0` at step K.
fn worst_z(out: &ReplicateOutput) -> (f64, f64) {
    let ratios: Vec<f64> = out.iter().map(|(r, _)| *r).collect();
    let m = out[0].1.len();
    let means = (0..m)
        .map(|c| {
            let d: Vec<f64> = out.iter().map(|(_, d)| d[c]).collect();
            replicate_z(&d, 0.0).abs()
        })
        .fold(0.0, f64::max);
    (replicate_z(&ratios, 1.0).abs(), means)
}

/// `E[Ẑ_K] = Z_K` and the weighted means at step K are the exact ones: on
/// `linear-target` with K = 30, R = 900 replicates of N = 256 tempered particles
/// (α_ESS = 0.9, 2 sweeps, lag 4; seeds 1..=900), each z statistic stays within
/// ±3.48 (α = 0.0015 in all, Bonferroni over the 3 statistics, two-sided). Twin: the
/// same moves without the density of their window's head
/// (`AdaptiveTempering::without_head_density`, R = 100, seeds 1..=100) are rejected.
///
/// N = 256, not the guided test's 64: the increments and the moves' scales are chosen
/// from the particles themselves, which leaves `Ẑ` an `O(1/N)` bias (adaptive SMC is
/// consistent, and unbiased only for a fixed schedule). Measured with the CLI on seeds
/// 301..=900: `mean Ẑ/Z` = 1.039 (z = 2.0) at N = 64, 1.001 (z = 0.12) at N = 256;
/// on seeds 1..=300 at N = 256, 1.037 (z = 3.04): hence R = 900.
#[test]
fn tempered_z_hat_is_unbiased_and_a_wrong_move_is_rejected() {
    let s: Scenario = load("linear-target.toml", Some(30));
    let run = |head_density, replicates| {
        s.visit(Replicates {
            replicates,
            paths: 256,
            head_density,
        })
    };
    let (z_ratio, z_mean) = worst_z(&run(true, 900));
    let (w_ratio, w_mean) = worst_z(&run(false, 100));
    eprintln!(
        "tempered: |z| of E[Ẑ/Z] = 1 {z_ratio:.3}, of the means {z_mean:.3}; \
         twin: {w_ratio:.3}, {w_mean:.3}"
    );
    assert!(z_ratio < 3.48, "tempered: z = {z_ratio:.3} for E[Ẑ/Z] = 1");
    assert!(z_mean < 3.48, "tempered: z = {z_mean:.3} for the means");
    assert!(
        w_ratio.max(w_mean) > 3.48,
        "twin: without the head's density, z = {w_ratio:.3} / {w_mean:.3} should reject"
    );
}

fn run_tempered(dir: &std::path::Path, file: &str, extra: &[&str]) -> std::process::Output {
    run_seed(dir, file, "5", extra)
}

fn run_seed(dir: &std::path::Path, file: &str, seed: &str, extra: &[&str]) -> std::process::Output {
    let out = dir.join(file);
    let mut a = vec![
        "run",
        "--quiet",
        "--sampler",
        "weighted",
        "--paths",
        "3000",
        "--steps",
        "12",
        "--seed",
        seed,
        "--block",
        "512",
        "--out",
        out.to_str().unwrap(),
    ];
    a.extend_from_slice(extra);
    let mut with_scenario = vec![a[0]];
    let sc = scenario_path("paper-log-barrier.toml");
    with_scenario.push(sc.to_str().unwrap());
    with_scenario.extend_from_slice(&a[1..]);
    cito(&with_scenario)
}

/// `cito run --tempering` on the log barrier (N = 3000, K = 12, seed 5, blocks of
/// 512): the same bytes with 1 and 2 threads, another seed gives other numbers; the
/// metadata names the fraction, sweeps and lag, the `temper_` columns are there, step
/// 1 is split into several increments, its ESS is at least α N, its moves are
/// accepted at a rate in (0, 1) and its resampling keeps more than one ancestor.
#[test]
fn tempered_runs_are_reproducible_and_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let flags = ["--tempering", "0.5", "--tempering-lag", "3"];
    let with_threads = |file: &str, threads: &str| {
        let mut a = flags.to_vec();
        a.extend_from_slice(&["--threads", threads]);
        let o = run_tempered(dir.path(), file, &a);
        assert!(o.status.success(), "{}", stderr(&o));
        std::fs::read(dir.path().join(file)).unwrap()
    };
    let one = with_threads("t1.parquet", "1");
    let two = with_threads("t2.parquet", "2");
    assert!(one == two, "1 and 2 threads must write the same bytes");
    let o = run_seed(dir.path(), "s6.parquet", "6", &flags);
    assert!(o.status.success(), "{}", stderr(&o));
    let t5 = cito::io::ReadTable::open(&dir.path().join("t1.parquet")).unwrap();
    let t6 = cito::io::ReadTable::open(&dir.path().join("s6.parquet")).unwrap();
    assert_ne!(
        t5.opt_f64_column("mean_x1").unwrap(),
        t6.opt_f64_column("mean_x1").unwrap()
    );
    assert_eq!(t5.meta("cito.tempering"), Some("0.5"));
    assert_eq!(t5.meta("cito.tempering_moves"), Some("5"));
    assert_eq!(t5.meta("cito.tempering_lag"), Some("3"));
    let t = &t5;
    let col = |name: &str| t.opt_f64_column(name).unwrap();
    let incs = t.u64_column("temper_increments").unwrap();
    assert_eq!(incs[0], 0, "step 0 is not tempered");
    assert!(
        incs[1] > 1,
        "step 1 of the log barrier needs several increments"
    );
    let ess = col("ess")[1].unwrap();
    assert!(ess >= 0.5 * 3000.0, "ESS after step 1 = {ess}");
    let acc = col("temper_acceptance")[1].unwrap();
    assert!(acc > 0.0 && acc < 1.0, "acceptance {acc}");
    let distinct = col("temper_distinct")[1].unwrap();
    assert!(distinct > 1.0 && distinct <= 3000.0, "distinct {distinct}");
    // An untempered run has neither the keys nor the columns.
    let o = run_tempered(dir.path(), "b.parquet", &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let b = cito::io::ReadTable::open(&dir.path().join("b.parquet")).unwrap();
    assert_eq!(b.meta("cito.tempering"), None);
    assert!(!b.has_column("temper_increments"));
}

/// Bad tempering flags are clear errors (exit 2, nothing written): α outside (0, 1)
/// (NaN included), zero sweeps or lag, tempering with the guided proposal, a model
/// without a potential, and `--tempering-moves` without `--tempering`.
#[test]
fn bad_tempering_flags_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    for (extra, needle) in [
        (&["--tempering", "1"][..], "--tempering 1"),
        (&["--tempering", "0"][..], "--tempering 0"),
        (&["--tempering", "-0.5"][..], "--tempering -0.5"),
        (&["--tempering", "NaN"][..], "--tempering NaN"),
        (
            &["--tempering", "0.5", "--tempering-moves", "0"][..],
            "--tempering-moves",
        ),
        (
            &["--tempering", "0.5", "--tempering-lag", "0"][..],
            "--tempering-lag",
        ),
        (
            &["--tempering", "0.5", "--proposal", "guided"][..],
            "option of the bootstrap proposal",
        ),
        (&["--tempering-moves", "3"][..], "--tempering"),
    ] {
        let o = run_tempered(dir.path(), "bad.parquet", extra);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{extra:?}: {}", stderr(&o));
        assert!(!dir.path().join("bad.parquet").exists(), "{extra:?}");
    }
    let out = dir.path().join("free.parquet");
    let o = cito(&[
        "run",
        scenario_path("linear-free.toml").to_str().unwrap(),
        "--sampler",
        "weighted",
        "--tempering",
        "0.5",
        "--paths",
        "100",
        "--steps",
        "3",
        "--seed",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("needs a potential"), "{}", stderr(&o));
    assert!(!out.exists());
}

/// `cito validate --suite data/validation/tempered.toml` at CI size (α = 0.01,
/// N = 1000 × R = 20, K = 20, seed 1) passes with both tempered cases listed; its twin,
/// the Monte Carlo drift's `A` scaled by 1.5, fails (exit 1) in both cases.
#[test]
fn the_tempered_suite_passes_and_its_twin_fails() {
    let run = |extra: &[&str]| suite_at_ci_size("tempered.toml", extra);
    let o = run(&[]);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
    for case in [
        "linear-target/weighted/tempered",
        "linear-4d-target/weighted/tempered",
    ] {
        assert!(out.contains(case), "{case} missing:\n{out}");
    }
    let o = run(&["--perturb", "drift=1.5"]);
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert_eq!(o.status.code(), Some(1), "{out}{}", stderr(&o));
    for case in [
        "linear-target/weighted/tempered ",
        "linear-4d-target/weighted/tempered ",
    ] {
        assert!(
            out.lines()
                .any(|l| l.starts_with(case) && l.trim_end().ends_with("FAIL")),
            "no failing test of {case}:\n{out}"
        );
    }
}
