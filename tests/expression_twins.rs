//! Every bundled paper scenario (and `linear-target`) has an expression twin under
//! `data/scenarios/expr/`: the same model written as expressions, its derivatives
//! computed symbolically. `cito moments` and `cito run` (every sampler, the same seed,
//! so the same noise) must give the built-in's numbers.
//!
//! Tolerances, each relative to the column's largest magnitude (a covariance entry that
//! crosses zero has no relative error of its own):
//!
//! * `1e-12` for the moments and every sampler's statistics. The expressions give `f`,
//!   `l` and `V` to the bit (they are written in the built-ins' order of operations),
//!   so the free and the weighted samplers are compared **bit for bit**; the symbolic
//!   Jacobian of the limit cycle differs from the hand-written one by an ulp in
//!   `∂f₂/∂x₂`, which reaches the moments and the closed-loop sampler.
//! * `1e-9` for the `cl_*` columns of `cito moments`: the closed-loop moments take
//!   central differences of the update map (`closed_loop_step`), which divide an ulp
//!   of difference by the difference step. Measured worst: 1.3e-10 (paper-ekf).
//! * `1e-6` for the closed-loop sampler on `paper-double-well`: around steps 900–1000
//!   the wells separate and paths near `x = 0` sit at a saddle, where an ulp of `J_f`
//!   grows for a while (measured worst 1.2e-7 at step 939, back to 1e-16 by step
//!   2000). Everywhere else the closed-loop statistics agree to 1e-12.

mod common;
use common::cito;
use std::path::{Path, PathBuf};

const TWINS: &[&str] = &[
    "paper-free",
    "paper-quadratic-target",
    "paper-log-barrier",
    "paper-double-well",
    "paper-ekf",
    "linear-target",
];

fn scenario(twin: bool, name: &str) -> String {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/scenarios");
    let dir = if twin { dir.join("expr") } else { dir };
    dir.join(format!("{name}.toml")).display().to_string()
}

/// Runs `args` (a command line after `cito`, with the scenario last) for the built-in
/// and the twin and returns both tables.
fn both(dir: &Path, tag: &str, name: &str, args: &[&str]) -> [cito::io::Table; 2] {
    [false, true].map(|twin| {
        let out: PathBuf = dir.join(format!("{tag}-{name}-{twin}.parquet"));
        let s = scenario(twin, name);
        let mut full: Vec<&str> = args.to_vec();
        full.extend([s.as_str(), "--out", out.to_str().unwrap(), "--quiet"]);
        let o = cito(&full);
        assert!(o.status.success(), "{full:?}: {}", common::stderr(&o));
        cito::io::read_parquet(&out).unwrap().0
    })
}

/// The largest difference over the float columns selected by `pick`, relative to each
/// column's largest finite magnitude; non-finite entries must match in place.
fn worst(a: &cito::io::Table, b: &cito::io::Table, pick: impl Fn(&str) -> bool) -> (f64, String) {
    assert_eq!(a.column_names(), b.column_names());
    let mut worst = (0.0, String::new());
    for name in a.column_names() {
        if !pick(name) {
            continue;
        }
        let (Some(x), Some(y)) = (
            a.column(name).unwrap().as_f64(),
            b.column(name).unwrap().as_f64(),
        ) else {
            assert_eq!(
                a.column(name).unwrap().as_u64(),
                b.column(name).unwrap().as_u64(),
                "column {name}"
            );
            continue;
        };
        let scale = x
            .iter()
            .flatten()
            .filter(|v| v.is_finite())
            .fold(0.0f64, |m, v| m.max(v.abs()));
        for (i, (u, v)) in x.iter().zip(y).enumerate() {
            match (u, v) {
                (Some(u), Some(v)) if u.is_finite() && v.is_finite() => {
                    let r = (u - v).abs() / scale.max(f64::MIN_POSITIVE);
                    if r > worst.0 {
                        worst = (r, format!("{name} at row {i}"));
                    }
                }
                (u, v) => assert_eq!(
                    u.is_none_or(|u| !u.is_finite()),
                    v.is_none_or(|v| !v.is_finite()),
                    "column {name} row {i}: {u:?} vs {v:?}"
                ),
            }
        }
    }
    worst
}

#[test]
fn moments_of_the_twins_match_the_built_ins() {
    let dir = tempfile::tempdir().unwrap();
    for name in TWINS {
        let [a, b] = both(dir.path(), "moments", name, &["moments"]);
        let (r, at) = worst(&a, &b, |c| !c.starts_with("cl_"));
        assert!(r <= 1e-12, "{name}: {r:e} ({at})");
        let (r, at) = worst(&a, &b, |c| c.starts_with("cl_"));
        assert!(r <= 1e-9, "{name} closed-loop moments: {r:e} ({at})");
    }
}

#[test]
fn samplers_on_the_twins_match_the_built_ins() {
    // N = 2000 paths, seed 7, every sampler on every twin (paper-free has no potential,
    // so only the free sampler).
    let dir = tempfile::tempdir().unwrap();
    for name in TWINS {
        for sampler in ["free", "weighted", "closed-loop"] {
            if *name == "paper-free" && sampler != "free" {
                continue;
            }
            let args = [
                "run",
                "--sampler",
                sampler,
                "--paths",
                "2000",
                "--seed",
                "7",
            ];
            let [a, b] = both(dir.path(), sampler, name, &args);
            let (r, at) = worst(&a, &b, |_| true);
            let tolerance = match (sampler, *name) {
                ("free" | "weighted", _) => 0.0,
                ("closed-loop", "paper-double-well") => 1e-6,
                _ => 1e-12,
            };
            assert!(r <= tolerance, "{sampler} on {name}: {r:e} ({at})");
        }
    }
}

#[test]
fn a_wrong_twin_is_caught() {
    // The twin of the tests above: the quadratic target with the target moved by 1e-9
    // (a --set of nothing would not do: the twin has no parameter there) is not within
    // 1e-12 of the built-in.
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(scenario(true, "paper-quadratic-target"))
        .unwrap()
        .replace("\"x1 - 0.2\"", "\"x1 - 0.200000001\"");
    let moved = dir.path().join("moved.toml");
    std::fs::write(&moved, text).unwrap();
    let out = dir.path().join("moved.parquet");
    let o = cito(&[
        "moments",
        moved.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let b = cito::io::read_parquet(&out).unwrap().0;
    let [a, _] = both(
        dir.path(),
        "moments",
        "paper-quadratic-target",
        &["moments"],
    );
    let (r, _) = worst(&a, &b, |c| !c.starts_with("cl_"));
    assert!(r > 1e-12, "{r:e}");
}
