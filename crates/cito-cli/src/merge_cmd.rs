//! `cito merge`: the partial files of every shard of a run into the run's statistics
//! file, the same bytes as the run in one process.

use crate::partial::PartialFile;
use crate::run_cmd::{StatsShape, stats_table_of};
use anyhow::{Context, Result, bail};
use cito_engine::{Moments, StatsLevel};
use cito_io::schema::meta;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `cito merge`.
#[derive(Debug, clap::Args)]
pub(crate) struct MergeArgs {
    /// The partial files (`cito run --shard I/N --out …`), all N of one run, in any
    /// order.
    #[arg(required = true)]
    parts: Vec<PathBuf>,
    /// The merged statistics (Parquet, written atomically).
    #[arg(long)]
    out: PathBuf,
}

pub(crate) fn run(args: &MergeArgs) -> Result<ExitCode> {
    crate::check_output_path(&args.out, "--out")?;
    if let Some(p) = args.parts.iter().find(|p| **p == args.out) {
        bail!("--out {} is also one of the partial files", p.display());
    }
    let files: Vec<PartialFile> = args
        .parts
        .iter()
        .map(|p| PartialFile::open(p))
        .collect::<Result<_>>()?;
    let first = &files[0];
    let name = |f: &PartialFile| f.table.path().display().to_string();
    for f in &files[1..] {
        same_run(first, f)?;
    }
    // Every index of 0..N exactly once.
    let count = first.shard.count;
    let mut by_index: BTreeMap<u64, &PartialFile> = BTreeMap::new();
    for f in &files {
        if let Some(other) = by_index.insert(f.shard.index, f) {
            bail!(
                "{} and {} are both shard {}: give each shard once",
                name(other),
                name(f),
                f.shard
            );
        }
    }
    let missing: Vec<String> = (0..count)
        .filter(|i| !by_index.contains_key(i))
        .map(|i| i.to_string())
        .collect();
    if !missing.is_empty() {
        bail!(
            "shard{} {} of {count} missing (given: {} file{}); run {} with `--shard I/{count}` \
             and merge again (the files given stay valid)",
            if missing.len() == 1 { " is" } else { "s are" },
            missing.join(", "),
            files.len(),
            if files.len() == 1 { "" } else { "s" },
            if missing.len() == 1 { "it" } else { "them" },
        );
    }
    if first.n_starts.is_some() {
        return merge_expectation(args, &by_index);
    }
    let moments = collector_of(first)?;
    let steps: usize = first
        .table
        .meta(meta::STEPS)
        .and_then(|s| s.parse().ok())
        .with_context(|| {
            format!(
                "{}: {} is missing or not a number",
                name(first),
                meta::STEPS
            )
        })?;
    let mut pieces = Vec::new();
    let mut times: Option<Vec<f64>> = None;
    for f in by_index.values() {
        let (p, t) = f.pieces(&moments, steps)?;
        if p.is_empty() {
            continue;
        }
        match &times {
            Some(t0) if t0.iter().zip(&t).any(|(a, b)| a.to_bits() != b.to_bits()) => {
                bail!("{}: its times t_k differ from the other shards'", name(f));
            }
            Some(_) => {}
            None => times = Some(t),
        }
        pieces.extend(p);
    }
    let times = times.with_context(|| "the shards hold no block (a run has at least one)")?;
    let out = cito_engine::merge_partials(&moments, &(), &times, pieces, first.n_blocks)
        .map_err(|e| anyhow::anyhow!("the shards' pieces do not make the run: {e}"))?;
    let sampler = cito_engine::registry::find(first.table.meta(meta::SAMPLER).unwrap_or(""))
        .map_err(anyhow::Error::msg)?;
    let shape = StatsShape {
        states: &first.state_names,
        controls: &first.control_names,
        control: sampler.control,
        stats: moments.stats,
        control_stats: moments.control_stats,
        // A sharded run cannot temper (`cito run` refuses it).
        tempering: false,
    };
    let table = stats_table_of(&shape, &out.steps, None);
    crate::write_tables(&[(&args.out, &table, &first.merged_metadata())])?;
    if !crate::progress::quiet() {
        eprintln!(
            "cito merge: {count} shard{} of {} blocks into {}",
            if count == 1 { "" } else { "s" },
            first.n_blocks,
            args.out.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `cito merge` of an expectation's shards (`cito expect --shard`).
fn merge_expectation(args: &MergeArgs, by_index: &BTreeMap<u64, &PartialFile>) -> Result<ExitCode> {
    let first = by_index.values().next().expect("at least one file");
    let shown = |f: &PartialFile| f.table.path().display().to_string();
    let n_starts = first.n_starts.expect("an expectation") as usize;
    let m = first.state_names.len();
    let log_normaliser: f64 = first
        .table
        .meta(cito_io::schema::partial::LOG_NORMALISER)
        .and_then(|v| v.parse().ok())
        .with_context(|| format!("{}: no readable log normaliser", shown(first)))?;
    let mut pieces = Vec::new();
    let mut starts: Vec<Option<(Vec<f64>, Option<f64>)>> = vec![None; n_starts];
    for f in by_index.values() {
        let rows = f.expect_rows(m)?;
        for (j, x, c) in rows.starts {
            match &starts[j] {
                Some((x0, c0))
                    if x0.iter().zip(&x).any(|(a, b)| a.to_bits() != b.to_bits())
                        || c0.map(f64::to_bits) != c.map(f64::to_bits) =>
                {
                    bail!(
                        "{}: start point {j} differs from the other shards'",
                        shown(f)
                    );
                }
                Some(_) => {}
                None => starts[j] = Some((x, c)),
            }
        }
        pieces.extend(rows.pieces);
    }
    let estimates =
        cito_engine::merge_expect_pieces(pieces, n_starts, first.n_blocks, log_normaliser)
            .map_err(|(j, e)| {
                anyhow::anyhow!("the shards' pieces of start point {j} do not make the run: {e}")
            })?;
    let starts: Vec<(Vec<f64>, Option<f64>)> = starts
        .into_iter()
        .map(|s| s.expect("a start point with pieces has its coordinates"))
        .collect();
    let points: Vec<&[f64]> = starts.iter().map(|s| s.0.as_slice()).collect();
    let closed: Vec<Option<f64>> = starts.iter().map(|s| s.1).collect();
    let table =
        crate::expect_cmd::expectation_table(&first.state_names, &points, &estimates, &closed);
    crate::write_tables(&[(&args.out, &table, &first.merged_metadata())])?;
    if !crate::progress::quiet() {
        eprintln!(
            "cito merge: {} shard{} of {n_starts} start point{} into {}",
            first.shard.count,
            if first.shard.count == 1 { "" } else { "s" },
            if n_starts == 1 { "" } else { "s" },
            args.out.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Refuses two shards of different runs, naming the first key that differs.
fn same_run(a: &PartialFile, b: &PartialFile) -> Result<()> {
    let (ia, ib) = (a.identity(), b.identity());
    let name = |f: &PartialFile| f.table.path().display().to_string();
    let short = |v: &str| {
        if v.chars().count() > 60 {
            format!("{}…", v.chars().take(60).collect::<String>())
        } else {
            v.to_string()
        }
    };
    let get =
        |m: &[(&str, &str)], k: &str| m.iter().find(|(x, _)| *x == k).map(|(_, v)| v.to_string());
    // The command line last: it differs whenever a field does, and the field is the
    // better message.
    let keys = ia
        .iter()
        .chain(&ib)
        .map(|(k, _)| *k)
        .filter(|k| *k != meta::COMMAND)
        .chain([meta::COMMAND]);
    for k in keys {
        let (va, vb) = (get(&ia, k), get(&ib, k));
        if va != vb {
            let shown =
                |v: Option<String>| v.map_or("(absent)".into(), |v| format!("`{}`", short(&v)));
            let what = if k == meta::SCENARIO {
                format!("{k} (the scenario text) differs")
            } else {
                format!(
                    "{k} is {} in the first and {} in the second",
                    shown(va),
                    shown(vb)
                )
            };
            bail!(
                "{} and {} are shards of different runs: {what}",
                name(a),
                name(b),
            );
        }
    }
    if a.shard.count != b.shard.count {
        bail!(
            "{} and {} are shards of different splits: {} and {}",
            name(a),
            name(b),
            a.shard,
            b.shard
        );
    }
    Ok(())
}

/// The default collector of the run a partial file belongs to.
fn collector_of(f: &PartialFile) -> Result<Moments> {
    let shown = f.table.path().display();
    let level = |key: &str, default: StatsLevel| -> Result<StatsLevel> {
        f.table.meta(key).map_or(Ok(default), |v| {
            v.parse()
                .map_err(|_| anyhow::anyhow!("{shown}: {key} = `{v}` is not full, diag or mean"))
        })
    };
    let stats = level(meta::STATS, StatsLevel::Full)?;
    let control_stats = level(meta::CONTROL_STATS, stats)?;
    let sampler = cito_engine::registry::find(f.table.meta(meta::SAMPLER).unwrap_or("(none)"))
        .map_err(|e| anyhow::anyhow!("{shown}: {e}"))?;
    Ok(Moments {
        m: f.state_names.len(),
        control: sampler.control.then_some(f.control_names.len()),
        stats,
        control_stats,
    })
}
