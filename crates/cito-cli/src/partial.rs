//! Partial statistics files (`cito run --shard I/N`): the `--shard` argument, and
//! the table of a shard's pieces written and read back bit for bit.

use anyhow::{Context, Result, bail};
use cito_engine::{Moments, PartialRun, Piece, PieceKind, Shard, ShardPieces, StepStats};
use cito_io::schema::partial::{self, Col, Part};
use cito_io::{ColumnData as D, ReadTable, Table};
use cito_stats::{RawMoments, StatsLevel, WeightedMoments};
use std::path::Path;

/// `--shard I/N` or `--shard auto/N`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ShardArg {
    /// Shard `I` of `N`, given.
    Given(Shard),
    /// Shard `?` of `N`: the index from the environment ([`SHARD_INDEX_VARIABLES`]).
    Auto(u64),
}

/// The environment variables `--shard auto/N` takes the index from, the first one set:
/// a Slurm job array's task, a Kubernetes Indexed Job's completion index, or cito's own.
pub(crate) const SHARD_INDEX_VARIABLES: [&str; 3] = [
    "SLURM_ARRAY_TASK_ID",
    "JOB_COMPLETION_INDEX",
    "CITO_SHARD_INDEX",
];

/// clap's parser of `--shard`.
pub(crate) fn parse_shard(s: &str) -> std::result::Result<ShardArg, String> {
    let (i, n) = s
        .split_once('/')
        .ok_or_else(|| format!("expected I/N or auto/N (e.g. 0/4), found `{s}`"))?;
    let count =
        n.parse::<u64>().ok().filter(|&n| n >= 1).ok_or_else(|| {
            format!("the number of shards N must be a whole number ≥ 1, found `{n}`")
        })?;
    if i == "auto" {
        return Ok(ShardArg::Auto(count));
    }
    let index = i
        .parse::<u64>()
        .map_err(|_| format!("the shard index I must be a whole number or `auto`, found `{i}`"))?;
    Shard::new(index, count).map(ShardArg::Given)
}

impl ShardArg {
    /// The shard, taking an `auto` index from the environment (and saying which
    /// variable it used on stderr).
    pub(crate) fn resolve(self, env: impl Fn(&str) -> Option<String>) -> Result<Shard> {
        match self {
            ShardArg::Given(s) => Ok(s),
            ShardArg::Auto(count) => {
                let Some((var, value)) = SHARD_INDEX_VARIABLES
                    .iter()
                    .find_map(|v| env(v).map(|x| (*v, x)))
                else {
                    bail!(
                        "--shard auto/{count}: none of {} is set; give the index (--shard I/{count})",
                        SHARD_INDEX_VARIABLES.join(", ")
                    );
                };
                let index: u64 = value.trim().parse().map_err(|_| {
                    anyhow::anyhow!("--shard auto/{count}: {var}={value} is not a whole number")
                })?;
                let shard = Shard::new(index, count)
                    .map_err(|e| anyhow::anyhow!("--shard auto/{count}: {var}={value}: {e}"))?;
                if !crate::progress::quiet() {
                    eprintln!("cito run: shard {shard} (the index from {var})");
                }
                Ok(shard)
            }
        }
    }
}

