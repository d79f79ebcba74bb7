//! `cito validate` and `cito plan` end to end: the bundled suites at CI size, the
//! report, exit codes, errors.

mod common;

use common::{cito, scenario_path, stderr};
use std::path::PathBuf;

fn suite(name: &str) -> PathBuf {
    common::suite_path(name)
}

fn stdout(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn meta<'a>(m: &'a [(String, String)], key: &str) -> &'a str {
    m.iter()
        .find(|(k, _)| k == key)
        .map(|(_, v)| v.as_str())
        .unwrap_or_else(|| panic!("no metadata {key}"))
}

/// The exact suite at CI size (α = 0.01, N = 1000, weighted R = 20 × 1000 with each
/// proposal, K = 20, seed 1) passes with exit 0, every case and statistic listed.
#[test]
fn exact_suite_passes_at_ci_size() {
    let o = exact_suite("exact.toml", &[]);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
    for case in [
        "linear-free/free",
        "linear-target/weighted",
        "linear-target/weighted/guided",
        "linear-target/closed-loop",
        "linear-4d-target/free",
        "linear-4d-target/weighted",
        "linear-4d-target/weighted/guided",
        "linear-4d-target/closed-loop",
    ] {
        assert!(out.contains(case), "{case} missing:\n{out}");
    }
    for stat in [
        "mean-chi2",
        "cov-lr",
        "u-mean-chi2",
        "mean-hotelling",
        "cov-hotelling",
        "logz-t",
    ] {
        assert!(out.contains(stat), "{stat} missing:\n{out}");
    }
    assert!(out.contains("run: PASS"), "{out}");
}

/// Twin of [`exact_suite_passes_at_ci_size`]: the same suite and sizes with the
/// Monte Carlo drift's `A` scaled by 1.5 exits 1, and both weighted cases of
/// `linear-target` (bootstrap and guided) have a failing test.
#[test]
fn exact_suite_fails_on_a_wrong_model() {
    let o = exact_suite("exact.toml", &["--perturb", "drift=1.5"]);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(1), "{out}{}", stderr(&o));
    assert!(out.contains("run: FAIL"), "{out}");
    for case in ["linear-target/weighted ", "linear-target/weighted/guided "] {
        assert!(
            out.lines()
                .any(|l| l.starts_with(case) && l.trim_end().ends_with("FAIL")),
            "no failing test of {case}:\n{out}"
        );
    }
}

/// The m = 8 exact suite (`exact-8d.toml`: free, weighted, closed-loop on
/// `linear-8d-target`) at CI size: α = 0.01, N = 1000 (weighted R = 20 × 1000),
/// K = 20, seed 1, passes with exit 0, every case listed.
#[test]
fn exact_8d_suite_passes_at_ci_size() {
    let o = exact_suite("exact-8d.toml", &[]);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
    for case in [
        "linear-8d-target/free",
        "linear-8d-target/weighted",
        "linear-8d-target/closed-loop",
    ] {
        assert!(out.contains(case), "{case} missing:\n{out}");
    }
    assert!(out.contains("run: PASS"), "{out}");
}

/// Twin of [`exact_8d_suite_passes_at_ci_size`]: the same suite, sizes and seed with
/// the Monte Carlo drift's `A` scaled by 1.5 exits 1, and every sampler's case fails.
#[test]
fn exact_8d_suite_fails_on_a_wrong_model() {
    let o = exact_suite("exact-8d.toml", &["--perturb", "drift=1.5"]);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(1), "{out}{}", stderr(&o));
    assert!(out.contains("run: FAIL"), "{out}");
    for sampler in ["free", "weighted", "closed-loop"] {
        let case = format!("linear-8d-target/{sampler}");
        assert!(
            out.lines()
                .any(|l| l.starts_with(&case) && l.trim_end().ends_with("FAIL")),
            "no failing test of {case}:\n{out}"
        );
    }
}

/// `cito validate --suite SUITE --paths 1000 --steps 20 --seed 1 EXTRA…`, the CI size
/// of the exact suites.
fn exact_suite(suite_file: &str, extra: &[&str]) -> std::process::Output {
    common::suite_at_ci_size(suite_file, extra)
}

