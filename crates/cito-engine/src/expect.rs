//! Backward expectations (the paper's §2.3): the executor of
//! [`cito_samplers::backward`], and the weighted side of the identity eq:d_01.
//!
//! [`expect`] estimates `C_0(x) = E_x[C_N(x_N) Π_k e^{−V(l(x_k))Δt}] · Π_k N_k` at each
//! start point: the paths of every start point are cut into blocks, all (start,
//! block) pairs run in parallel, and each start point's blocks are merged in block
//! order, so the result is the same bits for any thread count. The caller gives
//! `log Π_k N_k = −Σ_k log Z_k` (from the forward equations).
//!
//! [`weighted_terminal_mean`] runs the weighted sampler and returns `E_{P_N}[C_N]`
//! from the normalised weights of the final step (before its resampling), with the
//! run's `log Ẑ`.

use crate::{EngineError, Progress, RunConfig, Silent};
use cito_model::Model;
use cito_model::terminal::Terminal;
use cito_samplers::Sampler;
use cito_samplers::backward::{Estimate, ExpectMoments, START_STRIDE, Start, expect_block};
use cito_samplers::weighted::Weighted;
use rayon::prelude::*;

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
    let b = cfg.block as u64;
    let nblocks = cfg.paths.div_ceil(b);
    let tasks: Vec<(usize, u64)> = (0..starts.len())
        .flat_map(|j| (0..nblocks).map(move |i| (j, i * b)))
        .collect();
    let parts: Vec<ExpectMoments> = tasks
        .par_iter()
        .map(|&(j, first)| {
            let (start, index) = match &starts[j] {
                Some(p) => (Start::Point(p), j as u64),
                None => (Start::Drawn, DRAWN_START),
            };
            let n = (cfg.paths - first).min(b) as usize;
            let part = expect_block(model, terminal, start, cfg.seed, index, first, n);
            progress.advance(n as u64 * model.spec().steps as u64);
            part
        })
        .collect();
    Ok(parts
        .chunks(nblocks as usize)
        .map(|blocks| {
            let mut acc = ExpectMoments::default();
            for p in blocks {
                acc.merge(p);
            }
            acc.finish(log_normaliser)
        })
        .collect())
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
