//! The closed-loop sampler with a shared covariance (`--covariance shared`): every
//! path uses the covariance and gain of the difference equations along their own
//! mean instead of carrying a covariance of its own.
//!
//! The shared state `(m_k, P_k)` follows `m_{k+1} = x̂⁺(m_k; P_k)`,
//! `P_{k+1} = P⁺(m_k; P_k)`: the closed-loop moment equations' mean and path
//! covariance (MODEL.md §5), which are the difference equations of §3 started at
//! `(x̂₀, P₀)`. Each step runs that one update (`O(m³)`, through
//! [`update_path`](super::general::update_path), once per block: every block computes
//! the same bits), then every path `i`
//!
//! ```text
//! x̂⁻_i = x_i + f(t_k, x_i) Δt,   δ_i = K_k Σ_ν,k ∇V(l(x̂⁻_i)),   u_i = G δ_i,
//! x_i ← x̂⁻_i + δ_i + chol(P⁺_k) ε_i
//! ```
//!
//! (`O(m²)` per path, with the gain at the mean and each path's own residual). In the
//! exact cases (affine `f` and `l`, quadratic `V`, constant `Σ_ν`) `P_k` does not depend
//! on the path, so this is the per-path sampler up to rounding; elsewhere it freezes
//! the covariance at the mean's, which is the approximation `cito validate` measures.

use super::general::{Scratch, update_path};
use super::{ClosedLoopBlock, ClosedLoopSetup};
use crate::kernels::{Dynamic, cholesky_in_place};
use crate::{FailureKind, SampleError};
use cito_model::dense::add_lower_times;
use cito_model::{Drift, Model, Potential};

/// The shared state of one block: `(m_k, P_k)`, the step's gain and the scratch.
#[derive(Debug, Clone)]
pub(super) struct SharedGain {
    mean: Vec<f64>,
    /// `P_k` (`m × m`, row-major).
    cov: Vec<f64>,
    /// `K Σ_ν` of the step (`m × n`).
    gain: Vec<f64>,
    /// `chol(P⁺)` of the step (`m × m`, lower).
    chol: Vec<f64>,
    scratch: Scratch,
    /// Per-path scratch: `f` for the block, `x̂⁻`, `l`, `∇V`, `δ`.
    f: Vec<f64>,
    xm: Vec<f64>,
    l: Vec<f64>,
    g: Vec<f64>,
    delta: Vec<f64>,
    x: Vec<f64>,
    /// The path's normals.
    e: Vec<f64>,
}

impl SharedGain {
    /// The shared state at `(x̂₀, P₀)` for a block of `nb` paths.
    pub(super) fn new(spec: &cito_model::ModelSpec, n_res: usize, nb: usize) -> Self {
        let (m, p) = (spec.dim(), spec.control_dim());
        SharedGain {
            mean: spec.mean0.clone(),
            cov: spec.cov0.clone(),
            gain: vec![0.0; m * n_res],
            chol: vec![0.0; m * m],
            scratch: Scratch::new(m, n_res, p),
            f: vec![0.0; m * nb],
            xm: vec![0.0; m],
            l: vec![0.0; n_res],
            g: vec![0.0; n_res],
            delta: vec![0.0; m],
            x: vec![0.0; m],
            e: vec![0.0; m],
        }
    }

    /// `P_k`, the covariance every path uses.
    pub(super) fn covariance(&self) -> &[f64] {
        &self.cov
    }

    /// One update of the shared state from step `k`: the gain `K Σ_ν`, `chol(P⁺)`,
    /// and `(m_{k+1}, P_{k+1})`.
    fn advance<M: Model>(
        &mut self,
        model: &M,
        pot: &M::Potential,
        control: &[f64],
        k: usize,
    ) -> Result<(), FailureKind> {
        let m = model.spec().dim();
        let (n, p) = (pot.residual_dim(), model.spec().control_dim());
        let s = &mut self.scratch;
        s.x.copy_from_slice(&self.mean);
        s.p.copy_from_slice(&self.cov);
        let q = model.spec().diffusion_at(k);
        update_path(Dynamic { m, n, p }, model, pot, control, &q, k, s)?;
        // K Σ_ν with K = (Kᵀ)ᵀ: (K Σ_ν)_ij = Σ_r Kᵀ_ri Σ_rj.
        for i in 0..m {
            for j in 0..n {
                let mut acc = 0.0;
                for r in 0..n {
                    acc += s.kt[r * m + i] * s.sig[r * n + j];
                }
                self.gain[i * n + j] = acc;
            }
        }
        self.chol.copy_from_slice(&s.p);
        if !cholesky_in_place(&mut self.chol, m) {
            return Err(FailureKind::NotPositiveDefinite);
        }
        self.mean.copy_from_slice(&s.xu);
        self.cov.copy_from_slice(&s.p);
        Ok(())
    }
}

