//! The one interface every sampler implements: a block of paths, one step, and what
//! the block shows the statistics.
//!
//! The split follows `particles` (a `FeynmanKac` model versus the `SMC` algorithm) and
//! argmin (a problem versus its solver's `next_iter`): a [`Sampler`] says how one
//! block of paths starts and advances by one step; the engine (`cito-engine`) owns the
//! loop over steps, the parallelism over blocks, the merge of the statistics in block
//! order and, for particle systems, the global resampling.
//!
//! A sampler whose paths are independent (free, closed-loop) reports states, an
//! optional live mask and optional control inputs. A particle system (weighted) also
//! reports its weights ([`Weights`]) and says [`SamplerInfo::interacting`]; the engine
//! then advances all blocks one step at a time and resamples across blocks through
//! [`Sampler::particles_mut`].
//!
//! ```
//! use cito_model::Model;
//! use cito_samplers::{BlockRange, BlockReport, SampleError, Sampler, SamplerInfo, Reference};
//!
//! /// Every path stays where it starts (a sampler for nothing, to show the shape).
//! struct Frozen;
//! struct FrozenBlock { range: BlockRange, x: Vec<f64>, m: usize }
//!
//! static FROZEN: SamplerInfo = SamplerInfo {
//!     name: "frozen",
//!     about: "paths stay at x̂₀",
//!     reference: Reference::Prediction,
//!     interacting: false,
//!     control: false,
//! };
//!
//! impl<M: Model> Sampler<M> for Frozen {
//!     type Block = FrozenBlock;
//!     fn info(&self) -> &'static SamplerInfo { &FROZEN }
//!     fn init(&self, model: &M, range: BlockRange) -> FrozenBlock {
//!         let spec = model.spec();
//!         let m = spec.dim();
//!         let x = (0..m).flat_map(|c| std::iter::repeat_n(spec.mean0[c], range.n)).collect();
//!         FrozenBlock { range, x, m }
//!     }
//!     fn step(&self, _: &M, _: &mut FrozenBlock, _: usize, _: bool) -> Result<(), SampleError> {
//!         Ok(())
//!     }
//!     fn report<'a>(&self, b: &'a FrozenBlock, _: usize) -> BlockReport<'a> {
//!         BlockReport::states(b.range, b.m, &b.x)
//!     }
//! }
//! ```

use crate::BlockRange;
use cito_model::Model;

/// Which moment equations a sampler's statistics estimate (MODEL.md §5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Reference {
    /// The plain process: the prediction-only equations.
    Prediction,
    /// The weighted distribution: prediction + update, and `log Z`.
    Weighted,
    /// The closed-loop paths: `m_{k+1} = x̂⁺(m_k)`, `C_{k+1} = M C_k Mᵀ + P⁺_k`.
    ClosedLoop,
}

/// What a sampler is, for the command line, the metadata and validation.
#[derive(Debug, PartialEq, Eq, Hash)]
pub struct SamplerInfo {
    /// The name on the command line and in the `cito.sampler` metadata.
    pub name: &'static str,
    /// One line for `--help`.
    pub about: &'static str,
    /// The moment equations its statistics estimate.
    pub reference: Reference,
    /// Whether its paths interact (weighted particles resampled across blocks): the
    /// engine then steps all blocks together, and its replicates, not its paths, are
    /// the independent draws of validation.
    pub interacting: bool,
    /// Whether it reports control inputs.
    pub control: bool,
}

/// The weights of a particle block (see [`BlockReport::weights`]).
#[derive(Debug, Clone, Copy)]
pub struct Weights<'a> {
    /// `wᵢ = exp(log wᵢ − log_max)`: the weights relative to the largest.
    pub linear: &'a [f64],
    /// Inclusive prefix sums of `linear` (non-decreasing; the last is the block's total).
    pub cumulative: &'a [f64],
    /// The largest log-weight (`−∞` when every particle has weight zero).
    pub log_max: f64,
    /// The log-weights themselves.
    pub log: &'a [f64],
    /// `ln Σ wᵢ` of the weights the particles had before this step's reweighting
    /// (`−∞` at step 0): the denominator of `Ẑ_k = Σ wᵢ Gᵢ / Σ wᵢ`.
    pub log_sum_in: f64,
}

