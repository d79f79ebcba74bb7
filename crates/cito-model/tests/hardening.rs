//! Regression tests of issue 14's model-layer defects (each failed before its fix),
//! the fuzz target's findings, and a property test that the scenario loader never
//! panics: any text, and any mutation of the bundled scenarios, gives `Ok` or `Err`.

use cito_model::{LoadOptions, MAX_STEPS, ModelError, ModelSpec, Scenario};
use proptest::prelude::*;
use std::path::Path;

const BASE: &str = include_str!("../../../data/scenarios/linear-target.toml");
const SCENARIOS: &[&str] = &[
    include_str!("../../../data/scenarios/linear-4d-target.toml"),
    include_str!("../../../data/scenarios/linear-free.toml"),
    include_str!("../../../data/scenarios/linear-target.toml"),
    include_str!("../../../data/scenarios/paper-double-well.toml"),
    include_str!("../../../data/scenarios/paper-ekf.toml"),
    include_str!("../../../data/scenarios/paper-free.toml"),
    include_str!("../../../data/scenarios/paper-log-barrier.toml"),
    include_str!("../../../data/scenarios/paper-quadratic-target.toml"),
];

fn load_with(text: &str, options: &LoadOptions<'_>) -> Result<Scenario, String> {
    Scenario::from_toml(text, Path::new("dir/bad.toml"), options).map_err(|e| e.to_string())
}

fn load(text: &str) -> Result<Scenario, String> {
    load_with(text, &LoadOptions::default())
}

fn replaced(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "`{from}` not in the scenario");
    text.replacen(from, to, 1)
}

fn expect_error(text: &str, needles: &[&str]) -> String {
    let err = load(text).expect_err("the scenario should be refused");
    for n in ["dir/bad.toml"].iter().chain(needles) {
        assert!(err.contains(n), "error `{err}` does not mention `{n}`");
    }
    err
}

#[test]
fn every_bundled_scenario_loads() {
    for text in SCENARIOS {
        load(text).unwrap();
    }
}

// ---- Huge step counts (were `capacity overflow` / an allocation abort downstream).

#[test]
fn huge_step_counts_are_refused_naming_the_field() {
    let err = expect_error(
        &replaced(BASE, "steps = 1000", "steps = 9223372036854775807"),
        &["time.steps", "9223372036854775807", &MAX_STEPS.to_string()],
    );
    assert!(!err.contains("--steps"), "{err}");
    expect_error(
        &replaced(BASE, "steps = 1000", &format!("steps = {}", MAX_STEPS + 1)),
        &["time.steps"],
    );
    // The bound itself is accepted.
    let s = load(&replaced(
        BASE,
        "steps = 1000",
        &format!("steps = {MAX_STEPS}"),
    ))
    .unwrap();
    assert_eq!(s.spec.steps, MAX_STEPS);
}

#[test]
fn huge_step_overrides_are_refused_naming_the_flag() {
    for steps in [1_000_000_000_000_000, usize::MAX, MAX_STEPS + 1] {
        let options = LoadOptions {
            steps: Some(steps),
            observations: None,
            ..Default::default()
        };
        let err = load_with(BASE, &options).unwrap_err();
        assert!(
            err.contains("dir/bad.toml") && err.contains("--steps") && err.contains("at most"),
            "{err}"
        );
    }
    let options = LoadOptions {
        steps: Some(MAX_STEPS),
        observations: None,
        ..Default::default()
    };
    assert_eq!(load_with(BASE, &options).unwrap().spec.steps, MAX_STEPS);
}

// ---- Singular matrices (the plain `pivot > 0` check accepted rounding-level pivots).

#[test]
fn a_singular_q_is_refused_naming_the_pivot() {
    // Rank one: the last Cholesky pivot is 7e-18 > 0 from rounding alone.
    let err = expect_error(
        &replaced(
            BASE,
            "q = [[0.01, 0.002], [0.002, 0.02]]",
            "q = [[0.01, 0.02], [0.02, 0.04]]",
        ),
        &["diffusion.q", "positive definite", "pivot 1", "singular"],
    );
    assert!(err.contains("6.939e-18"), "{err}");
}