/// The partial table of a shard, and the keys it adds to the merged file's metadata.
pub(crate) fn partial_table(
    run: &PartialRun,
    state_names: &[String],
    control_names: &[String],
) -> Result<(Table, Vec<(String, String)>)> {
    for n in state_names.iter().chain(control_names) {
        if n.contains(',') {
            bail!("--shard: the name `{n}` holds a comma, which a partial file cannot list");
        }
    }
    let m = &run.moments;
    let columns = partial::columns(
        m.m,
        m.stats.com_len(m.m),
        m.control.map(|p| (p, m.control_stats.com_len(p))),
    );
    let steps = run.times.len();
    let rows: Vec<(PieceKind, usize, &StepStats)> = run
        .pieces
        .iter()
        .flat_map(|p| {
            p.value
                .iter()
                .enumerate()
                .map(|(k, (s, ()))| (p.kind, k, s))
        })
        .collect();
    debug_assert!(run.pieces.iter().all(|p| p.value.len() == steps));
    let raw: Vec<(RawMoments, Option<RawMoments>)> = rows
        .iter()
        .map(|(_, _, s)| (s.x.to_raw(), s.u.as_ref().map(|u| u.to_raw())))
        .collect();
    let part = |p: Part, i: usize| match p {
        Part::States => &raw[i].0,
        Part::Controls => raw[i]
            .1
            .as_ref()
            .expect("control columns only with controls"),
    };
    let n = rows.len();
    let table = cito_io::schema::build(&columns, |col| match *col {
        Col::Piece => D::strs(rows.iter().map(|r| piece_fields(r.0).0)),
        Col::PieceA => D::u64s(rows.iter().map(|r| piece_fields(r.0).1)),
        Col::PieceB => D::u64s(rows.iter().map(|r| piece_fields(r.0).2)),
        Col::Step => D::u64s(rows.iter().map(|r| r.1 as u64)),
        Col::T => D::f64s(rows.iter().map(|r| run.times[r.1])),
        Col::NFailed => D::u64s(rows.iter().map(|r| r.2.n_failed)),
        Col::NFallback => D::u64s(rows.iter().map(|r| r.2.n_fallback)),
        Col::LogWIn => D::opt_f64s(
            rows.iter()
                .map(|r| (r.2.log_w_in != f64::NEG_INFINITY).then_some(r.2.log_w_in)),
        ),
        Col::Count(p) => D::u64s((0..n).map(|i| part(p, i).count)),
        Col::LogShift(p) => D::f64s((0..n).map(|i| part(p, i).log_shift)),
        Col::SumW(p) => D::f64s((0..n).map(|i| part(p, i).sum_w)),
        Col::SumW2(p) => D::f64s((0..n).map(|i| part(p, i).sum_w2)),
        Col::Pivot(p, c) => D::f64s((0..n).map(|i| part(p, i).pivot[c])),
        Col::Mean(p, c) => D::f64s((0..n).map(|i| part(p, i).mean[c])),
        Col::Com(p, c) => D::f64s((0..n).map(|i| part(p, i).com[c])),
    })
    .expect("the partial table follows its schema");
    let added = vec![
        (
            partial::MERGES_TO.into(),
            cito_io::schema::TableKind::Ensemble.name().into(),
        ),
        (partial::SHARD.into(), run.shard.to_string()),
        (
            partial::SHARD_BLOCKS.into(),
            format!("{}..{}", run.blocks.start, run.blocks.end),
        ),
        (
            partial::SHARD_PATHS.into(),
            format!("{}..{}", run.paths.start, run.paths.end),
        ),
        (partial::BLOCKS.into(), run.n_blocks.to_string()),
        (partial::STATE_NAMES.into(), state_names.join(",")),
        (partial::CONTROL_NAMES.into(), control_names.join(",")),
    ];
    Ok((table, added))
}

/// A piece's `piece, piece_a, piece_b`.
pub(crate) fn piece_fields(kind: PieceKind) -> (&'static str, u64, u64) {
    match kind {
        PieceKind::Node { level, index } => (partial::PIECE_NODE, level as u64, index),
        PieceKind::Prefix { chunk, len } => (partial::PIECE_PREFIX, chunk, len),
        PieceKind::Block { index } => (partial::PIECE_BLOCK, index, 0),
    }
}

/// A shard's file read back: its metadata, its shard and its pieces.
pub(crate) struct PartialFile {
    pub(crate) table: ReadTable,
    pub(crate) shard: Shard,
    /// Blocks of the run (of each start point, for an expectation).
    pub(crate) n_blocks: u64,
    /// An expectation's start points (`None`: an ensemble).
    pub(crate) n_starts: Option<u64>,
    pub(crate) state_names: Vec<String>,
    pub(crate) control_names: Vec<String>,
}

