//! Regression tests for the consistency part of issue 14: degenerate backward
//! expectations are warned about and flagged in the file, one meaning per flag name,
//! metadata that reproduces a file (steps after `--steps`, the command line without
//! the thread count and the output paths, the git revision, the observation file's
//! hash, readable numbers, statistic names), and progress bars that show on a
//! terminal, never in a pipe, never with `--quiet`. Each fails on the code before the
//! change (noted per test).

mod common;
use cito::io::ReadTable;
use common::*;
use std::path::Path;
use std::process::Command;

fn open(path: &Path) -> ReadTable {
    ReadTable::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn meta<'a>(t: &'a ReadTable, key: &str) -> &'a str {
    t.meta(key)
        .unwrap_or_else(|| panic!("{}: no metadata key {key}", t.path().display()))
}

/// Before: `2.69e-18 ± 2.69e-18` against a closed form of `1.41e-7`, ESS 1.0, with no
/// warning. Now a warning on stderr names the point and the ESS, and the file flags
/// the estimate `degenerate`; the twin, 3 steps from the origin, is healthy (ESS
/// about 11 000 of 20 000): no warning, `degenerate = false`.
#[test]
fn a_degenerate_expectation_is_warned_about_and_flagged() {
    let dir = tempfile::tempdir().unwrap();
    let s = scenario_path("linear-target.toml");
    let run = |steps: &str, from: &str, name: &str| {
        let out = dir.path().join(name);
        let o = cito(&[
            "expect",
            s.to_str().unwrap(),
            "--terminal",
            "x1",
            "--paths",
            "20000",
            "--seed",
            "1",
            "--steps",
            steps,
            "--from",
            from,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        (stderr(&o), open(&out))
    };
    let (err, t) = run("100", "-1,0", "bad.parquet");
    assert!(err.contains("warning: point 0"), "{err}");
    assert!(err.contains("ESS of"), "{err}");
    assert_eq!(t.opt_bool_column("degenerate").unwrap(), vec![Some(true)]);
    assert!(t.f64_column("ess").unwrap()[0] < 100.0);
    assert_eq!(meta(&t, "cito.ess_warning"), "100");

    let (err, t) = run("3", "0,0", "good.parquet");
    assert!(!err.contains("warning"), "{err}");
    assert_eq!(t.opt_bool_column("degenerate").unwrap(), vec![Some(false)]);
    assert!(t.f64_column("ess").unwrap()[0] >= 100.0);
}

/// Before: `--keep`/`--every` of `cito run` were ignored without `--paths-out`, and
/// `--every` meant "record every E-th step" there but "check every E-th step" in
/// `validate`/`plan`; `cito figures --out` was a directory. Now the recording flags
/// are `--paths-keep`/`--paths-every` and need `--paths-out`, the old names are
/// refused with a pointer to the new ones, and `figures` takes `--out-dir`.
#[test]
fn one_meaning_per_flag_name() {
    let dir = tempfile::tempdir().unwrap();
    let s = scenario_path("linear-free.toml");
    let out = dir.path().join("s.parquet");
    let base = [
        "run",
        s.to_str().unwrap(),
        "--sampler",
        "free",
        "--paths",
        "10",
        "--seed",
        "1",
        "--out",
        out.to_str().unwrap(),
    ];
    let with = |extra: &[&str]| {
        let mut a = base.to_vec();
        a.extend_from_slice(extra);
        cito(&a)
    };
    for extra in [["--paths-keep", "3"], ["--paths-every", "2"]] {
        let o = with(&extra);
        assert_eq!(o.status.code(), Some(2), "{extra:?}");
        assert!(stderr(&o).contains("--paths-out"), "{}", stderr(&o));
    }
    for extra in [["--every", "2"], ["--keep", "3"]] {
        let o = with(&extra);
        assert_eq!(o.status.code(), Some(2), "{extra:?}");
        let e = stderr(&o);
        assert!(
            e.contains("--paths-every") && e.contains("--paths-keep"),
            "{e}"
        );
    }
    assert!(!out.exists(), "a refused command wrote its output");
    let paths = dir.path().join("p.parquet");
    let o = with(&[
        "--paths-out",
        paths.to_str().unwrap(),
        "--paths-keep",
        "3",
        "--paths-every",
        "4",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let t = open(&paths);
    assert_eq!(meta(&t, "cito.keep"), "3");
    assert_eq!(meta(&t, "cito.every"), "4");

    let o = cito(&["figures", "--out", dir.path().to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--out-dir"), "{}", stderr(&o));
}

/// Before: no `cito.steps` in a moments file whose `--steps` overrode the scenario,
/// no command line, no git revision, no observation hash. Now every file has them;
/// the command line leaves out `--threads` and the output path, so that the bytes of
/// a 1-thread and a 2-thread run written to different files are still identical.
#[test]
fn metadata_reproduces_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let s = scenario_path("paper-ekf.toml");
    let out = |n: &str| dir.path().join(n);
    let o = cito(&[
        "moments",
        s.to_str().unwrap(),
        "--steps",
        "40",
        "--out",
        out("m.parquet").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let t = open(&out("m.parquet"));
    assert_eq!(meta(&t, "cito.steps"), "40");
    assert_eq!(t.num_rows(), 41);
    let command = meta(&t, "cito.command");
    assert!(command.starts_with("cito moments "), "{command}");
    assert!(command.contains("--steps 40"), "{command}");
    assert!(!command.contains("m.parquet"), "{command}");
    let revision = meta(&t, "cito.git_revision");
    assert!(
        revision == "unknown"
            || (revision.len() >= 7 && revision.chars().all(|c| c.is_ascii_hexdigit())),
        "{revision}"
    );
    let obs = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/observations/paper-ekf.csv");
    let bytes = std::fs::read(obs).unwrap();
    use sha2::Digest;
    let want: String = sha2::Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    assert_eq!(meta(&t, "cito.observations_sha256"), want);
    assert!(meta(&t, "cito.observations_file").ends_with("paper-ekf.csv"));

    // Threads and output names stay out of the bytes.
    let s = scenario_path("paper-quadratic-target.toml");
    let mut files = Vec::new();
    for threads in ["1", "2"] {
        let name = format!("run-{threads}.parquet");
        let o = cito(&[
            "run",
            s.to_str().unwrap(),
            "--sampler",
            "closed-loop",
            "--paths",
            "3000",
            "--steps",
            "30",
            "--seed",
            "5",
            "--block",
            "500",
            "--threads",
            threads,
            "--quiet",
            "--out",
            out(&name).to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        files.push(std::fs::read(out(&name)).unwrap());
    }
    assert!(files[0] == files[1], "1 and 2 threads give different bytes");
    let t = open(&out("run-1.parquet"));
    let command = meta(&t, "cito.command");
    assert!(
        !command.contains("--threads") && !command.contains("--quiet"),
        "{command}"
    );
    assert!(
        command.contains("--seed 5") && command.contains("--block 500"),
        "{command}"
    );
}

/// Before: `cito.p_run` was a 300-digit decimal and the report's statistics were
/// integer codes only. Now numbers in the metadata are short round-trip decimals and
/// each row names its statistic; the names agree with the codes of `cito.statistics`.
#[test]
fn the_validation_report_is_readable() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("v.parquet");
    let s = scenario_path("linear-target.toml");
    // A wrong model (q × 1.5): a p-value far below 1e-100.
    let o = cito(&[
        "validate",
        s.to_str().unwrap(),
        "--sampler",
        "free",
        "--paths",
        "20000",
        "--seed",
        "1",
        "--perturb",
        "q=1.5",
        "--quiet",
        "--out",
        report.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let t = open(&report);
    let p_run = meta(&t, "cito.p_run");
    assert!(p_run.len() <= 25, "{p_run}");
    let p: f64 = p_run.parse().unwrap();
    assert!(p < 1e-10, "{p_run}");
    let min_adj = t
        .opt_f64_column("p_adjusted")
        .unwrap()
        .into_iter()
        .flatten()
        .fold(f64::INFINITY, f64::min);
    assert_eq!(p, min_adj, "cito.p_run is the smallest adjusted p-value");
    let names = t.str_column("statistic_name").unwrap();
    let codes = t.u64_column("statistic").unwrap();
    let table: Vec<(u64, String)> = meta(&t, "cito.statistics")
        .split(',')
        .map(|kv| {
            let (k, v) = kv.split_once('=').unwrap();
            (k.parse().unwrap(), v.to_string())
        })
        .collect();
    assert!(!names.is_empty());
    for (row, (code, name)) in codes.iter().zip(&names).enumerate() {
        let want = &table.iter().find(|(c, _)| c == code).unwrap().1;
        assert_eq!(name, want, "row {row}");
    }
    assert!(names.iter().any(|n| n == "mean-chi2"), "no mean-chi2 row");
}

/// Runs `args` under a pseudo-terminal (`script`), returning what the terminal got.
fn on_a_terminal(args: &[&str]) -> String {
    let mut line = String::from(env!("CARGO_BIN_EXE_cito"));
    for a in args {
        line.push(' ');
        line.push_str(a);
    }
    let o = Command::new("script")
        .args(["-qefc", &line, "/dev/null"])
        .output()
        .expect("script (util-linux) runs");
    assert!(
        o.status.success(),
        "{line}: {}",
        String::from_utf8_lossy(&o.stdout)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Before: only `cito run` had a progress bar. Now `validate` (and `expect`, `bench`,
/// `figures`, `plan`'s pilot) draw one on a terminal once the work takes over a
/// second; never into a pipe; never with `--quiet`.
#[test]
fn progress_bars_show_on_a_terminal_only() {
    let s = scenario_path("paper-quadratic-target.toml");
    let s = s.to_str().unwrap();
    let validate = [
        "validate",
        s,
        "--sampler",
        "closed-loop",
        "--paths",
        "100000",
        "--steps",
        "3000",
        "--seed",
        "1",
        "--every",
        "500",
    ];
    let shown = on_a_terminal(&validate);
    assert!(
        shown.contains("cito validate") && shown.contains('%'),
        "{shown}"
    );
    let mut quiet = validate.to_vec();
    quiet.push("--quiet");
    let hidden = on_a_terminal(&quiet);
    assert!(!hidden.contains('%'), "{hidden}");
    // In a pipe: the timing line only.
    let o = cito(&validate);
    let e = stderr(&o);
    assert!(!e.contains('%') && e.contains("s wall"), "{e}");
}

/// Before: `cito plan … | head -1` panicked with "failed printing to stdout: Broken
/// pipe" and a backtrace. Now a reader that goes away ends the command quietly with
/// status 141 (128 + SIGPIPE), as a shell pipeline expects; the twin, reading all of
/// stdout, succeeds with status 0.
#[test]
fn a_closed_pipe_ends_the_command_quietly() {
    use std::process::Stdio;
    let s = scenario_path("linear-target.toml");
    let args = [
        "plan",
        s.to_str().unwrap(),
        "--sampler",
        "closed-loop",
        "--detect",
        "q=1.05",
    ];
    let mut child = Command::new(env!("CARGO_BIN_EXE_cito"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The reader goes away before the first line (as `head` does after its lines):
    // the command's first write to stdout finds the pipe closed.
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    let e = stderr(&o);
    assert!(!e.contains("panicked"), "{e}");
    assert_eq!(o.status.code(), Some(141), "{e}");

    let o = cito(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).lines().count() > 2);
}

/// Recording `cito.command` with `std::env::args()` (as 8d41cbe did) panics on an
/// argument that is not UTF-8, a legal file name on Linux. With `args_os` a missing
/// scenario of such a name is the usual clear error (exit 2), like its twin, a
/// missing UTF-8 name.
#[test]
fn a_file_name_that_is_not_utf8_is_an_error_not_a_panic() {
    use std::os::unix::ffi::OsStrExt;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.parquet");
    let bad = std::ffi::OsStr::from_bytes(b"/nonexistent/sc\xffenario.toml");
    let o = Command::new(env!("CARGO_BIN_EXE_cito"))
        .arg("moments")
        .arg(bad)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    let o = cito(&[
        "moments",
        "/nonexistent/scenario.toml",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}
