//! The closed-loop sampler: the paper's sample paths (Figs. 2–7, MODEL.md §4.3).
//!
//! Every path starts at `x̂₀` carrying `P_i = P₀` (or, by option, `x₀ ~ N(x̂₀, P₀)`).
//! Each step runs prediction + update (with the counter term) from the path's own
//! state, with the Jacobians at its own state:
//!
//! ```text
//! x̂⁻ = x_i + f(t_k, x_i) Δt,   P⁻ = F P_i Fᵀ + Q Δt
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

use crate::kernels::{
    Dims, Dynamic, cholesky_in_place, cholesky_solve, mul, mul_t, packed_index, split_cols,
    split_cols_mut,
};
use crate::{BlockRange, BlockReport, FailureKind, Reference, SampleError, Sampler, SamplerInfo};
use cito_model::dense::add_lower_times;
use cito_model::traits::LinearizationMut;
use cito_model::{Drift, Model, ModelSpec, Potential};
use cito_paths::BlockNormals;

/// Scratch of one path update, sized once per block.
#[derive(Debug, Clone)]
struct Scratch {
    x: Vec<f64>,
    f: Vec<f64>,
    jf: Vec<f64>,
    tmp: Vec<f64>,
    pp: Vec<f64>,
    l: Vec<f64>,
    h: Vec<f64>,
    g: Vec<f64>,
    w: Vec<f64>,
    sig: Vec<f64>,
    s: Vec<f64>,
    kt: Vec<f64>,
    nu: Vec<f64>,
    xu: Vec<f64>,
    a: Vec<f64>,
    p: Vec<f64>,
    u: Vec<f64>,
    eps: Vec<f64>,
}

