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

/// Paths per chunk of the per-path part: its structure-of-arrays scratch
/// (`(3m + 2n + p + 1) · CHUNK` values) stays in the L1/L2 cache at m = 40.
const CHUNK: usize = 64;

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
    /// `f` for the block.
    f: Vec<f64>,
    /// One chunk of `c ≤ CHUNK` paths, structure of arrays (`[a * c + i]`): `x̂⁻`
    /// and then the new state, `l`, `V`, `∇V`, `δ`, the normals and the controls.
    x: Vec<f64>,
    l: Vec<f64>,
    v: Vec<f64>,
    g: Vec<f64>,
    delta: Vec<f64>,
    e: Vec<f64>,
    u: Vec<f64>,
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
            x: vec![0.0; m * CHUNK],
            l: vec![0.0; n_res * CHUNK],
            v: vec![0.0; CHUNK],
            g: vec![0.0; n_res * CHUNK],
            delta: vec![0.0; m * CHUNK],
            e: vec![0.0; m * CHUNK],
            u: vec![0.0; p * CHUNK],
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

/// The step of `c ≤ CHUNK` paths with the shared gain, from `x̂⁻` in `sh.x` and
/// their normals in `sh.e` (structure of arrays with stride `c`): leaves the new
/// states in `sh.x`, the controls in `sh.u`, and the failure of each path that
/// fails in `failed`. Each path's sums run in the order of the per-path formulas
/// (`δ = (K Σ_ν) ∇V`, `u = G δ`, `x = x̂⁻ + δ + chol(P⁺) ε`), so vectorising across
/// the paths changes no bit.
fn shared_chunk<P: Potential>(
    pot: &P,
    at: cito_model::At,
    control: &[f64],
    sh: &mut SharedGain,
    c: usize,
    failed: &mut [Option<FailureKind>],
) {
    let (m, n, p) = (sh.mean.len(), sh.l.len() / CHUNK, sh.u.len() / CHUNK);
    let (x, l, v, g) = (&mut sh.x[..m * c], &mut sh.l, &mut sh.v, &mut sh.g);
    pot.gradient_block(at, m, x, c, l, v, g);
    for (i, f) in failed[..c].iter_mut().enumerate() {
        *f = if !(0..n).all(|j| l[j * c + i].is_finite()) || v[i].is_nan() {
            Some(FailureKind::NonFinite)
        } else if v[i].is_infinite() {
            Some(FailureKind::Domain)
        } else {
            None
        };
    }
    for a in 0..m {
        let da = &mut sh.delta[a * c..(a + 1) * c];
        da.fill(0.0);
        for j in 0..n {
            let k = sh.gain[a * n + j];
            for (d, gj) in da.iter_mut().zip(&g[j * c..(j + 1) * c]) {
                *d += k * gj;
            }
        }
        for (x, d) in x[a * c..(a + 1) * c].iter_mut().zip(da.iter()) {
            *x += d;
        }
    }
    for r in 0..p {
        let ur = &mut sh.u[r * c..(r + 1) * c];
        ur.fill(0.0);
        for a in 0..m {
            let k = control[r * m + a];
            for (u, d) in ur.iter_mut().zip(&sh.delta[a * c..(a + 1) * c]) {
                *u += k * d;
            }
        }
    }
    add_lower_times(x, &sh.chol, 1.0, &sh.e[..m * c], m, c);
    for (i, f) in failed[..c].iter_mut().enumerate() {
        if f.is_none() && !(0..m).all(|a| x[a * c + i].is_finite()) {
            *f = Some(FailureKind::NonFinite);
        }
    }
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

    /// The per-path part of [`step_shared`](Self::step_shared), [`CHUNK`] paths at
    /// a time. Dead paths run along on their last state; their results are not
    /// stored.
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
        let mut failed = [None; CHUNK];
        for i0 in (0..nb).step_by(CHUNK) {
            let c = CHUNK.min(nb - i0);
            for a in 0..m {
                let (row, lane) = (a * nb + i0, a * c);
                for i in 0..c {
                    sh.x[lane + i] = self.x[row + i] + sh.f[row + i] * dt;
                    sh.e[lane + i] = self.eps[row + i];
                }
            }
            shared_chunk(pot, at, &setup.control, sh, c, &mut failed);
            for i in 0..c {
                if !self.live[i0 + i] {
                    continue;
                }
                match failed[i] {
                    None => {
                        for a in 0..m {
                            self.x[a * nb + i0 + i] = sh.x[a * c + i];
                        }
                        for r in 0..p {
                            self.u[r * nb + i0 + i] = sh.u[r * c + i];
                        }
                    }
                    Some(kind) => {
                        self.live[i0 + i] = false;
                        self.n_failed += 1;
                        if strict {
                            return Err(SampleError::PathFailed {
                                step: k + 1,
                                path: self.range.first_path + (i0 + i) as u64,
                                kind,
                            });
                        }
                    }
                }
            }
        }
        Ok(())
    }
}
