//! Regression tests for the defects of issue 14 that the command line owns: outputs are
//! checked before any work and named as the user gave them, several outputs are written
//! all or none, `--no-clobber`, `--paths` errors, and an interrupted run leaves no
//! temporary file. Each fails on the code before the fix (noted per test).

mod common;
use common::*;
use std::path::Path;

fn no_temporaries(dir: &Path) {
    for e in std::fs::read_dir(dir).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.contains(".tmp-"), "temporary file left: {name}");
    }
}

/// Before: the run computed, then failed naming the hidden temporary file. Now the
/// output is checked first: a closed-loop run on a scenario without a potential (which
/// the engine refuses) reports the unwritable output, not the sampler.
#[test]
fn an_unwritable_output_is_found_before_the_work_and_named() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("plain-file");
    std::fs::write(&file, b"x").unwrap();
    let out = file.join("stats.parquet");
    let s = scenario_path("linear-free.toml");
    let o = cito(&[
        "run",
        s.to_str().unwrap(),
        "--sampler",
        "closed-loop",
        "--paths",
        "10",
        "--seed",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(e.contains(out.to_str().unwrap()), "{e}");
    assert!(e.contains("regular file"), "{e}");
    assert!(!e.contains(".tmp-") && !e.contains("potential"), "{e}");
    assert!(!e.contains("File exists"), "{e}");
}

/// Before: with `--paths-out` unwritable, the statistics file was written (an existing
/// one replaced) and then the paths failed. Now neither is written.
#[test]
fn outputs_are_written_all_or_none() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("stats.parquet");
    std::fs::write(&out, b"old").unwrap();
    let file = dir.path().join("plain-file");
    std::fs::write(&file, b"x").unwrap();
    let paths = file.join("paths.parquet");
    let s = scenario_path("linear-target.toml");
    let o = cito(&[
        "run",
        s.to_str().unwrap(),
        "--sampler",
        "free",
        "--paths",
        "100",
        "--seed",
        "1",
        "--out",
        out.to_str().unwrap(),
        "--paths-out",
        paths.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--paths-out"), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(&out).unwrap(),
        b"old",
        "the statistics were replaced"
    );
    no_temporaries(dir.path());
}

/// `--no-clobber` refuses an existing output (before: no such flag); without it the
/// output is replaced, as scripts expect.
#[test]
fn no_clobber_refuses_an_existing_output() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.parquet");
    std::fs::write(&out, b"old").unwrap();
    let s = scenario_path("linear-target.toml");
    let o = cito(&[
        "moments",
        s.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--no-clobber",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--no-clobber"), "{}", stderr(&o));
    assert_eq!(std::fs::read(&out).unwrap(), b"old");
    let o = cito(&[
        "moments",
        s.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_ne!(std::fs::read(&out).unwrap(), b"old");
}

/// Before: `--paths 0` blamed the scenario file ("linear-free.toml: the free run
/// failed"), `--paths -5` got clap's tip to write `-- -5`.
#[test]
fn paths_errors_name_the_flag_and_value() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("s.parquet");
    let s = scenario_path("linear-free.toml");
    for (v, want) in [("0", "at least 1"), ("-5", "`-5`"), ("many", "`many`")] {
        let o = cito(&[
            "run",
            s.to_str().unwrap(),
            "--sampler",
            "free",
            "--paths",
            v,
            "--seed",
            "1",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2));
        let e = stderr(&o);
        assert!(e.contains("--paths") && e.contains(want), "{v}: {e}");
        assert!(
            !e.contains("linear-free.toml") && !e.contains("-- -5"),
            "{v}: {e}"
        );
    }
    assert!(!out.exists());
}

/// SIGINT stops a run with exit code 130, leaving the old output and no temporary
/// file (before: a SIGINT during the final write left the temporary file).
#[test]
fn sigint_leaves_the_old_output_and_no_temporary_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("stats.parquet");
    std::fs::write(&out, b"old").unwrap();
    let s = scenario_path("paper-quadratic-target.toml");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_cito"))
        .args([
            "run",
            s.to_str().unwrap(),
            "--sampler",
            "closed-loop",
            "--paths",
            "20000000",
            "--seed",
            "1",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ])
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(700));
    let kill = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130));
    assert_eq!(std::fs::read(&out).unwrap(), b"old");
    no_temporaries(dir.path());
}

/// The signal handler's cleanup itself: a staged (written, not renamed) file is removed
/// by `remove_temporary_files`, and the target is untouched.
#[test]
fn staged_temporaries_are_removed_on_request() {
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("t.bin");
    let staged = cito::io::stage(&target, |mut f| {
        use std::io::Write;
        f.write_all(b"new").unwrap();
        Ok(f)
    })
    .unwrap();
    let count = || std::fs::read_dir(dir.path()).unwrap().count();
    assert_eq!(count(), 1, "the temporary file exists while staged");
    cito::io::remove_temporary_files();
    assert_eq!(count(), 0);
    assert!(!target.exists());
    assert!(staged.commit().is_err(), "nothing left to rename");
}
