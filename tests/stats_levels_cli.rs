//! `cito run --stats full|diag|mean`: the columns of each level, the values they share
//! with the full run bit for bit (every sampler, two bundled scenarios), the default
//! (full up to m = 40, diag above, the control statistics by the control dimension),
//! the metadata `cito.stats` / `cito.control_stats`, the refusal of an unknown level,
//! and the readers of a reduced file (`cito plot moments`, `ReadTable`).
//!
//! Deterministic: fixed seeds, comparisons of bits.

mod common;
use cito::io::ReadTable;
use cito::io::schema::{self, TableKind};
use common::*;
use std::path::{Path, PathBuf};

/// Runs `cito run SCENARIO --sampler S … --out OUT` with `extra` flags.
fn run(scenario: &Path, sampler: &str, out: &Path, extra: &[&str]) -> ReadTable {
    let mut a = vec![
        "run",
        scenario.to_str().unwrap(),
        "--sampler",
        sampler,
        "--paths",
        "1000",
        "--seed",
        "5",
        "--steps",
        "30",
        "--block",
        "256",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    a.extend_from_slice(extra);
    let o = cito(&a);
    assert!(o.status.success(), "{a:?}: {}", stderr(&o));
    ReadTable::open(out).unwrap()
}

/// The values of column `name` as comparable bits (`None` for a null).
fn bits(t: &ReadTable, name: &str) -> Vec<Option<u64>> {
    match t.column_type(name).unwrap() {
        "UInt64" => t.u64_column(name).unwrap().into_iter().map(Some).collect(),
        "Float64" => t
            .opt_f64_column(name)
            .unwrap()
            .into_iter()
            .map(|v| v.map(f64::to_bits))
            .collect(),
        "Boolean" => t
            .opt_bool_column(name)
            .unwrap()
            .into_iter()
            .map(|v| v.map(u64::from))
            .collect(),
        other => panic!("{name}: unexpected type {other}"),
    }
}

/// `reduced` has exactly the columns of `full` that `keep` keeps, in order, of the
/// same types and with the same bits.
fn shares_bits(full: &ReadTable, reduced: &ReadTable, keep: impl Fn(&str) -> bool, what: &str) {
    let want: Vec<&str> = full
        .column_names()
        .into_iter()
        .filter(|n| keep(n))
        .collect();
    assert_eq!(reduced.column_names(), want, "{what}: columns");
    for n in want {
        assert_eq!(full.column_type(n), reduced.column_type(n), "{what}: {n}");
        assert_eq!(bits(full, n), bits(reduced, n), "{what}: {n}");
    }
}

/// The metadata without `cito.command` and the keys in `drop`.
fn meta_without(t: &ReadTable, drop: &[&str]) -> Vec<(String, String)> {
    t.metadata()
        .iter()
        .filter(|(k, _)| k != schema::meta::COMMAND && !drop.contains(&k.as_str()))
        .cloned()
        .collect()
}

fn is_cov(n: &str) -> bool {
    n.starts_with(schema::ensemble::COV_PREFIX) || n.starts_with(schema::ensemble::U_COV_PREFIX)
}

/// `cov_<a>_<a>` or `u_cov_<a>_<a>` (names without `_`, as in the bundled scenarios).
fn is_diagonal(n: &str) -> bool {
    let pair = n
        .strip_prefix(schema::ensemble::U_COV_PREFIX)
        .or_else(|| n.strip_prefix(schema::ensemble::COV_PREFIX));
    pair.and_then(|p| p.split_once('_'))
        .is_some_and(|(a, b)| a == b)
}

/// Every key of the file is one the schema lists.
fn keys_in_schema(t: &ReadTable, kind: TableKind) {
    for (k, _) in t.metadata() {
        assert!(
            kind.metadata_keys().contains(&k.as_str()),
            "{}: metadata key {k} is not in the schema",
            t.path().display()
        );
    }
}

#[test]
fn diag_and_mean_keep_the_full_bits_for_every_sampler() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    for file in ["linear-4d-target.toml", "paper-quadratic-target.toml"] {
        let sc = scenario_path(file);
        for sampler in ["free", "weighted", "closed-loop"] {
            let what = format!("{file} {sampler}");
            let default = run(&sc, sampler, &p("default.parquet"), &[]);
            let full = run(&sc, sampler, &p("full.parquet"), &["--stats", "full"]);
            let diag = run(&sc, sampler, &p("diag.parquet"), &["--stats", "diag"]);
            let mean = run(&sc, sampler, &p("mean.parquet"), &["--stats", "mean"]);

            // m ≤ 40: the default is full, which writes no key (a full run's file
            // keeps the bytes it had before levels existed); nothing else changes.
            assert_eq!(default.meta(schema::meta::STATS), None, "{what}");
            assert_eq!(default.meta(schema::meta::CONTROL_STATS), None, "{what}");
            shares_bits(&full, &default, |_| true, &what);
            assert_eq!(meta_without(&default, &[]), meta_without(&full, &[]));
            let names = |t: &ReadTable, prefix: &str| -> Vec<String> {
                t.column_names()
                    .iter()
                    .filter_map(|n| n.strip_prefix(prefix))
                    .map(str::to_string)
                    .collect()
            };
            let (states, controls) = (
                names(&full, schema::ensemble::MEAN_PREFIX),
                names(&full, schema::ensemble::U_MEAN_PREFIX),
            );
            let schema_names: Vec<String> = schema::ensemble::columns(&states, &controls, false)
                .into_iter()
                .map(|c| c.name)
                .collect();
            assert_eq!(full.column_names(), schema_names, "{what}");

            // The reduced levels: their columns, the full run's bits, their metadata.
            shares_bits(&full, &diag, |n| !is_cov(n) || is_diagonal(n), &what);
            shares_bits(&full, &mean, |n| !is_cov(n), &what);
            assert!(diag.column_names().iter().any(|n| is_diagonal(n)), "{what}");
            assert_eq!(diag.meta(schema::meta::STATS), Some("diag"));
            assert_eq!(mean.meta(schema::meta::STATS), Some("mean"));
            let stats = [schema::meta::STATS];
            assert_eq!(meta_without(&diag, &stats), meta_without(&full, &stats));
            assert_eq!(meta_without(&mean, &stats), meta_without(&full, &stats));
            for t in [&default, &diag, &mean] {
                keys_in_schema(t, TableKind::Ensemble);
            }
            // The variances are really there (a closed-loop u_cov too).
            let var = bits(&diag, &schema::ensemble::cov(&states[0], &states[0]));
            assert!(var.iter().skip(1).all(Option::is_some), "{what}");
            if sampler == "closed-loop" {
                let u = &controls[0];
                let uvar = bits(&diag, &schema::ensemble::u_cov(u, u));
                assert!(uvar.iter().skip(1).all(Option::is_some), "{what}");
            }
        }
    }
}

