//! A value that is not finite during a run of an expression model (here `ln` of a
//! negative state) is a failed path: counted and dropped, never a NaN in the
//! statistics; `--strict` stops with the step and the path.

mod common;
use common::{cito, f64_column, stderr};

const LN_OF_STATE: &str = r#"
[time]
dt = 0.1
steps = 20
[state]
names = ["x"]
mean = [0.3]
cov = [[0.04]]
[drift]
kind = "expression"
f = ["ln(x)"]
[diffusion]
q = [[0.01]]
"#;

#[test]
fn a_non_finite_drift_is_a_failed_path_and_strict_stops() {
    // N = 2000 paths, seed 5: x₀ ~ N(0.3, 0.04) is negative for about 7 % of them.
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("ln.toml");
    std::fs::write(&scenario, LN_OF_STATE).unwrap();
    let out = dir.path().join("ln.parquet");
    let args = |strict: bool| {
        let mut a = vec![
            "run".to_string(),
            scenario.display().to_string(),
            "--sampler".into(),
            "free".into(),
            "--paths".into(),
            "2000".into(),
            "--seed".into(),
            "5".into(),
            "--out".into(),
            out.display().to_string(),
            "--quiet".into(),
        ];
        if strict {
            a.push("--strict".into());
        }
        a
    };
    let a = args(false);
    let o = cito(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(o.status.success(), "{}", stderr(&o));
    let (t, _) = cito::io::read_parquet(&out).unwrap();
    let failed = t.column("n_failed").unwrap().as_u64().unwrap().to_vec();
    assert!(*failed.last().unwrap() > 50, "{failed:?}");
    for v in f64_column(&t, "mean_x").into_iter().flatten() {
        assert!(v.is_finite());
    }
    let a = args(true);
    let o = cito(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("step 1") && e.contains("path"), "{e}");
}
