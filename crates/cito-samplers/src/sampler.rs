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