/// One path's step with the shared gain from `x̂⁻` in `sh.xm` and its normals in
/// `sh.e`: leaves the new state in `sh.x` and the control in `u`.
#[inline(always)]
fn shared_path<P: Potential>(
    pot: &P,
    at: cito_model::At,
    control: &[f64],
    sh: &mut SharedGain,
    u: &mut [f64],
) -> Result<(), FailureKind> {
    let (m, n) = (sh.xm.len(), sh.l.len());
    pot.residual(at, &sh.xm, &mut sh.l);
    if !sh.l.iter().all(|v| v.is_finite()) {
        return Err(FailureKind::NonFinite);
    }
    let v = pot.value(at, &sh.l);
    if v.is_nan() {
        return Err(FailureKind::NonFinite);
    }
    if v.is_infinite() {
        return Err(FailureKind::Domain);
    }
    pot.gradient(at, &sh.l, &mut sh.g);
    for a in 0..m {
        let mut acc = 0.0;
        for j in 0..n {
            acc += sh.gain[a * n + j] * sh.g[j];
        }
        sh.delta[a] = acc;
        sh.x[a] = sh.xm[a] + acc;
    }
    for (c, u) in u.iter_mut().enumerate() {
        let mut acc = 0.0;
        for a in 0..m {
            acc += control[c * m + a] * sh.delta[a];
        }
        *u = acc;
    }
    add_lower_times(&mut sh.x, &sh.chol, 1.0, &sh.e, m, 1);
    if !sh.x.iter().all(|v| v.is_finite()) {
        return Err(FailureKind::NonFinite);
    }
    Ok(())
}

impl ClosedLoopBlock {
    /// [`step`](ClosedLoopBlock::step) with the shared covariance: the shared update,
    /// then every live path with the step's gain. If the shared update fails, every
    /// live path fails with it.
    pub(super) fn step_shared<M: Model>(
        &mut self,
        model: &M,
        setup: &ClosedLoopSetup,
        k: usize,
        strict: bool,
    ) -> Result<(), SampleError> {
        let pot = model.potential().ok_or(SampleError::NoPotential)?;
        self.normals.fill(self.m, &mut self.eps);
        let mut sh = self.shared.take().expect("shared state");
        let result = match sh.advance(model, pot, &setup.control, k) {
            Ok(()) => self.shared_paths(model, pot, setup, &mut sh, k, strict),
            Err(kind) => {
                let first = self.live.iter().position(|&l| l);
                for live in &mut self.live {
                    if *live {
                        *live = false;
                        self.n_failed += 1;
                    }
                }
                match first {
                    Some(i) if strict => Err(SampleError::PathFailed {
                        step: k + 1,
                        path: self.range.first_path + i as u64,
                        kind,
                    }),
                    _ => Ok(()),
                }
            }
        };
        self.shared = Some(sh);
        result
    }

    /// The per-path part of [`step_shared`](Self::step_shared).
    fn shared_paths<M: Model>(
        &mut self,
        model: &M,
        pot: &M::Potential,
        setup: &ClosedLoopSetup,
        sh: &mut SharedGain,
        k: usize,
        strict: bool,
    ) -> Result<(), SampleError> {
        let spec = model.spec();
        let (m, p, nb) = (self.m, self.p, self.range.n);
        let (dt, at) = (spec.dt, spec.at(k + 1));
        model
            .drift()
            .eval_block(spec.time(k), &self.x, nb, &mut sh.f);
        let mut u = vec![0.0; p];
        for i in 0..nb {
            if !self.live[i] {
                continue;
            }
            for a in 0..m {
                sh.xm[a] = self.x[a * nb + i] + sh.f[a * nb + i] * dt;
                sh.e[a] = self.eps[a * nb + i];
            }
            match shared_path(pot, at, &setup.control, sh, &mut u) {
                Ok(()) => {
                    for a in 0..m {
                        self.x[a * nb + i] = sh.x[a];
                    }
                    for (c, &v) in u.iter().enumerate() {
                        self.u[c * nb + i] = v;
                    }
                }
                Err(kind) => {
                    self.live[i] = false;
                    self.n_failed += 1;
                    if strict {
                        return Err(SampleError::PathFailed {
                            step: k + 1,
                            path: self.range.first_path + i as u64,
                            kind,
                        });
                    }
                }
            }
        }
        Ok(())
    }
}