/// A single case with a report: α = 0.01, N = 2000, K = 40, every 4th step, seed 7.
/// The report has one row per checked step and statistic (tests and closure), raw
/// and adjusted p-values, and the metadata of the run.
#[test]
fn single_case_report() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("sub/report.parquet");
    let sc = scenario_path("linear-target.toml");
    let o = cito(&[
        "validate",
        sc.to_str().unwrap(),
        "--sampler",
        "closed-loop",
        "--paths",
        "2000",
        "--seed",
        "7",
        "--steps",
        "40",
        "--every",
        "4",
        "--report",
        report.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}{}", stdout(&o), stderr(&o));
    let (t, m) = cito::io::read_parquet(&report).unwrap();
    for c in [
        "case",
        "statistic",
        "step",
        "t",
        "value",
        "df1",
        "df2",
        "p_raw",
        "p_adjusted",
        "reject",
        "se",
        "n_paths",
        "ess",
    ] {
        assert!(t.column(c).is_some(), "column {c}");
    }
    assert_eq!(meta(&m, "cito.kind"), "validation");
    assert_eq!(meta(&m, "cito.scenario_name"), "linear-target");
    assert_eq!(meta(&m, "cito.case.0.sampler"), "closed-loop");
    assert_eq!(meta(&m, "cito.case.0.seed"), "7");
    assert_eq!(meta(&m, "cito.case.0.paths"), "2000");
    assert_eq!(meta(&m, "cito.alpha"), "0.01");
    assert_eq!(meta(&m, "cito.verdict"), "pass");
    assert!(meta(&m, "cito.statistics").contains("1=mean-chi2"));
    let steps = t.column("step").unwrap().as_u64().unwrap();
    assert!(steps.iter().all(|k| k % 4 == 0));
    let stat = t.column("statistic").unwrap().as_u64().unwrap();
    let p = t.column("p_raw").unwrap().as_f64().unwrap();
    let q = t.column("p_adjusted").unwrap().as_f64().unwrap();
    // Steps 4..40 checked: 10 steps × (mean, cov, control, closure mean, closure cov),
    // step 0 degenerate (C₀ = 0).
    assert_eq!(stat.iter().filter(|&&s| s == 1).count(), 10);
    assert_eq!(stat.iter().filter(|&&s| s == 3).count(), 10);
    let n_tests: usize = meta(&m, "cito.n_tests").parse().unwrap();
    assert_eq!(n_tests, 30);
    for i in 0..t.num_rows() {
        match (p[i], q[i]) {
            (Some(a), Some(b)) => assert!(b >= a && b <= 1.0),
            (None, None) => assert!(stat[i] >= 7),
            other => panic!("row {i}: {other:?}"),
        }
    }
    // The same run again gives the same bytes.
    let again = dir.path().join("again.parquet");
    let o = cito(&[
        "validate",
        sc.to_str().unwrap(),
        "--sampler",
        "closed-loop",
        "--paths",
        "2000",
        "--seed",
        "7",
        "--steps",
        "40",
        "--every",
        "4",
        "--report",
        again.to_str().unwrap(),
        "--threads",
        "1",
    ]);
    assert_eq!(o.status.code(), Some(0));
    assert_eq!(
        std::fs::read(&report).unwrap(),
        std::fs::read(&again).unwrap()
    );
}

/// The paper suite at a tiny size (N = 300, weighted R = 20 × 300, K = 30, every
/// 10th step): closure errors reported for every case, no verdict, exit 0.
#[test]
fn paper_suite_reports_closure_errors() {
    let s = suite("paper.toml");
    let o = cito(&[
        "validate",
        "--suite",
        s.to_str().unwrap(),
        "--paths",
        "300",
        "--steps",
        "30",
    ]);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
    assert!(out.contains("closure error"), "{out}");
    assert!(
        out.contains("closure-mean") && out.contains("closure-cov"),
        "{out}"
    );
    assert!(out.contains("closure-logz"), "{out}");
    assert!(out.contains("run: no test"), "{out}");
    assert!(out.contains("paper-double-well/closed-loop"), "{out}");
}

