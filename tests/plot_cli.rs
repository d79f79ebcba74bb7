//! `cito plot` and `cito figures` end to end: the figures written are valid PNG/SVG of
//! the requested size; bad input gets a clear error naming the file and the column,
//! and leaves no file.

mod common;
use common::*;
use std::path::{Path, PathBuf};

// ---------------------------------------------------------------------------------
// Image checks.

fn crc32(bytes: &[u8]) -> u32 {
    let mut table = [0u32; 256];
    for (n, e) in table.iter_mut().enumerate() {
        let mut c = n as u32;
        for _ in 0..8 {
            c = if c & 1 == 1 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
        *e = c;
    }
    let mut c = 0xFFFF_FFFFu32;
    for &b in bytes {
        c = table[((c ^ u32::from(b)) & 0xFF) as usize] ^ (c >> 8);
    }
    c ^ 0xFFFF_FFFF
}

/// Checks the PNG signature, that every chunk's CRC is right, that IHDR comes first
/// with the given size (8-bit RGB or RGBA), that there is image data, and that IEND
/// ends the file.
fn assert_png(path: &Path, width: u32, height: u32) {
    let b = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        b.starts_with(&[0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1A, b'\n']),
        "{}: not a PNG",
        path.display()
    );
    let mut pos = 8;
    let mut kinds = Vec::new();
    while pos + 12 <= b.len() {
        let len = u32::from_be_bytes(b[pos..pos + 4].try_into().unwrap()) as usize;
        let kind = &b[pos + 4..pos + 8];
        assert!(
            pos + 12 + len <= b.len(),
            "{}: truncated chunk",
            path.display()
        );
        let data = &b[pos + 8..pos + 8 + len];
        let crc = u32::from_be_bytes(b[pos + 8 + len..pos + 12 + len].try_into().unwrap());
        assert_eq!(
            crc32(&b[pos + 4..pos + 8 + len]),
            crc,
            "{}: bad CRC",
            path.display()
        );
        if kind == b"IHDR" {
            assert!(kinds.is_empty(), "IHDR must come first");
            let w = u32::from_be_bytes(data[0..4].try_into().unwrap());
            let h = u32::from_be_bytes(data[4..8].try_into().unwrap());
            assert_eq!((w, h), (width, height), "{}: size", path.display());
            assert_eq!(data[8], 8, "bit depth");
            assert!(data[9] == 2 || data[9] == 6, "colour type {}", data[9]);
        }
        kinds.push(String::from_utf8_lossy(kind).into_owned());
        pos += 12 + len;
    }
    assert_eq!(pos, b.len(), "{}: trailing bytes", path.display());
    assert_eq!(kinds.first().map(String::as_str), Some("IHDR"));
    assert_eq!(kinds.last().map(String::as_str), Some("IEND"));
    assert!(kinds.iter().any(|k| k == "IDAT"), "no image data");
}

/// Checks an SVG document: one `<svg>` root of the given size, closed at the end, with
/// drawing and text inside.
fn assert_svg(path: &Path, width: u32, height: u32) {
    let s = std::fs::read_to_string(path).unwrap();
    let start = s.find("<svg").expect("an <svg> element");
    let tag_end = start + s[start..].find('>').unwrap();
    let tag = &s[start..tag_end];
    assert!(tag.contains(&format!("width=\"{width}\"")), "{tag}");
    assert!(tag.contains(&format!("height=\"{height}\"")), "{tag}");
    assert!(s.trim_end().ends_with("</svg>"), "unterminated SVG");
    assert_eq!(s.matches("<svg").count(), 1);
    assert!(s.contains("<polyline") || s.contains("<path"), "no lines");
    assert!(s.contains("<text"), "no text");
}

// ---------------------------------------------------------------------------------
// Inputs.

struct Data {
    _dir: tempfile::TempDir,
    dir: PathBuf,
}