impl Scratch {
    fn new(m: usize, n: usize, p: usize) -> Self {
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

/// One prediction + update from `(s.x, s.p)` at step `k`, leaving `x̂⁺` in `s.xu`,
/// `P⁺` in `s.p` and `u` in `s.u`.
#[inline(always)]
fn update_path<D: Dims, M: Model>(
    d: D,
    model: &M,
    pot: &M::Potential,
    g_ctrl: &[f64],
    k: usize,
    s: &mut Scratch,
) -> Result<(), FailureKind> {
    let (m, n, p) = (d.m(), d.n(), d.p());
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
        s.pp[i] += spec.q[i] * dt;
    }
    // Linearisation of the potential at x̂⁻.
    let at = spec.at(k + 1);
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

/// Paths per chunk of the batched 2-D kernel: its scratch (23 arrays) stays in L1.
const CHUNK: usize = 64;

/// Failure codes of the batched kernel's lanes (0: the update succeeded).
const CODE_NON_FINITE: u64 = 1;
const CODE_DOMAIN: u64 = 2;
const CODE_NOT_PD: u64 = 3;

fn failure_kind(code: u64) -> FailureKind {
    match code {
        CODE_DOMAIN => FailureKind::Domain,
        CODE_NOT_PD => FailureKind::NotPositiveDefinite,
        _ => FailureKind::NonFinite,
    }
}

/// The per-step constants of the batched 2-D kernel.
#[derive(Debug, Clone, Copy)]
struct Consts2 {
    dt: f64,
    inv_dt: f64,
    /// `Q Δt`: (0,0), the symmetrised (0,1), (1,1).
    qd: [f64; 3],
    /// The control map `G` (2 × 2, row-major).
    g: [f64; 4],
}

impl Consts2 {
    fn new(spec: &ModelSpec, control: &[f64]) -> Self {
        let dt = spec.dt;
        let q = &spec.q;
        Consts2 {
            dt,
            inv_dt: 1.0 / dt,
            qd: [q[0] * dt, 0.5 * (q[1] + q[2]) * dt, q[3] * dt],
            g: [control[0], control[1], control[2], control[3]],
        }
    }
}

/// Scratch of the batched 2-D kernel for one chunk of `len ≤ CHUNK` paths: the
/// model's outputs (`COLS` structure-of-arrays columns of stride `len`, see the `C_*`
/// column indices), the intermediates between the passes of [`riccati_lanes`], and the
/// per-lane failure codes.
#[derive(Debug, Clone)]
struct Chunk2 {
    buf: Vec<f64>,
    mid: Vec<f64>,
    out: Vec<f64>,
    code: Vec<u64>,
}

/// Columns of [`Chunk2::buf`]: the chunk's states `x` (copied out of the block),
/// `f(t_k, x)`, `∂f/∂x`, `x̂⁻`, and the potential's linearisation at `x̂⁻`: `l`,
/// `∂l/∂x`, `V`, `∇V`, `∇²V`.
const C_X: usize = 0;
const C_F: usize = 2;
const C_JAC: usize = 4;
const C_XM: usize = 8;
const C_L: usize = 10;
const C_DL: usize = 12;
const C_V: usize = 16;
const C_G: usize = 17;
const C_W: usize = 19;
const COLS: usize = 23;

/// Columns of [`Chunk2::mid`] (pass 1 → 2): `P⁻`, `S`, `M = D P⁻`, `Σ_ν`.
const M_PM: usize = 0;
const M_SG: usize = 3;
const M_M: usize = 6;
const M_SIG: usize = 10;
const MID_COLS: usize = 13;

/// Columns of [`Chunk2::out`] (pass 2 → 3): `P⁺`, `x̂⁺`, `u`.
const O_PP: usize = 0;
const O_XP: usize = 3;
const O_U: usize = 5;
const OUT_COLS: usize = 7;

impl Chunk2 {
    fn new() -> Self {
        Chunk2 {
            buf: vec![0.0; COLS * CHUNK],
            mid: vec![0.0; MID_COLS * CHUNK],
            out: vec![0.0; OUT_COLS * CHUNK],
            code: vec![0; CHUNK],
        }
    }
}

/// One chunk's view of the block's state arrays.
struct Lanes2<'a> {
    x: [&'a mut [f64]; 2],
    /// Packed `P`: (0,0), (0,1), (1,1).
    cov: [&'a mut [f64]; 3],
    u: [&'a mut [f64]; 2],
    eps: [&'a [f64]; 2],
}

/// `a > 0` and finite: a Cholesky pivot that passes.
#[inline(always)]
fn pivot_ok(a: f64) -> bool {
    a > 0.0 && a < f64::INFINITY
}

/// One step of the closed-loop update for a chunk of paths with `m = n = p = 2`:
/// the batched model calls (drift and Jacobian, the potential's linearisation at
/// `x̂⁻`), then [`riccati_lanes`].
fn chunk_2x2<M: Model>(
    model: &M,
    pot: &M::Potential,
    c: &Consts2,
    k: usize,
    sc: &mut Chunk2,
    st: Lanes2<'_>,
) {
    let spec = model.spec();
    let Lanes2 {
        x: [xa, xb],
        cov: [c00, c01, c11],
        u: [ua, ub],
        eps: [ea, eb],
    } = st;
    let len = xa.len();
    let buf = &mut sc.buf[..COLS * len];
    let col = |c: usize| c * len;
    buf[col(C_X)..col(C_X + 1)].copy_from_slice(xa);
    buf[col(C_X + 1)..col(C_X + 2)].copy_from_slice(xb);
    {
        let (head, tail) = buf.split_at_mut(col(C_F));
        let (f, jac) = tail[..col(C_XM - C_F)].split_at_mut(col(C_JAC - C_F));
        model
            .drift()
            .eval_jacobian_block(spec.time(k), &head[col(C_X)..], len, f, jac);
    }
    {
        let (head, tail) = buf.split_at_mut(col(C_XM));
        let [m0, m1] = split_cols_mut::<2>(tail, len);
        let [x0, x1] = split_cols::<2>(&head[col(C_X)..], len);
        let [f0, f1] = split_cols::<2>(&head[col(C_F)..], len);
        let dt = c.dt;
        for i in 0..len {
            m0[i] = x0[i] + f0[i] * dt;
            m1[i] = x1[i] + f1[i] * dt;
        }
    }
    let shape = {
        let (head, tail) = buf.split_at_mut(col(C_L));
        let (l, tail) = tail.split_at_mut(col(C_DL - C_L));
        let (dl, tail) = tail.split_at_mut(col(C_V - C_DL));
        let (v, tail) = tail.split_at_mut(col(C_G - C_V));
        let (g, w) = tail.split_at_mut(col(C_W - C_G));
        let out = LinearizationMut { l, dl, v, g, w };
        pot.linearize_block(spec.at(k + 1), 2, &head[col(C_XM)..], len, out)
    };
    let kernel: Kernel = match (shape.identity_jacobian, shape.constant_hessian, c.dt == 1.0) {
        (false, false, false) => riccati_lanes::<false, false, false>,
        (false, false, true) => riccati_lanes::<false, false, true>,
        (false, true, false) => riccati_lanes::<false, true, false>,
        (false, true, true) => riccati_lanes::<false, true, true>,
        (true, false, false) => riccati_lanes::<true, false, false>,
        (true, false, true) => riccati_lanes::<true, false, true>,
        (true, true, false) => riccati_lanes::<true, true, false>,
        (true, true, true) => riccati_lanes::<true, true, true>,
    };
    kernel(
        c,
        &sc.buf[..COLS * len],
        &mut sc.mid[..MID_COLS * len],
        &mut sc.out[..OUT_COLS * len],
        ea,
        eb,
        xa,
        xb,
        c00,
        c01,
        c11,
        ua,
        ub,
        &mut sc.code[..len],
    );
}

/// The signature of the [`riccati_lanes`] specialisations.
type Kernel = fn(
    &Consts2,
    &[f64],
    &mut [f64],
    &mut [f64],
    &[f64],
    &[f64],
    &mut [f64],
    &mut [f64],
    &mut [f64],
    &mut [f64],
    &mut [f64],
    &mut [f64],
    &mut [f64],
    &mut [u64],
);

/// `Σ_ν = W⁻¹` of a symmetric 2 × 2 `W = [[w00, w01], [w01, w11]]` by its adjugate,
/// and whether `W` is positive definite (leading entry and determinant positive and
/// finite: the pivots of its Cholesky factor).
#[inline(always)]
fn sigma_of(w00: f64, w01: f64, w11: f64) -> ([f64; 3], bool) {
    let det = w00 * w11 - w01 * w01;
    let pd = pivot_ok(w00) & pivot_ok(det);
    let r = 1.0 / det;
    ([w11 * r, -w01 * r, w00 * r], pd)
}

/// `new` if `ok`, else `old`, as a bit mask: LLVM turns `if ok { new } else { a[i] }`
/// stored back to `a[i]` into a conditional store, and with several of those in a loop
/// it gives up vectorising it.
#[inline(always)]
fn blend(ok: bool, new: f64, old: f64) -> f64 {
    let m = u64::from(ok).wrapping_neg();
    f64::from_bits((new.to_bits() & m) | (old.to_bits() & !m))
}

/// `code` unless it is 0 (an earlier check failed first), else `fail` if `bad`.
#[inline(always)]
fn first_failure(code: u64, bad: bool, fail: u64) -> u64 {
    if code != 0 {
        code
    } else if bad {
        fail
    } else {
        0
    }
}

/// The prediction, update, control and draw of every lane of a chunk, in
/// straight-line, branch-free code that the loop vectoriser turns into 4-wide AVX2.
/// The Riccati algebra is that of [`update_path`] written out for 2 × 2 matrices:
/// `Σ_ν = W⁻¹` and `S⁻¹` by their adjugates (positive definite iff the leading entry
/// and the determinant are positive), `P⁺` by the Joseph form, the draw by the
/// Cholesky factor of `P⁺`.
///
/// It runs in three passes over the chunk — prediction and `S`; gain, `x̂⁺`, `u` and
/// `P⁺`; the draw — with the intermediates in `mid` and `out`: one loop would carry a
/// dependency chain of two divisions and two square roots through ~300 instructions,
/// more than the out-of-order window overlaps across lanes. (A function of its own so
/// that every slice is a separate `noalias` argument: with the slices as locals LLVM
/// would need a run-time alias check per pair and gives up.)
///
/// The specialisations drop arithmetic whose result is known, and nothing else, so
/// they give the values of the general kernel: `IDENT` (`∂l/∂x = I` in every lane:
/// `H P⁻ = −P⁻`, `I − K H = I + K`), `CONST_W` (one `∇²_l V` for the chunk: `Σ_ν`
/// once, not per lane), `UNIT_DT` (`Δt = 1`: no products with `Δt` or `1/Δt`).
///
/// `inp` holds the chunk's [`Chunk2::buf`] columns. A lane whose update fails keeps
/// its state and gets a non-zero `code` (the first failing check in the order of
/// [`update_path`]). Dead paths are not masked here (a `bool` mask in the loop stops
/// the vectoriser): they run on from their last good state, are never counted again
/// (the caller only looks at the codes of live paths) and are never observed
/// (statistics and recorded paths skip them).
#[inline(never)]
fn riccati_lanes<const IDENT: bool, const CONST_W: bool, const UNIT_DT: bool>(
    c: &Consts2,
    inp: &[f64],
    mid: &mut [f64],
    out: &mut [f64],
    ea: &[f64],
    eb: &[f64],
    xa: &mut [f64],
    xb: &mut [f64],
    c00: &mut [f64],
    c01: &mut [f64],
    c11: &mut [f64],
    ua: &mut [f64],
    ub: &mut [f64],
    code: &mut [u64],
) {
    let len = code.len();
    let at = |k: usize| &inp[k * len..(k + 1) * len];
    let (dt, inv_dt) = if UNIT_DT {
        (1.0, 1.0)
    } else {
        (c.dt, c.inv_dt)
    };
    // `× Δt` and `× 1/Δt`, dropped when Δt = 1 (`x · 1 = x` exactly).
    let tdt = |x: f64| if UNIT_DT { x } else { x * dt };
    let tinv = |x: f64| if UNIT_DT { x } else { x * inv_dt };
    let (w00s, w01s, w10s, w11s) = (at(C_W), at(C_W + 1), at(C_W + 2), at(C_W + 3));
    let const_sigma = if CONST_W && len > 0 {
        sigma_of(w00s[0], 0.5 * (w01s[0] + w10s[0]), w11s[0])
    } else {
        ([0.0; 3], true)
    };
    let (d00s, d01s, d10s, d11s) = (at(C_DL), at(C_DL + 1), at(C_DL + 2), at(C_DL + 3));
    let (c00, c01, c11) = (&mut c00[..len], &mut c01[..len], &mut c11[..len]);
    let code = &mut code[..len];

    // Pass 1: P⁻ = F P Fᵀ + Q Δt (F = I + J Δt), Σ_ν = W⁻¹, S = Σ_ν/Δt + H P⁻ Hᵀ, and
    // the checks of l, V and W.
    {
        let (j00s, j01s, j10s, j11s) = (at(C_JAC), at(C_JAC + 1), at(C_JAC + 2), at(C_JAC + 3));
        let (l0s, l1s, vs) = (at(C_L), at(C_L + 1), at(C_V));
        let (pm, rest) = mid.split_at_mut(M_SG * len);
        let (sg, rest) = rest.split_at_mut((M_M - M_SG) * len);
        let (mm, sig) = rest.split_at_mut((M_SIG - M_M) * len);
        let [pm00s, pm01s, pm11s] = split_cols_mut::<3>(pm, len);
        let [sg00s, sg01s, sg11s] = split_cols_mut::<3>(sg, len);
        let [m00s, m01s, m10s, m11s] = split_cols_mut::<4>(mm, len);
        let [s00s, s01s, s11s] = split_cols_mut::<3>(sig, len);
        let [qd00, qd01, qd11] = c.qd;
        for i in 0..len {
            let (f00, f01) = (1.0 + tdt(j00s[i]), tdt(j01s[i]));
            let (f10, f11) = (tdt(j10s[i]), 1.0 + tdt(j11s[i]));
            let (p00, p01, p11) = (c00[i], c01[i], c11[i]);
            let (t00, t01) = (f00 * p00 + f01 * p01, f00 * p01 + f01 * p11);
            let (t10, t11) = (f10 * p00 + f11 * p01, f10 * p01 + f11 * p11);
            let pm00 = (t00 * f00 + t01 * f01) + qd00;
            let pm01 = (t00 * f10 + t01 * f11) + qd01;
            let pm11 = (t10 * f10 + t11 * f11) + qd11;
            let ([s00, s01, s11], w_pd) = if CONST_W {
                const_sigma
            } else {
                sigma_of(w00s[i], 0.5 * (w01s[i] + w10s[i]), w11s[i])
            };
            // M = D P⁻ (H P⁻ = −M), H P⁻ Hᵀ = M Dᵀ.
            let (hph00, hph01, hph11) = if IDENT {
                (pm00, pm01, pm11)
            } else {
                let (d00, d01, d10, d11) = (d00s[i], d01s[i], d10s[i], d11s[i]);
                let (m00, m01) = (d00 * pm00 + d01 * pm01, d00 * pm01 + d01 * pm11);
                let (m10, m11) = (d10 * pm00 + d11 * pm01, d10 * pm01 + d11 * pm11);
                (m00s[i], m01s[i], m10s[i], m11s[i]) = (m00, m01, m10, m11);
                (
                    m00 * d00 + m01 * d01,
                    m00 * d10 + m01 * d11,
                    m10 * d10 + m11 * d11,
                )
            };
            (pm00s[i], pm01s[i], pm11s[i]) = (pm00, pm01, pm11);
            sg00s[i] = tinv(s00) + hph00;
            sg01s[i] = tinv(s01) + hph01;
            sg11s[i] = tinv(s11) + hph11;
            if !CONST_W {
                (s00s[i], s01s[i], s11s[i]) = (s00, s01, s11);
            }
            let (l0, l1, v) = (l0s[i], l1s[i], vs[i]);
            let l_finite = l0 * 0.0 + l1 * 0.0 == 0.0;
            // The first failing check, in the order of `update_path`.
            let mut cd = if w_pd { 0 } else { CODE_NOT_PD };
            cd = if v.is_infinite() { CODE_DOMAIN } else { cd };
            cd = if v.is_nan() | !l_finite {
                CODE_NON_FINITE
            } else {
                cd
            };
            code[i] = cd;
        }
    }

    // Pass 2: Kᵀ = S⁻¹ H P⁻ = −S⁻¹ M, ν = Σ_ν g, x̂⁺ = x̂⁻ + K ν, u = G (x̂⁺ − x̂⁻),
    // A = I − K H = I + K D, P⁺ = A P⁻ Aᵀ + K (Σ_ν/Δt) Kᵀ.
    {
        let (xm0s, xm1s) = (at(C_XM), at(C_XM + 1));
        let (g0s, g1s) = (at(C_G), at(C_G + 1));
        let mc = |k: usize| &mid[k * len..(k + 1) * len];
        let (pm00s, pm01s, pm11s) = (mc(M_PM), mc(M_PM + 1), mc(M_PM + 2));
        let (sg00s, sg01s, sg11s) = (mc(M_SG), mc(M_SG + 1), mc(M_SG + 2));
        let (m00s, m01s, m10s, m11s) = (mc(M_M), mc(M_M + 1), mc(M_M + 2), mc(M_M + 3));
        let (s00s, s01s, s11s) = (mc(M_SIG), mc(M_SIG + 1), mc(M_SIG + 2));
        let [pp00s, pp01s, pp11s, xp0s, xp1s, u0s, u1s] = split_cols_mut::<7>(out, len);
        let [g00, g01, g10, g11] = c.g;
        for i in 0..len {
            let (pm00, pm01, pm11) = (pm00s[i], pm01s[i], pm11s[i]);
            let (m00, m01, m10, m11) = if IDENT {
                (pm00, pm01, pm01, pm11)
            } else {
                (m00s[i], m01s[i], m10s[i], m11s[i])
            };
            let [s00, s01, s11] = if CONST_W {
                const_sigma.0
            } else {
                [s00s[i], s01s[i], s11s[i]]
            };
            let (sg00, sg01, sg11) = (sg00s[i], sg01s[i], sg11s[i]);
            let det_s = sg00 * sg11 - sg01 * sg01;
            let s_pd = pivot_ok(sg00) & pivot_ok(det_s);
            let rs = 1.0 / det_s;
            let (i00, i01, i11) = (sg11 * rs, -sg01 * rs, sg00 * rs);
            // kRC = Kᵀ[r][c].
            let (k00, k01) = (-(i00 * m00 + i01 * m10), -(i00 * m01 + i01 * m11));
            let (k10, k11) = (-(i01 * m00 + i11 * m10), -(i01 * m01 + i11 * m11));
            let (g0, g1) = (g0s[i], g1s[i]);
            let (nu0, nu1) = (s00 * g0 + s01 * g1, s01 * g0 + s11 * g1);
            let (dx0, dx1) = (k00 * nu0 + k10 * nu1, k01 * nu0 + k11 * nu1);
            let (u0, u1) = (g00 * dx0 + g01 * dx1, g10 * dx0 + g11 * dx1);
            let (xp0, xp1) = (xm0s[i] + dx0, xm1s[i] + dx1);
            let (a00, a01, a10, a11) = if IDENT {
                (1.0 + k00, k10, k01, 1.0 + k11)
            } else {
                let (d00, d01, d10, d11) = (d00s[i], d01s[i], d10s[i], d11s[i]);
                (
                    1.0 + (k00 * d00 + k10 * d10),
                    k00 * d01 + k10 * d11,
                    k01 * d00 + k11 * d10,
                    1.0 + (k01 * d01 + k11 * d11),
                )
            };
            let (sd00, sd01, sd11) = (tinv(s00), tinv(s01), tinv(s11)); // Σ_ν/Δt
            let (e00, e01) = (a00 * pm00 + a01 * pm01, a00 * pm01 + a01 * pm11);
            let (e10, e11) = (a10 * pm00 + a11 * pm01, a10 * pm01 + a11 * pm11);
            let (z00, z01) = (sd00 * k00 + sd01 * k10, sd00 * k01 + sd01 * k11);
            let (z10, z11) = (sd01 * k00 + sd11 * k10, sd01 * k01 + sd11 * k11);
            let pp00 = (e00 * a00 + e01 * a01) + (k00 * z00 + k10 * z10);
            let pp01 = (e00 * a10 + e01 * a11) + (k00 * z01 + k10 * z11);
            let pp11 = (e10 * a10 + e11 * a11) + (k01 * z01 + k11 * z11);
            let out_finite =
                xp0 * 0.0 + xp1 * 0.0 + pp00 * 0.0 + pp01 * 0.0 + pp11 * 0.0 + u0 * 0.0 + u1 * 0.0
                    == 0.0;
            (pp00s[i], pp01s[i], pp11s[i]) = (pp00, pp01, pp11);
            (xp0s[i], xp1s[i], u0s[i], u1s[i]) = (xp0, xp1, u0, u1);
            let cd = first_failure(code[i], !s_pd, CODE_NOT_PD);
            code[i] = first_failure(cd, !out_finite, CODE_NON_FINITE);
        }
    }

    // Pass 3: the draw x ← x̂⁺ + chol(P⁺) ε, and the new state of the lanes that passed.
    {
        let oc = |k: usize| &out[k * len..(k + 1) * len];
        let (pp00s, pp01s, pp11s) = (oc(O_PP), oc(O_PP + 1), oc(O_PP + 2));
        let (xp0s, xp1s, u0s, u1s) = (oc(O_XP), oc(O_XP + 1), oc(O_U), oc(O_U + 1));
        let (ea, eb) = (&ea[..len], &eb[..len]);
        let (xa, xb, ua, ub) = (
            &mut xa[..len],
            &mut xb[..len],
            &mut ua[..len],
            &mut ub[..len],
        );
        for i in 0..len {
            let (pp00, pp01, pp11) = (pp00s[i], pp01s[i], pp11s[i]);
            // chol(P⁺) = [[√p00, 0], [p01/√p00, √(p11 − p01²/p00)]], with p01/p00 and
            // √p00 side by side (a shorter chain than p01/√p00 after the root).
            let q = pp01 / pp00;
            let r00 = pp00.sqrt();
            let piv1 = pp11 - pp01 * q;
            let r10 = q * r00;
            let r11 = piv1.sqrt();
            let p_pd = pivot_ok(pp00) & pivot_ok(piv1);
            let xn0 = xp0s[i] + r00 * ea[i];
            let xn1 = (xp1s[i] + r10 * ea[i]) + r11 * eb[i];
            let xn_finite = xn0 * 0.0 + xn1 * 0.0 == 0.0;
            let cd = first_failure(code[i], !p_pd, CODE_NOT_PD);
            let cd = first_failure(cd, !xn_finite, CODE_NON_FINITE);
            code[i] = cd;
            let ok = cd == 0;
            xa[i] = blend(ok, xn0, xa[i]);
            xb[i] = blend(ok, xn1, xb[i]);
            c00[i] = blend(ok, pp00, c00[i]);
            c01[i] = blend(ok, pp01, c01[i]);
            c11[i] = blend(ok, pp11, c11[i]);
            ua[i] = blend(ok, u0s[i], ua[i]);
            ub[i] = blend(ok, u1s[i], ub[i]);
        }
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
            let c = Consts2::new(model.spec(), &setup.control);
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
        update_path(d, model, pot, &setup.control, k, &mut s)?;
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

    /// [`step`](Self::step) for `m = n = p = 2`: the batched kernel, chunk by chunk.
    fn step_2x2<M: Model>(
        &mut self,
        model: &M,
        setup: &ClosedLoopSetup,
        k: usize,
        strict: bool,
    ) -> Result<(), SampleError> {
        let pot = model.potential().ok_or(SampleError::NoPotential)?;
        let nb = self.range.n;
        self.normals.fill(2, &mut self.eps);
        let c = Consts2::new(model.spec(), &setup.control);
        let sc = self.chunk.as_mut().expect("2-D scratch");
        let [xa, xb] = split_cols_mut::<2>(&mut self.x, nb);
        let [c00, c01, c11] = split_cols_mut::<3>(&mut self.cov, nb);
        let [ua, ub] = split_cols_mut::<2>(&mut self.u, nb);
        let [ea, eb] = split_cols::<2>(&self.eps, nb);
        let mut c0 = 0;
        while c0 < nb {
            let r = c0..(c0 + CHUNK).min(nb);
            let lanes = Lanes2 {
                x: [&mut xa[r.clone()], &mut xb[r.clone()]],
                cov: [
                    &mut c00[r.clone()],
                    &mut c01[r.clone()],
                    &mut c11[r.clone()],
                ],
                u: [&mut ua[r.clone()], &mut ub[r.clone()]],
                eps: [&ea[r.clone()], &eb[r.clone()]],
            };
            chunk_2x2(model, pot, &c, k, sc, lanes);
            // Failures are rare: a scan of the codes, then the bookkeeping.
            let codes = &sc.code[..r.len()];
            if codes.iter().any(|&cd| cd != 0) {
                for (i, &cd) in codes.iter().enumerate() {
                    let path = c0 + i;
                    if cd != 0 && self.live[path] {
                        self.live[path] = false;
                        self.n_failed += 1;
                        if strict {
                            return Err(SampleError::PathFailed {
                                step: k + 1,
                                path: self.range.first_path + path as u64,
                                kind: failure_kind(cd),
                            });
                        }
                    }
                }
            }
            c0 = r.end;
        }
        Ok(())
    }

    fn step_with<D: Dims, M: Model>(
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
            let mut result = update_path(d, model, pot, &setup.control, k, s);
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