/// What one block shows the statistics after a step: everything is structure of
/// arrays (`x[c * n + i]` is coordinate `c` of path `i`).
#[derive(Debug, Clone, Copy)]
pub struct BlockReport<'a> {
    /// The block's paths.
    pub range: BlockRange,
    /// State dimension.
    pub m: usize,
    /// States, `m · n` values.
    pub x: &'a [f64],
    /// Which paths are live; `None`: all of them.
    pub live: Option<&'a [bool]>,
    /// Particle weights; `None`: every path has weight one.
    pub weights: Option<Weights<'a>>,
    /// Control inputs of the step into this one, `p · n` values (closed-loop, `k > 0`).
    pub control: Option<&'a [f64]>,
    /// Failed paths: free and closed-loop count them since the start, the weighted
    /// sampler the particles of weight zero at this step.
    pub n_failed: u64,
    /// Particles of this step whose proposal fell back to the bootstrap one (the
    /// guided weighted proposal, where its update fails); 0 for every other sampler.
    pub n_fallback: u64,
}

impl<'a> BlockReport<'a> {
    /// A report of states only: every path live, unweighted, no control.
    pub fn states(range: BlockRange, m: usize, x: &'a [f64]) -> Self {
        BlockReport {
            range,
            m,
            x,
            live: None,
            weights: None,
            control: None,
            n_failed: 0,
            n_fallback: 0,
        }
    }

    /// Number of paths.
    pub fn n(&self) -> usize {
        self.range.n
    }
}

/// A Monte Carlo sampler over blocks of paths (see the module docs).
///
/// # Requirements
/// * `init` and `step` draw only from the block's own streams (`cito_paths`, keyed by
///   the run's seed and the global path index), so a path's noise depends neither on
///   the block size nor on the thread count.
/// * `report` is a view: it allocates nothing and changes nothing.
/// * Failures of a path are counted (and the path dropped) unless `strict`, where the
///   first one is returned as [`crate::SampleError::PathFailed`].
pub trait Sampler<M: Model>: Sync {
    /// One block of paths (structure of arrays).
    type Block: Send + Sync;

    /// Name, target and kind.
    fn info(&self) -> &'static SamplerInfo;

    /// The block's paths at step 0.
    fn init(&self, model: &M, range: BlockRange) -> Self::Block;

    /// Advances every path of the block from step `k` to `k + 1`.
    fn step(
        &self,
        model: &M,
        block: &mut Self::Block,
        k: usize,
        strict: bool,
    ) -> Result<(), crate::SampleError>;

    /// What the block shows the statistics at step `k` (after `step(k − 1)`).
    fn report<'a>(&self, block: &'a Self::Block, k: usize) -> BlockReport<'a>;

    /// Particle systems ([`SamplerInfo::interacting`]): the engine's handle to the
    /// block for global resampling. Independent samplers keep the default `None`.
    fn particles_mut<'a>(&self, _block: &'a mut Self::Block) -> Option<&'a mut dyn Particles> {
        None
    }

    /// Tempered particle systems (`--tempering`): the engine's view of the block for
    /// the choice of the increments and the gather of the moves' history. Every other
    /// sampler keeps the default `None`, and the engine refuses to temper it.
    fn tempering<'a>(&self, _block: &'a Self::Block) -> Option<&'a dyn Tempered> {
        None
    }

    /// [`tempering`](Self::tempering), mutable.
    fn tempering_mut<'a>(&self, _block: &'a mut Self::Block) -> Option<&'a mut dyn Tempered> {
        None
    }

    /// Tempered particle systems: one sweep of Metropolis–Hastings moves over the
    /// block that leaves the tempered target of `sweep` invariant; returns the
    /// accepted and the proposed moves. Only called on blocks for which
    /// [`tempering_mut`](Self::tempering_mut) is `Some`.
    fn rejuvenate(
        &self,
        _model: &M,
        _block: &mut Self::Block,
        _sweep: &Sweep<'_>,
    ) -> Result<(u64, u64), crate::SampleError> {
        Err(crate::SampleError::NotTempered(self.info().name))
    }
}

