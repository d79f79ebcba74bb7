//! The closed-loop sampler: the paper's sample paths (Figs. 2–7, MODEL.md §4.3).
//!
//! Every path starts at `x̂₀` carrying `P_i = P₀` (or, by option, `x₀ ~ N(x̂₀, P₀)`).
//! Each step runs prediction + update (with the counter term) from the path's own
//! state, with the Jacobians at its own state:
//!
//! ```text
//! x̂⁻ = x_i + f(t_k, x_i) Δt,   P⁻ = F P_i Fᵀ + Q(t_k) Δt
//! S = Σ_ν/Δt + H P⁻ Hᵀ,   K = P⁻ Hᵀ S⁻¹,   x̂⁺ = x̂⁻ + K Σ_ν g
//! P⁺ = (I − KH) P⁻ (I − KH)ᵀ + K (Σ_ν/Δt) Kᵀ,   u_i = G (x̂⁺ − x̂⁻)
//! ```
//!
//! records `u_i`, draws `x_i ← N(x̂⁺, P⁺)` and keeps `P_i ← P⁺`. A path whose update
//! fails (domain, not positive definite, non-finite) is counted and dropped from the
//! statistics from then on, or stops the run in strict mode. Without a potential `P_i`
//! only grows, so such a model is refused.
//!
//! The 2-D case with a 2-D residual and control (all the paper's scenarios) runs a
//! batched structure-of-arrays kernel over chunks of paths: the model is called once
//! per chunk ([`Drift::eval_jacobian_block`], [`Potential::linearize_block`], so the
//! time-dependent parts such as `sin(ωt)` and `d(t)` are computed once), then the
//! 2 × 2 Riccati algebra runs lane by lane in branch-free code that vectorises;
//! failures become a per-lane code handled after the chunk. Other dimensions run the
//! per-path kernel of [`crate::kernels`] with run-time dimensions. Both are tested
//! against the faer reference of `cito-moments` (`tests/kernel_vs_moments.rs`).
//!
//! This module holds the sampler, its per-run constants and the block with its public
//! API; the kernels live in
//!
//! - `general`: the per-path update for any dimensions and the block step running it;
//! - `riccati2`: the batched 2 × 2 structure-of-arrays kernel and its block step;
//! - `failure`: the per-lane failure codes of the batched kernel.
//!
//! [`Drift::eval_jacobian_block`]: cito_model::Drift::eval_jacobian_block

mod failure;
mod general;
mod riccati2;

use crate::kernels::{Dynamic, cholesky_in_place, packed_index};
use crate::{BlockRange, BlockReport, FailureKind, Reference, SampleError, Sampler, SamplerInfo};
use cito_model::{Model, Potential};
use cito_paths::BlockNormals;
use failure::failure_kind;
use general::{Scratch, update_path};
use riccati2::{Chunk2, Consts2, Lanes2, chunk_2x2};

/// The closed-loop sampler (its per-run constants: the control map and the start).
#[derive(Debug, Clone)]
pub struct ClosedLoop {
    setup: ClosedLoopSetup,
}

/// Its registration.
pub static INFO: SamplerInfo = SamplerInfo {
    name: "closed-loop",
    about: "each path carries its own covariance and control input (the paper's figures)",
    reference: Reference::ClosedLoop,
    interacting: false,
    control: true,
};

impl ClosedLoop {
    /// Checks that the model has a potential and precomputes the control map.
    /// `drawn`: start paths from `N(x̂₀, P₀)` instead of at `x̂₀`.
    pub fn new<M: Model>(model: &M, drawn: bool) -> Result<Self, SampleError> {
        Ok(ClosedLoop {
            setup: ClosedLoopSetup::new(model, drawn)?,
        })
    }

    /// The per-run constants.
    pub fn setup(&self) -> &ClosedLoopSetup {
        &self.setup
    }
}

impl<M: Model> Sampler<M> for ClosedLoop {
    type Block = ClosedLoopBlock;

