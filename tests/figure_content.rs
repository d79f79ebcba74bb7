//! The content of the SVG figures, not only their size (issue 14): series counts,
//! legend entries, axis tick labels against the data range, titles naming the
//! scenario and the sampler. The SVG text is scanned with plain string search (no
//! XML dependency): plotters writes one element per line, `<text …>` with its content
//! on the next line, `<polyline … points="…"/>` for lines and `<polygon …/>` for bands.
//!
//! Every check is a function returning `Result`, and each has a twin that feeds it a
//! figure it must reject (5 paths where 20 are expected, a figure without the
//! reference, a cut time window, another figure's data range, another scenario's name).

mod common;

use common::*;
use std::path::Path;

/// A `<text>` element: its opening tag and its content.
#[derive(Debug)]
struct Text {
    tag: String,
    text: String,
}

fn attr<'a>(tag: &'a str, name: &str) -> Option<&'a str> {
    let key = format!(" {name}=\"");
    let i = tag.find(&key)? + key.len();
    let j = tag[i..].find('"')? + i;
    Some(&tag[i..j])
}

fn texts(svg: &str) -> Vec<Text> {
    let mut out = Vec::new();
    let mut rest = svg;
    while let Some(i) = rest.find("<text") {
        let after = &rest[i..];
        let close = after.find('>').unwrap();
        let end = after.find("</text>").unwrap();
        out.push(Text {
            tag: after[..close].to_string(),
            text: after[close + 1..end].trim().to_string(),
        });
        rest = &after[end..];
    }
    out
}

/// The opening tags of all elements named `name` (`polyline`, `polygon`).
fn elements<'a>(svg: &'a str, name: &str) -> Vec<&'a str> {
    let open = format!("<{name} ");
    svg.match_indices(&open)
        .map(|(i, _)| {
            let e = svg[i..].find("/>").unwrap();
            &svg[i..i + e]
        })
        .collect()
}

/// The polylines of sample paths: the paths figure draws them 1 px wide at opacity
/// 0.85 (crates/cito-plot/src/paths.rs); the legend's swatch is 2 px wide.
fn path_lines(svg: &str) -> Vec<&str> {
    elements(svg, "polyline")
        .into_iter()
        .filter(|t| attr(t, "opacity") == Some("0.85") && attr(t, "stroke-width") == Some("1"))
        .collect()
}

/// `n_paths` paths in each of `panels` panels: exactly `panels · n_paths` path
/// polylines, in min(n_paths, 10) palette colours.
fn check_path_series(svg: &str, panels: usize, n_paths: usize) -> Result<(), String> {
    let lines = path_lines(svg);
    let mut colours: Vec<&str> = lines.iter().filter_map(|t| attr(t, "stroke")).collect();
    colours.sort();
    colours.dedup();
    if lines.len() != panels * n_paths || colours.len() != n_paths.min(10) {
        return Err(format!(
            "{} path polylines in {} colours, expected {panels} × {n_paths} in {}",
            lines.len(),
            colours.len(),
            n_paths.min(10)
        ));
    }
    Ok(())
}

/// The legend entries (left-anchored texts).
fn legend(svg: &str) -> Vec<String> {
    texts(svg)
        .into_iter()
        .filter(|t| attr(&t.tag, "text-anchor") == Some("start"))
        .map(|t| t.text)
        .collect()
}

fn check_legend(svg: &str, want: &[&str]) -> Result<(), String> {
    let have = legend(svg);
    let missing: Vec<&&str> = want
        .iter()
        .filter(|w| !have.iter().any(|h| h == **w))
        .collect();
    if missing.is_empty() {
        Ok(())
    } else {
        Err(format!("legend {have:?} lacks {missing:?}"))
    }
}

/// The title (the bold text) names the scenario and the sampler.
fn check_title(svg: &str, scenario: &str, sampler: &str) -> Result<(), String> {
    let t = texts(svg)
        .into_iter()
        .find(|t| attr(&t.tag, "font-weight") == Some("bold"))
        .ok_or("no title")?;
    let words: Vec<&str> = t.text.split([' ', ',']).collect();
    if words.contains(&scenario) && words.contains(&sampler) {
        Ok(())
    } else {
        Err(format!(
            "title {:?} does not name {scenario} and {sampler}",
            t.text
        ))
    }
}

/// Per panel, its y label (the rotated text) and its numeric y tick labels
/// (right-anchored texts that follow it).
fn y_axes(svg: &str) -> Vec<(String, Vec<f64>)> {
    let mut out: Vec<(String, Vec<f64>)> = Vec::new();
    for t in texts(svg) {
        if attr(&t.tag, "transform").is_some_and(|v| v.starts_with("rotate(270")) {
            out.push((t.text, Vec::new()));
        } else if attr(&t.tag, "text-anchor") == Some("end")
            && let (Some(last), Ok(v)) = (out.last_mut(), t.text.parse::<f64>())
        {
            last.1.push(v);
        }
    }
    out
}

