//! The vector width of the hot loops (`CITO_SIMD`, `cito_paths::simd`) does not change a
//! bit of any output: on a CPU with AVX-512 each case runs twice, `CITO_SIMD=avx2`
//! (the x86-64-v3 copies) and the default (the AVX-512 copies), and the two Parquet
//! files must be byte-identical. The cases cover every sampler on the paper's 2-D
//! scenarios (the multiversioned normal generator, closed-loop kernel, limit-cycle and
//! quadratic-target block functions, summation kernels, the weighted sampler's linear
//! weights, weighted sums and resampling slots), a short last chunk and block
//! (`--block 333`, 1000 paths: chunks of 128 lanes with a remainder that is not a
//! multiple of 8; for the weighted sampler with resampling at every step), a
//! failure-heavy closed-loop run on the log barrier, and two threads. Deterministic:
//! no α; each case's twin is the same comparison against a run with another seed,
//! which must differ (so the comparison can see a difference).
//!
//! On a CPU without AVX-512 the wide copies cannot run; the test then checks that
//! `CITO_SIMD=avx512` is refused with a clear error and that `avx2` and the default
//! agree (both narrow).

mod common;
use common::*;
use std::process::Command;

fn run(simd: &str, args: &[&str], out: &std::path::Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_cito"))
        .env("CITO_SIMD", simd)
        .args(args)
        .args(["--quiet", "--out", out.to_str().unwrap()])
        .output()
        .expect("cito runs")
}

fn has_avx512() -> bool {
    cito::paths::simd::cpu_has_avx512()
}

/// `(scenario, sampler, extra arguments)`.
const CASES: &[(&str, &str, &[&str])] = &[
    (
        "paper-free.toml",
        "free",
        &["--paths", "1000", "--steps", "40"],
    ),
    (
        "paper-quadratic-target.toml",
        "closed-loop",
        &["--paths", "1000", "--steps", "40", "--block", "333"],
    ),
    (
        "paper-quadratic-target.toml",
        "weighted",
        &["--paths", "1000", "--steps", "40", "--threads", "2"],
    ),
    (
        "paper-quadratic-target.toml",
        "weighted",
        &[
            "--paths",
            "1000",
            "--steps",
            "40",
            "--block",
            "333",
            "--resample-threshold",
            "1",
        ],
    ),
    (
        "paper-log-barrier.toml",
        "closed-loop",
        &["--paths", "2000", "--steps", "60", "--threads", "2"],
    ),
    (
        "van-der-pol.toml",
        "closed-loop",
        &["--paths", "700", "--steps", "30"],
    ),
    (
        "paper-double-well.toml",
        "weighted",
        &["--paths", "1000", "--steps", "30"],
    ),
];

#[test]
fn the_outputs_do_not_depend_on_the_vector_width() {
    let dir = tempfile::tempdir().unwrap();
    for (i, (file, sampler, extra)) in CASES.iter().enumerate() {
        let s = scenario_path(file);
        let mut args = vec!["run", s.to_str().unwrap(), "--sampler", sampler];
        args.extend_from_slice(extra);
        let mut seeded = args.clone();
        seeded.extend_from_slice(&["--seed", "3"]);
        let (a, b, c) = (
            dir.path().join(format!("{i}-avx2.parquet")),
            dir.path().join(format!("{i}-default.parquet")),
            dir.path().join(format!("{i}-seed4.parquet")),
        );
        let oa = run("avx2", &seeded, &a);
        assert!(oa.status.success(), "{file} {sampler}: {}", stderr(&oa));
        let ob = run("auto", &seeded, &b);
        assert!(ob.status.success(), "{file} {sampler}: {}", stderr(&ob));
        let (ba, bb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        assert!(
            ba == bb,
            "{file} {sampler}: CITO_SIMD=avx2 and the default wrote different bytes"
        );
        // The twin: another seed must give other bytes, or the check above is blind.
        let mut other = args.clone();
        other.extend_from_slice(&["--seed", "4"]);
        let oc = run("avx2", &other, &c);
        assert!(oc.status.success(), "{file} {sampler}: {}", stderr(&oc));
        assert!(
            std::fs::read(&c).unwrap() != ba,
            "{file} {sampler}: seeds 3 and 4 wrote the same bytes"
        );
    }
}

#[test]
fn a_bad_cito_simd_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let s = scenario_path("paper-free.toml");
    let out = dir.path().join("x.parquet");
    let args = [
        "run",
        s.to_str().unwrap(),
        "--sampler",
        "free",
        "--seed",
        "1",
        "--paths",
        "10",
        "--steps",
        "2",
    ];
    let o = run("sse9", &args, &out);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(e.contains("CITO_SIMD") && e.contains("sse9"), "{e}");
    assert!(!out.exists(), "no output after a refused CITO_SIMD");
    let o = run("avx512", &args, &out);
    if has_avx512() {
        assert!(o.status.success(), "{}", stderr(&o));
    } else {
        assert_eq!(o.status.code(), Some(2));
        assert!(stderr(&o).contains("lacks AVX-512"), "{}", stderr(&o));
    }
}
