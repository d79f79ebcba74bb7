//! `cito compare`: runs checked against each other, each test with its twin that
//! must reject. Every test states α (the default 0.01, family-wise over all its
//! entries and steps), N and the seeds.

mod common;

use common::{cito, scenario_path, stderr};
use std::path::{Path, PathBuf};

/// `cito run SCENARIO --sampler S --paths N --steps K --seed SEED` into `dir`, with
/// `extra` flags; returns the file.
fn run(
    dir: &Path,
    scenario: &str,
    sampler: &str,
    n: u32,
    k: u32,
    seed: u64,
    extra: &[&str],
) -> PathBuf {
    let out = dir.join(format!(
        "{}-{sampler}-{seed}-{}.parquet",
        scenario.trim_end_matches(".toml"),
        extra.join("").replace(['-', '=', '.'], "")
    ));
    let s = scenario_path(scenario);
    let (n, k, seed) = (n.to_string(), k.to_string(), seed.to_string());
    let mut a = vec![
        "--quiet",
        "run",
        s.to_str().unwrap(),
        "--sampler",
        sampler,
        "--paths",
        &n,
        "--steps",
        &k,
        "--seed",
        &seed,
        "--out",
        out.to_str().unwrap(),
    ];
    a.extend_from_slice(extra);
    let o = cito(&a);
    assert!(o.status.success(), "cito run: {}", stderr(&o));
    out
}

/// `cito compare FILES… [--against …]`: (exit code, stdout, stderr).
fn compare(files: &[&Path], against: &[&Path]) -> (i32, String, String) {
    let mut a: Vec<&str> = vec!["compare"];
    a.extend(files.iter().map(|p| p.to_str().unwrap()));
    if !against.is_empty() {
        a.push("--against");
        a.extend(against.iter().map(|p| p.to_str().unwrap()));
    }
    let o = cito(&a);
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        stderr(&o),
    )
}

/// Two free runs of the Van der Pol model (N = 4000, K = 100, seeds 1 and 2) agree
/// by their own standard errors (α = 0.01 over 400 tests); the twin: seed 2 run with
/// `mu = 0.6` instead of 0.5 is rejected.
#[test]
fn two_free_runs_agree_and_a_changed_model_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let a = run(dir.path(), "van-der-pol.toml", "free", 4000, 100, 1, &[]);
    let b = run(dir.path(), "van-der-pol.toml", "free", 4000, 100, 2, &[]);
    let (code, out, err) = compare(&[&a, &b], &[]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(
        out.contains("two-sample z") && out.contains("verdict: agree"),
        "{out}"
    );
    // The printed worst |z| of each mean is max_k |a − b| / √(var_a/ESS_a + var_b/ESS_b),
    // computed here from the files themselves.
    for s in ["x", "v"] {
        let col = |path: &Path, name: &str| -> Vec<f64> {
            let t = cito::io::ReadTable::open(path).unwrap();
            t.opt_f64_column(name).unwrap()[1..]
                .iter()
                .map(|v| v.unwrap())
                .collect()
        };
        let (ma, mb) = (col(&a, &format!("mean_{s}")), col(&b, &format!("mean_{s}")));
        let cov = format!("cov_{s}_{s}");
        let (va, vb) = (col(&a, &cov), col(&b, &cov));
        let (ea, eb) = (col(&a, "ess"), col(&b, "ess"));
        let worst = (0..ma.len())
            .map(|k| (ma[k] - mb[k]).abs() / (va[k] / ea[k] + vb[k] / eb[k]).sqrt())
            .fold(0.0, f64::max);
        let row: Vec<&str> = out
            .lines()
            .find(|l| l.split_whitespace().next() == Some(&format!("mean_{s}")))
            .unwrap_or_else(|| panic!("no row mean_{s}: {out}"))
            .split_whitespace()
            .collect();
        assert_eq!(row[2], format!("{worst:.2}"), "mean_{s}: {out}");
    }
    let c = run(
        dir.path(),
        "van-der-pol.toml",
        "free",
        4000,
        100,
        2,
        &["--set", "mu=0.6"],
    );
    let (code, out, err) = compare(&[&a, &c], &[]);
    assert_eq!(code, 1, "{out}{err}");
    assert!(
        out.contains("verdict: DISAGREE") && out.contains("mu=0.6"),
        "{out}"
    );
}

