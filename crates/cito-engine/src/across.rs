//! Runs across ranks ([`Ranks`]: MPI ranks, or threads standing in for them): every
//! rank returns the whole run's output, the bits of the run in one process.
//!
//! * A particle sampler (weighted) runs its blocks split over the ranks, exchanging
//!   statistics and resampled particles every step ([`crate::particles_ranks`]).
//! * Independent paths (free, closed-loop) run as shards: rank `r` of `R` runs shard
//!   `r/R` ([`crate::run_shard`]), one `all_gather` hands every rank every shard's
//!   pieces, and each merges them in the fixed order of [`crate::merge_order`] — what
//!   `cito merge` does with partial files.

use crate::collect::moments::{decode_stats, encode_stats};
use crate::merge_order::{Piece, PieceKind};
use crate::ranks::{Ranks, gather_or_stop};
use crate::registry::{SamplerJob, dispatch};
use crate::shard::shard_of;
use crate::{
    EngineError, Moments, Progress, RunConfig, RunOutput, Shard, ShardPieces, merge_partials,
};
use cito_model::Model;
use cito_samplers::Sampler;

struct AcrossJob<'a, M> {
    model: &'a M,
    cfg: &'a RunConfig,
    ranks: &'a dyn Ranks,
    progress: &'a dyn Progress,
}

impl<M: Model> SamplerJob<M> for AcrossJob<'_, M> {
    type Output = Result<RunOutput, EngineError>;
    fn with<S: Sampler<M>>(self, sampler: &S) -> Self::Output {
        run_sampler_across(self.model, sampler, self.cfg, self.ranks, self.progress)
    }
}

/// Runs the registered sampler `cfg.sampler` across `ranks`, with the default
/// statistics. Every rank gets the whole run's output (no paths are recorded).
pub fn run_across<M: Model>(
    model: &M,
    cfg: &RunConfig,
    ranks: &dyn Ranks,
    progress: &dyn Progress,
) -> Result<RunOutput, EngineError> {
    cfg.check()?;
    let job = AcrossJob {
        model,
        cfg,
        ranks,
        progress,
    };
    dispatch(model, cfg, job)?
}

/// Runs any sampler across `ranks` (see the module docs); `progress` hears of this
/// rank's path-steps only.
pub fn run_sampler_across<M: Model, S: Sampler<M>>(
    model: &M,
    sampler: &S,
    cfg: &RunConfig,
    ranks: &dyn Ranks,
    progress: &dyn Progress,
) -> Result<RunOutput, EngineError> {
    cfg.check()?;
    if sampler.info().interacting {
        return crate::particles_ranks::run(model, sampler, cfg, ranks, progress);
    }
    let shard = Shard {
        index: ranks.rank() as u64,
        count: ranks.size() as u64,
    };
    let local = shard_of(model, sampler, cfg, shard, &(), progress);
    let (part, all) = gather_or_stop(ranks, local, |part, out| encode_pieces(&part.pieces, out))?;
    let steps = part.times.len();
    let mut pieces = Vec::new();
    for (rank, values) in all.iter().enumerate() {
        decode_pieces(&part.moments, steps, &values[1..], &mut pieces)
            .map_err(|e| EngineError::Config(format!("the pieces of rank {rank}: {e}")))?;
    }
    merge_partials(&part.moments, &(), &part.times, pieces, part.n_blocks)
        .map_err(|e| EngineError::Config(format!("merging the ranks' pieces: {e}")))
}

/// `[pieces, then per piece: kind tag, its two numbers, the steps' statistics]`.
fn encode_pieces(pieces: &ShardPieces<()>, out: &mut Vec<f64>) {
    let bits = f64::from_bits;
    out.push(bits(pieces.len() as u64));
    for p in pieces {
        let (tag, a, b) = match p.kind {
            PieceKind::Node { level, index } => (0, level as u64, index),
            PieceKind::Prefix { chunk, len } => (1, chunk, len),
            PieceKind::Block { index } => (2, index, 0),
        };
        out.extend([bits(tag), bits(a), bits(b)]);
        for (s, ()) in &p.value {
            encode_stats(s, out);
        }
    }
}

fn decode_pieces(
    moments: &Moments,
    steps: usize,
    mut values: &[f64],
    out: &mut ShardPieces<()>,
) -> Result<(), String> {
    let short = || "the record ends early".to_string();
    let (&n, rest) = values.split_first().ok_or_else(short)?;
    values = rest;
    for _ in 0..n.to_bits() {
        let [tag, a, b] = match values {
            [t, a, b, ..] => [t.to_bits(), a.to_bits(), b.to_bits()],
            _ => return Err(short()),
        };
        values = &values[3..];
        let kind = match tag {
            0 => PieceKind::Node {
                level: u32::try_from(a).map_err(|_| format!("tree level {a}"))?,
                index: b,
            },
            1 => PieceKind::Prefix { chunk: a, len: b },
            2 => PieceKind::Block { index: a },
            t => return Err(format!("unknown piece kind {t}")),
        };
        let value = (0..steps)
            .map(|_| decode_stats(moments, &mut values).map(|s| (s, ())))
            .collect::<Result<_, _>>()?;
        out.push(Piece { kind, value });
    }
    if values.is_empty() {
        Ok(())
    } else {
        Err(format!("{} values left over", values.len()))
    }
}