/// An affine drift in `m` dimensions (a = −0.1 I, b = 0, q = 0.01 I, no potential),
/// with `p` controls when `p` is given.
fn affine_scenario(dir: &Path, m: usize, p: Option<usize>) -> PathBuf {
    let row = |i: usize, v: f64, n: usize| -> String {
        let r: Vec<String> = (0..n)
            .map(|j| if j == i { format!("{v}") } else { "0.0".into() })
            .collect();
        format!("[{}]", r.join(", "))
    };
    let mat = |v: f64, rows: usize, cols: usize| -> String {
        let r: Vec<String> = (0..rows).map(|i| row(i, v, cols)).collect();
        format!("[{}]", r.join(", "))
    };
    let names: Vec<String> = (1..=m).map(|i| format!("\"x{i}\"")).collect();
    let zeros = vec!["0.0"; m].join(", ");
    let mut text = format!(
        "name = \"affine-{m}\"\n\n[time]\ndt = 1.0\nt0 = 0.0\nsteps = 5\n\n\
         [state]\nnames = [{}]\nmean = [{zeros}]\ncov = {}\n\n\
         [drift]\nkind = \"affine\"\na = {}\nb = [{zeros}]\n\n\
         [diffusion]\nq = {}\n",
        names.join(", "),
        mat(1.0, m, m),
        mat(-0.1, m, m),
        mat(0.01, m, m),
    );
    if let Some(p) = p {
        text.push_str(&format!(
            "\n[control]\nb = {}\nr = {}\n",
            mat(1.0, m, p),
            mat(1.0, p, p)
        ));
    }
    let path = dir.join(format!("affine-{m}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn above_forty_states_the_default_is_diag() {
    let dir = tempfile::tempdir().unwrap();
    let sc = affine_scenario(dir.path(), 41, None);
    let default = run(&sc, "free", &dir.path().join("d.parquet"), &[]);
    let full = run(
        &sc,
        "free",
        &dir.path().join("f.parquet"),
        &["--stats", "full"],
    );
    let cov = |t: &ReadTable, prefix: &str| {
        t.column_names()
            .iter()
            .filter(|n| n.starts_with(prefix))
            .count()
    };
    assert_eq!(default.meta(schema::meta::STATS), Some("diag"));
    assert_eq!(default.meta(schema::meta::CONTROL_STATS), None);
    assert_eq!(cov(&default, "cov_"), 41);
    assert_eq!(cov(&default, "u_cov_"), 41);
    assert!(default.has_column("cov_x41_x41") && !default.has_column("cov_x1_x2"));
    assert_eq!(full.meta(schema::meta::STATS), None);
    assert_eq!(cov(&full, "cov_"), 41 * 42 / 2);
    assert_eq!(cov(&full, "u_cov_"), 41 * 42 / 2);
    shares_bits(&full, &default, |n| !is_cov(n) || is_diagonal(n), "m = 41");
    keys_in_schema(&default, TableKind::Ensemble);
    // Reading an off-diagonal column of the diag file says why it is missing.
    let e = default.opt_f64_column("cov_x1_x2").unwrap_err().to_string();
    assert!(
        e.contains("cov_x1_x2") && e.contains("cito.stats = diag") && e.contains("--stats full"),
        "{e}"
    );
}

#[test]
fn the_control_statistics_follow_the_control_dimension() {
    // m = 40 states (full by default), p = 41 controls (diag by default).
    let dir = tempfile::tempdir().unwrap();
    let sc = affine_scenario(dir.path(), 40, Some(41));
    let t = run(&sc, "free", &dir.path().join("c.parquet"), &[]);
    assert_eq!(t.meta(schema::meta::STATS), None);
    assert_eq!(t.meta(schema::meta::CONTROL_STATS), Some("diag"));
    keys_in_schema(&t, TableKind::Ensemble);
    let n = |prefix: &str| {
        t.column_names()
            .iter()
            .filter(|n| n.starts_with(prefix))
            .count()
    };
    assert_eq!((n("cov_"), n("u_cov_")), (40 * 41 / 2, 41));
    // An explicit level applies to both, and then one key says it.
    let t = run(
        &sc,
        "free",
        &dir.path().join("m.parquet"),
        &["--stats", "mean"],
    );
    assert_eq!(t.meta(schema::meta::STATS), Some("mean"));
    assert_eq!(t.meta(schema::meta::CONTROL_STATS), None);
    assert!(!t.column_names().iter().any(|n| is_cov(n)));
}

#[test]
fn an_unknown_level_is_refused_naming_the_three() {
    let dir = tempfile::tempdir().unwrap();
    let sc = scenario_path("linear-free.toml");
    let out = dir.path().join("x.parquet");
    let o = cito(&[
        "run",
        sc.to_str().unwrap(),
        "--sampler",
        "free",
        "--paths",
        "10",
        "--seed",
        "1",
        "--stats",
        "bogus",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("--stats") && e.contains("bogus") && e.contains("full, diag or mean"),
        "{e}"
    );
    assert!(!out.exists());
    // `cito validate` has no --stats (it always needs the covariances).
    let o = cito(&["validate", sc.to_str().unwrap(), "--stats", "diag"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

#[test]
fn the_paths_file_carries_the_level_too() {
    let dir = tempfile::tempdir().unwrap();
    let sc = scenario_path("paper-quadratic-target.toml");
    let paths = dir.path().join("p.parquet");
    run(
        &sc,
        "weighted",
        &dir.path().join("e.parquet"),
        &["--stats", "diag", "--paths-out", paths.to_str().unwrap()],
    );
    let t = ReadTable::open(&paths).unwrap();
    assert_eq!(t.meta(schema::meta::STATS), Some("diag"));
    keys_in_schema(&t, TableKind::Paths);
}

#[test]
fn plot_moments_reads_diag_and_explains_mean() {
    let dir = tempfile::tempdir().unwrap();
    let sc = scenario_path("paper-quadratic-target.toml");
    let p = |n: &str| dir.path().join(n);
    let plot = |file: &Path, svg: &Path| {
        cito(&[
            "plot",
            "moments",
            file.to_str().unwrap(),
            "--out",
            svg.to_str().unwrap(),
        ])
    };
    run(&sc, "weighted", &p("full.parquet"), &[]);
    run(&sc, "weighted", &p("diag.parquet"), &["--stats", "diag"]);
    run(&sc, "weighted", &p("mean.parquet"), &["--stats", "mean"]);
    let o = plot(&p("full.parquet"), &p("full.svg"));
    assert!(o.status.success(), "{}", stderr(&o));
    let o = plot(&p("diag.parquet"), &p("diag.svg"));
    assert!(o.status.success(), "{}", stderr(&o));
    // The variances are the same bits, so the figures differ only in nothing.
    assert_eq!(
        std::fs::read_to_string(p("full.svg")).unwrap(),
        std::fs::read_to_string(p("diag.svg")).unwrap()
    );
    let o = plot(&p("mean.parquet"), &p("mean.svg"));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("cov_x1_x1") && e.contains("cito.stats = mean") && e.contains("--stats full"),
        "{e}"
    );
    assert!(!p("mean.svg").exists());
    // With quantile bands no variance is needed.
    run(
        &sc,
        "weighted",
        &p("mean-q.parquet"),
        &["--stats", "mean", "--quantiles"],
    );
    let o = plot(&p("mean-q.parquet"), &p("mean-q.svg"));
    assert!(o.status.success(), "{}", stderr(&o));
}