/// Eight free runs (Van der Pol, N = 2000, K = 50, seeds 1–8) scatter as their own
/// standard errors say (χ²(7) per entry, α = 0.01 over 100 tests), and the printed
/// inflation (the spread over the mean own variance, median over the steps; 0.91 and
/// 0.50 here, its spread over sets of eight runs is wide) is within [0.25, 4]: a gross
/// error (a missing square, a wrong column) would leave it; the exact wiring of
/// `var/ESS` is checked in the two-run test. The twin: five bootstrap weighted runs
/// of the log barrier (N = 2000, K = 20, seeds 1–5), whose ESS-based errors are known
/// to be far too small, are rejected.
#[test]
fn free_runs_have_honest_errors_and_a_collapsed_particle_system_has_not() {
    let dir = tempfile::tempdir().unwrap();
    let free: Vec<PathBuf> = (1..=8)
        .map(|s| run(dir.path(), "van-der-pol.toml", "free", 2000, 50, s, &[]))
        .collect();
    let refs: Vec<&Path> = free.iter().map(PathBuf::as_path).collect();
    let (code, out, err) = compare(&refs, &[]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(
        out.contains("χ²(R−1)") && out.contains("inflation"),
        "{out}"
    );
    for entry in ["mean_x", "mean_v"] {
        let row: Vec<&str> = out
            .lines()
            .find(|l| l.split_whitespace().next() == Some(entry))
            .unwrap_or_else(|| panic!("no row {entry}: {out}"))
            .split_whitespace()
            .collect();
        let inflation: f64 = row[6].parse().unwrap();
        assert!(
            (0.25..=4.0).contains(&inflation),
            "{entry}: {inflation}\n{out}"
        );
    }
    // A set of the spread test must be one setting: a weighted run among free ones
    // is refused.
    let w = run(dir.path(), "van-der-pol.toml", "weighted", 2000, 50, 9, &[]);
    let (code, _, err) = compare(&[&free[0], &w, &free[1]], &[]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("runs of one setting") && err.contains("--against"),
        "{err}"
    );
    let boot: Vec<PathBuf> = (1..=5)
        .map(|s| {
            run(
                dir.path(),
                "paper-log-barrier.toml",
                "weighted",
                2000,
                20,
                s,
                &[],
            )
        })
        .collect();
    let refs: Vec<&Path> = boot.iter().map(PathBuf::as_path).collect();
    let (code, out, err) = compare(&refs, &[]);
    assert_eq!(code, 1, "{out}{err}");
    assert!(
        out.contains("scatter more than their own standard errors"),
        "{out}"
    );
}

/// The bootstrap and the tempered weighted samplers estimate the same quantities:
/// on `linear-target` (N = 1000, K = 10; bootstrap seeds 1–4, tempered seeds 11–14,
/// `--tempering 0.9`) Welch's t finds no difference (α = 0.01 over the means,
/// variances and log Ẑ of 10 steps); the twin: the free sampler's runs (seeds 21–24)
/// against the bootstrap's are rejected (they are another distribution).
#[test]
fn two_samplers_of_one_target_agree_and_the_free_process_does_not() {
    let dir = tempfile::tempdir().unwrap();
    let sc = "linear-target.toml";
    let boot: Vec<PathBuf> = (1..=4)
        .map(|s| run(dir.path(), sc, "weighted", 1000, 10, s, &[]))
        .collect();
    let temp: Vec<PathBuf> = (11..=14)
        .map(|s| {
            let o = dir.path().join(format!("tempered-{s}.parquet"));
            let p = scenario_path(sc);
            let seed = s.to_string();
            let args = [
                "--quiet",
                "run",
                p.to_str().unwrap(),
                "--sampler",
                "weighted",
                "--paths",
                "1000",
                "--steps",
                "10",
                "--seed",
                &seed,
                "--tempering",
                "0.9",
                "--out",
                o.to_str().unwrap(),
            ];
            let r = cito(&args);
            assert!(r.status.success(), "{}", stderr(&r));
            o
        })
        .collect();
    let free: Vec<PathBuf> = (21..=24)
        .map(|s| run(dir.path(), sc, "free", 1000, 10, s, &[]))
        .collect();
    let b: Vec<&Path> = boot.iter().map(PathBuf::as_path).collect();
    let t: Vec<&Path> = temp.iter().map(PathBuf::as_path).collect();
    let f: Vec<&Path> = free.iter().map(PathBuf::as_path).collect();
    let (code, out, err) = compare(&t, &b);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("Welch") && out.contains("log_z"), "{out}");
    let (code, out, err) = compare(&f, &b);
    assert_eq!(code, 1, "{out}{err}");
    assert!(out.contains("verdict: DISAGREE"), "{out}");
}