    fn info(&self) -> &'static SamplerInfo {
        &INFO
    }

    fn init(&self, model: &M, range: BlockRange) -> ClosedLoopBlock {
        ClosedLoopBlock::init(model, &self.setup, range)
    }

    fn step(
        &self,
        model: &M,
        b: &mut ClosedLoopBlock,
        k: usize,
        strict: bool,
    ) -> Result<(), SampleError> {
        b.step(model, &self.setup, k, strict)
    }

    /// The live paths' states and, after the first step, their controls.
    fn report<'a>(&self, b: &'a ClosedLoopBlock, k: usize) -> BlockReport<'a> {
        BlockReport {
            live: (b.n_failed > 0).then_some(&b.live[..]),
            control: (k > 0).then_some(&b.u[..]),
            n_failed: b.n_failed,
            ..BlockReport::states(b.range, b.m, &b.x)
        }
    }
}

/// The per-run constants of the update: `G = R⁻¹Bᵀ(BR⁻¹Bᵀ)⁻¹` (`p × m`, row-major).
#[derive(Debug, Clone)]
pub struct ClosedLoopSetup {
    control: Vec<f64>,
    drawn: bool,
}

impl ClosedLoopSetup {
    /// Checks that the model has a potential and precomputes the control map.
    /// `drawn`: start paths from `N(x̂₀, P₀)` instead of at `x̂₀`.
    pub fn new<M: Model>(model: &M, drawn: bool) -> Result<Self, SampleError> {
        if model.potential().is_none() {
            return Err(SampleError::NoPotential);
        }
        let spec = model.spec();
        let g = cito_moments::ControlMap::new(spec);
        let (p, m) = (spec.control_dim(), spec.dim());
        let control = (0..p * m).map(|k| g.matrix()[(k / m, k % m)]).collect();
        Ok(ClosedLoopSetup { control, drawn })
    }
}

/// The result of one noise-free closed-loop update of a single path
/// ([`ClosedLoopBlock::update_single`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SingleUpdate {
    /// `x̂⁺` (length `m`).
    pub mean: Vec<f64>,
    /// `P⁺` (`m × m`, row-major).
    pub cov: Vec<f64>,
    /// The control input `u` (length `p`).
    pub control: Vec<f64>,
}

/// One block of closed-loop paths.
#[derive(Debug, Clone)]
pub struct ClosedLoopBlock {
    range: BlockRange,
    m: usize,
    n_res: usize,
    p: usize,
    x: Vec<f64>,
    /// Packed upper triangles of the path covariances, `m(m+1)/2` arrays of `n`.
    cov: Vec<f64>,
    u: Vec<f64>,
    eps: Vec<f64>,
    live: Vec<bool>,
    n_failed: u64,
    normals: BlockNormals,
    scratch: Scratch,
    /// Scratch of the batched kernel (`m = n = p = 2` only).
    chunk: Option<Chunk2>,
}

impl ClosedLoopBlock {
    /// Paths at `x̂₀` (or drawn from `N(x̂₀, P₀)`), each carrying `P₀`.
    pub fn init<M: Model>(model: &M, setup: &ClosedLoopSetup, range: BlockRange) -> Self {
        let spec = model.spec();
        let (m, n) = (spec.dim(), range.n);
        let n_res = model.potential().map_or(0, |p| p.residual_dim());
        let p = spec.control_dim();
        let mut normals = BlockNormals::new(range.seed, range.first_path, n);
        let start = if setup.drawn {
            crate::em::Start::Drawn
        } else {
            crate::em::Start::Point(&spec.mean0)
        };
        let (x, eps) = crate::em::start_states(spec, &mut normals, start, n);
        let packed = m * (m + 1) / 2;
        let mut cov = vec![0.0; packed * n];
        for i in 0..m {
            for j in i..m {
                cov[packed_index(i, j, m) * n..][..n].fill(spec.cov0[i * m + j]);
            }
        }
        ClosedLoopBlock {
            range,
            m,
            n_res,
            p,
            x,
            cov,
            u: vec![0.0; p * n],
            eps,
            live: vec![true; n],
            n_failed: 0,
            normals,
            scratch: Scratch::new(m, n_res, p),
            chunk: ((m, n_res, p) == (2, 2, 2)).then(Chunk2::new),
        }
    }

