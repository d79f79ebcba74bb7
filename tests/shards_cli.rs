//! Sharded runs end to end (`cito run --shard I/N`, `cito merge`): the merged file is
//! the same bytes as the run in one process for 1, 2, 3 and 7 shards, given in any
//! order; missing, duplicate, foreign and truncated shards are refused by name; the
//! `auto` index comes from the environment.
//!
//! The runs use `--block 8` so that 1000 paths make 125 blocks, two chunks of the
//! merge order (`cito_engine::merge_order`): the shards then split chunks, leave
//! single blocks and meet in the tree above the chunks. Any difference in the order
//! of a single floating-point merge changes the bytes, which `cmp` would see.

mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const SCENARIO: &str = "paper-quadratic-target.toml";

/// `cito run` of the test's ensemble (N = 1000, K = 30, seed 5, block 8) with `extra`.
fn run_args(sampler: &str, paths: &str, out: &Path, extra: &[&str]) -> Vec<String> {
    let scenario = scenario_path(SCENARIO);
    let mut a: Vec<String> = [
        "run",
        scenario.to_str().unwrap(),
        "--sampler",
        sampler,
        "--paths",
        paths,
        "--steps",
        "30",
        "--seed",
        "5",
        "--block",
        "8",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]
    .map(String::from)
    .to_vec();
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

fn ok(o: Output) {
    assert!(o.status.success(), "{}", stderr(&o));
}

fn cito_owned(args: &[String]) -> Output {
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    cito(&a)
}

/// The partial files of all `n` shards, written with one thread each.
fn shards(dir: &Path, sampler: &str, paths: &str, n: u64) -> Vec<PathBuf> {
    (0..n)
        .map(|i| {
            let out = dir.join(format!("{sampler}-{n}-{i}.parquet"));
            let shard = format!("{i}/{n}");
            ok(cito_owned(&run_args(
                sampler,
                paths,
                &out,
                &["--shard", &shard, "--threads", "1"],
            )));
            out
        })
        .collect()
}

fn merge(parts: &[PathBuf], out: &Path) -> Output {
    let mut a = vec!["merge".to_string()];
    a.extend(parts.iter().map(|p| p.to_str().unwrap().to_string()));
    a.extend(["--quiet", "--out", out.to_str().unwrap()].map(String::from));
    cito_owned(&a)
}

#[test]
fn shards_merge_to_the_bytes_of_one_process() {
    let dir = tempfile::tempdir().unwrap();
    // 1000 paths: 125 blocks in two chunks; 20 paths: 3 blocks, so that 7 shards
    // leave four empty.
    for (sampler, paths) in [("free", "1000"), ("closed-loop", "1000"), ("free", "20")] {
        let whole = dir.path().join(format!("{sampler}-{paths}.parquet"));
        ok(cito_owned(&run_args(sampler, paths, &whole, &[])));
        let whole = std::fs::read(&whole).unwrap();
        for n in [1, 2, 3, 7] {
            let mut parts = shards(dir.path(), sampler, paths, n);
            // The order the files are given in does not matter.
            parts.reverse();
            let merged = dir.path().join("merged.parquet");
            ok(merge(&parts, &merged));
            assert!(
                std::fs::read(&merged).unwrap() == whole,
                "{sampler}, N = {paths}: the merge of {n} shards differs from the run in one process"
            );
        }
    }
}

/// The error of a refused merge: exit 2, no output file, the message.
fn refused(parts: &[PathBuf], dir: &Path) -> String {
    let out = dir.join("refused.parquet");
    let o = merge(parts, &out);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(!out.exists(), "a refused merge wrote {}", out.display());
    stderr(&o)
}

#[test]
fn missing_duplicate_foreign_and_truncated_shards_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let parts = shards(dir.path(), "free", "1000", 7);
    let name = |p: &PathBuf| p.to_str().unwrap().to_string();

    let err = refused(
        &[&parts[..2], &parts[3..5], &parts[6..]].concat(),
        dir.path(),
    );
    assert!(err.contains("shards are 2, 5 of 7 missing"), "{err}");

    let mut twice = parts.clone();
    twice.push(parts[4].clone());
    let err = refused(&twice, dir.path());
    assert!(
        err.contains("both shard 4/7") && err.contains(&name(&parts[4])),
        "{err}"
    );

    // A shard of another seed is another run.
    let foreign = dir.path().join("seed6.parquet");
    let mut a = run_args("free", "1000", &foreign, &["--shard", "3/7"]);
    a[9] = "6".into();
    ok(cito_owned(&a));
    let mut mixed = parts.clone();
    mixed[3] = foreign.clone();
    let err = refused(&mixed, dir.path());
    assert!(
        err.contains("different runs")
            && err.contains("cito.seed")
            && err.contains(&name(&foreign)),
        "{err}"
    );

    // The same run split another way.
    let other_split = shards(dir.path(), "free", "1000", 3);
    let mut mixed = parts[..6].to_vec();
    mixed.push(other_split[2].clone());
    let err = refused(&mixed, dir.path());
    assert!(err.contains("different splits"), "{err}");

    // A truncated file, and a file that is not a partial one.
    let bytes = std::fs::read(&parts[2]).unwrap();
    let cut = dir.path().join("cut.parquet");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let mut mixed = parts.clone();
    mixed[2] = cut.clone();
    let err = refused(&mixed, dir.path());
    assert!(err.contains(&name(&cut)), "{err}");
    let whole = dir.path().join("whole.parquet");
    ok(cito_owned(&run_args("free", "1000", &whole, &[])));
    mixed[2] = whole.clone();
    let err = refused(&mixed, dir.path());
    assert!(
        err.contains("not a partial file") && err.contains(&name(&whole)),
        "{err}"
    );
}

