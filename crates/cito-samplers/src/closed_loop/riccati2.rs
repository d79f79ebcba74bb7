//! The batched closed-loop kernel for `m = n = p = 2` (all the paper's scenarios):
//! chunks of paths in structure-of-arrays form, one batched model call per chunk
//! ([`chunk_2x2`]), then the 2 × 2 Riccati algebra lane by lane in branch-free code
//! that vectorises ([`riccati_lanes`]), and the block step that runs it chunk by chunk.

use super::failure::{CODE_DOMAIN, CODE_NON_FINITE, CODE_NOT_PD, failure_kind, first_failure};
use super::{ClosedLoopBlock, ClosedLoopSetup};
use crate::SampleError;
use crate::kernels::{split_cols, split_cols_mut};
use cito_model::traits::LinearizationMut;
use cito_model::{Drift, Model, ModelSpec, Potential};

/// Paths per chunk of the batched 2-D kernel: its scratch (23 arrays) stays in L1.
const CHUNK: usize = 64;

/// The per-step constants of the batched 2-D kernel.
#[derive(Debug, Clone, Copy)]
pub(super) struct Consts2 {
    dt: f64,
    inv_dt: f64,
    /// `Q Δt`: (0,0), the symmetrised (0,1), (1,1).
    qd: [f64; 3],
    /// The control map `G` (2 × 2, row-major).
    g: [f64; 4],
}

impl Consts2 {
    pub(super) fn new(spec: &ModelSpec, control: &[f64]) -> Self {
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
pub(super) struct Chunk2 {
    buf: Vec<f64>,
    mid: Vec<f64>,
    out: Vec<f64>,
    pub(super) code: Vec<u64>,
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
    pub(super) fn new() -> Self {
        Chunk2 {
            buf: vec![0.0; COLS * CHUNK],
            mid: vec![0.0; MID_COLS * CHUNK],
            out: vec![0.0; OUT_COLS * CHUNK],
            code: vec![0; CHUNK],
        }
    }
}

/// One chunk's view of the block's state arrays.
pub(super) struct Lanes2<'a> {
    pub(super) x: [&'a mut [f64]; 2],
    /// Packed `P`: (0,0), (0,1), (1,1).
    pub(super) cov: [&'a mut [f64]; 3],
    pub(super) u: [&'a mut [f64]; 2],
    pub(super) eps: [&'a [f64]; 2],
}

/// `a > 0` and finite: a Cholesky pivot that passes.
#[inline(always)]
fn pivot_ok(a: f64) -> bool {
    a > 0.0 && a < f64::INFINITY
}

/// One step of the closed-loop update for a chunk of paths with `m = n = p = 2`:
/// the batched model calls (drift and Jacobian, the potential's linearisation at
/// `x̂⁻`), then [`riccati_lanes`].
pub(super) fn chunk_2x2<M: Model>(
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
///
/// [`update_path`]: super::general::update_path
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

impl ClosedLoopBlock {
    /// [`step`](Self::step) for `m = n = p = 2`: the batched kernel, chunk by chunk.
    pub(super) fn step_2x2<M: Model>(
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
}