/// The numeric x tick labels (centred, below the axis, not rotated).
fn x_ticks(svg: &str) -> Vec<f64> {
    texts(svg)
        .into_iter()
        .filter(|t| {
            attr(&t.tag, "text-anchor") == Some("middle")
                && attr(&t.tag, "dy") == Some("0.76em")
                && attr(&t.tag, "transform").is_none()
        })
        .filter_map(|t| t.text.parse().ok())
        .collect()
}

/// The x axis runs from `t0` to `t1`: its first and last tick labels are those times.
fn check_x_span(svg: &str, t0: f64, t1: f64) -> Result<(), String> {
    let x = x_ticks(svg);
    let (lo, hi) = (
        x.iter().cloned().fold(f64::INFINITY, f64::min),
        x.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
    );
    if (lo - t0).abs() < 1e-9 && (hi - t1).abs() < 1e-9 {
        Ok(())
    } else {
        Err(format!("x ticks {x:?} do not span [{t0}, {t1}]"))
    }
}

/// The y ticks of panel `label` cover the data range `[lo, hi]`: every tick lies in
/// the plotted range (the data with 5 % margins, crates/cito-plot/src/axes.rs), the
/// first within one tick spacing above `lo`, the last within one below `hi`.
fn check_y_range(svg: &str, label: &str, lo: f64, hi: f64) -> Result<(), String> {
    let axes = y_axes(svg);
    let ticks = &axes
        .iter()
        .find(|a| a.0 == label)
        .ok_or_else(|| format!("no panel {label}: {axes:?}"))?
        .1;
    if ticks.len() < 2 {
        return Err(format!("{label}: ticks {ticks:?}"));
    }
    let step = ticks
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(f64::INFINITY, f64::min);
    let (first, last) = (
        ticks.iter().cloned().fold(f64::INFINITY, f64::min),
        ticks.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
    );
    let m = 0.05 * (hi - lo) + 1e-9 * step;
    if first >= lo - m && last <= hi + m && first <= lo + step && last >= hi - step {
        Ok(())
    } else {
        Err(format!(
            "{label}: ticks {ticks:?} do not cover the data range [{lo}, {hi}]"
        ))
    }
}

fn range(v: impl IntoIterator<Item = f64>) -> (f64, f64) {
    v.into_iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        })
}

/// The range of a nullable column.
fn col_range(path: &Path, col: &str) -> (f64, f64) {
    let t = cito::io::ReadTable::open(path).unwrap();
    range(t.opt_f64_column(col).unwrap().into_iter().flatten())
}

fn read_svg(p: &Path) -> String {
    let s = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    assert!(s.starts_with("<svg"), "{}", p.display());
    s
}

