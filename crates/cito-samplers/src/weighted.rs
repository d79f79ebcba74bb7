//! The weighted sampler's per-block half: a Feynman–Kac particle system (MODEL.md §4.2).
//!
//! Particles start from `N(x̂₀, P₀)` with equal weights, are propagated by the free
//! process, and their log-weights gain `−V(t_{k+1}, l(x_{k+1})) Δt` (the exact
//! potential: no expansion, no counter term). Outside the potential's domain `V = +∞`:
//! the weight is zero and the particle is counted as killed, which is not an error;
//! a non-finite state is killed the same way. The statistics of step `k` are those of
//! the reweighted particles before resampling, and `Ẑ_k = Σ wᵢ Gᵢ / Σ wᵢ` over the
//! incoming weights. Resampling, which mixes blocks, is done by the engine through
//! [`WeightedBlock::linear_weights`] (or [`WeightedBlock::log_weights`]) and
//! [`WeightedBlock::take_spare`] / [`WeightedBlock::install`] (or
//! [`WeightedBlock::replace`]).
//!
//! Per step a block makes a few vectorised passes: the Euler–Maruyama step
//! ([`cito_model::Drift::euler_block`], one fused pass for the built-ins), `V` of every
//! particle, the reweighting fused with the maximum and the killed count, one `exp`
//! per particle (branch-free, [`crate::kernels::exp_nonpos`]) for the linear weights
//! `exp(log w − max log w)`, and their prefix sums. The statistics take the linear
//! weights with the log-scale `max log w` (no second `exp`), the engine's resampling
//! the prefix sums, and `ln Σ w` of the next step's incoming weights is carried along
//! rather than recomputed.

pub mod guided;
pub mod tempered;

use crate::em::{euler_maruyama, initial_block, noise_factor, refresh_noise_factor};
use crate::kernels::{inclusive_prefix, linear_weights, max_and_dead, reweight_max};
use crate::{
    BlockRange, BlockReport, Particles, Reference, SampleError, Sampler, SamplerInfo, Weights,
};
use cito_model::{Model, Potential};
use cito_paths::BlockNormals;

/// The weighted sampler (bootstrap proposal: the free process).
#[derive(Debug, Clone, Copy, Default)]
pub struct Weighted;

/// How the weighted sampler proposes each particle's next state (`cito run
/// --proposal`): both sample the same weighted distribution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Proposal {
    /// The free process, weighted by `exp(−V Δt)` ([`Weighted`]).
    #[default]
    Bootstrap,
    /// The update of the difference equations from each particle's prediction,
    /// weighted by `p/q · exp(−V Δt)` ([`guided::Guided`]).
    Guided,
}

impl Proposal {
    /// The names on the command line, in this order.
    pub const NAMES: [&'static str; 2] = ["bootstrap", "guided"];

    /// The name on the command line and in the metadata.
    pub fn name(self) -> &'static str {
        match self {
            Proposal::Bootstrap => Self::NAMES[0],
            Proposal::Guided => Self::NAMES[1],
        }
    }
}

impl std::str::FromStr for Proposal {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "bootstrap" => Ok(Proposal::Bootstrap),
            "guided" => Ok(Proposal::Guided),
            other => Err(format!(
                "unknown proposal `{other}`; valid values are {}",
                Self::NAMES.join(", ")
            )),
        }
    }
}

/// Its registration.
pub static INFO: SamplerInfo = SamplerInfo {
    name: "weighted",
    about: "the weighted distribution as a Feynman–Kac particle system (resampled globally)",
    reference: Reference::Weighted,
    interacting: true,
    control: false,
};

impl<M: Model> Sampler<M> for Weighted {
    type Block = WeightedBlock;

    fn info(&self) -> &'static SamplerInfo {
        &INFO
    }

    fn init(&self, model: &M, range: BlockRange) -> WeightedBlock {
        WeightedBlock::init(model, range)
    }

    /// Killing is never an error, so `strict` does not apply here.
    fn step(&self, model: &M, b: &mut WeightedBlock, k: usize, _: bool) -> Result<(), SampleError> {
        b.step(model, k)
    }

    fn report<'a>(&self, b: &'a WeightedBlock, _k: usize) -> BlockReport<'a> {
        b.report()
    }

    fn particles_mut<'a>(&self, b: &'a mut WeightedBlock) -> Option<&'a mut dyn Particles> {
        Some(b)
    }
}