#[test]
fn every_positive_definite_field_uses_the_relative_tolerance() {
    // diag(1, 1e-13): a positive pivot of 1e-13 of the largest diagonal entry.
    let near = "[[1.0, 0.0], [0.0, 1e-13]]";
    let rank_one = "[[0.01, 0.02], [0.02, 0.04]]";
    for m in [near, rank_one] {
        expect_error(
            &replaced(
                BASE,
                "cov = [[1.0, 0.0], [0.0, 1.0]]",
                &format!("cov = {m}"),
            ),
            &["state.cov", "pivot 1"],
        );
        expect_error(
            &replaced(
                BASE,
                "sigma_nu = [[0.1, 0.0], [0.0, 0.05]]",
                &format!("sigma_nu = {m}"),
            ),
            &["potential.sigma_nu", "pivot 1"],
        );
        expect_error(
            &format!("{BASE}\n[control]\nr = {m}\n"),
            &["control.r", "pivot 1"],
        );
    }
    // B R⁻¹ Bᵀ singular to rounding: B = [[1, 2], [1/3, 2/3]] has rank one.
    expect_error(
        &format!("{BASE}\n[control]\nb = [[1.0, 2.0], [0.3333333333333333, 0.6666666666666666]]\n"),
        &["control.b", "full row rank", "pivot 1"],
    );
    // Definite but ill-conditioned within the tolerance: accepted.
    load(&replaced(
        BASE,
        "cov = [[1.0, 0.0], [0.0, 1.0]]",
        "cov = [[1.0, 0.0], [0.0, 1e-10]]",
    ))
    .unwrap();
}

#[test]
fn the_constructors_use_the_relative_tolerance() {
    let names = vec!["a".to_string(), "b".to_string()];
    let i2 = vec![1.0, 0.0, 0.0, 1.0];
    let e = ModelSpec::new(
        names,
        1.0,
        0.0,
        10,
        vec![0.0; 2],
        i2,
        vec![0.01, 0.02, 0.02, 0.04],
    )
    .unwrap_err();
    match &e {
        ModelError::NotPositiveDefinite { param, pivot } => {
            assert_eq!(param, "q");
            assert_eq!(pivot.index, 1);
            assert!(pivot.pivot > 0.0 && pivot.pivot <= pivot.threshold, "{e}");
        }
        other => panic!("expected NotPositiveDefinite, got {other:?}"),
    }
    assert!(e.to_string().contains("pivot 1"), "{e}");
}

// ---- Type errors inside tagged tables (were reported at `[potential]`).

#[test]
fn a_wrong_typed_nested_value_names_its_field_path() {
    let err = expect_error(
        &replaced(BASE, "value = [0.2, -0.1]", "value = \"0.2, -0.1\""),
        &[
            "potential.target.value",
            "invalid type",
            "line 25, column 39",
        ],
    );
    assert!(!err.contains("[potential]"), "points at the header: {err}");
    // Deeper and inside arrays, in every tagged table.
    expect_error(
        &replaced(BASE, "b = [0.01, 0.0]", "b = [0.01, \"x\"]"),
        &["drift.b[1]", "line 17"],
    );
    expect_error(
        &replaced(
            BASE,
            "sigma_nu = [[0.1, 0.0], [0.0, 0.05]]",
            "sigma_nu = [[0.1, 0.0], [0.0, true]]",
        ),
        &["potential.sigma_nu[1][1]", "boolean"],
    );
    expect_error(
        &replaced(BASE, "kind = \"constant\"", "kind = \"konstant\""),
        &["potential.target.kind", "konstant", "constant", "tanh"],
    );
    expect_error(
        &replaced(BASE, "kind = \"constant\"", "kind = 3"),
        &["potential.target.kind", "integer"],
    );
    expect_error(
        &replaced(BASE, "kind = \"affine\"", "kind = \"afine\""),
        &["drift.kind", "afine", "line 15"],
    );
    expect_error(
        &replaced(
            BASE,
            "value = [0.2, -0.1]",
            "value = [0.2, -0.1], speed = 1",
        ),
        &["potential.target.speed", "unknown field"],
    );
    let ekf = SCENARIOS[4];
    let err = expect_error(
        &replaced(ekf, "origin = [-3.0, 0.0]", "origin = [-3.0, \"0\"]"),
        &["potential.measurement.origin[1]"],
    );
    assert!(err.contains("invalid type"), "{err}");
    // Plain tables keep toml's exact position and gain the path.
    expect_error(
        &replaced(BASE, "dt = 1.0", "dt = \"one\""),
        &["time.dt", "line 5, column 6"],
    );
}