/// `cito figures --format svg --paths 500 --steps 200 --keep-data`: every figure's title
/// names its scenario and sampler and its x axis runs from 0 to 200; the path figures
/// hold 20 paths in each of their 2 panels with the legend entries of the paths and the
/// reference, and y ticks that cover the range of the kept paths (`--keep-data` tables);
/// the band figures have one band per coordinate and the legend of the Monte Carlo and
/// the reference; the weighted band figure's legend quotes the final `log Ẑ` and
/// `log Z` of its tables. Twins: the same checks fail on another figure's scenario,
/// path count and data range.
#[test]
fn gallery_svg_content() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("figs");
    let o = cito(&[
        "figures",
        "--format",
        "svg",
        "--paths",
        "500",
        "--steps",
        "200",
        "--keep-data",
        "--out-dir",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let data = out.join("data");
    // (file, scenario, sampler, data slug, y columns)
    let paths_figs = [
        (
            "fig1-free-paths",
            "paper-free",
            "free",
            "free",
            ["x_x1", "x_x2"],
            ["x1", "x2"],
        ),
        (
            "fig2-quadratic-target-paths",
            "paper-quadratic-target",
            "closed-loop",
            "quadratic-target",
            ["x_x1", "x_x2"],
            ["x1", "x2"],
        ),
        (
            "fig3-quadratic-target-controls",
            "paper-quadratic-target",
            "closed-loop",
            "quadratic-target",
            ["u_x1", "u_x2"],
            ["u_x1", "u_x2"],
        ),
        (
            "fig4-log-barrier-paths",
            "paper-log-barrier",
            "closed-loop",
            "log-barrier",
            ["x_x1", "x_x2"],
            ["x1", "x2"],
        ),
        (
            "fig5-log-barrier-controls",
            "paper-log-barrier",
            "closed-loop",
            "log-barrier",
            ["u_x1", "u_x2"],
            ["u_x1", "u_x2"],
        ),
        (
            "fig6-double-well-paths",
            "paper-double-well",
            "closed-loop",
            "double-well",
            ["x_x1", "x_x2"],
            ["x1", "x2"],
        ),
        (
            "fig7-double-well-controls",
            "paper-double-well",
            "closed-loop",
            "double-well",
            ["u_x1", "u_x2"],
            ["u_x1", "u_x2"],
        ),
    ];
    for (file, scenario, sampler, slug, cols, labels) in paths_figs {
        let svg = read_svg(&out.join(format!("{file}.svg")));
        let ctx = |e: String| format!("{file}: {e}");
        check_title(&svg, scenario, sampler).map_err(ctx).unwrap();
        check_x_span(&svg, 0.0, 200.0).map_err(ctx).unwrap();
        let y: Vec<String> = y_axes(&svg).into_iter().map(|a| a.0).collect();
        assert_eq!(y, labels, "{file}");
        let reference = if sampler == "free" {
            "difference equations: mean"
        } else if file.ends_with("controls") {
            "closed-loop moment equations: mean control"
        } else {
            "closed-loop moment equations: mean"
        };
        check_legend(&svg, &["20 sample paths (one colour per path)", reference])
            .map_err(ctx)
            .unwrap();
        let table = data.join(format!("{slug}-paths.parquet"));
        for (c, l) in cols.iter().zip(labels) {
            let (lo, hi) = col_range(&table, c);
            check_y_range(&svg, l, lo, hi).map_err(ctx).unwrap();
        }
        // Paths that fail are cut short (fewer points), not split: still 20 per panel
        // where no path fails; the barrier's failed paths may end early.
        if !file.contains("log-barrier") {
            check_path_series(&svg, 2, 20).map_err(ctx).unwrap();
        } else {
            assert!(path_lines(&svg).len() >= 40, "{file}");
        }
    }
    // Twins on real figures: another scenario's name, another figure's data range.
    let fig1 = read_svg(&out.join("fig1-free-paths.svg"));
    let fig2 = read_svg(&out.join("fig2-quadratic-target-paths.svg"));
    assert!(check_title(&fig2, "paper-free", "free").is_err());
    assert!(check_title(&fig1, "paper-free", "closed-loop").is_err());
    let (lo, hi) = col_range(&data.join("free-paths.parquet"), "x_x1");
    assert!(check_y_range(&fig2, "x1", lo, hi).is_err());
    assert!(check_y_range(&fig1, "x1", 0.9 * lo, 0.9 * hi).is_err());
    assert!(check_x_span(&fig1, 0.0, 5000.0).is_err());
    assert!(check_path_series(&fig1, 2, 19).is_err());

    let bands = [
        (
            "moments-free",
            "paper-free",
            "free",
            "difference equations (prediction)",
        ),
        (
            "moments-quadratic-target",
            "paper-quadratic-target",
            "closed-loop",
            "closed-loop moment equations",
        ),
        (
            "moments-log-barrier",
            "paper-log-barrier",
            "closed-loop",
            "closed-loop moment equations",
        ),
        (
            "moments-double-well",
            "paper-double-well",
            "closed-loop",
            "closed-loop moment equations",
        ),
        (
            "moments-quadratic-target-weighted",
            "paper-quadratic-target",
            "weighted",
            "difference equations",
        ),
    ];
    for (file, scenario, sampler, reference) in bands {
        let svg = read_svg(&out.join(format!("{file}.svg")));
        let ctx = |e: String| format!("{file}: {e}");
        check_title(&svg, scenario, sampler).map_err(ctx).unwrap();
        let ticks = x_ticks(&svg);
        assert_eq!(
            ticks.iter().cloned().fold(0.0, f64::max),
            200.0,
            "{file}: {ticks:?}"
        );
        assert_eq!(
            elements(&svg, "polygon").len(),
            2,
            "{file}: one band per coordinate"
        );
        let entries = legend(&svg);
        for want in [
            "Monte Carlo (N = 500) ±2σ".to_string(),
            "Monte Carlo (N = 500) mean".to_string(),
            format!("{reference} mean"),
        ] {
            assert!(entries.contains(&want), "{file}: {entries:?} lacks {want}");
        }
        assert!(
            entries
                .iter()
                .any(|e| e.starts_with(&format!("{reference} ±2σ"))),
            "{file}: {entries:?}"
        );
    }
    // The weighted figure: four panels, and the final log Z values of its tables.
    let w = read_svg(&out.join("moments-quadratic-target-weighted.svg"));
    let y: Vec<String> = y_axes(&w).into_iter().map(|a| a.0).collect();
    assert_eq!(y, ["x1", "x2", "ESS / N", "log Z"]);
    let last = |p: &str| {
        let t = cito::io::ReadTable::open(&data.join(p)).unwrap();
        t.opt_f64_column("log_z").unwrap().last().unwrap().unwrap()
    };
    let mc = last("quadratic-target-weighted-stats.parquet");
    let eq = last("quadratic-target-weighted-moments.parquet");
    check_legend(
        &w,
        &[
            &format!("Monte Carlo (N = 500) log Ẑ, final {mc:.2}"),
            &format!("difference equations log Z, final {eq:.2}"),
        ],
    )
    .unwrap();
    assert!(
        check_legend(
            &w,
            &[&format!(
                "difference equations log Z, final {:.2}",
                eq + 0.01
            )]
        )
        .is_err()
    );
}

/// `cito plot paths` and `cito plot moments` on a small closed-loop run of the quadratic
/// target (200 paths, 100 steps, seed 3, 20 kept): 20 paths per panel by default and 5
/// with `--max-paths 5` (the twin: the count check for 20 fails on it); the reference's
/// legend entry only with `--reference` (the twin fails without); `--t-max 60` ends the x
/// axis at 60, so the span check for [0, 100] fails on it; the band figure's title
/// names the scenario and sampler, its legend the Monte Carlo and the reference, and its
/// y ticks cover the range of mean ± 2σ.
#[test]
fn plot_commands_svg_content() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let sc = scenario_path("paper-quadratic-target.toml");
    let sc = sc.to_str().unwrap();
    let o = cito(&[
        "run",
        sc,
        "--sampler",
        "closed-loop",
        "--paths",
        "200",
        "--steps",
        "100",
        "--seed",
        "3",
        "--quiet",
        "--out",
        &d("s.parquet"),
        "--paths-out",
        &d("p.parquet"),
        "--paths-keep",
        "20",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = cito(&["moments", sc, "--steps", "100", "--out", &d("m.parquet")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let plot = |args: &[&str], out: &str| {
        let mut a = vec!["plot"];
        a.extend_from_slice(args);
        let f = d(out);
        a.extend_from_slice(&["--out", &f]);
        let o = cito(&a);
        assert!(o.status.success(), "{}", stderr(&o));
        read_svg(Path::new(&f))
    };
    let p = d("p.parquet");
    let m = d("m.parquet");
    let s = d("s.parquet");
    let all = plot(&["paths", &p, "--reference", &m], "a.svg");
    let five = plot(
        &["paths", &p, "--reference", &m, "--max-paths", "5"],
        "b.svg",
    );
    let bare = plot(&["paths", &p], "c.svg");
    let cut = plot(&["paths", &p, "--t-max", "60"], "d.svg");
    check_path_series(&all, 2, 20).unwrap();
    check_path_series(&five, 2, 5).unwrap();
    assert!(check_path_series(&five, 2, 20).is_err());
    let reference = "closed-loop moment equations: mean";
    check_legend(&all, &[reference]).unwrap();
    assert!(check_legend(&bare, &[reference]).is_err());
    check_title(&all, "paper-quadratic-target", "closed-loop").unwrap();
    check_x_span(&all, 0.0, 100.0).unwrap();
    assert!(check_x_span(&cut, 0.0, 100.0).is_err());
    check_x_span(&cut, 0.0, 60.0).unwrap();
    for (c, l) in [("x_x1", "x1"), ("x_x2", "x2")] {
        let (lo, hi) = col_range(Path::new(&p), c);
        check_y_range(&all, l, lo, hi).unwrap();
    }

    let bands = plot(&["moments", &s, "--reference", &m], "e.svg");
    let no_ref = plot(&["moments", &s], "f.svg");
    check_title(&bands, "paper-quadratic-target", "closed-loop").unwrap();
    let want = [
        "Monte Carlo (N = 200) ±2σ",
        "Monte Carlo (N = 200) mean",
        "closed-loop moment equations mean",
    ];
    check_legend(&bands, &want).unwrap();
    assert!(check_legend(&no_ref, &want).is_err());
    assert_eq!(elements(&bands, "polygon").len(), 2);
    check_x_span(&bands, 0.0, 100.0).unwrap();
    let t = cito::io::ReadTable::open(Path::new(&s)).unwrap();
    for a in ["x1", "x2"] {
        let mean = t.opt_f64_column(&format!("mean_{a}")).unwrap();
        let var = t.opt_f64_column(&format!("cov_{a}_{a}")).unwrap();
        let (lo, hi) = range(mean.iter().zip(&var).flat_map(|(m, v)| match (m, v) {
            (Some(m), Some(v)) => vec![m - 2.0 * v.sqrt(), m + 2.0 * v.sqrt()],
            _ => vec![],
        }));
        check_y_range(&bands, a, lo, hi).unwrap();
    }
}