impl PartialFile {
    /// Opens `path` and checks that it is a partial file, reading its shard keys.
    pub(crate) fn open(path: &Path) -> Result<PartialFile> {
        let table = ReadTable::open(path)?;
        let shown = path.display();
        let kind = table.kind().unwrap_or("(none)");
        if kind != cito_io::schema::TableKind::Partial.name() {
            bail!("{shown}: not a partial file of `cito run --shard` (its cito.kind is {kind})");
        }
        let key = |k: &str| {
            table
                .meta(k)
                .map(str::to_string)
                .with_context(|| format!("{shown}: the partial file has no {k}"))
        };
        let shard_text = key(partial::SHARD)?;
        let shard = parse_shard(&shard_text)
            .ok()
            .and_then(|s| match s {
                ShardArg::Given(s) => Some(s),
                ShardArg::Auto(_) => None,
            })
            .with_context(|| format!("{shown}: {} = `{shard_text}` is not I/N", partial::SHARD))?;
        let n_blocks: u64 = key(partial::BLOCKS)?
            .parse()
            .with_context(|| format!("{shown}: {} is not a whole number", partial::BLOCKS))?;
        let merges_to = key(partial::MERGES_TO)?;
        let n_starts =
            match merges_to.as_str() {
                "ensemble" => None,
                "expectation" => Some(key(partial::STARTS)?.parse::<u64>().with_context(|| {
                    format!("{shown}: {} is not a whole number", partial::STARTS)
                })?),
                other => bail!(
                    "{shown}: {} = `{other}` is neither ensemble nor expectation",
                    partial::MERGES_TO
                ),
            };
        let units = n_starts.map_or(Some(n_blocks), |s| s.checked_mul(n_blocks));
        let units = units.with_context(|| format!("{shown}: too many (start, block) pairs"))?;
        let blocks = shard.blocks(units);
        let declared = key(partial::SHARD_BLOCKS)?;
        if declared != format!("{}..{}", blocks.start, blocks.end) {
            bail!(
                "{shown}: {} = {declared}, but shard {shard} of {units} is {}..{}",
                partial::SHARD_BLOCKS,
                blocks.start,
                blocks.end
            );
        }
        let names = |k: &str| -> Vec<String> {
            match table.meta(k) {
                None | Some("") => Vec::new(),
                Some(v) => v.split(',').map(str::to_string).collect(),
            }
        };
        key(partial::STATE_NAMES)?;
        Ok(PartialFile {
            shard,
            n_blocks,
            n_starts,
            state_names: names(partial::STATE_NAMES),
            control_names: names(partial::CONTROL_NAMES),
            table,
        })
    }

    /// The metadata without the keys that differ between shards: the run's identity.
    pub(crate) fn identity(&self) -> Vec<(&str, &str)> {
        self.table
            .metadata()
            .iter()
            .filter(|(k, _)| !partial::SHARD_KEYS.contains(&k.as_str()))
            .map(|(k, v)| (k.as_str(), v.as_str()))
            .collect()
    }

    /// The merged file's metadata: this file's, without the keys a partial adds and
    /// with the merged file's kind (ensemble or expectation).
    pub(crate) fn merged_metadata(&self) -> Vec<(String, String)> {
        self.table
            .metadata()
            .iter()
            .filter(|(k, _)| !partial::ADDED.contains(&k.as_str()))
            .map(|(k, v)| {
                if k == cito_io::schema::meta::KIND {
                    let kind = if self.n_starts.is_some() {
                        cito_io::schema::TableKind::Expectation
                    } else {
                        cito_io::schema::TableKind::Ensemble
                    };
                    (k.clone(), kind.name().into())
                } else {
                    (k.clone(), v.clone())
                }
            })
            .collect()
    }

