//! The readers accept tables rewritten by other tools: a moments and an ensemble file
//! rewritten by pyarrow (`tests/data/pyarrow/rewrite.py`: `step`, `n_paths`,
//! `n_failed` as Int64, one value column as float32, every column nullable) read as
//! the originals do, give the same numbers, and `cito plot moments` draws the same
//! figure from them; `cito expect --grid` reads an Int64/float32 grid. Also: what
//! cito writes follows `cito_io::schema` (names, order, types).

mod common;
use cito::io::schema::{self, ColumnType, TableKind};
use cito::io::{ReadTable, SchemaError};
use common::*;
use std::path::{Path, PathBuf};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/pyarrow")
        .join(name)
}

fn open(name: &str) -> ReadTable {
    ReadTable::open(&fixture(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Every column of `original` is in `rewritten` with the same values: integers
/// equal, floats equal (rounded to f32 first for the columns in `float32`), flags
/// equal; and the metadata is the same.
fn same_numbers(original: &ReadTable, rewritten: &ReadTable, float32: &[&str]) {
    assert_eq!(original.column_names(), rewritten.column_names());
    assert_eq!(original.metadata(), rewritten.metadata());
    assert_eq!(original.num_rows(), rewritten.num_rows());
    for name in original.column_names() {
        match original.column_type(name).unwrap() {
            "UInt64" => assert_eq!(
                original.u64_column(name).unwrap(),
                rewritten.u64_column(name).unwrap(),
                "{name}"
            ),
            "Float64" => {
                let mut want = original.opt_f64_column(name).unwrap();
                if float32.contains(&name) {
                    for v in want.iter_mut().flatten() {
                        *v = f64::from(*v as f32);
                    }
                }
                assert_eq!(want, rewritten.opt_f64_column(name).unwrap(), "{name}");
            }
            "Boolean" => assert_eq!(
                original.opt_bool_column(name).unwrap(),
                rewritten.opt_bool_column(name).unwrap(),
                "{name}"
            ),
            other => panic!("{name}: cito wrote a column of type {other}"),
        }
    }
}

#[test]
fn pyarrow_rewrites_read_as_the_originals() {
    let (m, mp) = (open("moments.parquet"), open("moments-pyarrow.parquet"));
    let (e, ep) = (open("ensemble.parquet"), open("ensemble-pyarrow.parquet"));
    // The rewrite really changed the types.
    assert_eq!(m.column_type("step"), Some("UInt64"));
    assert_eq!(mp.column_type("step"), Some("Int64"));
    assert_eq!(mp.column_type("pred_mean_x1"), Some("Float32"));
    for c in ["step", "n_paths", "n_failed"] {
        assert_eq!(ep.column_type(c), Some("Int64"), "{c}");
    }
    assert_eq!(ep.column_type("cov_x1_x2"), Some("Float32"));
    // A float32 column is not an integer one.
    let err = ep.u64_column("cov_x1_x2").unwrap_err().to_string();
    assert!(
        err.contains("cov_x1_x2") && err.contains("ensemble-pyarrow.parquet"),
        "{err}"
    );

    same_numbers(&m, &mp, &["pred_mean_x1"]);
    same_numbers(&e, &ep, &["cov_x1_x2"]);
    assert_eq!(ep.kind(), Some(TableKind::Ensemble.name()));
    assert_eq!(mp.kind(), Some(TableKind::Moments.name()));
}

/// Plots `args` (plus `--out`, SVG) and returns the SVG text.
fn plot_svg(dir: &Path, name: &str, args: &[&str]) -> String {
    let out = dir.join(format!("{name}.svg"));
    let mut a = vec!["plot", "moments"];
    a.extend_from_slice(args);
    a.extend(["--out", out.to_str().unwrap()]);
    let o = cito(&a);
    assert!(o.status.success(), "{name}: {}", stderr(&o));
    std::fs::read_to_string(&out).unwrap()
}

#[test]
fn plot_moments_draws_the_same_figure_from_the_rewrites() {
    let dir = tempfile::tempdir().unwrap();
    let s = |n: &str| fixture(n).to_str().unwrap().to_string();
    let (e, ep, m, mp) = (
        s("ensemble.parquet"),
        s("ensemble-pyarrow.parquet"),
        s("moments.parquet"),
        s("moments-pyarrow.parquet"),
    );
    // The float32 columns (cov_x1_x2, pred_mean_x1) are not drawn, so the figures
    // must agree to the byte; the Int64 `step` is the join of the two files.
    let original = plot_svg(dir.path(), "original", &[&e, "--reference", &m]);
    let rewritten = plot_svg(dir.path(), "rewritten", &[&ep, "--reference", &mp]);
    assert!(
        original.contains("weighted"),
        "the weighted panels are drawn"
    );
    assert_eq!(original, rewritten);
    let mixed = plot_svg(dir.path(), "mixed", &[&e, "--reference", &mp]);
    assert_eq!(original, mixed);
    let alone = plot_svg(dir.path(), "alone", &[&ep]);
    assert_eq!(alone, plot_svg(dir.path(), "alone-original", &[&e]));
}

#[test]
fn expect_reads_an_int64_and_float32_grid() {
    let sc = scenario_path("paper-quadratic-target.toml");
    let sc = sc.to_str().unwrap();
    let grid = fixture("grid-pyarrow.parquet");
    let base = [
        "expect",
        sc,
        "--terminal",
        "x1*x2",
        "--paths",
        "200",
        "--seed",
        "3",
        "--steps",
        "20",
    ];
    let run = |extra: &[&str]| {
        let mut a = base.to_vec();
        a.extend_from_slice(extra);
        let o = cito(&a);
        assert!(o.status.success(), "{}", stderr(&o));
        String::from_utf8(o.stdout).unwrap()
    };
    let from_grid = run(&["--grid", grid.to_str().unwrap()]);
    let from_flags = run(&["--from", "0,0.5", "--from", "1,-0.25"]);
    assert_eq!(from_grid, from_flags);
    assert!(from_grid.contains("1,-0.25"), "{from_grid}");
}

/// Names and types of the columns of a file, against a schema's.
fn follows<R>(path: &Path, kind: TableKind, specs: &[schema::ColumnSpec<R>]) {
    let t = ReadTable::open(path).unwrap();
    assert_eq!(t.kind(), Some(kind.name()), "{}", path.display());
    let want: Vec<(&str, &str)> = specs
        .iter()
        .map(|s| (s.name.as_str(), s.ty.name()))
        .collect();
    let got: Vec<(&str, &str)> = t
        .column_names()
        .into_iter()
        .map(|n| (n, t.column_type(n).unwrap()))
        .collect();
    assert_eq!(got, want, "{}", path.display());
    let keys: Vec<&str> = t.metadata().iter().map(|(k, _)| k.as_str()).collect();
    for k in &keys {
        let case_key = k
            .strip_prefix("cito.case.")
            .and_then(|r| r.split_once('.'))
            .is_some_and(|(i, key)| {
                i.parse::<usize>().is_ok() && schema::validation::CASE_KEYS.contains(&key)
            });
        assert!(
            case_key || kind.metadata_keys().contains(k),
            "{}: metadata key {k} is not in the schema",
            path.display()
        );
    }
}

#[test]
fn what_cito_writes_follows_the_schema() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let s = |n: &str| p(n).to_str().unwrap().to_string();
    let sc = scenario_path("paper-quadratic-target.toml");
    let sc = sc.to_str().unwrap();
    let states = vec!["x1".to_string(), "x2".to_string()];
    let controls = states.clone();
    for sampler in ["free", "weighted", "closed-loop"] {
        let o = cito(&[
            "run",
            sc,
            "--sampler",
            sampler,
            "--paths",
            "50",
            "--seed",
            "1",
            "--steps",
            "10",
            "--quiet",
            "--out",
            &s("e.parquet"),
            "--paths-out",
            &s("p.parquet"),
            "--paths-keep",
            "3",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        follows(
            &p("e.parquet"),
            TableKind::Ensemble,
            &schema::ensemble::columns(&states, &controls, false),
        );
        follows(
            &p("p.parquet"),
            TableKind::Paths,
            &schema::paths::columns(&states, &controls, sampler == "weighted"),
        );
    }
    let o = cito(&["moments", sc, "--steps", "10", "--out", &s("m.parquet")]);
    assert!(o.status.success(), "{}", stderr(&o));
    follows(
        &p("m.parquet"),
        TableKind::Moments,
        &schema::moments::columns(&states, &controls),
    );
    let o = cito(&[
        "expect",
        sc,
        "--terminal",
        "x1",
        "--paths",
        "50",
        "--seed",
        "1",
        "--steps",
        "10",
        "--from",
        "0,0",
        "--out",
        &s("x.parquet"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    follows(
        &p("x.parquet"),
        TableKind::Expectation,
        &schema::expectation::columns(&states),
    );
    let free = scenario_path("linear-free.toml");
    let o = cito(&[
        "validate",
        free.to_str().unwrap(),
        "--sampler",
        "free",
        "--paths",
        "200",
        "--seed",
        "1",
        "--steps",
        "10",
        "--quiet",
        "--report",
        &s("v.parquet"),
    ]);
    // Exit 1 would be a (rare, α = 0.01) rejection: the report is written either way.
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", stderr(&o));
    follows(
        &p("v.parquet"),
        TableKind::Validation,
        &schema::validation::columns(),
    );
}

#[test]
fn the_schema_types_are_the_written_types() {
    assert_eq!(ColumnType::U64.name(), "UInt64");
    assert_eq!(ColumnType::F64.name(), "Float64");
    assert_eq!(ColumnType::Bool.name(), "Boolean");
    // A writer handing a column values of the wrong type is refused, naming it.
    let specs = schema::calibration::columns();
    let err = schema::build(&specs, |_| cito::io::ColumnData::u64s([1])).unwrap_err();
    assert_eq!(
        err,
        SchemaError::Type {
            column: "p_run".into(),
            expected: "Float64",
            found: "UInt64"
        }
    );
}