// ---- The parser never panics.

/// Loads `text` from a directory that does not exist, no observation reader: no
/// file is read. A panic fails the test; `Ok` and `Err` are both fine.
fn loads_or_refuses(text: &str) {
    let _ = Scenario::from_toml(
        text,
        Path::new("/nonexistent/fuzz.toml"),
        &LoadOptions::default(),
    );
}

/// Values that stress the checks: extremes, wrong types, empty and nested arrays.
fn odd_value() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("0".to_string()),
        Just("-1".to_string()),
        Just("9223372036854775807".to_string()),
        Just("-9223372036854775808".to_string()),
        Just("1e308".to_string()),
        Just("nan".to_string()),
        Just("-inf".to_string()),
        Just("\"x\"".to_string()),
        Just("true".to_string()),
        Just("[]".to_string()),
        Just("[[]]".to_string()),
        Just("[[1.0]]".to_string()),
        Just("[1.0, 2.0, 3.0]".to_string()),
        Just("[[0.0, 0.0], [0.0, 0.0]]".to_string()),
        Just("[[1e-300, 0.0], [0.0, 1e300]]".to_string()),
        Just("{ kind = \"constant\", value = [1.0] }".to_string()),
        Just(
            "{ kind = \"tanh\", scale = [1e308, 1e308], rate = 1e308, center = -1e308 }"
                .to_string()
        ),
        Just("{}".to_string()),
        Just("1979-05-27T07:32:00Z".to_string()),
        any::<f64>().prop_map(|v| format!("{v:?}")),
        any::<i64>().prop_map(|v| v.to_string()),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,300}") {
        loads_or_refuses(&text);
    }

    /// A bundled scenario with one line's value replaced by an odd value.
    #[test]
    fn a_scenario_with_an_odd_value_never_panics(
        which in 0..SCENARIOS.len(),
        line in any::<prop::sample::Index>(),
        value in odd_value(),
    ) {
        let lines: Vec<&str> = SCENARIOS[which].lines().collect();
        let k = line.index(lines.len());
        let mut out: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        if let Some((key, _)) = lines[k].split_once('=') {
            out[k] = format!("{key}= {value}");
        }
        loads_or_refuses(&out.join("\n"));
    }

    /// A bundled scenario with bytes deleted, duplicated or overwritten.
    #[test]
    fn a_mutated_scenario_never_panics(
        which in 0..SCENARIOS.len(),
        edits in prop::collection::vec((any::<prop::sample::Index>(), 0u8..3, any::<char>()), 1..8),
    ) {
        let mut text: Vec<char> = SCENARIOS[which].chars().collect();
        for (at, op, c) in edits {
            if text.is_empty() {
                break;
            }
            let i = at.index(text.len());
            match op {
                0 => { text.remove(i); }
                1 => text.insert(i, text[i]),
                _ => text[i] = c,
            }
        }
        loads_or_refuses(&text.into_iter().collect::<String>());
    }
}