impl Particles for WeightedBlock {
    fn take_spare(&mut self) -> Vec<f64> {
        WeightedBlock::take_spare(self)
    }
    fn install(&mut self, x_new: Vec<f64>) {
        WeightedBlock::install(self, x_new)
    }
    fn shift_log_weights(&mut self, shift: f64) {
        WeightedBlock::shift_log_weights(self, shift)
    }
}

/// One block of weighted particles.
///
/// The log-weights are kept with their linear twins `w = exp(log_w − max log_w)`,
/// computed once per step (one vectorised `exp` per particle): the statistics take
/// them with the log-scale `max log_w`, the engine's resampling scales them by one
/// factor per block, and `ln Σ exp(log_w)` is carried along instead of recomputed.
#[derive(Debug, Clone)]
pub struct WeightedBlock {
    range: BlockRange,
    m: usize,
    x: Vec<f64>,
    /// The buffer the next resampling gathers the new states into.
    spare: Vec<f64>,
    log_w: Vec<f64>,
    /// `exp(log_w − log_w_max)` and its inclusive prefix sums, computed by each step
    /// (`weights_current`: not yet invalidated by resampling).
    w: Vec<f64>,
    cum: Vec<f64>,
    weights_current: bool,
    log_w_max: f64,
    /// `ln Σ exp(log_w)` of the current log-weights.
    log_sum: f64,
    f: Vec<f64>,
    eps: Vec<f64>,
    /// `L √Δt` (of step `k` with a diffusion schedule).
    b: Vec<f64>,
    v: Vec<f64>,
    killed: u64,
    log_w_in: f64,
    normals: BlockNormals,
    /// The guided proposal's scratch (`None` for the bootstrap proposal).
    guided: Option<Box<guided::GuidedScratch>>,
}

impl WeightedBlock {
    /// Particles drawn from `N(x̂₀, P₀)` with log-weight 0. Slot `i` keeps the noise
    /// stream of path `first_path + i` whatever resampling copies into it.
    pub fn init<M: Model>(model: &M, range: BlockRange) -> Self {
        let spec = model.spec();
        let (m, n) = (spec.dim(), range.n);
        let (normals, x, eps) = initial_block(spec, &range);
        WeightedBlock {
            range,
            m,
            x,
            spare: vec![0.0; m * n],
            log_w: vec![0.0; n],
            w: vec![1.0; n],
            cum: (1..=n).map(|i| i as f64).collect(),
            weights_current: true,
            log_w_max: 0.0,
            log_sum: (n as f64).ln(),
            f: vec![0.0; m * n],
            eps,
            b: noise_factor(spec),
            v: vec![0.0; n],
            killed: 0,
            log_w_in: f64::NEG_INFINITY,
            normals,
            guided: None,
        }
    }

    /// Propagates from step `k` to `k + 1` and reweights with the potential at
    /// `t_{k+1}`. Killing is never an error, so `strict` does not apply here.
    pub fn step<M: Model>(&mut self, model: &M, k: usize) -> Result<(), SampleError> {
        let spec = model.spec();
        let (m, n) = (self.m, self.range.n);
        self.log_w_in = self.log_sum;
        self.normals.fill(m, &mut self.eps);
        refresh_noise_factor(spec, k, &mut self.b);
        let finite = euler_maruyama(
            model.drift(),
            spec,
            &self.b,
            k,
            &mut self.x,
            &mut self.f,
            &self.eps,
            n,
        );
        // Reweight, kill, and find the largest log-weight and the killed count: one
        // fused pass in the common case (every state finite).
        let (lmax, killed) = match model.potential() {
            Some(pot) => {
                pot.value_block(spec.at(k + 1), m, &self.x, n, &mut self.v);
                if finite {
                    reweight_max(&mut self.log_w, &self.v, spec.dt)
                } else {
                    reweight_max(&mut self.log_w, &self.v, spec.dt);
                    self.kill_non_finite();
                    max_and_dead(&self.log_w)
                }
            }
            None => {
                if !finite {
                    self.kill_non_finite();
                }
                max_and_dead(&self.log_w)
            }
        };
        self.finish_weights(lmax, killed);
        Ok(())
    }

    /// After the reweighting: records the largest log-weight `lmax` and the killed
    /// count, and computes the linear weights, their prefix sums and `ln Σ w`.
    fn finish_weights(&mut self, lmax: f64, killed: u64) {
        self.killed = killed;
        self.log_w_max = lmax;
        self.weights_current = true;
        if lmax == f64::NEG_INFINITY {
            self.w.fill(0.0);
            self.cum.fill(0.0);
            self.log_sum = f64::NEG_INFINITY;
            return;
        }
        // The linear weights (a vectorised map, `kernels::linear_weights`), then the
        // prefix sums that resampling uses, whose last entry is the block's total.
        linear_weights(&self.log_w, lmax, &mut self.w);
        let sum = inclusive_prefix(&self.w, &mut self.cum);
        self.log_sum = lmax + sum.ln();
    }

