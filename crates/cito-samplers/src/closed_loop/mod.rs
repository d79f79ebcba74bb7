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
//! failures become a per-lane code handled after the chunk. The other square cases up
//! to m = 8 (and m = 2 with a scalar residual) run the same scheme generically: the
//! lane kernel, const-generic in `(m, n)`, whose arithmetic is the per-path kernel's
//! operation for operation (so its bits are the per-path kernel's). Other dimensions
//! run the per-path kernel of [`crate::kernels`] with run-time dimensions. All are
//! tested against the faer reference of `cito-moments` (`tests/kernel_vs_moments.rs`).
//!
//! This module holds the sampler, its per-run constants and the block with its public
//! API; the kernels live in
//!
//! - `general`: the per-path update for any dimensions and the block step running it;
//! - `riccati2`: the batched 2 × 2 structure-of-arrays kernel and its block step;
//! - `lanes`: the batched kernel for small `(m, n)`, const-generic, and its block step;
//! - `failure`: the per-lane failure codes of the batched kernel.
//!
//! [`Drift::eval_jacobian_block`]: cito_model::Drift::eval_jacobian_block

mod faer_path;
mod failure;
pub(crate) mod general;
mod lanes;
mod riccati2;
mod shared;

use crate::kernels::{Dynamic, cholesky_in_place, packed_index};
use crate::{BlockRange, BlockReport, FailureKind, Reference, SampleError, Sampler, SamplerInfo};
use cito_model::{Model, Potential};
use cito_paths::BlockNormals;
use faer_path::{FAER_MIN, FaerScratch, update_path_faer};
use failure::failure_kind;
use general::{Scratch, update_path};
use lanes::{ChunkLanes, LaneConsts, model_calls, update_single_lanes};
use riccati2::{Chunk2, Consts2, Lanes2, chunk_2x2};
use shared::SharedGain;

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

/// Which covariance the paths use (`cito run --covariance`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Covariance {
    /// Every path carries its own covariance (the paper's sampler, `O(m³)` per path).
    #[default]
    PerPath,
    /// Every path uses the covariance and gain of the difference equations along their
    /// own mean (`O(m³)` per step, `O(m²)` per path; see the `shared` module).
    Shared,
}

impl Covariance {
    /// The names on the command line, in this order.
    pub const NAMES: [&'static str; 2] = ["per-path", "shared"];

    /// The name on the command line and in the metadata.
    pub fn name(self) -> &'static str {
        match self {
            Covariance::PerPath => Self::NAMES[0],
            Covariance::Shared => Self::NAMES[1],
        }
    }
}

impl std::str::FromStr for Covariance {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "per-path" => Ok(Covariance::PerPath),
            "shared" => Ok(Covariance::Shared),
            other => Err(format!(
                "unknown covariance `{other}`; valid values are {}",
                Self::NAMES.join(", ")
            )),
        }
    }
}

impl ClosedLoop {
    /// Checks that the model has a potential and precomputes the control map.
    /// `drawn`: start paths from `N(x̂₀, P₀)` instead of at `x̂₀`.
    pub fn new<M: Model>(model: &M, drawn: bool) -> Result<Self, SampleError> {
        Self::with_covariance(model, drawn, Covariance::PerPath)
    }

