//! The closed-loop update for any dimensions `m`, `n`, `p`: the scratch of one path,
//! one path's prediction + update ([`update_path`], also the reference order of the
//! checks for the batched 2-D kernel), and the block step that runs it path by path
//! with the draw `x ← x̂⁺ + chol(P⁺) ε`.

use super::{ClosedLoopBlock, ClosedLoopSetup};
use crate::kernels::{Dims, cholesky_in_place, cholesky_solve, mul, mul_t, packed_index};
use crate::{FailureKind, SampleError};
use cito_model::dense::add_lower_times;
use cito_model::{Drift, Model, Potential};

/// Scratch of one path update, sized once per block.
#[derive(Debug, Clone)]
pub(crate) struct Scratch {
    pub(crate) x: Vec<f64>,
    pub(crate) f: Vec<f64>,
    pub(crate) jf: Vec<f64>,
    pub(crate) tmp: Vec<f64>,
    pub(crate) pp: Vec<f64>,
    pub(crate) l: Vec<f64>,
    pub(crate) h: Vec<f64>,
    pub(crate) g: Vec<f64>,
    pub(crate) w: Vec<f64>,
    pub(crate) sig: Vec<f64>,
    pub(crate) s: Vec<f64>,
    pub(crate) kt: Vec<f64>,
    pub(crate) nu: Vec<f64>,
    pub(crate) xu: Vec<f64>,
    pub(crate) a: Vec<f64>,
    pub(crate) p: Vec<f64>,
    pub(crate) u: Vec<f64>,
    pub(crate) eps: Vec<f64>,
}

impl Scratch {
    pub(crate) fn new(m: usize, n: usize, p: usize) -> Self {
        let v = |k| vec![0.0; k];
        Scratch {
            x: v(m),
            f: v(m),
            jf: v(m * m),
            tmp: v(m * m.max(n)),
            pp: v(m * m),
            l: v(n),
            h: v(n * m),
            g: v(n),
            w: v(n * n),
            sig: v(n * n),
            s: v(n * n),
            kt: v(n * m),
            nu: v(n),
            xu: v(m),
            a: v(m * m),
            p: v(m * m),
            u: v(p),
            eps: v(m),
        }
    }
}

/// One prediction + update from `(s.x, s.p)` at step `k` with the diffusion
/// covariance `q = Q(t_k)` (`m × m`, evaluated once per step by the caller), leaving
/// `x̂⁺` in `s.xu`, `P⁺` in `s.p` and `u` in `s.u`.
#[inline(always)]
pub(super) fn update_path<D: Dims, M: Model>(
    d: D,
    model: &M,
    pot: &M::Potential,
    g_ctrl: &[f64],
    q: &[f64],
    k: usize,
    s: &mut Scratch,
) -> Result<(), FailureKind> {
    let m = d.m();
    let spec = model.spec();
    let dt = spec.dt;
    let t = spec.time(k);
    model.drift().eval(t, &s.x[..m], &mut s.f[..m]);
    model.drift().jacobian(t, &s.x[..m], &mut s.jf[..m * m]);
    // Prediction.
    for i in 0..m {
        s.xu[i] = s.x[i] + s.f[i] * dt; // x̂⁻, kept in xu until the update adds to it
        for j in 0..m {
            s.jf[i * m + j] = if i == j { 1.0 } else { 0.0 } + s.jf[i * m + j] * dt; // F
        }
    }
    mul(&s.jf[..m * m], &s.p[..m * m], &mut s.tmp[..m * m], m, m, m);
    mul_t(&s.tmp[..m * m], &s.jf[..m * m], &mut s.pp[..m * m], m, m, m);
    for i in 0..m * m {
        s.pp[i] += q[i] * dt;
    }
    update_at_prediction(d, pot, g_ctrl, spec.at(k + 1), dt, s)
}

