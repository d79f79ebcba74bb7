//! The free sampler: the unconstrained process (stnc_02, the paper's Fig. 1).
//!
//! `x₀ ~ N(x̂₀, P₀)`, then `x_{k+1} = x_k + f(t_k, x_k) Δt + L ε_k √Δt` for every path.
//! A path that turns non-finite is counted and dropped from the statistics (or stops
//! the run in strict mode). Its reference is the prediction-only moment equations,
//! exact when `f` is affine.

use crate::em::{
    euler_maruyama, initial_block, mark_non_finite, noise_factor, refresh_noise_factor,
};
use crate::{BlockRange, BlockReport, FailureKind, Reference, SampleError, Sampler, SamplerInfo};
use cito_model::Model;
use cito_paths::BlockNormals;

/// The free sampler.
#[derive(Debug, Clone, Copy, Default)]
pub struct Free;

/// Its registration.
pub static INFO: SamplerInfo = SamplerInfo {
    name: "free",
    about: "the plain process (stnc_02), x₀ ~ N(x̂₀, P₀)",
    reference: Reference::Prediction,
    interacting: false,
    control: false,
};

impl<M: Model> Sampler<M> for Free {
    type Block = FreeBlock;

    fn info(&self) -> &'static SamplerInfo {
        &INFO
    }

    fn init(&self, model: &M, range: BlockRange) -> FreeBlock {
        FreeBlock::init(model, range)
    }

    fn step(
        &self,
        model: &M,
        b: &mut FreeBlock,
        k: usize,
        strict: bool,
    ) -> Result<(), SampleError> {
        b.step(model, k, strict)
    }

    fn report<'a>(&self, b: &'a FreeBlock, _k: usize) -> BlockReport<'a> {
        BlockReport {
            live: (b.n_failed > 0).then_some(&b.live[..]),
            n_failed: b.n_failed,
            ..BlockReport::states(b.range, b.m, &b.x)
        }
    }
}

/// One block of free paths.
#[derive(Debug, Clone)]
pub struct FreeBlock {
    range: BlockRange,
    m: usize,
    /// States, coordinate-major.
    x: Vec<f64>,
    f: Vec<f64>,
    eps: Vec<f64>,
    /// `L √Δt` (of step `k` with a diffusion schedule).
    b: Vec<f64>,
    live: Vec<bool>,
    n_failed: u64,
    normals: BlockNormals,
}

impl FreeBlock {
    /// Paths drawn from `N(x̂₀, P₀)`, each from its own stream.
    pub fn init<M: Model>(model: &M, range: BlockRange) -> Self {
        let spec = model.spec();
        let (m, n) = (spec.dim(), range.n);
        let (normals, x, eps) = initial_block(spec, &range);
        FreeBlock {
            range,
            m,
            x,
            f: vec![0.0; m * n],
            eps,
            b: noise_factor(spec),
            live: vec![true; n],
            n_failed: 0,
            normals,
        }
    }

    /// Advances every path from step `k` to `k + 1`.
    pub fn step<M: Model>(&mut self, model: &M, k: usize, strict: bool) -> Result<(), SampleError> {
        let n = self.range.n;
        self.normals.fill(self.m, &mut self.eps);
        refresh_noise_factor(model.spec(), k, &mut self.b);
        let finite = euler_maruyama(
            model.drift(),
            model.spec(),
            &self.b,
            k,
            &mut self.x,
            &mut self.f,
            &self.eps,
            n,
        );
        if !finite {
            let (newly, first) = mark_non_finite(&self.x, self.m, n, &mut self.live);
            self.n_failed += newly;
            if strict && let Some(i) = first {
                return Err(SampleError::PathFailed {
                    step: k + 1,
                    path: self.range.first_path + i as u64,
                    kind: FailureKind::NonFinite,
                });
            }
        }
        Ok(())
    }
}