    /// The pieces (each with its `K + 1` steps) and the times `t_k`, checked against
    /// the run's collector `moments`.
    pub(crate) fn pieces(
        &self,
        moments: &Moments,
        steps: usize,
    ) -> Result<(ShardPieces<()>, Vec<f64>)> {
        let t = &self.table;
        let shown = t.path().display();
        let kinds = t.str_column(partial::PIECE)?;
        let a = t.u64_column(partial::PIECE_A)?;
        let b = t.u64_column(partial::PIECE_B)?;
        let step = t.u64_column(partial::STEP)?;
        let times = t.f64_column(partial::T)?;
        let n_failed = t.u64_column(partial::N_FAILED)?;
        let n_fallback = t.u64_column(partial::N_FALLBACK)?;
        let log_w_in = t.opt_f64_column(partial::LOG_W_IN)?;
        let x = Accumulators::read(t, Part::States, moments.m, moments.stats)?;
        let u = moments
            .control
            .map(|p| Accumulators::read(t, Part::Controls, p, moments.control_stats))
            .transpose()?;
        let rows = kinds.len();
        if rows % (steps + 1) != 0 {
            bail!(
                "{shown}: {rows} rows are not whole pieces of {} steps",
                steps + 1
            );
        }
        let mut pieces = Vec::with_capacity(rows / (steps + 1));
        let mut run_times = vec![0.0; steps + 1];
        for first in (0..rows).step_by(steps + 1) {
            let kind = piece_kind(&kinds[first], a[first], b[first])
                .with_context(|| format!("{shown}: row {first}"))?;
            let mut value = Vec::with_capacity(steps + 1);
            for (k, row) in (first..first + steps + 1).enumerate() {
                if kinds[row] != kinds[first] || a[row] != a[first] || b[row] != b[first] {
                    bail!("{shown}: row {row}: the piece {kind:?} ends before its step {k}");
                }
                if step[row] != k as u64 {
                    bail!("{shown}: row {row}: step {} where {k} was due", step[row]);
                }
                run_times[k] = times[row];
                let stats = StepStats {
                    x: x.at(row).with_context(|| format!("{shown}: row {row}"))?,
                    u: u.as_ref()
                        .map(|u| u.at(row))
                        .transpose()
                        .with_context(|| format!("{shown}: row {row}"))?,
                    n_failed: n_failed[row],
                    n_fallback: n_fallback[row],
                    log_w_in: log_w_in[row].unwrap_or(f64::NEG_INFINITY),
                };
                value.push((stats, ()));
            }
            pieces.push(Piece { kind, value });
        }
        Ok((pieces, run_times))
    }
}

/// The columns of one accumulator of a partial file.
struct Accumulators {
    m: usize,
    level: StatsLevel,
    count: Vec<u64>,
    log_shift: Vec<f64>,
    sum_w: Vec<f64>,
    sum_w2: Vec<f64>,
    pivot: Vec<Vec<f64>>,
    mean: Vec<Vec<f64>>,
    com: Vec<Vec<f64>>,
}

impl Accumulators {
    fn read(t: &ReadTable, part: Part, m: usize, level: StatsLevel) -> Result<Self> {
        let columns = partial::columns(m, level.com_len(m), None);
        let mut acc = Accumulators {
            m,
            level,
            count: Vec::new(),
            log_shift: Vec::new(),
            sum_w: Vec::new(),
            sum_w2: Vec::new(),
            pivot: Vec::new(),
            mean: Vec::new(),
            com: Vec::new(),
        };
        for spec in &columns {
            // The schema's names of the states' columns, with this part's prefix.
            let name = match part {
                Part::States => spec.name.clone(),
                Part::Controls => match spec.name.strip_prefix(partial::STATES) {
                    Some(rest) => format!("{}{rest}", partial::CONTROLS),
                    None => continue,
                },
            };
            match spec.role {
                Col::Count(_) => acc.count = t.u64_column(&name)?,
                Col::LogShift(_) => acc.log_shift = t.f64_column(&name)?,
                Col::SumW(_) => acc.sum_w = t.f64_column(&name)?,
                Col::SumW2(_) => acc.sum_w2 = t.f64_column(&name)?,
                Col::Pivot(..) => acc.pivot.push(t.f64_column(&name)?),
                Col::Mean(..) => acc.mean.push(t.f64_column(&name)?),
                Col::Com(..) => acc.com.push(t.f64_column(&name)?),
                _ => {}
            }
        }
        Ok(acc)
    }