/// The update of MODEL.md §3 from a given prediction: from `x̂⁻` in `s.xu` and `P⁻`
/// in `s.pp` (read only), with the potential linearised at `x̂⁻` and evaluated at
/// `at` (step `k + 1`), leaves `x̂⁺` in `s.xu`, `P⁺` in `s.p` and `u = G (x̂⁺ − x̂⁻)`
/// in `s.u`. [`update_path`] runs it after its own prediction; the guided weighted
/// proposal runs it from each particle's prediction with `P⁻ = Q Δt`.
#[inline(always)]
pub(crate) fn update_at_prediction<D: Dims, P: Potential>(
    d: D,
    pot: &P,
    g_ctrl: &[f64],
    at: cito_model::At,
    dt: f64,
    s: &mut Scratch,
) -> Result<(), FailureKind> {
    let (m, n, p) = (d.m(), d.n(), d.p());
    // Linearisation of the potential at x̂⁻.
    pot.residual(at, &s.xu[..m], &mut s.l[..n]);
    if !s.l[..n].iter().all(|v| v.is_finite()) {
        return Err(FailureKind::NonFinite);
    }
    let v0 = pot.value(at, &s.l[..n]);
    if v0.is_nan() {
        return Err(FailureKind::NonFinite);
    }
    if v0.is_infinite() {
        return Err(FailureKind::Domain);
    }
    pot.residual_jacobian(at, &s.xu[..m], &mut s.h[..n * m]);
    for v in &mut s.h[..n * m] {
        *v = -*v; // H = −∂l/∂x
    }
    pot.gradient(at, &s.l[..n], &mut s.g[..n]);
    pot.hessian(at, &s.l[..n], &mut s.w[..n * n]);
    // Σ_ν = W⁻¹.
    if !cholesky_in_place(&mut s.w[..n * n], n) {
        return Err(FailureKind::NotPositiveDefinite);
    }
    for i in 0..n * n {
        s.sig[i] = if i % (n + 1) == 0 { 1.0 } else { 0.0 };
    }
    cholesky_solve(&s.w[..n * n], &mut s.sig[..n * n], n, n);
    // S = Σ_ν/Δt + H P⁻ Hᵀ, with tmp = H P⁻ (n × m).
    mul(&s.h[..n * m], &s.pp[..m * m], &mut s.tmp[..n * m], n, m, m);
    mul_t(&s.tmp[..n * m], &s.h[..n * m], &mut s.s[..n * n], n, m, n);
    for i in 0..n * n {
        s.s[i] += s.sig[i] / dt;
    }
    if !cholesky_in_place(&mut s.s[..n * n], n) {
        return Err(FailureKind::NotPositiveDefinite);
    }
    // Kᵀ = S⁻¹ H P⁻ (n × m).
    s.kt[..n * m].copy_from_slice(&s.tmp[..n * m]);
    cholesky_solve(&s.s[..n * n], &mut s.kt[..n * m], n, m);
    // ν = Σ_ν g; x̂⁺ = x̂⁻ + K ν.
    mul(&s.sig[..n * n], &s.g[..n], &mut s.nu[..n], n, n, 1);
    let mut delta = [0.0; 64];
    let delta = if m <= 64 {
        &mut delta[..m]
    } else {
        &mut s.tmp[..m]
    };
    for i in 0..m {
        let mut acc = 0.0;
        for r in 0..n {
            acc += s.kt[r * m + i] * s.nu[r];
        }
        delta[i] = acc;
    }
    // u = G (x̂⁺ − x̂⁻).
    mul(g_ctrl, delta, &mut s.u[..p], p, m, 1);
    for i in 0..m {
        s.xu[i] += delta[i];
    }
    // A = I − K H;  P⁺ = A P⁻ Aᵀ + K (Σ_ν/Δt) Kᵀ.
    for i in 0..m {
        for j in 0..m {
            let mut acc = 0.0;
            for r in 0..n {
                acc += s.kt[r * m + i] * s.h[r * m + j];
            }
            s.a[i * m + j] = if i == j { 1.0 } else { 0.0 } - acc;
        }
    }
    mul(&s.a[..m * m], &s.pp[..m * m], &mut s.tmp[..m * m], m, m, m);
    mul_t(&s.tmp[..m * m], &s.a[..m * m], &mut s.p[..m * m], m, m, m);
    // K (Σ_ν/Δt) Kᵀ with K = Ktᵀ: Σ_{r,q} Kt[r,i] Σ[r,q] Kt[q,j] / Δt.
    mul(
        &s.sig[..n * n],
        &s.kt[..n * m],
        &mut s.tmp[..n * m],
        n,
        n,
        m,
    );
    for i in 0..m {
        for j in 0..m {
            let mut acc = 0.0;
            for r in 0..n {
                acc += s.kt[r * m + i] * s.tmp[r * m + j];
            }
            s.p[i * m + j] += acc / dt;
        }
    }
    for i in 0..m {
        for j in 0..i {
            let v = 0.5 * (s.p[i * m + j] + s.p[j * m + i]);
            s.p[i * m + j] = v;
            s.p[j * m + i] = v;
        }
    }
    if !s.xu[..m]
        .iter()
        .chain(&s.p[..m * m])
        .chain(&s.u[..p])
        .all(|v| v.is_finite())
    {
        return Err(FailureKind::NonFinite);
    }
    Ok(())
}

impl ClosedLoopBlock {
    /// [`step`](ClosedLoopBlock::step) for any other dimensions: [`update_path`] and
    /// the draw, path by path.
    pub(super) fn step_with<D: Dims, M: Model>(
        &mut self,
        d: D,
        model: &M,
        setup: &ClosedLoopSetup,
        k: usize,
        strict: bool,
    ) -> Result<(), SampleError> {
        let pot = model.potential().ok_or(SampleError::NoPotential)?;
        let (m, p, nb) = (d.m(), d.p(), self.range.n);
        self.normals.fill(m, &mut self.eps);
        let q = model.spec().diffusion_at(k);
        let s = &mut self.scratch;
        for i in 0..nb {
            if !self.live[i] {
                continue;
            }
            for a in 0..m {
                s.x[a] = self.x[a * nb + i];
                s.eps[a] = self.eps[a * nb + i];
                for b in a..m {
                    let v = self.cov[packed_index(a, b, m) * nb + i];
                    s.p[a * m + b] = v;
                    s.p[b * m + a] = v;
                }
            }
            let mut result = update_path(d, model, pot, &setup.control, &q, k, s);
            if result.is_ok() {
                // Draw x ← x̂⁺ + chol(P⁺) ε.
                s.a[..m * m].copy_from_slice(&s.p[..m * m]);
                if cholesky_in_place(&mut s.a[..m * m], m) {
                    s.x[..m].copy_from_slice(&s.xu[..m]);
                    add_lower_times(&mut s.x, &s.a, 1.0, &s.eps, m, 1);
                    if !s.x[..m].iter().all(|v| v.is_finite()) {
                        result = Err(FailureKind::NonFinite);
                    }
                } else {
                    result = Err(FailureKind::NotPositiveDefinite);
                }
            }
            match result {
                Ok(()) => {
                    for a in 0..m {
                        self.x[a * nb + i] = s.x[a];
                        for b in a..m {
                            self.cov[packed_index(a, b, m) * nb + i] = s.p[a * m + b];
                        }
                    }
                    for c in 0..p {
                        self.u[c * nb + i] = s.u[c];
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