const INDEX_VARIABLES: [&str; 3] = [
    "SLURM_ARRAY_TASK_ID",
    "JOB_COMPLETION_INDEX",
    "CITO_SHARD_INDEX",
];

/// `cito run … --shard auto/4` with exactly `var=value` of the index variables set.
fn auto(dir: &Path, var: Option<(&str, &str)>) -> (Output, PathBuf) {
    let out = dir.join(format!("auto-{}.parquet", var.map_or("none", |v| v.0)));
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_cito"));
    cmd.args(run_args("free", "1000", &out, &["--shard", "auto/4"]));
    for v in INDEX_VARIABLES {
        cmd.env_remove(v);
    }
    if let Some((k, v)) = var {
        cmd.env(k, v);
    }
    (cmd.output().unwrap(), out)
}

#[test]
fn the_auto_index_comes_from_slurm_kubernetes_or_cito() {
    let dir = tempfile::tempdir().unwrap();
    let given = shards(dir.path(), "free", "1000", 4);
    for (var, i) in [
        ("SLURM_ARRAY_TASK_ID", 2),
        ("JOB_COMPLETION_INDEX", 1),
        ("CITO_SHARD_INDEX", 3),
    ] {
        let (o, out) = auto(dir.path(), Some((var, &i.to_string())));
        ok(o);
        assert!(
            std::fs::read(&out).unwrap() == std::fs::read(&given[i]).unwrap(),
            "{var}={i}: not the bytes of --shard {i}/4"
        );
    }
    let (o, _) = auto(dir.path(), None);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("none of SLURM_ARRAY_TASK_ID"),
        "{}",
        stderr(&o)
    );
    let (o, _) = auto(dir.path(), Some(("SLURM_ARRAY_TASK_ID", "4")));
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("SLURM_ARRAY_TASK_ID=4"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn what_does_not_shard_is_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("w.parquet");
    for (sampler, extra, says) in [
        ("weighted", vec!["--shard", "0/2"], "particles interact"),
        ("weighted", vec!["--shard", "0/2"], "--features mpi"),
        ("free", vec!["--shard", "0/2", "--quantiles"], "--quantiles"),
        (
            "free",
            vec!["--shard", "0/2", "--paths-out", "/tmp/never.parquet"],
            "records no paths",
        ),
        ("free", vec!["--shard", "2/2"], "out of range"),
        ("free", vec!["--shard", "1"], "I/N"),
    ] {
        let o = cito_owned(&run_args(sampler, "1000", &out, &extra));
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(says), "{extra:?}: {}", stderr(&o));
        assert!(!out.exists());
    }
}

