//! Backward expectations (the paper's §2.3): the executor of
//! [`cito_samplers::backward`], and the weighted side of the identity eq:d_01.
//!
//! [`expect`] estimates `C_0(x) = E_x[C_N(x_N) Π_k e^{−V(l(x_k))Δt}] · Π_k N_k` at each
//! start point: the paths of every start point are cut into blocks, all (start,
//! block) pairs run in parallel, and each start point's blocks are merged in the
//! order of [`crate::merge_order`], so the result is the same bits for any thread
//! count and any split into shards ([`expect_shard`]). The caller gives
//! `log Π_k N_k = −Σ_k log Z_k` (from the forward equations).
//!
//! [`weighted_terminal_mean`] runs the weighted sampler and returns `E_{P_N}[C_N]`
//! from the normalised weights of the final step (before its resampling), with the
//! run's `log Ẑ`.

use crate::merge_order::{AssembleError, Piece, PieceBuilder, assemble};
use crate::{EngineError, Progress, RunConfig, Shard, Silent};
use cito_model::Model;
use cito_model::terminal::Terminal;
use cito_samplers::Sampler;
use cito_samplers::backward::{Estimate, ExpectMoments, START_STRIDE, Start, expect_block};
use cito_samplers::weighted::Weighted;
use rayon::prelude::*;
use std::ops::Range;

/// How a backward expectation is run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ExpectConfig {
    /// Paths per start point, `N ≥ 1`.
    pub paths: u64,
    /// The seed.
    pub seed: u64,
    /// Paths per block (fixes the merge order; part of the reproducibility key).
    pub block: usize,
}

impl ExpectConfig {
    /// Block 4096.
    pub fn new(paths: u64, seed: u64) -> Self {
        ExpectConfig {
            paths,
            seed,
            block: 4096,
        }
    }
}

/// The start index of paths drawn from `N(x̂₀, P₀)`: their streams are
/// `(seed, DOMAIN_EXPECT, DRAWN_START · 2⁴⁰ + i)`, apart from every start point's.
pub const DRAWN_START: u64 = (1 << 24) - 1;

/// The estimates of `C_0` at each start (`None`: paths drawn from `N(x̂₀, P₀)`, i.e.
/// `∫ C_0 P_0`), with `log_normaliser = log Π_k N_k` applied.
pub fn expect<M: Model>(
    model: &M,
    terminal: &Terminal,
    starts: &[Option<Vec<f64>>],
    log_normaliser: f64,
    cfg: &ExpectConfig,
) -> Result<Vec<Estimate>, EngineError> {
    expect_with(model, terminal, starts, log_normaliser, cfg, &Silent)
}

/// [`expect`], reporting each finished block's path-steps to `progress`.
pub fn expect_with<M: Model>(
    model: &M,
    terminal: &Terminal,
    starts: &[Option<Vec<f64>>],
    log_normaliser: f64,
    cfg: &ExpectConfig,
    progress: &dyn Progress,
) -> Result<Vec<Estimate>, EngineError> {
    let n_blocks = check(model, starts, cfg)?;
    let tasks = 0..starts.len() as u64 * n_blocks;
    let pieces = run_tasks(model, terminal, starts, cfg, tasks, progress);
    let flat = pieces
        .into_iter()
        .flat_map(|(j, p)| p.into_iter().map(move |p| (j, p)))
        .collect();
    Ok(
        merge_expect_pieces(flat, starts.len(), n_blocks, log_normaliser)
            .expect("one shard of every block tiles the run"),
    )
}

