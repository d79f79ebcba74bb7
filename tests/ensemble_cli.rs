//! `cito run` end to end: reproducibility, schema, errors.

mod common;
use common::*;

fn run(args: &[&str]) -> std::process::Output {
    let mut a = vec!["run"];
    a.extend_from_slice(args);
    a.push("--quiet");
    cito(&a)
}

fn bytes(p: &std::path::Path) -> Vec<u8> {
    std::fs::read(p).unwrap()
}

const CASES: [(&str, &str); 3] = [
    ("free", "paper-free.toml"),
    ("weighted", "paper-quadratic-target.toml"),
    ("closed-loop", "paper-quadratic-target.toml"),
];

/// The same scenario and seed give the same bytes with 1 and 2 threads, for every
/// sampler, statistics and paths alike; another seed gives other bytes.
#[test]
fn one_and_two_threads_give_identical_files() {
    let dir = tempfile::tempdir().unwrap();
    for (sampler, scenario) in CASES {
        let sc = scenario_path(scenario);
        let mut outs = Vec::new();
        for (threads, seed) in [("1", "3"), ("2", "3"), ("2", "4")] {
            let out = dir
                .path()
                .join(format!("{sampler}-{threads}-{seed}.parquet"));
            let paths = dir
                .path()
                .join(format!("{sampler}-{threads}-{seed}-paths.parquet"));
            let o = run(&[
                sc.to_str().unwrap(),
                "--sampler",
                sampler,
                "--paths",
                "9000",
                "--steps",
                "60",
                "--seed",
                seed,
                "--threads",
                threads,
                "--block",
                "1024",
                "--out",
                out.to_str().unwrap(),
                "--paths-out",
                paths.to_str().unwrap(),
                "--paths-keep",
                "5",
                "--paths-every",
                "7",
            ]);
            assert!(o.status.success(), "{sampler}: {}", stderr(&o));
            outs.push((bytes(&out), bytes(&paths)));
        }
        assert!(outs[0] == outs[1], "{sampler}: 1 and 2 threads differ");
        assert!(
            outs[1].0 != outs[2].0,
            "{sampler}: the seed did not change the statistics"
        );
    }
}

/// The noise of path i depends only on (seed, i): the recorded paths of the free and
/// closed-loop samplers do not depend on the block size.
#[test]
fn recorded_paths_do_not_depend_on_the_block_size() {
    let dir = tempfile::tempdir().unwrap();
    for (sampler, scenario) in [CASES[0], CASES[2]] {
        let mut got = Vec::new();
        for block in ["64", "4096"] {
            let out = dir.path().join(format!("{sampler}-{block}.parquet"));
            let paths = dir.path().join(format!("{sampler}-{block}-paths.parquet"));
            let o = run(&[
                scenario_path(scenario).to_str().unwrap(),
                "--sampler",
                sampler,
                "--paths",
                "300",
                "--steps",
                "20",
                "--seed",
                "9",
                "--block",
                block,
                "--out",
                out.to_str().unwrap(),
                "--paths-out",
                paths.to_str().unwrap(),
                "--paths-keep",
                "200",
            ]);
            assert!(o.status.success(), "{}", stderr(&o));
            let (t, _) = cito::io::read_parquet(&paths).unwrap();
            got.push(t);
        }
        assert_eq!(got[0], got[1], "{sampler}");
        assert_eq!(got[0].num_rows(), 200 * 21);
    }
}