impl Data {
    fn p(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
    fn s(&self, name: &str) -> String {
        self.p(name).to_str().unwrap().to_string()
    }
}

/// A small closed-loop run with kept paths, a weighted run, and their moments.
fn data() -> Data {
    let dir = tempfile::tempdir().unwrap();
    let d = Data {
        dir: dir.path().to_path_buf(),
        _dir: dir,
    };
    let sc = scenario_path("paper-quadratic-target.toml");
    let sc = sc.to_str().unwrap();
    let o = cito(&[
        "run",
        sc,
        "--sampler",
        "closed-loop",
        "--paths",
        "300",
        "--seed",
        "1",
        "--steps",
        "200",
        "--out",
        &d.s("cl.parquet"),
        "--paths-out",
        &d.s("paths.parquet"),
        "--paths-keep",
        "6",
        "--paths-every",
        "2",
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = cito(&[
        "run",
        sc,
        "--sampler",
        "weighted",
        "--paths",
        "300",
        "--seed",
        "1",
        "--steps",
        "200",
        "--out",
        &d.s("w.parquet"),
        "--paths-out",
        &d.s("wpaths.parquet"),
        "--paths-keep",
        "300",
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = cito(&["moments", sc, "--steps", "200", "--out", &d.s("m.parquet")]);
    assert!(o.status.success(), "{}", stderr(&o));
    d
}

fn read(p: &Path) -> (cito::io::Table, Vec<(String, String)>) {
    cito::io::read_parquet(p).unwrap()
}

/// A copy of `src` without the named columns (metadata kept).
fn without(src: &Path, dst: &Path, drop: &[&str]) {
    let (mut t, meta) = read(src);
    t.columns.retain(|c| !drop.contains(&c.name.as_str()));
    cito::io::write_parquet_atomic(dst, &t, &meta).unwrap();
}

/// A validation report in the wide contract: step, t, stat_<S>, p_<S>, p_adj_<S>.
fn report(path: &Path, with_alpha: bool, drop: &[&str]) {
    let n = 50;
    let mut t = cito::io::Table::new();
    t.push_u64("step", (0..n as u64).collect());
    t.push_f64("t", (0..n).map(f64::from).collect());
    for (s, shift) in [("mean_x1", 0.0), ("cov_x1_x1", 2.0)] {
        let stat: Vec<Option<f64>> = (0..n)
            .map(|k| Some((f64::from(k) * 0.3).sin() + shift))
            .collect();
        let p: Vec<Option<f64>> = (0..n)
            .map(|k| {
                if k == 0 {
                    None
                } else {
                    Some((0.5 + 0.5 * (f64::from(k) * 0.7).cos()).max(1e-4) / (1.0 + shift * 10.0))
                }
            })
            .collect();
        let p_adj: Vec<Option<f64>> = p.iter().map(|v| v.map(|v| (v * 8.0).min(1.0))).collect();
        for (name, col) in [
            (format!("stat_{s}"), stat),
            (format!("p_{s}"), p),
            (format!("p_adj_{s}"), p_adj),
        ] {
            if !drop.contains(&name.as_str()) {
                t.push_opt_f64(&name, col);
            }
        }
    }
    let mut meta = vec![
        ("cito.kind".to_string(), "validation".to_string()),
        (
            "cito.scenario_name".to_string(),
            "paper-quadratic-target".to_string(),
        ),
        ("cito.sampler".to_string(), "closed-loop".to_string()),
    ];
    if with_alpha {
        meta.push(("cito.alpha".into(), "0.05".into()));
    }
    cito::io::write_parquet_atomic(path, &t, &meta).unwrap();
}

/// A validation report in the long form of `cito validate --report`: one row per case,
/// statistic (a code, named by `cito.statistics`) and step.
fn long_report(path: &Path, cases: u64, drop: &[&str]) {
    let mut cols: Vec<(&str, Vec<u64>)> =
        vec![("case", vec![]), ("statistic", vec![]), ("step", vec![])];
    let (mut t, mut value, mut p, mut p_adj) = (vec![], vec![], vec![], vec![]);
    for c in 0..cases {
        for s in 0..3u64 {
            for k in 1..=40u64 {
                cols[0].1.push(c);
                cols[1].1.push(s);
                cols[2].1.push(k);
                t.push(k as f64);
                value.push(Some((k as f64 * 0.2 + s as f64).sin().abs() * 5.0));
                let pr = (0.5 + 0.5 * (k as f64 * 0.3 + c as f64).cos()).max(1e-5);
                p.push(Some(pr));
                p_adj.push(if s == 2 {
                    None
                } else {
                    Some((pr * 40.0).min(1.0))
                });
            }
        }
    }
    let mut table = cito::io::Table::new();
    for (name, v) in cols {
        if !drop.contains(&name) {
            table.push_u64(name, v);
        }
    }
    for (name, v) in [
        ("t", t.into_iter().map(Some).collect()),
        ("value", value),
        ("p_raw", p),
        ("p_adjusted", p_adj),
    ] {
        if !drop.contains(&name) {
            table.push_opt_f64(name, v);
        }
    }
    let mut meta = vec![
        ("cito.kind".to_string(), "validation".to_string()),
        ("cito.suite_name".to_string(), "test-suite".to_string()),
        ("cito.alpha".to_string(), "0.01".to_string()),
        (
            "cito.statistics".to_string(),
            "0=mean-chi2,1=cov-lr,2=closure-mean".to_string(),
        ),
    ];
    for c in 0..cases {
        meta.push((
            format!("cito.case.{c}.name"),
            format!("case-{c}/closed-loop"),
        ));
        meta.push((format!("cito.case.{c}.sampler"), "closed-loop".to_string()));
    }
    cito::io::write_parquet_atomic(path, &table, &meta).unwrap();
}

fn plot(args: &[&str]) -> std::process::Output {
    let mut a = vec!["plot"];
    a.extend_from_slice(args);
    cito(&a)
}

/// Runs a plot command that must fail: exit 2, no output file, and every `needle` in
/// the message.
fn fails(args: &[&str], out: &Path, needles: &[&str]) {
    let o = plot(args);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "expected failure: {args:?}\n{e}");
    for n in needles {
        assert!(e.contains(n), "message lacks `{n}`:\n{e}");
    }
    assert!(!out.exists(), "a failed plot left {}", out.display());
}

// ---------------------------------------------------------------------------------

/// Paths (states and controls), moment bands (closed-loop, weighted) and a validation
/// report, as PNG and SVG, each of the requested size.
#[test]
fn every_figure_is_a_valid_image_of_the_requested_size() {
    let d = data();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["paths".into(), d.s("paths.parquet")], "paths"),
        (
            vec!["paths".into(), d.s("wpaths.parquet"), "--lineages".into()],
            "lineages",
        ),
        (
            vec![
                "paths".into(),
                d.s("paths.parquet"),
                "--control".into(),
                "--reference".into(),
                d.s("m.parquet"),
            ],
            "controls",
        ),
        (
            vec![
                "paths".into(),
                d.s("paths.parquet"),
                "--reference".into(),
                d.s("m.parquet"),
                "--max-paths".into(),
                "3".into(),
            ],
            "paths-ref",
        ),
        (
            vec![
                "moments".into(),
                d.s("cl.parquet"),
                "--reference".into(),
                d.s("m.parquet"),
            ],
            "bands",
        ),
        (
            vec![
                "moments".into(),
                d.s("cl.parquet"),
                "--control".into(),
                "--reference".into(),
                d.s("m.parquet"),
            ],
            "u-bands",
        ),
        (
            vec![
                "moments".into(),
                d.s("w.parquet"),
                "--reference".into(),
                d.s("m.parquet"),
                "--t-min".into(),
                "1".into(),
            ],
            "weighted",
        ),
        (vec!["moments".into(), d.s("w.parquet")], "weighted-alone"),
        (
            vec!["validation".into(), d.s("report.parquet")],
            "validation",
        ),
        (
            vec!["validation".into(), d.s("long.parquet")],
            "validation-long",
        ),
        (
            vec!["validation".into(), d.s("suite.parquet")],
            "validation-suite",
        ),
        (
            vec![
                "validation".into(),
                d.s("suite.parquet"),
                "--case".into(),
                "2".into(),
            ],
            "validation-case",
        ),
    ];
    report(&d.p("report.parquet"), true, &[]);
    long_report(&d.p("long.parquet"), 1, &[]);
    long_report(&d.p("suite.parquet"), 4, &[]);
    for (args, name) in &cases {
        for (fmt, w, h) in [("png", 640u32, 480u32), ("svg", 900, 500)] {
            let out = d.p(&format!("{name}.{fmt}"));
            let mut a: Vec<&str> = args.iter().map(String::as_str).collect();
            let (ws, hs) = (w.to_string(), h.to_string());
            a.extend([
                "--out",
                out.to_str().unwrap(),
                "--width",
                &ws,
                "--height",
                &hs,
            ]);
            if fmt == "svg" {
                a.extend(["--format", "svg"]);
            }
            let o = plot(&a);
            assert!(o.status.success(), "{name} {fmt}: {}", stderr(&o));
            if fmt == "png" {
                assert_png(&out, w, h);
            } else {
                assert_svg(&out, w, h);
            }
        }
    }
    // A suite's report gets one panel per case and, by default, the height for them.
    let out = d.p("suite-default.png");
    let o = plot(&[
        "validation",
        &d.s("suite.parquet"),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_png(&out, 1000, 150 + 150 * 4);
    // The default is a 1000 × 650 PNG, whatever the extension.
    let out = d.p("default-figure");
    let o = plot(&[
        "paths",
        &d.s("paths.parquet"),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_png(&out, 1000, 650);
    // The SVG names the scenario and the sampler in its title.
    let svg = std::fs::read_to_string(d.p("bands.svg")).unwrap();
    assert!(svg.contains("paper-quadratic-target") && svg.contains("closed-loop"));
}

/// A file without a needed column, an empty file, a file of the wrong kind, a table
/// without rows: each a clear error naming the file and what is missing.
#[test]
fn bad_inputs_are_named() {
    let d = data();
    let out = d.p("fig.png");
    let o = out.to_str().unwrap();

    // Empty (0-byte) file.
    std::fs::write(d.p("empty.parquet"), b"").unwrap();
    fails(
        &["paths", &d.s("empty.parquet"), "--out", o],
        &out,
        &["empty.parquet"],
    );
    // Not Parquet at all.
    std::fs::write(d.p("text.parquet"), b"step,t\n0,0\n").unwrap();
    fails(
        &["moments", &d.s("text.parquet"), "--out", o],
        &out,
        &["text.parquet"],
    );
    // Missing file.
    fails(
        &["paths", &d.s("nowhere.parquet"), "--out", o],
        &out,
        &["nowhere.parquet"],
    );

    // Wrong kinds.
    fails(
        &["paths", &d.s("cl.parquet"), "--out", o],
        &out,
        &["cl.parquet", "`ensemble` file", "paths"],
    );
    fails(
        &["moments", &d.s("paths.parquet"), "--out", o],
        &out,
        &["paths.parquet", "`paths` file", "ensemble"],
    );
    fails(
        &["moments", &d.s("m.parquet"), "--out", o],
        &out,
        &["`moments` file"],
    );
    fails(
        &[
            "moments",
            &d.s("cl.parquet"),
            "--reference",
            &d.s("w.parquet"),
            "--out",
            o,
        ],
        &out,
        &["w.parquet", "`ensemble` file", "moments"],
    );
    fails(
        &["validation", &d.s("cl.parquet"), "--out", o],
        &out,
        &["`ensemble` file", "validation"],
    );
    fails(
        &[
            "paths",
            &d.s("paths.parquet"),
            "--reference",
            &d.s("cl.parquet"),
            "--out",
            o,
        ],
        &out,
        &["cl.parquet", "`ensemble` file"],
    );

    // Lineages need a weighted run's ancestors.
    fails(
        &["paths", &d.s("paths.parquet"), "--lineages", "--out", o],
        &out,
        &["paths.parquet", "--lineages", "`ancestor` column"],
    );

    // Missing columns, each named.
    without(&d.p("paths.parquet"), &d.p("no-x.parquet"), &["x_x2"]);
    fails(
        &["paths", &d.s("no-x.parquet"), "--out", o],
        &out,
        &["no-x.parquet", "no column `x_x2`"],
    );
    without(&d.p("paths.parquet"), &d.p("no-path.parquet"), &["path"]);
    fails(
        &["paths", &d.s("no-path.parquet"), "--out", o],
        &out,
        &["no column `path`"],
    );
    without(&d.p("paths.parquet"), &d.p("no-u.parquet"), &["u_x1"]);
    fails(
        &["paths", &d.s("no-u.parquet"), "--control", "--out", o],
        &out,
        &["no column `u_x1`"],
    );
    without(&d.p("cl.parquet"), &d.p("no-cov.parquet"), &["cov_x1_x1"]);
    fails(
        &["moments", &d.s("no-cov.parquet"), "--out", o],
        &out,
        &["no-cov.parquet", "no column `cov_x1_x1`"],
    );
    without(&d.p("cl.parquet"), &d.p("no-t.parquet"), &["t"]);
    fails(
        &["moments", &d.s("no-t.parquet"), "--out", o],
        &out,
        &["no column `t`"],
    );
    without(&d.p("w.parquet"), &d.p("no-ess.parquet"), &["ess"]);
    fails(
        &["moments", &d.s("no-ess.parquet"), "--out", o],
        &out,
        &["no column `ess`"],
    );
    without(&d.p("m.parquet"), &d.p("no-cl.parquet"), &["cl_cov_x2_x2"]);
    fails(
        &[
            "moments",
            &d.s("cl.parquet"),
            "--reference",
            &d.s("no-cl.parquet"),
            "--out",
            o,
        ],
        &out,
        &["no-cl.parquet", "no column `cl_cov_x2_x2`"],
    );
    without(&d.p("m.parquet"), &d.p("no-logz.parquet"), &["log_z"]);
    fails(
        &[
            "moments",
            &d.s("w.parquet"),
            "--reference",
            &d.s("no-logz.parquet"),
            "--out",
            o,
        ],
        &out,
        &["no column `log_z`"],
    );
    report(&d.p("no-padj.parquet"), true, &["p_adj_cov_x1_x1"]);
    fails(
        &["validation", &d.s("no-padj.parquet"), "--out", o],
        &out,
        &["no column `p_adj_cov_x1_x1`"],
    );
    report(
        &d.p("no-stat.parquet"),
        true,
        &["stat_mean_x1", "stat_cov_x1_x1"],
    );
    fails(
        &["validation", &d.s("no-stat.parquet"), "--out", o],
        &out,
        &["no column `stat_<S>`"],
    );
    long_report(&d.p("long-no-p.parquet"), 2, &["p_adjusted"]);
    fails(
        &["validation", &d.s("long-no-p.parquet"), "--out", o],
        &out,
        &["long-no-p.parquet", "no column `p_adjusted`"],
    );
    long_report(&d.p("long-no-value.parquet"), 1, &["value"]);
    fails(
        &["validation", &d.s("long-no-value.parquet"), "--out", o],
        &out,
        &["no column `value`"],
    );
    long_report(&d.p("long.parquet"), 2, &[]);
    fails(
        &[
            "validation",
            &d.s("long.parquet"),
            "--case",
            "7",
            "--out",
            o,
        ],
        &out,
        &["has no case 7"],
    );
    report(&d.p("no-alpha.parquet"), false, &[]);
    fails(
        &["validation", &d.s("no-alpha.parquet"), "--out", o],
        &out,
        &["cito.alpha", "--alpha"],
    );
    let o2 = plot(&[
        "validation",
        &d.s("no-alpha.parquet"),
        "--alpha",
        "0.01",
        "--out",
        o,
    ]);
    assert!(o2.status.success(), "{}", stderr(&o2));
    std::fs::remove_file(&out).unwrap();

    // A foreign Parquet file (no cito metadata) is judged by its columns.
    let mut t = cito::io::Table::new();
    t.push_u64("step", vec![0, 1]);
    t.push_f64("value", vec![1.0, 2.0]);
    cito::io::write_parquet_atomic(&d.p("foreign.parquet"), &t, &[]).unwrap();
    fails(
        &["paths", &d.s("foreign.parquet"), "--out", o],
        &out,
        &["foreign.parquet", "no column `x_<name>`"],
    );
    fails(
        &["moments", &d.s("foreign.parquet"), "--out", o],
        &out,
        &["no column `mean_<name>`"],
    );

    // A table without rows.
    let (mut t, meta) = read(&d.p("paths.parquet"));
    for c in &mut t.columns {
        c.data = match &c.data {
            cito::io::ColumnData::U64(_) => cito::io::ColumnData::U64(vec![]),
            cito::io::ColumnData::F64(_) => cito::io::ColumnData::F64(vec![]),
            cito::io::ColumnData::Bool(_) => cito::io::ColumnData::Bool(vec![]),
            cito::io::ColumnData::Str(_) => cito::io::ColumnData::Str(vec![]),
        };
    }
    cito::io::write_parquet_atomic(&d.p("norows.parquet"), &t, &meta).unwrap();
    fails(
        &["paths", &d.s("norows.parquet"), "--out", o],
        &out,
        &["norows.parquet", "no rows"],
    );

    // Controls of a run that records none.
    fails(
        &["moments", &d.s("w.parquet"), "--control", "--out", o],
        &out,
        &["no control inputs"],
    );
}

/// Bad output flags are refused before anything is read or written, and an existing
/// figure is not touched by a failed run.
#[test]
fn bad_output_flags_are_refused() {
    let d = data();
    let paths = d.s("paths.parquet");
    let out = d.p("fig.png");
    let o = out.to_str().unwrap();
    fails(
        &["paths", &paths, "--out", o, "--width", "10"],
        &out,
        &["--width 10"],
    );
    fails(
        &["paths", &paths, "--out", o, "--height", "90000"],
        &out,
        &["--height 90000"],
    );
    fails(
        &["paths", &paths, "--out", o, "--format", "svg"],
        &out,
        &["--format svg", ".png"],
    );
    fails(
        &["paths", &paths, "--out", o, "--format", "gif"],
        &out,
        &["gif"],
    );
    fails(
        &[
            "paths", &paths, "--out", o, "--t-min", "100", "--t-max", "50",
        ],
        &out,
        &["--t-min"],
    );
    fails(
        &["paths", &paths, "--out", o, "--t-min", "9000"],
        &out,
        &["holds no row"],
    );
    fails(
        &["paths", &paths, "--out", d.dir.to_str().unwrap()],
        &out,
        &["is a directory"],
    );
    // An existing figure survives a failed plot.
    std::fs::write(&out, b"old").unwrap();
    let r = plot(&["paths", &d.s("cl.parquet"), "--out", o]);
    assert_eq!(r.status.code(), Some(2));
    assert_eq!(std::fs::read(&out).unwrap(), b"old");
    // Missing directories are created.
    let nested = d.p("a/b/fig.svg");
    let r = plot(&[
        "paths",
        &paths,
        "--out",
        nested.to_str().unwrap(),
        "--width",
        "400",
        "--height",
        "300",
    ]);
    assert!(r.status.success(), "{}", stderr(&r));
    assert_svg(&nested, 400, 300);
}

/// `cito figures` on small sizes writes the seven paper figures and the five band
/// figures, each a valid PNG (SVG with --format svg) of the requested size.
#[test]
fn figures_writes_the_gallery() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("figs");
    let o = cito(&[
        "figures",
        "--out-dir",
        out.to_str().unwrap(),
        "--paths",
        "40",
        "--steps",
        "60",
        "--width",
        "800",
        "--height",
        "500",
        "--keep-data",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let figs = [
        "fig1-free-paths",
        "fig2-quadratic-target-paths",
        "fig3-quadratic-target-controls",
        "fig4-log-barrier-paths",
        "fig5-log-barrier-controls",
        "fig6-double-well-paths",
        "fig7-double-well-controls",
        "moments-free",
        "moments-quadratic-target",
        "moments-log-barrier",
        "moments-double-well",
    ];
    for f in figs {
        assert_png(&out.join(format!("{f}.png")), 800, 500);
    }
    assert_png(&out.join("moments-quadratic-target-weighted.png"), 800, 700);
    // The tables behind them are the files `cito plot` reads, and give its figures.
    let re = out.join("again.png");
    let o = plot(&[
        "paths",
        out.join("data/quadratic-target-paths.parquet")
            .to_str()
            .unwrap(),
        "--reference",
        out.join("data/quadratic-target-moments.parquet")
            .to_str()
            .unwrap(),
        "--out",
        re.to_str().unwrap(),
        "--width",
        "800",
        "--height",
        "500",
        "--title",
        "Fig. 2 · paper-quadratic-target — closed-loop sample paths",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(&re).unwrap(),
        std::fs::read(out.join("fig2-quadratic-target-paths.png")).unwrap(),
        "cito plot on the kept data does not reproduce the figure"
    );
    // SVG.
    let svg = dir.path().join("svg");
    let o = cito(&[
        "figures",
        "--out-dir",
        svg.to_str().unwrap(),
        "--paths",
        "20",
        "--steps",
        "30",
        "--format",
        "svg",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in figs {
        assert_svg(&svg.join(format!("{f}.svg")), 1000, 650);
    }
}