/// The run's arguments, checked; the blocks per start point.
fn check<M: Model>(
    model: &M,
    starts: &[Option<Vec<f64>>],
    cfg: &ExpectConfig,
) -> Result<u64, EngineError> {
    if cfg.paths == 0 {
        return Err(EngineError::Config("--paths must be at least 1".into()));
    }
    if cfg.paths > START_STRIDE {
        return Err(EngineError::Config(format!(
            "--paths must be at most 2^40 = {START_STRIDE}"
        )));
    }
    if cfg.block == 0 {
        return Err(EngineError::Config("--block must be at least 1".into()));
    }
    if starts.len() as u64 >= DRAWN_START {
        return Err(EngineError::Config(format!(
            "at most {} start points",
            DRAWN_START - 1
        )));
    }
    let m = model.spec().dim();
    if let Some(bad) = starts.iter().flatten().find(|p| p.len() != m) {
        return Err(EngineError::Config(format!(
            "a start point has {} coordinates, the model {m}",
            bad.len()
        )));
    }
    Ok(cfg.paths.div_ceil(cfg.block as u64))
}

/// One start point's pieces of the merge order ([`crate::merge_order`]).
pub type StartPieces = (usize, Vec<Piece<ExpectMoments>>);

/// Runs the tasks `tasks` of the (start point, block) pairs in start-major order
/// (task `t` is block `t mod B` of start `⌊t / B⌋`), and reduces each start point's
/// blocks to its pieces.
fn run_tasks<M: Model>(
    model: &M,
    terminal: &Terminal,
    starts: &[Option<Vec<f64>>],
    cfg: &ExpectConfig,
    tasks: Range<u64>,
    progress: &dyn Progress,
) -> Vec<StartPieces> {
    let b = cfg.block as u64;
    let n_blocks = cfg.paths.div_ceil(b);
    let list: Vec<(usize, u64)> = tasks
        .map(|t| ((t / n_blocks) as usize, t % n_blocks))
        .collect();
    let parts: Vec<ExpectMoments> = list
        .par_iter()
        .map(|&(j, block)| {
            let (start, index) = match &starts[j] {
                Some(p) => (Start::Point(p), j as u64),
                None => (Start::Drawn, DRAWN_START),
            };
            let first = block * b;
            let n = (cfg.paths - first).min(b) as usize;
            let part = expect_block(model, terminal, start, cfg.seed, index, first, n);
            progress.advance(n as u64 * model.spec().steps as u64);
            part
        })
        .collect();
    let mut out: Vec<StartPieces> = Vec::new();
    let mut builder: Option<(usize, PieceBuilder<ExpectMoments, _, _>)> = None;
    for (&(j, block), part) in list.iter().zip(parts) {
        if builder.as_ref().is_none_or(|(bj, _)| *bj != j) {
            if let Some((bj, done)) = builder.take() {
                out.push((bj, done.finish()));
            }
            builder = Some((
                j,
                PieceBuilder::new(n_blocks, ExpectMoments::default, merge_moments),
            ));
        }
        builder.as_mut().expect("just made").1.push(block, part);
    }
    if let Some((bj, done)) = builder {
        out.push((bj, done.finish()));
    }
    out
}

fn merge_moments(a: &mut ExpectMoments, b: ExpectMoments) {
    a.merge(&b);
}

/// The partial results of one shard of a backward expectation.
#[derive(Debug, Clone, PartialEq)]
pub struct ExpectPartial {
    /// Which shard.
    pub shard: Shard,
    /// Blocks per start point.
    pub n_blocks: u64,
    /// The shard's tasks: (start point, block) pairs in start-major order.
    pub tasks: Range<u64>,
    /// Per start point the shard touches, its pieces.
    pub pieces: Vec<StartPieces>,
}

/// Shard `shard` of [`expect`]: the `(start point × block)` tasks are cut into
/// `shard.count` contiguous ranges in start-major order, and the shard runs its own.
/// [`merge_expect_pieces`] of every shard's pieces gives [`expect`]'s bits.
pub fn expect_shard<M: Model>(
    model: &M,
    terminal: &Terminal,
    starts: &[Option<Vec<f64>>],
    cfg: &ExpectConfig,
    shard: Shard,
    progress: &dyn Progress,
) -> Result<ExpectPartial, EngineError> {
    let n_blocks = check(model, starts, cfg)?;
    let tasks = shard.blocks(starts.len() as u64 * n_blocks);
    Ok(ExpectPartial {
        shard,
        n_blocks,
        tasks: tasks.clone(),
        pieces: run_tasks(model, terminal, starts, cfg, tasks, progress),
    })
}

