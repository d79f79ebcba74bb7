//! `cito run --quantiles` end to end: the quantile columns are there, ordered, the
//! other statistics are the same bytes as without them, and `cito plot moments` draws
//! the quantile bands. (The quantiles' accuracy against the stored paths is tested in
//! `tests/engine_api.rs`.)

mod common;
use common::*;

fn run(dir: &std::path::Path, name: &str, extra: &[&str]) -> std::path::PathBuf {
    let out = dir.join(name);
    let scenario = scenario_path("paper-double-well.toml");
    let mut args = vec![
        "run",
        scenario.to_str().unwrap(),
        "--sampler",
        "closed-loop",
        "--paths",
        "3000",
        "--steps",
        "300",
        "--seed",
        "4",
        "--block",
        "1000",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = cito(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    out
}

/// N = 3000 closed-loop paths on the double well, K = 300, seed 4.
#[test]
fn quantile_columns_are_ordered_and_leave_the_other_statistics_alone() {
    let dir = tempfile::tempdir().unwrap();
    let plain = run(dir.path(), "plain.parquet", &[]);
    let with = run(
        dir.path(),
        "q.parquet",
        &["--quantiles", "--quantile-bins", "64"],
    );
    let a = cito::io::ReadTable::open(&plain).unwrap();
    let b = cito::io::ReadTable::open(&with).unwrap();
    assert!(!a.has_column("q50_x1"), "no quantiles unless asked for");
    assert_eq!(b.meta("cito.quantile_bins"), Some("64"));
    // Every column of the plain run is in the quantile run with the same values.
    let bits = |v: &[Option<f64>]| v.iter().map(|x| x.map(f64::to_bits)).collect::<Vec<_>>();
    for name in a.column_names() {
        if let Ok(x) = a.opt_f64_column(name) {
            let y = b.opt_f64_column(name).unwrap();
            assert_eq!(bits(&x), bits(&y), "column {name}");
        }
    }
    let mut present = 0;
    for s in ["x1", "x2"] {
        let q: Vec<Vec<Option<f64>>> = [5, 25, 50, 75, 95]
            .iter()
            .map(|l| b.opt_f64_column(&format!("q{l:02}_{s}")).unwrap())
            .collect();
        for k in 0..q[0].len() {
            let row: Vec<f64> = q.iter().filter_map(|c| c[k]).collect();
            present += row.len();
            assert!(
                row.windows(2).all(|w| w[0] <= w[1]),
                "step {k}, {s}: quantiles out of order: {row:?}"
            );
        }
    }
    // 2 states × 5 levels × 301 steps; the pilot's bins should hold nearly all.
    assert!(
        present >= 2 * 5 * 301 * 95 / 100,
        "only {present} quantiles present"
    );
}

/// The bands reach the figure: its legend names them (SVG text).
#[test]
fn plot_moments_draws_quantile_bands() {
    let dir = tempfile::tempdir().unwrap();
    let with = run(dir.path(), "q.parquet", &["--quantiles"]);
    let svg = dir.path().join("m.svg");
    let o = cito(&[
        "plot",
        "moments",
        with.to_str().unwrap(),
        "--out",
        svg.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.contains("25–75 %"), "no quantile band in the legend");
    let plain = run(dir.path(), "p.parquet", &[]);
    let svg2 = dir.path().join("p.svg");
    let o = cito(&[
        "plot",
        "moments",
        plain.to_str().unwrap(),
        "--out",
        svg2.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!std::fs::read_to_string(&svg2).unwrap().contains("25–75 %"));
}