    /// What the block shows the statistics after a step.
    fn report(&self) -> BlockReport<'_> {
        let (linear, cumulative, log_max) = self.linear_weights();
        BlockReport {
            weights: Some(Weights {
                linear,
                cumulative,
                log_max,
                log: &self.log_w,
                log_sum_in: self.log_w_in,
            }),
            n_failed: self.killed,
            n_fallback: self.guided.as_ref().map_or(0, |g| g.fallbacks),
            ..BlockReport::states(self.range, self.m, &self.x)
        }
    }

    /// Non-finite states are killed whatever the potential said.
    fn kill_non_finite(&mut self) {
        let n = self.range.n;
        for c in 0..self.m {
            for (lw, x) in self.log_w.iter_mut().zip(&self.x[c * n..(c + 1) * n]) {
                if !x.is_finite() {
                    *lw = f64::NEG_INFINITY;
                }
            }
        }
    }

    /// Log-weights of the particles.
    pub fn log_weights(&self) -> &[f64] {
        &self.log_w
    }

    /// The linear weights of the last step relative to the largest log-weight,
    /// `w = exp(log_w − max log_w)`, their inclusive prefix sums (computed four at a
    /// time; non-decreasing, a zero weight repeats the previous sum exactly), and that
    /// maximum (`−∞` when every particle is killed): the weights are `w · e^max`.
    ///
    /// # Panics
    /// Between a resampling ([`install`](Self::install), [`replace`](Self::replace))
    /// and the next [`step`](Self::step), when they describe no current weights.
    pub fn linear_weights(&self) -> (&[f64], &[f64], f64) {
        assert!(
            self.weights_current,
            "linear weights are computed by `step`; the particles were resampled since"
        );
        (&self.w, &self.cum, self.log_w_max)
    }

    /// States, coordinate-major.
    pub fn states(&self) -> &[f64] {
        &self.x
    }

    /// After resampling: slot `j` takes the state `x_new[c * n + j]`, all weights
    /// become equal (log-weight 0).
    pub fn replace(&mut self, x_new: &[f64]) {
        self.x.copy_from_slice(x_new);
        self.reset_weights();
    }

    /// The spare state buffer (`m n` values, contents unspecified), to gather the
    /// resampled states into; give it back with [`install`](Self::install).
    pub fn take_spare(&mut self) -> Vec<f64> {
        std::mem::take(&mut self.spare)
    }

    /// After resampling: the gathered states `x_new` (coordinate-major, from
    /// [`take_spare`](Self::take_spare)) become the particles, the old buffer the
    /// spare, and all weights become equal (log-weight 0). No copy, no allocation.
    pub fn install(&mut self, x_new: Vec<f64>) {
        assert_eq!(x_new.len(), self.x.len(), "install: m n states");
        self.spare = std::mem::replace(&mut self.x, x_new);
        self.reset_weights();
    }

    fn reset_weights(&mut self) {
        // The linear weights are left stale (and flagged): the next step recomputes
        // them, and filling them here would be a pass over the block for nothing.
        self.log_w.fill(0.0);
        self.weights_current = false;
        self.log_w_max = 0.0;
        self.log_sum = (self.range.n as f64).ln();
        self.killed = 0;
    }

    /// Subtracts `shift` from every log-weight (keeps them near 0 over long runs
    /// without resampling; ratios are unchanged).
    pub fn shift_log_weights(&mut self, shift: f64) {
        for w in &mut self.log_w {
            *w -= shift;
        }
        self.log_w_max -= shift;
        self.log_sum -= shift;
    }

    /// The block's path range.
    pub fn range(&self) -> BlockRange {
        self.range
    }

    /// State dimension.
    pub fn dim(&self) -> usize {
        self.m
    }
}

/// Solves `L z = d` by forward substitution (`L` lower triangular `m × m`, `d_r` given
/// by `d(r)`) into `z`, returning `|z|²` (the guided and the tempered moves' densities).
#[inline(always)]
fn solve_lower(l: &[f64], m: usize, d: impl Fn(usize) -> f64, z: &mut [f64]) -> f64 {
    let mut zz = 0.0;
    for r in 0..m {
        let mut acc = d(r);
        for c in 0..r {
            acc -= l[r * m + c] * z[c];
        }
        let v = acc / l[r * m + r];
        z[r] = v;
        zz += v * v;
    }
    zz
}
