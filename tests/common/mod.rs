//! Helpers shared by the end-to-end tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// `data/scenarios/<name>`.
pub fn scenario_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data/scenarios")
        .join(name)
}

/// Loads a bundled scenario with its observations.
pub fn load(name: &str, steps: Option<usize>) -> cito::model::Scenario {
    let reader = |p: &Path, names: &[&str]| {
        cito::io::read_numeric_columns(p, names).map_err(|e| e.to_string())
    };
    cito::model::Scenario::load(
        &scenario_path(name),
        &cito::model::LoadOptions {
            steps,
            observations: Some(&reader),
            ..Default::default()
        },
    )
    .unwrap()
}

/// Runs the `cito` binary.
pub fn cito(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cito"))
        .args(args)
        .output()
        .expect("cito runs")
}

/// stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A column of f64 values (panics on a missing or non-f64 column).
pub fn f64_column(t: &cito::io::Table, name: &str) -> Vec<Option<f64>> {
    t.column(name)
        .unwrap_or_else(|| panic!("no column {name}"))
        .as_f64()
        .unwrap()
        .to_vec()
}

/// `data/validation/<name>`.
pub fn suite_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data/validation")
        .join(name)
}

/// `cito validate --suite data/validation/<file>` at CI size (`--paths 1000 --steps 20
/// --seed 1`), with `extra` flags.
pub fn suite_at_ci_size(file: &str, extra: &[&str]) -> Output {
    let s = suite_path(file);
    let mut a = vec![
        "validate",
        "--suite",
        s.to_str().unwrap(),
        "--paths",
        "1000",
        "--steps",
        "20",
        "--seed",
        "1",
    ];
    a.extend_from_slice(extra);
    cito(&a)
}