    /// [`new`](Self::new) with the choice of covariance.
    pub fn with_covariance<M: Model>(
        model: &M,
        drawn: bool,
        covariance: Covariance,
    ) -> Result<Self, SampleError> {
        let mut setup = ClosedLoopSetup::new(model, drawn)?;
        setup.covariance = covariance;
        Ok(ClosedLoop { setup })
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
    covariance: Covariance,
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
        Ok(ClosedLoopSetup {
            control,
            drawn,
            covariance: Covariance::PerPath,
        })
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
    /// Scratch of the lane kernel (the dimensions of [`lane_kernel`] only).
    lanes: Option<ChunkLanes>,
    /// The shared covariance and gain (`Covariance::Shared` only; `cov` is then empty).
    shared: Option<SharedGain>,
    /// Scratch of the faer kernel (`m ≥ FAER_MIN` only).
    faer: Option<FaerScratch>,
}

/// Whether `(m, n, p)` run the lane kernel of [`lanes`] (instantiated for these
/// `(m, n)`, any `p`): every square case up to 8 and the 2-D state with a scalar
/// residual. `(2, 2, 2)` has the dedicated 2 × 2 kernel.
fn lane_kernel(m: usize, n: usize, p: usize) -> bool {
    (m, n, p) != (2, 2, 2)
        && matches!(
            (m, n),
            (2, 1) | (2, 2) | (3, 3) | (4, 4) | (5, 5) | (6, 6) | (7, 7) | (8, 8)
        )
}

/// Runs `$body` with the const generics `M`, `N` of the lane kernel for `(m, n)`
/// (one of [`lane_kernel`]'s cases).
macro_rules! with_lane_dims {
    ($m:expr, $n:expr, |$cm:ident, $cn:ident| $body:expr) => {
        match ($m, $n) {
            (2, 1) => {
                const $cm: usize = 2;
                const $cn: usize = 1;
                $body
            }
            (2, 2) => {
                const $cm: usize = 2;
                const $cn: usize = 2;
                $body
            }
            (3, 3) => {
                const $cm: usize = 3;
                const $cn: usize = 3;
                $body
            }
            (4, 4) => {
                const $cm: usize = 4;
                const $cn: usize = 4;
                $body
            }
            (5, 5) => {
                const $cm: usize = 5;
                const $cn: usize = 5;
                $body
            }
            (6, 6) => {
                const $cm: usize = 6;
                const $cn: usize = 6;
                $body
            }
            (7, 7) => {
                const $cm: usize = 7;
                const $cn: usize = 7;
                $body
            }
            (8, 8) => {
                const $cm: usize = 8;
                const $cn: usize = 8;
                $body
            }
            _ => unreachable!("lane_kernel admits only these dimensions"),
        }
    };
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
        let shared = setup.covariance == Covariance::Shared;
        let packed = if shared { 0 } else { m * (m + 1) / 2 };
        let mut cov = vec![0.0; packed * n];
        for i in 0..m {
            for j in i..m {
                if !shared {
                    cov[packed_index(i, j, m) * n..][..n].fill(spec.cov0[i * m + j]);
                }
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
            chunk: (!shared && (m, n_res, p) == (2, 2, 2)).then(Chunk2::new),
            lanes: (!shared && lane_kernel(m, n_res, p)).then(|| ChunkLanes::new(m, n_res, p)),
            shared: shared.then(|| SharedGain::new(spec, n_res, n)),
            faer: (!shared && m >= FAER_MIN).then(|| FaerScratch::new(m, n_res, p)),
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
        if lane_kernel(m, n_res, np) {
            let consts = LaneConsts::new(model.spec(), &setup.control, k);
            let mut calls = |sc: &mut ChunkLanes| model_calls(model, pot, k, m, sc);
            let (mean, cov, control) = with_lane_dims!(m, n_res, |CM, CN| {
                update_single_lanes::<CM, CN>(&consts, &mut calls, x, p)?
            });
            return Ok(SingleUpdate { mean, cov, control });
        }
        if m >= FAER_MIN {
            let mut s = FaerScratch::new(m, n_res, np);
            s.x.copy_from_slice(x);
            for (i, v) in p.iter().enumerate() {
                s.p[(i / m, i % m)] = *v;
            }
            let q = model.spec().diffusion_at(k);
            update_path_faer(model, pot, &setup.control, &q, k, &mut s)?;
            return Ok(SingleUpdate {
                mean: s.xu,
                cov: (0..m * m).map(|i| s.p[(i / m, i % m)]).collect(),
                control: s.u,
            });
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
        if self.shared.is_some() {
            return self.step_shared(model, setup, k, strict);
        }
        match (self.m, self.n_res, self.p) {
            (2, 2, 2) if self.chunk.is_some() => self.step_2x2(model, setup, k, strict),
            (m, n, _) if self.lanes.is_some() => {
                let pot = model.potential().ok_or(SampleError::NoPotential)?;
                let consts = LaneConsts::new(model.spec(), &setup.control, k);
                let mut calls = |sc: &mut ChunkLanes| model_calls(model, pot, k, m, sc);
                with_lane_dims!(m, n, |CM, CN| {
                    self.step_lanes::<CM, CN>(&consts, &mut calls, k, strict)
                })
            }
            _ if self.faer.is_some() => self.step_faer(model, setup, k, strict),
            (m, n, p) => self.step_with(Dynamic { m, n, p }, model, setup, k, strict),
        }
    }

    /// A test hook: from now on this block runs the per-path kernel whatever its
    /// dimensions, so that tests can compare the batched kernels with it bit for bit.
    #[doc(hidden)]
    pub fn use_per_path_kernel(&mut self) {
        self.chunk = None;
        self.lanes = None;
        self.faer = None;
    }

    /// The states of the block (`m` columns of `n`, structure of arrays), the packed
    /// upper triangles of the path covariances (`m(m+1)/2` columns), the controls
    /// (`p` columns) and which paths are live: a test hook for bit comparisons.
    #[doc(hidden)]
    pub fn raw_state(&self) -> (&[f64], &[f64], &[f64], &[bool]) {
        (&self.x, &self.cov, &self.u, &self.live)
    }

    /// The path covariance of block-local path `i` (`m × m`, row-major).
    pub fn path_covariance(&self, i: usize) -> Vec<f64> {
        let (m, n) = (self.m, self.range.n);
        if let Some(sh) = &self.shared {
            return sh.covariance().to_vec();
        }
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