/// `--expect-exact` turns the closure into a test: the paper's free scenario (N =
/// 2000, K = 200, seed 1) fails, exit 1 — its reference covariance is far off.
#[test]
fn expect_exact_fails_a_non_exact_case() {
    let sc = scenario_path("paper-free.toml");
    let o = cito(&[
        "validate",
        sc.to_str().unwrap(),
        "--sampler",
        "free",
        "--paths",
        "2000",
        "--seed",
        "1",
        "--steps",
        "200",
        "--expect-exact",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}{}", stdout(&o), stderr(&o));
    assert!(stdout(&o).contains("tested by --expect-exact"));
}

/// `--calibrate` at CI size: α = 0.01, `linear-free` free, N = 500, K = 10, 40 seeds
/// from 3: prints the rate and its 99 % interval, which contains α (exit 0).
#[test]
fn calibrate_prints_the_size() {
    let sc = scenario_path("linear-free.toml");
    let o = cito(&[
        "validate",
        sc.to_str().unwrap(),
        "--sampler",
        "free",
        "--paths",
        "500",
        "--seed",
        "3",
        "--steps",
        "10",
        "--calibrate",
        "--seeds",
        "40",
    ]);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
    assert!(out.contains("40 seeds (3..=42)"), "{out}");
    assert!(out.contains("99 % Clopper–Pearson interval"), "{out}");
    assert!(
        out.contains("calibrated (the interval contains α)"),
        "{out}"
    );
}

/// Twin of [`calibrate_prints_the_size`]: α = 0.01, N = 1000, K = 30, 20 seeds from 3,
/// `--perturb drift=1.2` measures power: every run rejects.
#[test]
fn calibrate_measures_power() {
    let sc = scenario_path("linear-free.toml");
    let o = cito(&[
        "validate",
        sc.to_str().unwrap(),
        "--sampler",
        "free",
        "--paths",
        "1000",
        "--seed",
        "3",
        "--steps",
        "30",
        "--calibrate",
        "--seeds",
        "20",
        "--perturb",
        "drift=1.2",
    ]);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
    assert!(
        out.contains("power (perturbed model): 20 of 20 runs rejected"),
        "{out}"
    );
}

#[test]
fn errors_exit_2_and_name_the_problem() {
    let sc = scenario_path("linear-free.toml");
    let sc = sc.to_str().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (
            &["validate", sc, "--paths", "10", "--seed", "1"],
            "--sampler",
        ),
        (
            &["validate", sc, "--sampler", "free", "--seed", "1"],
            "--paths",
        ),
        (
            &[
                "validate",
                sc,
                "--sampler",
                "free",
                "--paths",
                "10",
                "--seed",
                "1",
                "--perturb",
                "z=2",
            ],
            "unknown knob",
        ),
        (
            &[
                "validate",
                sc,
                "--sampler",
                "closed-loop",
                "--paths",
                "10",
                "--seed",
                "1",
            ],
            "potential",
        ),
        (
            &[
                "validate",
                sc,
                "--sampler",
                "free",
                "--paths",
                "10",
                "--seed",
                "1",
                "--perturb",
                "target=2",
            ],
            "quadratic-target",
        ),
        (
            &[
                "validate",
                sc,
                "--sampler",
                "free",
                "--paths",
                "10",
                "--seed",
                "1",
                "--alpha",
                "2",
            ],
            "--alpha",
        ),
        (
            &["validate", "--suite", "/nonexistent/suite.toml"],
            "suite.toml",
        ),
        (&["plan", sc, "--sampler", "free"], "--half-width"),
    ];
    for (args, needle) in cases {
        let o = cito(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
    }
    // A bad report path fails before any work and leaves nothing.
    let dir = tempfile::tempdir().unwrap();
    let o = cito(&[
        "validate",
        sc,
        "--sampler",
        "free",
        "--paths",
        "10",
        "--seed",
        "1",
        "--report",
        dir.path().to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--report"));
}

#[test]
fn plan_half_width_and_detect() {
    let sc = scenario_path("linear-free.toml");
    let o = cito(&[
        "plan",
        sc.to_str().unwrap(),
        "--sampler",
        "free",
        "--half-width",
        "0.01",
    ]);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
    // 2002 means, z at 0.01 / 4004: N = ⌈(z / 0.01)²⌉.
    assert!(out.contains("2002 checked mean coordinates"), "{out}");
    assert!(out.contains("paths needed: N = "), "{out}");
    let o = cito(&[
        "plan",
        sc.to_str().unwrap(),
        "--sampler",
        "free",
        "--detect",
        "q=1.05",
        "--power",
        "0.99",
    ]);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
    assert!(out.contains("cov-lr"), "{out}");
    assert!(out.contains("paths needed (sufficient"), "{out}");
    let tgt = scenario_path("linear-target.toml");
    let o = cito(&[
        "plan",
        tgt.to_str().unwrap(),
        "--sampler",
        "weighted",
        "--half-width",
        "0.05",
        "--steps",
        "20",
        "--pilot-paths",
        "300",
    ]);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
    assert!(out.contains("variance inflation"), "{out}");
    assert!(out.contains("per replicate"), "{out}");
}

/// The full calibration (measured result in the README): α = 0.01, the exact suite at
/// N = 5000 (weighted R = 20 × 5000), K = 100, 200 seeds from 1. The 99 % interval of
/// the run-level rejection rate must contain α.
#[test]
#[ignore = "about 10 minutes on 2 cores"]
fn full_calibration() {
    let s = suite("exact.toml");
    let o = cito(&[
        "validate",
        "--suite",
        s.to_str().unwrap(),
        "--paths",
        "5000",
        "--steps",
        "100",
        "--seed",
        "1",
        "--calibrate",
        "--seeds",
        "200",
    ]);
    let out = stdout(&o);
    eprintln!("{out}");
    assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
}

/// Power (measured result in the README): α = 0.01, the power suite (N = 1e5 paths
/// per case, weighted 20 × 5000, K = 100), 50 seeds from 1, Q and then the drift
/// scaled by 1.05: the suite rejects in at least 99 % of the runs.
#[test]
#[ignore = "about 15 minutes on 2 cores"]
fn full_power() {
    let s = suite("power.toml");
    for p in ["q=1.05", "drift=1.05"] {
        let o = cito(&[
            "validate",
            "--suite",
            s.to_str().unwrap(),
            "--perturb",
            p,
            "--calibrate",
            "--seeds",
            "50",
            "--seed",
            "1",
        ]);
        let out = stdout(&o);
        eprintln!("{out}");
        assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
        let line = out.lines().find(|l| l.starts_with("power")).unwrap();
        let k: u64 = line.split_whitespace().nth(3).unwrap().parse().unwrap();
        assert!(k >= 50 * 99 / 100, "{p}: {line}");
    }
}