/// What cannot be compared is refused with exit code 2 and a message naming the
/// file(s) and what is wrong.
#[test]
fn bad_inputs_are_refused_naming_the_files() {
    let dir = tempfile::tempdir().unwrap();
    let a = run(dir.path(), "linear-target.toml", "free", 200, 5, 1, &[]);
    let b = run(dir.path(), "linear-target.toml", "free", 200, 5, 2, &[]);
    let short = run(dir.path(), "linear-target.toml", "free", 200, 4, 3, &[]);
    let other = run(dir.path(), "van-der-pol.toml", "free", 200, 5, 4, &[]);
    let a_again = dir.path().join("copy.parquet");
    std::fs::copy(&a, &a_again).unwrap();
    let expect_error = |files: &[&Path], against: &[&Path], needles: &[&str]| {
        let (code, out, err) = compare(files, against);
        assert_eq!(code, 2, "{out}{err}");
        for n in needles {
            assert!(err.contains(n), "`{n}` not in: {err}");
        }
    };
    expect_error(&[&a], &[], &["two runs or more"]);
    expect_error(
        &[&a, &a_again],
        &[],
        &["copy.parquet", "both have seed 1", "independent"],
    );
    expect_error(&[&a, &other], &[], &["states", "van-der-pol-free-4"]);
    expect_error(&[&a, &short], &[], &["steps 1..=5", "1..=4"]);
    expect_error(&[&a, &b], &[&short], &["steps"]);
    let moments = dir.path().join("moments.parquet");
    let s = scenario_path("linear-target.toml");
    let o = cito(&[
        "moments",
        s.to_str().unwrap(),
        "--out",
        moments.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    expect_error(
        &[&a, &moments],
        &[],
        &["moments.parquet", "not a run's statistics"],
    );
    // Without the variances (`--stats mean`) a mean has no own error: nothing to test.
    let m1 = run(
        dir.path(),
        "linear-target.toml",
        "free",
        200,
        5,
        5,
        &["--stats", "mean"],
    );
    let m2 = run(
        dir.path(),
        "linear-target.toml",
        "free",
        200,
        5,
        6,
        &["--stats", "mean"],
    );
    expect_error(
        &[&m1, &m2],
        &[],
        &["nothing to test", "--stats mean", "--against"],
    );
    let missing = dir.path().join("nowhere.parquet");
    expect_error(&[&a, &missing], &[], &["nowhere.parquet"]);
    // `cito compare FIRST SECOND FLAGS…`.
    let with_flags = |first: &Path, second: &Path, flags: &[&str]| {
        let mut args = vec!["compare", first.to_str().unwrap(), second.to_str().unwrap()];
        args.extend_from_slice(flags);
        cito(&args)
    };
    let o = with_flags(&a, &b, &["--alpha", "1.5"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--alpha 1.5"), "{}", stderr(&o));
    let o = with_flags(&a, &b, &["--against", short.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let o = with_flags(&a, &b, &["--from-step", "9"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--from-step 9"), "{}", stderr(&o));
    let o = with_flags(&a, &b, &["--from-step", "4", "--to-step", "2"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("before --from-step 4"),
        "{}",
        stderr(&o)
    );
    // Runs of different lengths compare over the steps they share.
    let o = with_flags(&a, &short, &["--to-step", "4"]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
    assert!(out.contains("steps 1..=4"), "{out}");
}