/// Started by an MPI launcher as one of several processes (its variables set by hand
/// here), the build without MPI refuses before any work: every process would run the
/// whole ensemble and write the same file. As the only process it runs as usual.
/// (The `mpi` build's runs under a real `mpirun` are checked by scripts/ci/mpi.sh.)
#[test]
fn an_mpi_launch_of_the_build_without_mpi_is_refused() {
    if cfg!(feature = "mpi") {
        // The mpi build would start MPI on these made-up variables.
        return;
    }
    let launched = |args: &[String], var: &str, n: &str| {
        Command::new(env!("CARGO_BIN_EXE_cito"))
            .args(args)
            .env(var, n)
            .output()
            .unwrap()
    };
    let dir = tempfile::tempdir().unwrap();
    let plain = dir.path().join("plain.parquet");
    ok(cito_owned(&run_args("weighted", "300", &plain, &[])));
    let out = dir.path().join("launched.parquet");
    for (var, n) in [("OMPI_COMM_WORLD_SIZE", "2"), ("PMI_SIZE", "3")] {
        for args in [
            run_args("weighted", "300", &out, &[]),
            expect_args(&out, &[]),
        ] {
            let o = launched(&args, var, n);
            assert_eq!(
                o.status.code(),
                Some(2),
                "{var}={n} {args:?}: {}",
                stderr(&o)
            );
            let says = format!("one of {n} MPI processes ({var} = {n})");
            assert!(stderr(&o).contains(&says), "{}", stderr(&o));
            assert!(stderr(&o).contains("--features mpi"), "{}", stderr(&o));
            assert!(!out.exists());
        }
    }
    ok(launched(
        &run_args("weighted", "300", &out, &[]),
        "OMPI_COMM_WORLD_SIZE",
        "1",
    ));
    assert!(std::fs::read(&out).unwrap() == std::fs::read(&plain).unwrap());
}

/// `cito expect` on `linear-target` from three start points, 500 paths each in blocks
/// of 8 (63 blocks per start point, 189 (start, block) pairs), seed 9.
fn expect_args(out: &Path, extra: &[&str]) -> Vec<String> {
    let scenario = scenario_path("linear-target.toml");
    let mut a: Vec<String> = [
        "expect",
        scenario.to_str().unwrap(),
        "--terminal",
        "x1",
        "--paths",
        "500",
        "--seed",
        "9",
        "--steps",
        "20",
        "--block",
        "8",
        "--from",
        "0,0",
        "--from",
        "1,-1",
        "--from",
        "2,0.5",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]
    .map(String::from)
    .to_vec();
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

#[test]
fn expectation_shards_merge_to_the_bytes_of_one_process() {
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole.parquet");
    ok(cito_owned(&expect_args(&whole, &[])));
    let whole = std::fs::read(&whole).unwrap();
    for n in [1u64, 2, 3, 7] {
        let mut parts: Vec<PathBuf> = (0..n)
            .map(|i| {
                let out = dir.path().join(format!("x-{n}-{i}.parquet"));
                let shard = format!("{i}/{n}");
                ok(cito_owned(&expect_args(
                    &out,
                    &["--shard", &shard, "--threads", "1"],
                )));
                out
            })
            .collect();
        parts.rotate_left(1);
        let merged = dir.path().join("merged.parquet");
        ok(merge(&parts, &merged));
        assert!(
            std::fs::read(&merged).unwrap() == whole,
            "the merge of {n} expectation shards differs from the run in one process"
        );
        if n == 7 {
            parts.remove(3);
            let err = refused(&parts, dir.path());
            assert!(err.contains("missing"), "{err}");
        }
    }
    // --identity runs the weighted sampler: it does not shard.
    let o = cito_owned(
        &[
            "expect",
            scenario_path("linear-target.toml").to_str().unwrap(),
            "--terminal",
            "x1",
            "--paths",
            "100",
            "--seed",
            "1",
            "--identity",
            "--shard",
            "0/2",
        ]
        .map(String::from),
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}
