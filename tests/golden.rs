//! Engine value stability (rand's habit): a golden table of checksums of the
//! statistics of every sampler on every bundled scenario, and of the difference
//! equations, so that any change to the numbers is a visible, deliberate update of
//! `data/golden/checksums.txt`.
//!
//! Each row runs a small `cito run SCENARIO --sampler S --paths 2000 --steps 50 --seed 11
//! --block 512` (free on every scenario; weighted and closed-loop on those with a
//! potential) or `cito moments SCENARIO --steps 50`, reads the Parquet back with
//! `cito::io::ReadTable` and hashes the VALUES (FNV-1a 64 over each column's name and
//! the bits of every value in row order, a tag byte for nulls), not the file bytes: a
//! change of metadata, cito's version or the Parquet encoding leaves it alone, a change
//! of any statistic by one ulp does not.
//!
//! On a mismatch the test prints the new table. After checking that the change is
//! intended, regenerate the file with
//!
//! ```sh
//! CITO_BLESS=1 cargo test --release --test golden
//! ```

mod common;

use common::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

const PATHS: &str = "2000";
const STEPS: &str = "50";
const SEED: &str = "11";
const BLOCK: &str = "512";

fn golden_file() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/golden/checksums.txt")
}

/// FNV-1a, 64 bits.
struct Fnv(u64);

impl Fnv {
    fn new() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 ^= u64::from(x);
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
    }
}

/// The checksum of every column's values, in column order.
fn checksum(path: &Path) -> (usize, String) {
    checksum_of(&cito::io::ReadTable::open(path).unwrap())
}

/// [`checksum`] of a table already read.
fn checksum_of(t: &cito::io::ReadTable) -> (usize, String) {
    let path = t.path();
    let mut h = Fnv::new();
    for name in t.column_names() {
        h.bytes(name.as_bytes());
        h.bytes(&[0xff]);
        let ty = t.column_type(name).unwrap().to_string();
        match ty.as_str() {
            "UInt64" | "UInt32" | "Int64" | "Int32" => {
                for v in t.u64_column(name).unwrap() {
                    h.bytes(&[1]);
                    h.bytes(&v.to_le_bytes());
                }
            }
            "Float64" => {
                for v in t.opt_f64_column(name).unwrap() {
                    match v {
                        Some(x) => {
                            h.bytes(&[1]);
                            h.bytes(&x.to_bits().to_le_bytes());
                        }
                        None => h.bytes(&[0]),
                    }
                }
            }
            "Boolean" => {
                for v in t.opt_bool_column(name).unwrap() {
                    h.bytes(&[match v {
                        None => 0,
                        Some(false) => 2,
                        Some(true) => 3,
                    }]);
                }
            }
            other => panic!("{}: column {name} of type {other}", path.display()),
        }
    }
    (t.num_rows(), format!("{:016x}", h.0))
}

/// The bundled scenarios, sorted.
fn scenarios() -> Vec<String> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/scenarios");
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    v.sort();
    v
}

/// The current table: one line per (scenario, what).
fn table() -> String {
    let dir = tempfile::tempdir().unwrap();
    let mut out = String::new();
    for name in scenarios() {
        let sc = scenario_path(&name);
        let sc = sc.to_str().unwrap();
        let has_potential = load(&name, Some(1)).potential.is_some();
        let mut jobs = vec!["moments", "free"];
        if has_potential {
            jobs.extend(["weighted", "closed-loop"]);
        }
        for job in jobs {
            let file = dir.path().join(format!("{name}-{job}.parquet"));
            let f = file.to_str().unwrap();
            let o = if job == "moments" {
                cito(&["moments", sc, "--steps", STEPS, "--out", f])
            } else {
                cito(&[
                    "run",
                    sc,
                    "--sampler",
                    job,
                    "--paths",
                    PATHS,
                    "--steps",
                    STEPS,
                    "--seed",
                    SEED,
                    "--block",
                    BLOCK,
                    "--quiet",
                    "--out",
                    f,
                ])
            };
            assert!(o.status.success(), "{name} {job}: {}", stderr(&o));
            let (rows, sum) = checksum(&file);
            let stem = name.trim_end_matches(".toml");
            writeln!(out, "{stem:<24} {job:<12} {rows:>4} {sum}").unwrap();
        }
    }
    out
}

const HEADER: &str = "\
# Checksums of the statistics of every sampler on every bundled scenario (tests/golden.rs).
# cito run SCENARIO --sampler S --paths 2000 --steps 50 --seed 11 --block 512;
# cito moments SCENARIO --steps 50. FNV-1a 64 of the column names and value bits.
# scenario               what         rows checksum
";

/// The golden table equals the current build's. Regenerate with
/// `CITO_BLESS=1 cargo test --release --test golden` after a deliberate change.
#[test]
fn statistics_match_the_golden_checksums() {
    let now = format!("{HEADER}{}", table());
    let path = golden_file();
    if std::env::var_os("CITO_BLESS").is_some_and(|v| v == "1") {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, &now).unwrap();
        eprintln!("wrote {}", path.display());
        return;
    }
    let want = std::fs::read_to_string(&path).unwrap_or_default();
    if want != now {
        let changed: Vec<&str> = now
            .lines()
            .filter(|l| !l.starts_with('#') && !want.lines().any(|w| w == *l))
            .collect();
        panic!(
            "the engine's numbers changed ({} row(s) differ from {}):\n{}\n\nthe table of this build:\n{now}\nIf the change is intended, regenerate the file with\n    CITO_BLESS=1 cargo test --release --test golden\nand commit it with the change that caused it.",
            changed.len(),
            path.display(),
            changed.join("\n"),
        );
    }
}

/// The checksum sees one ulp: the same table with one value's last bit flipped hashes
/// differently, and so does a null in place of a value (the twin of the golden test:
/// a checksum that ignored the values would pass it).
#[test]
fn the_checksum_sees_one_ulp() {
    use cito::io::{ColumnData, ReadTable, Table};
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.parquet");
    let sc = scenario_path("linear-free.toml");
    let o = cito(&[
        "moments",
        sc.to_str().unwrap(),
        "--steps",
        "5",
        "--out",
        a.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (_, base) = checksum(&a);
    let t = ReadTable::open(&a).unwrap();
    let meta = t.metadata().to_vec();
    // The same table rebuilt: unchanged, then with `mean_x1` of row 3 changed by one
    // ulp, then with it null.
    let changes: [fn(Option<f64>) -> Option<f64>; 3] = [
        |v| v,
        |v| v.map(|x| f64::from_bits(x.to_bits() ^ 1)),
        |_| None,
    ];
    for (i, change) in changes.into_iter().enumerate() {
        let mut table = Table::new();
        for name in t.column_names() {
            let data = match t.column_type(name).unwrap() {
                "Float64" => {
                    let mut v = t.opt_f64_column(name).unwrap();
                    if name == "mean_x1" {
                        v[3] = change(v[3]);
                    }
                    ColumnData::F64(v)
                }
                _ => ColumnData::U64(t.u64_column(name).unwrap()),
            };
            table.push(name, data);
        }
        let (_, other) = checksum_of(&ReadTable::from_table(&a, &table, &meta));
        if i == 0 {
            assert_eq!(base, other, "the rebuilt table hashes as the file");
        } else {
            assert_ne!(base, other, "change {i} not seen");
        }
    }
}