/// One sweep of a tempered particle system's moves (see [`Sampler::rejuvenate`]).
#[derive(Debug, Clone, Copy)]
pub struct Sweep<'a> {
    /// The step `k → k + 1` being tempered.
    pub k: usize,
    /// The temperature `λ ∈ [0, 1)` reached: the target weights the step's factor
    /// `exp(−V(t_{k+1}) Δt)` to the power `λ` (0 when the step's incoming weights
    /// were already below `α N` and are moved before its first increment).
    pub lambda: f64,
    /// The scale `τ` of the random walk of the window's head, in units of the
    /// particles' spread (0: the head stays).
    pub head_scale: f64,
    /// The Crank–Nicolson weight `β ∈ [0, 1)` of the fresh noise in the window's
    /// noises, `η' = √(1 − β²) η + β B ξ` (0: the noises stay).
    pub noise_beta: f64,
    /// The spread (standard deviation over the particles) of each coordinate of the
    /// window's head.
    pub spread: &'a [f64],
}

/// What the engine's adaptive tempering does to a block of tempered particles: the
/// step's factor `exp(−V Δt)` is applied in increments `exp(−Δλ V Δt)`, and between
/// increments the particles are resampled (states through [`Particles`], the moves'
/// history through [`history`](Self::history)) and moved.
pub trait Tempered: Send + Sync {
    /// `(max, Σ e^{ℓᵢ − max}, Σ e^{2(ℓᵢ − max)})` of the log-weights after an
    /// increment `delta`, `ℓᵢ = log wᵢ − delta · Vᵢ Δt` (`max = −∞` and zero sums when
    /// every weight would be zero): the engine merges them into the ESS.
    fn ess_parts(&self, delta: f64) -> [f64; 3];
    /// Applies the increment `delta` to the log-weights (and recomputes the linear
    /// weights); `log_ratio_before` is `Σ ln Ẑ` of the step's earlier increments,
    /// so that the step's `ln Ẑ_k` spans them all.
    fn temper(&mut self, delta: f64, log_ratio_before: f64);
    /// The moves' history of every particle: `columns` values per particle,
    /// coordinate-major (`h[c * n + i]`), returned as `(columns, h)`.
    fn history(&self) -> (usize, &[f64]);
    /// The spare history buffer to gather the resampled history into.
    fn take_history_spare(&mut self) -> Vec<f64>;
    /// The gathered history becomes the particles' (the old buffer the spare).
    fn install_history(&mut self, h: Vec<f64>);
    /// `(Σ yᵢ, Σ yᵢ²)` per coordinate of the head `y` of each live particle's window,
    /// `2 m` values, for the moves' spread.
    fn spread_parts(&self) -> Vec<f64>;
}

/// What the engine's global resampling does to a block of weighted particles.
pub trait Particles: Send {
    /// The spare state buffer (`m n` values, contents unspecified) to gather the
    /// resampled states into; given back with [`install`](Self::install).
    fn take_spare(&mut self) -> Vec<f64>;
    /// The gathered states become the particles (the old buffer the spare), and every
    /// weight becomes equal (log-weight 0).
    fn install(&mut self, x_new: Vec<f64>);
    /// Subtracts `shift` from every log-weight (ratios unchanged).
    fn shift_log_weights(&mut self, shift: f64);
}
