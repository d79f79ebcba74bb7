//! The closed-loop update for large state dimensions (`m ≥ FAER_MIN`): the per-path
//! prediction + update of [`update_path`](super::general::update_path) with every
//! matrix product, Cholesky factor and solve done by faer's in-place routines on
//! scratch allocated once per block. Below `FAER_MIN` a faer call's fixed cost
//! (about 40 ns) outweighs its speed; above it the plain loops of the per-path kernel,
//! whose every sum is one serial chain, are many times slower.
//!
//! faer's products sum in their own order, so the bits differ from the per-path
//! kernel's (within rounding); the tests compare both with the faer reference of
//! `cito-moments`.

use super::{ClosedLoopBlock, ClosedLoopSetup};
use crate::kernels::packed_index;
use crate::{FailureKind, SampleError};
use cito_model::{Drift, Model, Potential};
use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, Par};

/// The smallest state dimension that runs this kernel.
pub(super) const FAER_MIN: usize = 16;

/// Scratch of one path update, sized once per block.
pub(super) struct FaerScratch {
    pub(super) x: Vec<f64>,
    f: Vec<f64>,
    jac: Vec<f64>,
    /// `F = I + J Δt`.
    tr: Mat<f64>,
    /// `P` on entry, `P⁺` on exit.
    pub(super) p: Mat<f64>,
    tmp: Mat<f64>,
    pp: Mat<f64>,
    pub(super) xu: Vec<f64>,
    l: Vec<f64>,
    dl: Vec<f64>,
    h: Mat<f64>,
    grad: Vec<f64>,
    g: Mat<f64>,
    wbuf: Vec<f64>,
    w: Mat<f64>,
    sig: Mat<f64>,
    s: Mat<f64>,
    hp: Mat<f64>,
    kt: Mat<f64>,
    nu: Mat<f64>,
    delta: Mat<f64>,
    a: Mat<f64>,
    skt: Mat<f64>,
    pub(super) chol: Mat<f64>,
    pub(super) u: Vec<f64>,
    stack: MemBuffer,
}

impl std::fmt::Debug for FaerScratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FaerScratch")
            .field("m", &self.x.len())
            .field("n", &self.l.len())
            .finish_non_exhaustive()
    }
}

impl Clone for FaerScratch {
    fn clone(&self) -> Self {
        FaerScratch::new(self.x.len(), self.l.len(), self.u.len())
    }
}

impl FaerScratch {
    pub(super) fn new(m: usize, n: usize, p: usize) -> Self {
        let z = |r, c| Mat::<f64>::zeros(r, c);
        let req = StackReq::any_of(&[
            llt::factor::cholesky_in_place_scratch::<f64>(m.max(n), Par::Seq, Default::default()),
            llt::solve::solve_in_place_scratch::<f64>(m.max(n), m.max(n), Par::Seq),
        ]);
        FaerScratch {
            x: vec![0.0; m],
            f: vec![0.0; m],
            jac: vec![0.0; m * m],
            tr: z(m, m),
            p: z(m, m),
            tmp: z(m, m),
            pp: z(m, m),
            xu: vec![0.0; m],
            l: vec![0.0; n],
            dl: vec![0.0; n * m],
            h: z(n, m),
            grad: vec![0.0; n],
            g: z(n, 1),
            wbuf: vec![0.0; n * n],
            w: z(n, n),
            sig: z(n, n),
            s: z(n, n),
            hp: z(n, m),
            kt: z(n, m),
            nu: z(n, 1),
            delta: z(m, 1),
            a: z(m, m),
            skt: z(n, m),
            chol: z(m, m),
            u: vec![0.0; p],
            stack: MemBuffer::new(req),
        }
    }
}

/// In-place lower Cholesky factor (faer); `false` when not positive definite or a
/// pivot is not finite.
fn factor(mut a: MatMut<'_, f64>, stack: &mut MemBuffer) -> bool {
    let n = a.nrows();
    let ok = llt::factor::cholesky_in_place(
        a.as_mut(),
        Default::default(),
        Par::Seq,
        MemStack::new(stack),
        Default::default(),
    )
    .is_ok();
    ok && (0..n).all(|i| a[(i, i)].is_finite() && a[(i, i)] > 0.0)
}