    /// A test hook: one noise-free step `k → k + 1` of a single path at state `x`
    /// carrying covariance `p` (`m × m`, row-major), through the same kernel that
    /// [`step`](Self::step) runs for this model's dimensions. Returns `x̂⁺`, `P⁺` and
    /// `u`, or the failure that would drop the path.
    pub fn update_single<M: Model>(
        model: &M,
        setup: &ClosedLoopSetup,
        k: usize,
        x: &[f64],
        p: &[f64],
    ) -> Result<SingleUpdate, FailureKind> {
        let pot = model
            .potential()
            .expect("ClosedLoopSetup checked the potential");
        let m = model.spec().dim();
        let (n_res, np) = (pot.residual_dim(), model.spec().control_dim());
        assert!(x.len() == m && p.len() == m * m, "x is m, p is m × m");
        if (m, n_res, np) == (2, 2, 2) {
            let c = Consts2::new(model.spec(), &setup.control, k);
            let mut sc = Chunk2::new();
            let (mut xa, mut xb) = ([x[0]], [x[1]]);
            let (mut p00, mut p01, mut p11) = ([p[0]], [0.5 * (p[1] + p[2])], [p[3]]);
            let (mut ua, mut ub) = ([0.0], [0.0]);
            let zero = [0.0];
            let lanes = Lanes2 {
                x: [&mut xa, &mut xb],
                cov: [&mut p00, &mut p01, &mut p11],
                u: [&mut ua, &mut ub],
                eps: [&zero, &zero],
            };
            chunk_2x2(model, pot, &c, k, &mut sc, lanes);
            return match sc.code[0] {
                0 => Ok(SingleUpdate {
                    mean: vec![xa[0], xb[0]],
                    cov: vec![p00[0], p01[0], p01[0], p11[0]],
                    control: vec![ua[0], ub[0]],
                }),
                code => Err(failure_kind(code)),
            };
        }
        let d = Dynamic { m, n: n_res, p: np };
        let mut s = Scratch::new(m, n_res, np);
        s.x.copy_from_slice(x);
        s.p.copy_from_slice(p);
        let q = model.spec().diffusion_at(k);
        update_path(d, model, pot, &setup.control, &q, k, &mut s)?;
        s.a.copy_from_slice(&s.p);
        if !cholesky_in_place(&mut s.a, m) {
            return Err(FailureKind::NotPositiveDefinite);
        }
        Ok(SingleUpdate {
            mean: s.xu,
            cov: s.p,
            control: s.u,
        })
    }

    /// Advances every live path from step `k` to `k + 1`.
    pub fn step<M: Model>(
        &mut self,
        model: &M,
        setup: &ClosedLoopSetup,
        k: usize,
        strict: bool,
    ) -> Result<(), SampleError> {
        match (self.m, self.n_res, self.p) {
            (2, 2, 2) => self.step_2x2(model, setup, k, strict),
            (m, n, p) => self.step_with(Dynamic { m, n, p }, model, setup, k, strict),
        }
    }

    /// The path covariance of block-local path `i` (`m × m`, row-major).
    pub fn path_covariance(&self, i: usize) -> Vec<f64> {
        let (m, n) = (self.m, self.range.n);
        let mut out = vec![0.0; m * m];
        for a in 0..m {
            for b in a..m {
                let v = self.cov[packed_index(a, b, m) * n + i];
                out[a * m + b] = v;
                out[b * m + a] = v;
            }
        }
        out
    }

    /// The block's path range.
    pub fn range(&self) -> BlockRange {
        self.range
    }
}