/// The estimates of every start point from the pieces of every shard (each with its
/// start point's index, in any order), merged in the order of [`crate::merge_order`],
/// with `log_normaliser = log Π_k N_k` applied.
pub fn merge_expect_pieces(
    pieces: Vec<(usize, Piece<ExpectMoments>)>,
    n_starts: usize,
    n_blocks: u64,
    log_normaliser: f64,
) -> Result<Vec<Estimate>, (usize, AssembleError)> {
    let mut by_start: Vec<Vec<Piece<ExpectMoments>>> = (0..n_starts).map(|_| Vec::new()).collect();
    for (j, p) in pieces {
        match by_start.get_mut(j) {
            Some(v) => v.push(p),
            None => return Err((j, AssembleError::Foreign(p.kind, n_blocks))),
        }
    }
    by_start
        .into_iter()
        .enumerate()
        .map(|(j, p)| {
            assemble(p, n_blocks, ExpectMoments::default, merge_moments)
                .map(|acc| acc.finish(log_normaliser))
                .map_err(|e| (j, e))
        })
        .collect()
}

/// `E_{P_N}[C_N]` of the weighted sampler (MODEL.md §4.2) at its last step `N`: the
/// terminal function averaged with the normalised weights of the particles of step
/// `N` (before resampling), summed in block order; and the run's `log Ẑ = Σ_k log Ẑ_k`.
/// It runs the weighted sampler whatever `cfg.sampler` says.
pub fn weighted_terminal_mean<M: Model>(
    model: &M,
    cfg: &RunConfig,
    terminal: &Terminal,
) -> Result<(f64, f64), EngineError> {
    weighted_terminal_mean_with(model, cfg, terminal, &Silent)
}

/// [`weighted_terminal_mean`], reporting path-steps to `progress`.
pub fn weighted_terminal_mean_with<M: Model>(
    model: &M,
    cfg: &RunConfig,
    terminal: &Terminal,
    progress: &dyn Progress,
) -> Result<(f64, f64), EngineError> {
    cfg.check()?;
    let spec = model.spec();
    let (m, last) = (spec.dim(), spec.steps);
    let (out, blocks) = crate::particles::run(model, &Weighted, cfg, &(), progress)?;
    let reports: Vec<_> = blocks
        .iter()
        .map(|b| Sampler::<M>::report(&Weighted, b, last))
        .collect();
    fn weights<'r>(r: &cito_samplers::BlockReport<'r>) -> (&'r [f64], f64) {
        let w = r.weights.expect("the weighted sampler reports weights");
        (w.linear, w.log_max)
    }
    let log_z = out
        .steps
        .last()
        .and_then(|s| s.log_z)
        .expect("a weighted run reports log Ẑ");
    let gmax = reports
        .iter()
        .map(|r| weights(r).1)
        .fold(f64::NEG_INFINITY, f64::max);
    let (mut num, mut den) = (0.0, 0.0);
    let mut x = vec![0.0; m];
    for r in &reports {
        let (w, lmax) = weights(r);
        if lmax == f64::NEG_INFINITY {
            continue;
        }
        let scale = (lmax - gmax).exp();
        let (xs, n) = (r.x, r.n());
        let (mut bn, mut bd) = (0.0, 0.0);
        for i in 0..n {
            if w[i] == 0.0 {
                continue;
            }
            for c in 0..m {
                x[c] = xs[c * n + i];
            }
            bn += w[i] * terminal.eval(&x);
            bd += w[i];
        }
        num += bn * scale;
        den += bd * scale;
    }
    let mean = num / den;
    if !mean.is_finite() {
        return Err(EngineError::Config(format!(
            "the weighted mean of the terminal function is not finite ({mean})"
        )));
    }
    Ok((mean, log_z))
}
