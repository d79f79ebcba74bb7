//! Every malformed scenario gets an error naming the file and the field.

use cito_model::{LoadOptions, Scenario, TableReader};
use std::path::Path;

const BASE: &str = include_str!("../../../data/scenarios/linear-target.toml");
const EKF: &str = include_str!("../../../data/scenarios/paper-ekf.toml");

fn load(text: &str) -> Result<Scenario, String> {
    Scenario::from_toml(text, Path::new("dir/bad.toml"), &LoadOptions::default())
        .map_err(|e| e.to_string())
}

/// Replaces the first line starting with `key` by `with` (or removes it).
fn edit(text: &str, key: &str, with: &str) -> String {
    let mut done = false;
    text.lines()
        .filter_map(|l| {
            if !done && l.trim_start().starts_with(key) {
                done = true;
                (!with.is_empty()).then(|| with.to_string())
            } else {
                Some(l.to_string())
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn expect_error(text: &str, needles: &[&str]) {
    let err = load(text).expect_err("the scenario should be refused");
    assert!(
        err.contains("dir/bad.toml"),
        "error does not name the file: {err}"
    );
    for n in needles {
        assert!(err.contains(n), "error `{err}` does not mention `{n}`");
    }
}

#[test]
fn the_base_scenario_loads() {
    let s = load(BASE).unwrap();
    assert_eq!(s.spec.dim(), 2);
    assert_eq!(s.potential_kind(), "quadratic-target");
}

#[test]
fn missing_field() {
    expect_error(&edit(BASE, "dt =", ""), &["dt"]);
    expect_error(&edit(BASE, "mean =", ""), &["mean"]);
}

#[test]
fn unknown_keys() {
    expect_error(
        &edit(BASE, "dt =", "dt = 1.0\nsteps_typo = 3"),
        &["steps_typo"],
    );
    expect_error(&format!("extra = 1\n{BASE}"), &["extra"]);
    expect_error(
        &edit(
            BASE,
            "sigma_nu =",
            "sigma_nu = [[0.1, 0.0], [0.0, 0.05]]\nsigma = 1",
        ),
        &["sigma"],
    );
    expect_error(
        &edit(
            BASE,
            "target =",
            "target = { kind = \"constant\", value = [0.2, -0.1], speed = 1 }",
        ),
        &["speed"],
    );
    expect_error(
        &edit(BASE, "kind = \"affine\"", "kind = \"afine\""),
        &["afine"],
    );
}

#[test]
fn wrong_types() {
    expect_error(&edit(BASE, "dt =", "dt = \"one\""), &["dt"]);
    expect_error(&edit(BASE, "steps =", "steps = -3"), &["steps"]);
}

#[test]
fn wrong_dimensions() {
    expect_error(
        &edit(BASE, "mean =", "mean = [0.5, 0.5, 0.1]"),
        &["state.mean", "expected 2"],
    );
    expect_error(
        &edit(BASE, "cov =", "cov = [[1.0, 0.0]]"),
        &["state.cov", "rows"],
    );
    expect_error(
        &edit(BASE, "q =", "q = [[0.01, 0.0], [0.0]]"),
        &["diffusion.q", "row 1"],
    );
    expect_error(&edit(BASE, "b = [0.01", "b = [0.01]"), &["drift.b"]);
    expect_error(
        &edit(
            BASE,
            "target =",
            "target = { kind = \"constant\", value = [0.2] }",
        ),
        &["potential.target.value"],
    );
    let three = edit(
        &edit(
            &edit(BASE, "names =", "names = [\"a\", \"b\", \"c\"]"),
            "mean =",
            "mean = [1, 2, 3]",
        ),
        "cov =",
        "cov = [[1,0,0],[0,1,0],[0,0,1]]",
    );
    expect_error(&three, &["diffusion.q", "3 × 3"]);
}

#[test]
fn matrices_must_be_symmetric_positive_definite() {
    expect_error(
        &edit(BASE, "cov =", "cov = [[1.0, 2.0], [2.0, 1.0]]"),
        &["state.cov", "positive definite"],
    );
    expect_error(
        &edit(BASE, "q =", "q = [[0.01, 0.002], [0.001, 0.02]]"),
        &["diffusion.q", "symmetric"],
    );
    expect_error(
        &edit(BASE, "sigma_nu =", "sigma_nu = [[0.1, 0.0], [0.0, 0.0]]"),
        &["potential.sigma_nu", "positive definite"],
    );
    expect_error(
        &edit(BASE, "q =", "q = [[0.01, 0.0], [0.0, nan]]"),
        &["diffusion.q[1][1]", "finite"],
    );
}

#[test]
fn time_grid() {
    expect_error(&edit(BASE, "dt =", "dt = 0.0"), &["time.dt", "positive"]);
    expect_error(&edit(BASE, "dt =", "dt = inf"), &["time.dt", "finite"]);
    expect_error(&edit(BASE, "steps =", "steps = 0"), &["time.steps"]);
}

#[test]
fn names() {
    expect_error(
        &edit(BASE, "names =", "names = [\"x1\", \"x1\"]"),
        &["state.names[1]", "twice"],
    );
    expect_error(
        &edit(BASE, "names =", "names = [\"x1\", \"2x\"]"),
        &["state.names[1]", "valid name"],
    );
}

#[test]
fn drift_dimension() {
    let paper_free = include_str!("../../../data/scenarios/paper-free.toml");
    let three = edit(
        &edit(
            &edit(
                &edit(paper_free, "names =", "names = [\"a\", \"b\", \"c\"]"),
                "mean =",
                "mean = [1, 2, 3]",
            ),
            "cov =",
            "cov = [[1,0,0],[0,1,0],[0,0,1]]",
        ),
        "q =",
        "q = [[1,0,0],[0,1,0],[0,0,1]]",
    );
    expect_error(&three, &["drift.kind", "two-dimensional"]);
}

#[test]
fn barrier_start_outside_the_domain() {
    let barrier = include_str!("../../../data/scenarios/paper-log-barrier.toml");
    assert!(load(barrier).is_ok());
    expect_error(
        &edit(barrier, "mean =", "mean = [0.5, -0.5]"),
        &["state.mean[1]", "log barrier", "-0.5"],
    );
    expect_error(
        &edit(barrier, "a =", "a = [10.0, 0.0]"),
        &["potential.a[1]", "positive"],
    );
}

#[test]
fn control_matrices() {
    let with = |c: &str| format!("{BASE}\n[control]\n{c}\n");
    assert!(load(&with("b = [[1.0, 0.0, 1.0], [0.0, 1.0, 1.0]]")).is_ok());
    expect_error(
        &with("b = [[1.0, 2.0], [0.5, 1.0]]"),
        &["control.b", "full row rank"],
    );
    expect_error(&with("b = [[1.0], [0.5]]"), &["control.b", "full row rank"]);
    expect_error(
        &with("r = [[1.0, 0.0], [0.0, -1.0]]"),
        &["control.r", "positive definite"],
    );
    expect_error(&with("names = [\"a\"]"), &["control.names"]);
    let s = load(&with("b = [[1.0, 0.0, 1.0], [0.0, 1.0, 1.0]]")).unwrap();
    assert_eq!(s.spec.control_names, ["1", "2", "3"]);
}

struct Fake(Result<Vec<Vec<f64>>, String>);
impl TableReader for Fake {
    fn read_columns(&self, _: &Path, _: &[&str]) -> Result<Vec<Vec<f64>>, String> {
        self.0.clone()
    }
}

fn load_ekf(reader: &Fake, steps: usize) -> Result<Scenario, String> {
    Scenario::from_toml(
        EKF,
        Path::new("dir/bad.toml"),
        &LoadOptions {
            steps: Some(steps),
            observations: Some(reader),
            ..Default::default()
        },
    )
    .map_err(|e| e.to_string())
}

#[test]
fn observation_files() {
    let ok = Fake(Ok(vec![
        vec![1.0, 2.0, 3.0],
        vec![3.4, 3.5, 3.6],
        vec![0.1, 0.1, 0.2],
    ]));
    assert!(load_ekf(&ok, 3).is_ok());
    let err = load_ekf(&ok, 4).unwrap_err();
    assert!(
        err.contains("potential.observations.file") && err.contains("step 4"),
        "{err}"
    );
    let err = load_ekf(&Fake(Err("cannot open: No such file".into())), 3).unwrap_err();
    assert!(
        err.contains("dir/bad.toml")
            && err.contains("paper-ekf.csv")
            && err.contains("No such file"),
        "{err}"
    );
    let dup = Fake(Ok(vec![vec![1.0, 1.0], vec![3.4, 3.5], vec![0.1, 0.1]]));
    assert!(load_ekf(&dup, 1).unwrap_err().contains("twice"));
    let frac = Fake(Ok(vec![vec![1.5], vec![3.4], vec![0.1]]));
    assert!(
        load_ekf(&frac, 1)
            .unwrap_err()
            .contains("not a non-negative integer")
    );
    expect_error(
        &edit(
            EKF,
            "observations =",
            "observations = { file = \"x.csv\", columns = [\"range\"] }",
        ),
        &["potential.observations.columns", "2 components"],
    );
}