    fn at(&self, row: usize) -> Result<WeightedMoments> {
        let raw = RawMoments {
            m: self.m,
            level: self.level,
            log_shift: self.log_shift[row],
            sum_w: self.sum_w[row],
            sum_w2: self.sum_w2[row],
            count: self.count[row],
            pivot: self.pivot.iter().map(|c| c[row]).collect(),
            mean: self.mean.iter().map(|c| c[row]).collect(),
            com: self.com.iter().map(|c| c[row]).collect(),
        };
        WeightedMoments::from_raw(raw).map_err(anyhow::Error::msg)
    }
}

/// An expectation's partial file read back: per row its start point, and the
/// start points' coordinates and closed forms.
pub(crate) struct ExpectRows {
    pub(crate) pieces: Vec<(usize, Piece<cito_engine::ExpectMoments>)>,
    pub(crate) starts: Vec<(usize, Vec<f64>, Option<f64>)>,
}

impl PartialFile {
    /// The pieces of an expectation's shard, each with its start point.
    pub(crate) fn expect_rows(&self, m: usize) -> Result<ExpectRows> {
        let t = &self.table;
        let shown = t.path().display();
        let n_starts = self.n_starts.expect("an expectation's partial file");
        let start = t.u64_column(partial::START)?;
        let xs: Vec<Vec<f64>> = (0..m)
            .map(|i| t.f64_column(&format!("{}{i}", partial::START_X)))
            .collect::<Result<_, _>>()?;
        let closed = t.opt_f64_column(partial::CLOSED_FORM)?;
        let kinds = t.str_column(partial::PIECE)?;
        let a = t.u64_column(partial::PIECE_A)?;
        let b = t.u64_column(partial::PIECE_B)?;
        let n = t.u64_column(partial::N)?;
        let n_failed = t.u64_column(partial::N_FAILED)?;
        let n_killed = t.u64_column(partial::N_KILLED)?;
        let fields: Vec<Vec<Option<f64>>> = partial::EXPECT_FIELDS
            .iter()
            .map(|f| t.opt_f64_column(f))
            .collect::<Result<_, _>>()?;
        let mut out = ExpectRows {
            pieces: Vec::with_capacity(start.len()),
            starts: Vec::new(),
        };
        for row in 0..start.len() {
            let j = start[row];
            if j >= n_starts {
                bail!("{shown}: row {row}: start point {j} of {n_starts}");
            }
            let kind = piece_kind(&kinds[row], a[row], b[row])
                .with_context(|| format!("{shown}: row {row}"))?;
            let mut f = [0.0; 5];
            for (i, v) in f.iter_mut().enumerate() {
                *v = match fields[i][row] {
                    Some(v) => v,
                    None if i == 1 || i == 2 => {
                        bail!("{shown}: row {row}: {} is null", partial::EXPECT_FIELDS[i])
                    }
                    None => f64::NEG_INFINITY,
                };
            }
            let value =
                cito_engine::ExpectMoments::from_raw(n[row], n_failed[row], n_killed[row], f);
            out.pieces.push((j as usize, Piece { kind, value }));
            out.starts
                .push((j as usize, xs.iter().map(|c| c[row]).collect(), closed[row]));
        }
        Ok(out)
    }
}

/// The piece of a row's `piece, piece_a, piece_b`.
fn piece_kind(kind: &str, a: u64, b: u64) -> Result<PieceKind> {
    Ok(match kind {
        partial::PIECE_NODE => PieceKind::Node {
            level: u32::try_from(a).unwrap_or(u32::MAX),
            index: b,
        },
        partial::PIECE_PREFIX => PieceKind::Prefix { chunk: a, len: b },
        partial::PIECE_BLOCK => PieceKind::Block { index: a },
        other => bail!("unknown piece kind `{other}`"),
    })
}