/// A weighted run's paths file: `(step, path) → (ancestor, log_w)` of every particle.
fn ancestry(
    dir: &std::path::Path,
    name: &str,
    n: usize,
    threshold: &str,
    every: &str,
) -> std::collections::BTreeMap<(u64, u64), (u64, Option<f64>)> {
    let out = dir.join(format!("{name}.parquet"));
    let paths = dir.join(format!("{name}-paths.parquet"));
    let o = run(&[
        scenario_path("paper-quadratic-target.toml")
            .to_str()
            .unwrap(),
        "--sampler",
        "weighted",
        "--paths",
        &n.to_string(),
        "--steps",
        "12",
        "--seed",
        "5",
        "--block",
        "64",
        "--resample-threshold",
        threshold,
        "--out",
        out.to_str().unwrap(),
        "--paths-out",
        paths.to_str().unwrap(),
        "--paths-keep",
        &n.to_string(),
        "--paths-every",
        every,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let t = cito::io::ReadTable::open(&paths).unwrap();
    let (path, step) = (t.u64_column("path").unwrap(), t.u64_column("step").unwrap());
    let anc = t.u64_column("ancestor").unwrap();
    let log_w = t.opt_f64_column("log_w").unwrap();
    (0..path.len())
        .map(|r| ((step[r], path[r]), (anc[r], log_w[r])))
        .collect()
}

/// The `ancestor` column of a weighted run (N = 500 in blocks of 64, resampling at
/// every step, systematic): at step 0 every particle is its own ancestor; at each later
/// step the ancestors do not decrease along the slots, and particle i of the step
/// before has ⌊N w̄ᵢ⌋ or ⌈N w̄ᵢ⌉ children (w̄ from that step's `log_w`), the systematic
/// scheme's property; recorded every 3rd step, the ancestors are the composition of
/// the three one-step ancestries of the same run; with no resampling every particle is
/// its own ancestor. Failure modes: ancestors of the wrong step (off by one
/// resampling), not composed over unrecorded steps, or block-local indices.
#[test]
fn weighted_paths_record_each_particles_ancestor() {
    let dir = tempfile::tempdir().unwrap();
    let n = 500u64;
    let one = ancestry(dir.path(), "every1", n as usize, "1", "1");
    for j in 0..n {
        assert_eq!(one[&(0, j)].0, j, "step 0, slot {j}");
    }
    for k in 1..=12u64 {
        let anc: Vec<u64> = (0..n).map(|j| one[&(k, j)].0).collect();
        assert!(anc.windows(2).all(|w| w[0] <= w[1]), "step {k}: {anc:?}");
        let lw: Vec<f64> = (0..n)
            .map(|i| one[&(k - 1, i)].1.unwrap_or(f64::NEG_INFINITY))
            .collect();
        let max = lw.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let w: Vec<f64> = lw.iter().map(|l| (l - max).exp()).collect();
        let total: f64 = w.iter().sum();
        for i in 0..n {
            let children = anc.iter().filter(|&&a| a == i).count() as f64;
            let expected = n as f64 * w[i as usize] / total;
            assert!(
                (children - expected).abs() < 1.0 + 1e-9,
                "step {k}, particle {i}: {children} children, N w = {expected}"
            );
        }
    }
    let third = ancestry(dir.path(), "every3", n as usize, "1", "3");
    for k in [3u64, 6, 9, 12] {
        for j in 0..n {
            let composed = (k - 2..=k).rev().fold(j, |slot, s| one[&(s, slot)].0);
            assert_eq!(third[&(k, j)].0, composed, "step {k}, slot {j}");
        }
    }
    assert!(
        !third.contains_key(&(4, 0)),
        "--paths-every 3 recorded step 4"
    );
    let never = ancestry(dir.path(), "never", n as usize, "0", "1");
    assert!(never.iter().all(|(&(_, j), &(a, _))| a == j));
}

#[test]
fn statistics_schema_and_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("w.parquet");
    let o = run(&[
        scenario_path("paper-quadratic-target.toml")
            .to_str()
            .unwrap(),
        "--sampler",
        "weighted",
        "--paths",
        "2000",
        "--steps",
        "30",
        "--seed",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (t, meta) = cito::io::read_parquet(&out).unwrap();
    assert_eq!(t.num_rows(), 31);
    for c in [
        "step",
        "t",
        "mean_x1",
        "cov_x1_x2",
        "n_paths",
        "n_failed",
        "ess",
        "resampled",
        "log_z_step",
        "log_z",
        "u_mean_x1",
        "u_cov_x1_x2",
    ] {
        assert!(t.column(c).is_some(), "missing {c}");
    }
    assert!(
        f64_column(&t, "u_mean_x1").iter().all(Option::is_none),
        "weighted has no control"
    );
    assert_eq!(f64_column(&t, "log_z")[0], Some(0.0));
    let get = |k: &str| meta.iter().find(|(a, _)| a == k).map(|(_, v)| v.as_str());
    assert_eq!(get("cito.kind"), Some("ensemble"));
    assert_eq!(get("cito.sampler"), Some("weighted"));
    assert_eq!(get("cito.seed"), Some("1"));
    assert_eq!(get("cito.paths"), Some("2000"));
    assert_eq!(get("cito.block"), Some("4096"));
    assert!(get("cito.scenario").unwrap().contains("quadratic-target"));
    assert!(
        meta.iter().all(|(k, _)| !k.contains("thread")),
        "no thread count in the metadata"
    );

    let out = dir.path().join("c.parquet");
    let o = run(&[
        scenario_path("paper-quadratic-target.toml")
            .to_str()
            .unwrap(),
        "--sampler",
        "closed-loop",
        "--paths",
        "500",
        "--steps",
        "10",
        "--seed",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (t, _) = cito::io::read_parquet(&out).unwrap();
    assert_eq!(
        f64_column(&t, "u_mean_x1")[0],
        None,
        "no control before the first step"
    );
    assert!(f64_column(&t, "u_mean_x1")[1].is_some());
    assert!(f64_column(&t, "log_z").iter().all(Option::is_none));
    assert!(
        t.column("resampled")
            .unwrap()
            .as_bool()
            .unwrap()
            .iter()
            .all(Option::is_none)
    );
    // Closed-loop paths start at x̂₀: no spread at step 0, hence no covariance.
    assert_eq!(f64_column(&t, "cov_x1_x1")[0], Some(0.0));
}

/// Closed-loop paths drawn from N(x̂₀, P₀) on the log barrier start partly outside the
/// domain: they are counted and dropped (never a NaN in the output), or, with
/// --strict, the run stops naming the step and the path.
#[test]
fn failed_paths_are_counted_or_fatal() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("b.parquet");
    let sc = scenario_path("paper-log-barrier.toml");
    let args = [
        sc.to_str().unwrap(),
        "--sampler",
        "closed-loop",
        "--closed-loop-drawn",
        "--paths",
        "1000",
        "--steps",
        "20",
        "--seed",
        "2",
        "--out",
        out.to_str().unwrap(),
    ];
    let o = run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let (t, _) = cito::io::read_parquet(&out).unwrap();
    let failed = t.column("n_failed").unwrap().as_u64().unwrap();
    let live = t.column("n_paths").unwrap().as_u64().unwrap();
    assert!(failed[20] > 100 && failed[20] < 1000, "{failed:?}");
    assert_eq!(failed[20] + live[20], 1000);
    let mut strict = args.to_vec();
    strict.push("--strict");
    std::fs::remove_file(&out).unwrap();
    let o = run(&strict);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains("step 1") && e.contains("path") && e.contains("domain"),
        "{e}"
    );
    assert!(!out.exists(), "no output after an error");
}

#[test]
fn bad_runs_get_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.parquet");
    let o_ = out.to_str().unwrap();
    let free = scenario_path("paper-free.toml");
    let f = free.to_str().unwrap();
    let cases: [(Vec<&str>, &str); 7] = [
        (
            vec![
                f,
                "--sampler",
                "closed-loop",
                "--paths",
                "10",
                "--seed",
                "1",
                "--out",
                o_,
            ],
            "needs a potential",
        ),
        (
            vec![
                f,
                "--sampler",
                "free",
                "--paths",
                "0",
                "--seed",
                "1",
                "--out",
                o_,
            ],
            "--paths",
        ),
        (
            vec![
                f,
                "--sampler",
                "weighted",
                "--paths",
                "10",
                "--seed",
                "1",
                "--resample-threshold",
                "1.5",
                "--out",
                o_,
            ],
            "--resample-threshold",
        ),
        (
            vec![
                f,
                "--sampler",
                "sideways",
                "--paths",
                "10",
                "--seed",
                "1",
                "--out",
                o_,
            ],
            "sideways",
        ),
        (
            vec![
                f,
                "--sampler",
                "weighted",
                "--paths",
                "10",
                "--seed",
                "1",
                "--resampler",
                "lottery",
                "--out",
                o_,
            ],
            "lottery",
        ),
        (
            vec![
                f,
                "--sampler",
                "free",
                "--paths",
                "10",
                "--seed",
                "1",
                "--threads",
                "0",
                "--out",
                o_,
            ],
            "--threads",
        ),
        (
            vec![
                f,
                "--sampler",
                "free",
                "--paths",
                "10",
                "--seed",
                "1",
                "--block",
                "0",
                "--out",
                o_,
            ],
            "--block",
        ),
    ];
    for (args, needle) in cases {
        let o = run(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
        assert!(!out.exists());
    }
}

/// `cito bench --scenario F --covariance per-path,shared` runs each closed-loop case
/// once per covariance (rows `closed-loop` and `closed-loop/shared`), the free case
/// once; `--stats mean` is accepted and an unknown covariance is refused with exit 2.
#[test]
fn bench_measures_both_covariances_side_by_side() {
    let sc = scenario_path("linear-4d-target.toml");
    let base = [
        "bench",
        "--scenario",
        sc.to_str().unwrap(),
        "--paths",
        "300",
        "--steps",
        "5",
        "--repeats",
        "1",
        "--threads",
        "1",
    ];
    let mut a = base.to_vec();
    a.extend(["--covariance", "per-path,shared", "--stats", "mean"]);
    let o = cito(&a);
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
    let labels: Vec<&str> = out
        .lines()
        .skip(2)
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    assert_eq!(
        labels,
        ["free", "weighted", "closed-loop", "closed-loop/shared"],
        "{out}"
    );
    let mut a = base.to_vec();
    a.extend(["--covariance", "joint"]);
    let o = cito(&a);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("joint"), "{}", stderr(&o));
}

/// `cito bench` at a tiny size prints one row per sampler and thread count with a
/// positive, finite rate and a scaling of exactly 1 for the first thread count; thread
/// counts of 0 and zero repeats are refused with exit 2.
#[test]
fn bench_prints_a_row_per_sampler_and_thread_count() {
    let o = cito(&[
        "bench",
        "--paths",
        "2000",
        "--steps",
        "20",
        "--repeats",
        "2",
        "--threads",
        "1,2",
    ]);
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert_eq!(o.status.code(), Some(0), "{out}{}", stderr(&o));
    let rows: Vec<Vec<&str>> = out
        .lines()
        .skip(2)
        .map(|l| l.split_whitespace().collect())
        .collect();
    assert_eq!(rows.len(), 6, "{out}");
    for (i, (sampler, _)) in CASES.iter().enumerate() {
        for (j, threads) in ["1", "2"].iter().enumerate() {
            let r = &rows[2 * i + j];
            assert_eq!((r[0], r[2]), (*sampler, *threads), "{out}");
            let rate: f64 = r[4].parse().unwrap();
            assert!(rate.is_finite() && rate > 0.0, "{out}");
            if j == 0 {
                assert_eq!(r[5], "1.00x", "{out}");
            }
        }
    }
    for bad in [
        &["bench", "--threads", "0"][..],
        &["bench", "--repeats", "0"],
    ] {
        let o = cito(bad);
        assert_eq!(o.status.code(), Some(2), "{bad:?}");
        assert!(stderr(&o).contains(bad[1]), "{bad:?}: {}", stderr(&o));
    }
}
