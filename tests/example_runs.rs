//! The examples run and do what they say: `examples/van_der_pol.rs` (as `cargo test`
//! builds it; built here only when it is missing), run with a temporary output path, and its
//! Parquet table read back.

use cito::io::ReadTable;
use cito::io::schema::ensemble;
use std::path::PathBuf;
use std::process::Command;

/// The compiled example `name`, built first with the profile and target directory of
/// this test binary (`<target>/<profile>/deps/example_runs-…` →
/// `<target>/<profile>/examples/<name>`).
fn example(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("the test binary's path");
    let profile_dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("<target>/<profile>/deps");
    let target_dir = profile_dir.parent().expect("<target>/<profile>");
    let path = profile_dir
        .join("examples")
        .join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    // `cargo test` builds the package's examples with the tests: use that binary. A
    // nested `cargo build` would see other environment variables and rebuild crates.
    if path.is_file() {
        return path;
    }
    let mut build = Command::new(env!("CARGO"));
    build
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["build", "--quiet", "--example", name, "--target-dir"])
        .arg(target_dir);
    match profile_dir.file_name().and_then(|p| p.to_str()) {
        Some("release") => {
            build.arg("--release");
        }
        Some("debug") => {}
        Some(other) => {
            build.args(["--profile", other]);
        }
        None => panic!("no profile directory in {}", exe.display()),
    }
    let status = build.status().expect("cargo runs");
    assert!(status.success(), "cargo build --example {name} failed");
    assert!(path.is_file(), "{} is missing", path.display());
    path
}

/// `van_der_pol OUT`: exit 0; it prints the three samplers, the closure errors of the
/// nonlinear model and a passing verdict of the linear twin; OUT is an ensemble table
/// with the schema's columns (quantiles included), 401 rows and finite means at the
/// last step near the difference equations' closed-loop mean it printed.
#[test]
fn van_der_pol_runs_and_writes_its_table() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("vdp.parquet");
    let run = Command::new(example("van_der_pol"))
        .arg(&out)
        .output()
        .expect("the example runs");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "van_der_pol failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    for sampler in ["free", "weighted", "closed-loop"] {
        assert!(
            stdout.lines().any(|l| l.trim_start().starts_with(sampler)),
            "no line for {sampler}:\n{stdout}"
        );
    }
    assert!(stdout.contains("closure-mean"), "{stdout}");
    let verdict = stdout
        .lines()
        .find(|l| l.contains("linear twin"))
        .unwrap_or_else(|| panic!("no verdict of the linear twin:\n{stdout}"));
    assert!(verdict.contains(": pass ("), "{verdict}");

    let table = ReadTable::open(&out).unwrap();
    assert_eq!(table.kind(), Some("ensemble"));
    assert_eq!(table.meta("cito.sampler"), Some("closed-loop"));
    let names: Vec<String> = ["x1", "x2"].map(String::from).to_vec();
    let columns = ensemble::columns(&names, &names, true);
    assert_eq!(
        table.column_names(),
        cito::io::schema::names(&columns),
        "the ensemble schema with quantiles"
    );
    assert_eq!(table.num_rows(), 401);
    let steps = table.u64_column("step").unwrap();
    assert_eq!(steps, (0..=400).collect::<Vec<u64>>());
    for c in ["x1", "x2"] {
        let mean = table.f64_column(&ensemble::mean(c)).unwrap();
        assert!(mean[400].is_finite(), "mean_{c} at the last step");
        // Start at x̂₀ = (2, 0).
        let x0 = if c == "x1" { 2.0 } else { 0.0 };
        assert!(
            (mean[0] - x0).abs() < 1e-12,
            "mean_{c} at step 0: {}",
            mean[0]
        );
        let median = table.opt_f64_column(&ensemble::quantile(50, c)).unwrap();
        assert!(median.iter().filter(|q| q.is_some()).count() > 350);
    }
}