/// `c += alpha a b` (or `=` with `Accum::Replace`).
fn mm(
    c: MatMut<'_, f64>,
    acc: Accum,
    a: faer::MatRef<'_, f64>,
    b: faer::MatRef<'_, f64>,
    alpha: f64,
) {
    matmul(c, acc, a, b, alpha, Par::Seq);
}

/// One prediction + update from `(s.x, s.p)` at step `k` with `q = Q(t_k)`, then the
/// factor `chol(P⁺)` in `s.chol`: leaves `x̂⁺` in `s.xu`, `P⁺` in `s.p` and `u` in
/// `s.u`. The checks and their order are the per-path kernel's.
pub(super) fn update_path_faer<M: Model>(
    model: &M,
    pot: &M::Potential,
    g_ctrl: &[f64],
    q: &[f64],
    k: usize,
    s: &mut FaerScratch,
) -> Result<(), FailureKind> {
    let spec = model.spec();
    let (m, n, p) = (spec.dim(), pot.residual_dim(), spec.control_dim());
    let (dt, t) = (spec.dt, spec.time(k));
    model.drift().eval(t, &s.x, &mut s.f);
    model.drift().jacobian(t, &s.x, &mut s.jac);
    // Prediction: x̂⁻ (kept in xu), F, P⁻ = F P Fᵀ + Q Δt.
    for i in 0..m {
        s.xu[i] = s.x[i] + s.f[i] * dt;
        for j in 0..m {
            s.tr[(i, j)] = if i == j { 1.0 } else { 0.0 } + s.jac[i * m + j] * dt;
            s.pp[(i, j)] = q[i * m + j] * dt;
        }
    }
    mm(
        s.tmp.as_mut(),
        Accum::Replace,
        s.tr.as_ref(),
        s.p.as_ref(),
        1.0,
    );
    mm(
        s.pp.as_mut(),
        Accum::Add,
        s.tmp.as_ref(),
        s.tr.transpose(),
        1.0,
    );
    // Linearisation of the potential at x̂⁻.
    let at = spec.at(k + 1);
    pot.residual(at, &s.xu, &mut s.l);
    if !s.l.iter().all(|v| v.is_finite()) {
        return Err(FailureKind::NonFinite);
    }
    let v0 = pot.value(at, &s.l);
    if v0.is_nan() {
        return Err(FailureKind::NonFinite);
    }
    if v0.is_infinite() {
        return Err(FailureKind::Domain);
    }
    pot.residual_jacobian(at, &s.xu, &mut s.dl);
    pot.gradient(at, &s.l, &mut s.grad);
    pot.hessian(at, &s.l, &mut s.wbuf);
    for r in 0..n {
        s.g[(r, 0)] = s.grad[r];
        for c in 0..m {
            s.h[(r, c)] = -s.dl[r * m + c];
        }
        for c in 0..n {
            s.w[(r, c)] = s.wbuf[r * n + c];
            s.sig[(r, c)] = if r == c { 1.0 } else { 0.0 };
        }
    }
    // Σ_ν = W⁻¹.
    if !factor(s.w.as_mut(), &mut s.stack) {
        return Err(FailureKind::NotPositiveDefinite);
    }
    llt::solve::solve_in_place(
        s.w.as_ref(),
        s.sig.as_mut(),
        Par::Seq,
        MemStack::new(&mut s.stack),
    );
    // S = Σ_ν/Δt + H P⁻ Hᵀ.
    mm(
        s.hp.as_mut(),
        Accum::Replace,
        s.h.as_ref(),
        s.pp.as_ref(),
        1.0,
    );
    for r in 0..n {
        for c in 0..n {
            s.s[(r, c)] = s.sig[(r, c)] / dt;
        }
    }
    mm(
        s.s.as_mut(),
        Accum::Add,
        s.hp.as_ref(),
        s.h.transpose(),
        1.0,
    );
    if !factor(s.s.as_mut(), &mut s.stack) {
        return Err(FailureKind::NotPositiveDefinite);
    }
    // Kᵀ = S⁻¹ H P⁻.
    s.kt.copy_from(&s.hp);
    llt::solve::solve_in_place(
        s.s.as_ref(),
        s.kt.as_mut(),
        Par::Seq,
        MemStack::new(&mut s.stack),
    );
    // ν = Σ_ν g; δ = K ν; u = G δ; x̂⁺ = x̂⁻ + δ.
    mm(
        s.nu.as_mut(),
        Accum::Replace,
        s.sig.as_ref(),
        s.g.as_ref(),
        1.0,
    );
    mm(
        s.delta.as_mut(),
        Accum::Replace,
        s.kt.transpose(),
        s.nu.as_ref(),
        1.0,
    );
    for (c, u) in s.u[..p].iter_mut().enumerate() {
        *u = (0..m).map(|i| g_ctrl[c * m + i] * s.delta[(i, 0)]).sum();
    }
    for i in 0..m {
        s.xu[i] += s.delta[(i, 0)];
    }
    // A = I − K H;  P⁺ = A P⁻ Aᵀ + K (Σ_ν/Δt) Kᵀ.
    for i in 0..m {
        for j in 0..m {
            s.a[(i, j)] = if i == j { 1.0 } else { 0.0 };
        }
    }
    mm(
        s.a.as_mut(),
        Accum::Add,
        s.kt.transpose(),
        s.h.as_ref(),
        -1.0,
    );
    mm(
        s.tmp.as_mut(),
        Accum::Replace,
        s.a.as_ref(),
        s.pp.as_ref(),
        1.0,
    );
    mm(
        s.p.as_mut(),
        Accum::Replace,
        s.tmp.as_ref(),
        s.a.transpose(),
        1.0,
    );
    mm(
        s.skt.as_mut(),
        Accum::Replace,
        s.sig.as_ref(),
        s.kt.as_ref(),
        1.0,
    );
    mm(
        s.p.as_mut(),
        Accum::Add,
        s.kt.transpose(),
        s.skt.as_ref(),
        1.0 / dt,
    );
    for i in 0..m {
        for j in 0..i {
            let v = 0.5 * (s.p[(i, j)] + s.p[(j, i)]);
            s.p[(i, j)] = v;
            s.p[(j, i)] = v;
        }
    }
    let finite = s.xu.iter().all(|v| v.is_finite())
        && s.u.iter().all(|v| v.is_finite())
        && (0..m).all(|j| s.p.col(j).iter().all(|v| v.is_finite()));
    if !finite {
        return Err(FailureKind::NonFinite);
    }
    s.chol.copy_from(&s.p);
    if !factor(s.chol.as_mut(), &mut s.stack) {
        return Err(FailureKind::NotPositiveDefinite);
    }
    Ok(())
}

impl ClosedLoopBlock {
    /// [`step`](ClosedLoopBlock::step) for `m ≥ FAER_MIN`: [`update_path_faer`] and the
    /// draw `x ← x̂⁺ + chol(P⁺) ε`, path by path.
    pub(super) fn step_faer<M: Model>(
        &mut self,
        model: &M,
        setup: &ClosedLoopSetup,
        k: usize,
        strict: bool,
    ) -> Result<(), SampleError> {
        let pot = model.potential().ok_or(SampleError::NoPotential)?;
        let (m, p, nb) = (self.m, self.p, self.range.n);
        self.normals.fill(m, &mut self.eps);
        let q = model.spec().diffusion_at(k);
        let mut s = self.faer.take().expect("faer scratch");
        for i in 0..nb {
            if !self.live[i] {
                continue;
            }
            for a in 0..m {
                s.x[a] = self.x[a * nb + i];
                for b in a..m {
                    let v = self.cov[packed_index(a, b, m) * nb + i];
                    s.p[(a, b)] = v;
                    s.p[(b, a)] = v;
                }
            }
            let mut result = update_path_faer(model, pot, &setup.control, &q, k, &mut s);
            if result.is_ok() {
                // x ← x̂⁺ + L ε, L the lower triangle of s.chol.
                for a in 0..m {
                    let mut acc = 0.0;
                    for b in 0..=a {
                        acc += s.chol[(a, b)] * self.eps[b * nb + i];
                    }
                    s.x[a] = s.xu[a] + acc;
                }
                if !s.x.iter().all(|v| v.is_finite()) {
                    result = Err(FailureKind::NonFinite);
                }
            }
            match result {
                Ok(()) => {
                    for a in 0..m {
                        self.x[a * nb + i] = s.x[a];
                        for b in a..m {
                            self.cov[packed_index(a, b, m) * nb + i] = s.p[(a, b)];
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
                        self.faer = Some(s);
                        return Err(SampleError::PathFailed {
                            step: k + 1,
                            path: self.range.first_path + i as u64,
                            kind,
                        });
                    }
                }
            }
        }
        self.faer = Some(s);
        Ok(())
    }
}
