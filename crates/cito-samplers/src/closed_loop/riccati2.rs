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

/// Paths per chunk of the batched 2-D kernel: its scratch (23 + 8 arrays, 31 kB) stays
/// in a 32 kB L1. (With the two-pass kernel, 64 measured 130.73 instructions per
/// path-step against 120.2 and 1.05 times the wall time of 128, both with a copy of
/// the new states that the kernel no longer makes. It was 64 while the potential's call filled the `∂l/∂x` columns every chunk,
/// whose 4 kB fill at 128 took glibc's `rep stosb` path, counted byte by byte by
/// callgrind; the lean linearisation no longer writes them. Measured with
/// `scripts/instructions.sh`: 64 → 143.65, 128 → 135.51, 256 → 131.50 per path-step;
/// 256 would be 47 kB, past the L1 of most CPUs.)
const CHUNK: usize = 128;

/// The per-step constants of the batched 2-D kernel.
#[derive(Debug, Clone, Copy)]
pub(super) struct Consts2 {
    dt: f64,
    inv_dt: f64,
    /// `Q(t_k) Δt`: (0,0), the symmetrised (0,1), (1,1).
    qd: [f64; 3],
    /// The control map `G` (2 × 2, row-major).
    g: [f64; 4],
}

impl Consts2 {
    /// The constants of the step `k → k + 1` (`Q(t_k)`: the constant `Q` unless the
    /// model has a diffusion schedule).
    pub(super) fn new(spec: &ModelSpec, control: &[f64], k: usize) -> Self {
        let dt = spec.dt;
        let q = spec.diffusion_at(k);
        Consts2 {
            dt,
            inv_dt: 1.0 / dt,
            qd: [q[0] * dt, 0.5 * (q[1] + q[2]) * dt, q[3] * dt],
            g: [control[0], control[1], control[2], control[3]],
        }
    }
}

/// Scratch of the batched 2-D kernel for one chunk of `len ≤ CHUNK` paths: the
/// model's outputs (`COLS` structure-of-arrays columns of stride [`CHUNK`], see the `C_*`
/// column indices) and the per-lane failure codes.
#[derive(Debug, Clone)]
pub(super) struct Chunk2 {
    buf: Vec<f64>,
    /// The lanes between [`lane_predict`] and [`lane_draw`]: `MID_COLS` columns of
    /// stride [`CHUNK`] (`x̂⁺`, the old packed `P` and `u`, the check).
    mid: Vec<f64>,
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
/// Columns of [`Chunk2::mid`].
const MID_COLS: usize = 8;

impl Chunk2 {
    pub(super) fn new() -> Self {
        Chunk2 {
            buf: vec![0.0; COLS * CHUNK],
            mid: vec![0.0; MID_COLS * CHUNK],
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

/// The first `len` entries of each of the first `K` columns (stride [`CHUNK`]) of `buf`.
#[inline(always)]
fn chunk_cols_mut<const K: usize>(buf: &mut [f64], len: usize) -> [&mut [f64]; K] {
    let mut rest = &mut buf[..K * CHUNK];
    std::array::from_fn(|_| {
        let (col, tail) = std::mem::take(&mut rest).split_at_mut(CHUNK);
        rest = tail;
        &mut col[..len]
    })
}

/// `a > 0` and finite: a Cholesky pivot that passes.
#[inline(always)]
fn pivot_ok(a: f64) -> bool {
    a > 0.0 && a < f64::INFINITY
}

/// One step of the closed-loop update for a chunk of paths with `m = n = p = 2`:
/// the batched model calls (drift and Jacobian, the potential's linearisation at
/// `x̂⁻`), then [`riccati_lanes`]. Returns whether a lane failed (those lanes have a
/// non-zero `sc.code`; without a failure the codes are all 0).
pub(super) fn chunk_2x2<M: Model>(
    model: &M,
    pot: &M::Potential,
    c: &Consts2,
    k: usize,
    sc: &mut Chunk2,
    st: Lanes2<'_>,
) -> bool {
    let spec = model.spec();
    let Lanes2 {
        x: [xa, xb],
        cov: [c00, c01, c11],
        u: [ua, ub],
        eps: [ea, eb],
    } = st;
    let len = xa.len();
    assert!((1..=CHUNK).contains(&len), "a chunk has 1 ..= CHUNK paths");
    // Every column has stride CHUNK, so that the kernel finds each at a constant
    // offset from one pointer. A short chunk (the last of a block) is padded with
    // copies of its last state: the model evaluates CHUNK points, the kernel reads
    // the first `len`.
    let buf = &mut sc.buf[..COLS * CHUNK];
    let col = |c: usize| c * CHUNK;
    for (c, xs) in [(C_X, &*xa), (C_X + 1, &*xb)] {
        let column = &mut buf[col(c)..col(c + 1)];
        column[..len].copy_from_slice(xs);
        column[len..].fill(xs[len - 1]);
    }
    {
        let (head, tail) = buf.split_at_mut(col(C_F));
        let (f, jac) = tail[..col(C_XM - C_F)].split_at_mut(col(C_JAC - C_F));
        model
            .drift()
            .eval_jacobian_block(spec.time(k), &head[col(C_X)..], CHUNK, f, jac);
    }
    {
        let (head, tail) = buf.split_at_mut(col(C_XM));
        let [m0, m1] = split_cols_mut::<2>(tail, CHUNK);
        let [x0, x1] = split_cols::<2>(&head[col(C_X)..], CHUNK);
        let [f0, f1] = split_cols::<2>(&head[col(C_F)..], CHUNK);
        let dt = c.dt;
        if dt == 1.0 {
            // `f · 1 = f` exactly: the same values without the products.
            for i in 0..CHUNK {
                m0[i] = x0[i] + f0[i];
                m1[i] = x1[i] + f1[i];
            }
        } else {
            for i in 0..CHUNK {
                m0[i] = x0[i] + f0[i] * dt;
                m1[i] = x1[i] + f1[i] * dt;
            }
        }
    }
    let shape = {
        let (head, tail) = buf.split_at_mut(col(C_L));
        let (l, tail) = tail.split_at_mut(col(C_DL - C_L));
        let (dl, tail) = tail.split_at_mut(col(C_V - C_DL));
        let (v, tail) = tail.split_at_mut(col(C_G - C_V));
        let (g, w) = tail.split_at_mut(col(C_W - C_G));
        let out = LinearizationMut { l, dl, v, g, w };
        // Lean: the kernel reads `∂l/∂x` only without `identity_jacobian` and `∇²V`
        // only at the first lane with `constant_hessian`.
        pot.linearize_block_lean(spec.at(k + 1), 2, &head[col(C_XM)..], CHUNK, out)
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
        &sc.buf,
        &mut sc.mid,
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
    )
}

/// The signature of the [`riccati_lanes`] specialisations.
type Kernel = fn(
    &Consts2,
    &[f64],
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
) -> bool;

/// `Σ_ν = W⁻¹` of a symmetric 2 × 2 `W = [[w00, w01], [w01, w11]]` by its adjugate,
/// and whether `W` is positive definite (leading entry and determinant positive and
/// finite: the pivots of its Cholesky factor) as one number: the smaller pivot if
/// both are finite, NaN otherwise (`> 0` iff positive definite).
#[inline(always)]
fn sigma_of(w00: f64, w01: f64, w11: f64) -> Sigma {
    let det = w00 * w11 - w01 * w01;
    let r = 1.0 / det;
    Sigma {
        s: [w11 * r, -w01 * r, w00 * r],
        pivot: min(w00, det) + (w00 * 0.0 + det * 0.0),
    }
}

/// [`sigma_of`]'s results.
#[derive(Debug, Clone, Copy)]
struct Sigma {
    /// Packed `Σ_ν`: (0,0), (0,1), (1,1).
    s: [f64; 3],
    /// `> 0` iff `W` is positive definite.
    pivot: f64,
}

/// `a b + c d`, the second product rounded, then one fused multiply-add (the kernel's
/// dot product of two 2-vectors; `mul_add` is correctly rounded on every IEEE-754
/// machine, so its bits do not depend on the CPU or the vector width).
#[inline(always)]
fn dot(a: f64, b: f64, c: f64, d: f64) -> f64 {
    a.mul_add(b, c * d)
}

/// `0` if `a`, `b`, `c`, `d` are all finite, NaN otherwise (`y · 0 = 0` exactly for
/// finite `y`; `∞ · 0` is NaN), in four operations.
#[inline(always)]
fn zero4(a: f64, b: f64, c: f64, d: f64) -> f64 {
    a.mul_add(0.0, b.mul_add(0.0, c.mul_add(0.0, d * 0.0)))
}

/// The inputs of one lane's update: the model's outputs at the lane's state (the
/// [`Chunk2::buf`] columns), its covariance and its two normals.
#[derive(Debug, Clone, Copy)]
struct LaneIn {
    /// `∂f/∂x` at `x` (row-major).
    j: [f64; 4],
    /// Packed `P`: (0,0), (0,1), (1,1).
    p: [f64; 3],
    /// `∇²_l V` (row-major; unused with `CONST_W`).
    w: [f64; 4],
    /// `∂l/∂x` (row-major; unused with `IDENT`).
    d: [f64; 4],
    /// `l`, `V` at `x̂⁻`.
    l: [f64; 2],
    v: f64,
    /// `x̂⁻`.
    xm: [f64; 2],
    /// `∇V` at `x̂⁻`.
    g: [f64; 2],
    eps: [f64; 2],
}

/// One lane's results: the new state, packed `P⁺`, `u`, and the checks of
/// [`update_path`](super::general::update_path) in its order.
#[derive(Debug, Clone, Copy)]
struct LaneOut {
    xn: [f64; 2],
    /// Every check passed (cheaply combined; see [`lane_update`]).
    ok: bool,
    /// The first failing check's code (0 if none), for the cold path.
    code: u64,
}

/// One lane after the update, before the draw ([`lane_predict`]'s results).
#[derive(Debug, Clone, Copy)]
struct LaneMid {
    xp: [f64; 2],
    pp: [f64; 3],
    u: [f64; 2],
    /// `> 0` iff `W` and `S` are positive definite and `l`, `V`, `u` finite (the
    /// smallest pivot of `S` and `W` if those values are finite, NaN otherwise).
    check: f64,
    /// The first failing check's code so far (0 if none), for the cold path.
    code: u64,
}

/// The per-chunk constants of [`lane_update`].
#[derive(Debug, Clone, Copy)]
struct LaneConsts {
    dt: f64,
    inv_dt: f64,
    qd: [f64; 3],
    g: [f64; 4],
    /// `Σ_ν` and whether `W` is positive definite, when `CONST_W`.
    const_sigma: Sigma,
}

/// The prediction, update, control and draw of one lane: [`lane_predict`], then
/// [`lane_draw`].
#[inline(always)]
fn lane_update<const IDENT: bool, const CONST_W: bool, const UNIT_DT: bool>(
    c: &LaneConsts,
    x: &LaneIn,
) -> LaneOut {
    let m = lane_predict::<IDENT, CONST_W, UNIT_DT>(c, x);
    lane_draw(m.xp, m.pp, m.check, m.code, x.eps)
}

/// The prediction, update and control of one lane, in straight-line,
/// branch-free code (the loop over lanes vectorises it). The Riccati algebra is that
/// of [`update_path`] written out for 2 × 2 matrices: `Σ_ν = W⁻¹` and `S⁻¹` by their
/// adjugates (positive definite iff the leading entry and the determinant are
/// positive), `P⁺` by the Joseph form (with `∂l/∂x = I`: `(Σ_ν/Δt) S⁻¹ P⁻`), the draw
/// by the Cholesky factor of `P⁺`; products summed by fused multiply-adds.
///
/// The checks are formed twice: as one number, `check` (see [`LaneMid`]), from which
/// [`lane_draw`] forms `ok`, and as the first-failure `code`, which the hot loop does
/// not use (so the compiler drops it).
///
/// [`update_path`]: super::general::update_path
#[inline(always)]
fn lane_predict<const IDENT: bool, const CONST_W: bool, const UNIT_DT: bool>(
    c: &LaneConsts,
    x: &LaneIn,
) -> LaneMid {
    let (dt, inv_dt) = if UNIT_DT {
        (1.0, 1.0)
    } else {
        (c.dt, c.inv_dt)
    };
    // `× Δt` and `× 1/Δt`, dropped when Δt = 1 (`x · 1 = x` exactly).
    let tdt = |v: f64| if UNIT_DT { v } else { v * dt };
    let tinv = |v: f64| if UNIT_DT { v } else { v * inv_dt };

    // P⁻ = F P Fᵀ + Q Δt (F = I + J Δt), Σ_ν = W⁻¹, S = Σ_ν/Δt + H P⁻ Hᵀ.
    let [j00, j01, j10, j11] = x.j;
    // `1 + j Δt` in one rounding.
    let one_plus = |j: f64| if UNIT_DT { 1.0 + j } else { j.mul_add(dt, 1.0) };
    let (f00, f01) = (one_plus(j00), tdt(j01));
    let (f10, f11) = (tdt(j10), one_plus(j11));
    let [p00, p01, p11] = x.p;
    let (t00, t01) = (dot(f00, p00, f01, p01), dot(f00, p01, f01, p11));
    let (t10, t11) = (dot(f10, p00, f11, p01), dot(f10, p01, f11, p11));
    let [qd00, qd01, qd11] = c.qd;
    let pm00 = t00.mul_add(f00, t01.mul_add(f01, qd00));
    let pm01 = t00.mul_add(f10, t01.mul_add(f11, qd01));
    let pm11 = t10.mul_add(f10, t11.mul_add(f11, qd11));
    let Sigma {
        s: [s00, s01, s11],
        pivot: w_pivot,
    } = if CONST_W {
        c.const_sigma
    } else {
        let [w00, w01, w10, w11] = x.w;
        sigma_of(w00, 0.5 * (w01 + w10), w11)
    };
    // M = D P⁻ (H P⁻ = −M), H P⁻ Hᵀ = M Dᵀ.
    let [d00, d01, d10, d11] = x.d;
    let (m00, m01, m10, m11, hph00, hph01, hph11) = if IDENT {
        (pm00, pm01, pm01, pm11, pm00, pm01, pm11)
    } else {
        let (m00, m01) = (dot(d00, pm00, d01, pm01), dot(d00, pm01, d01, pm11));
        let (m10, m11) = (dot(d10, pm00, d11, pm01), dot(d10, pm01, d11, pm11));
        (
            m00,
            m01,
            m10,
            m11,
            dot(m00, d00, m01, d01),
            dot(m00, d10, m01, d11),
            dot(m10, d10, m11, d11),
        )
    };
    // `Σ_ν/Δt + H P⁻ Hᵀ`, `Σ_ν/Δt` rounded once with the sum.
    let plus_sd = |s: f64, h: f64| if UNIT_DT { s + h } else { s.mul_add(inv_dt, h) };
    let sg00 = plus_sd(s00, hph00);
    let sg01 = plus_sd(s01, hph01);
    let sg11 = plus_sd(s11, hph11);
    let [l0, l1] = x.l;
    let v = x.v;
    let l_finite = l0 * 0.0 + l1 * 0.0 == 0.0;

    // Kᵀ = S⁻¹ H P⁻ = −S⁻¹ M, ν = Σ_ν g, x̂⁺ = x̂⁻ + K ν, u = G (x̂⁺ − x̂⁻).
    let det_s = sg00.mul_add(sg11, -(sg01 * sg01));
    let s_pd = pivot_ok(sg00) & pivot_ok(det_s);
    let rs = 1.0 / det_s;
    let (i00, i01, i11) = (sg11 * rs, -sg01 * rs, sg00 * rs);
    // kRC = Kᵀ[r][c].
    let (k00, k01) = (-dot(i00, m00, i01, m10), -dot(i00, m01, i01, m11));
    let (k10, k11) = (-dot(i01, m00, i11, m10), -dot(i01, m01, i11, m11));
    let [g0, g1] = x.g;
    let (nu0, nu1) = (dot(s00, g0, s01, g1), dot(s01, g0, s11, g1));
    let (dx0, dx1) = (dot(k00, nu0, k10, nu1), dot(k01, nu0, k11, nu1));
    let [g00, g01, g10, g11] = c.g;
    let (u0, u1) = (dot(g00, dx0, g01, dx1), dot(g10, dx0, g11, dx1));
    let (xp0, xp1) = (x.xm[0] + dx0, x.xm[1] + dx1);
    // Σ_ν/Δt.
    let (sd00, sd01, sd11) = (tinv(s00), tinv(s01), tinv(s11));
    let (pp00, pp01, pp11) = if IDENT {
        // H = −I: A = I − K H = I − P⁻ S⁻¹ = (Σ_ν/Δt) S⁻¹, formed as that product (no
        // cancellation in `1 + k` when the update is strong), and P⁺ = A P⁻, its upper
        // triangle (A P⁻ is symmetric in exact arithmetic).
        let (a00, a01) = (dot(sd00, i00, sd01, i01), dot(sd00, i01, sd01, i11));
        let (a10, a11) = (dot(sd01, i00, sd11, i01), dot(sd01, i01, sd11, i11));
        (
            dot(a00, pm00, a01, pm01),
            dot(a00, pm01, a01, pm11),
            dot(a10, pm01, a11, pm11),
        )
    } else {
        // A = I − K H = I + K D, P⁺ = A P⁻ Aᵀ + K (Σ_ν/Δt) Kᵀ (the Joseph form).
        let a00 = 1.0 + dot(k00, d00, k10, d10);
        let a01 = dot(k00, d01, k10, d11);
        let a10 = dot(k01, d00, k11, d10);
        let a11 = 1.0 + dot(k01, d01, k11, d11);
        let (e00, e01) = (dot(a00, pm00, a01, pm01), dot(a00, pm01, a01, pm11));
        let (e10, e11) = (dot(a10, pm00, a11, pm01), dot(a10, pm01, a11, pm11));
        let (z00, z01) = (dot(sd00, k00, sd01, k10), dot(sd00, k01, sd01, k11));
        let (z10, z11) = (dot(sd01, k00, sd11, k10), dot(sd01, k01, sd11, k11));
        (
            dot(e00, a00, e01, a01) + dot(k00, z00, k10, z10),
            dot(e00, a10, e01, a11) + dot(k00, z01, k10, z11),
            dot(e10, a10, e11, a11) + dot(k01, z01, k11, z11),
        )
    };

    // The checks so far in one number: the smallest pivot of `S` and `W` if the
    // values that must be finite are (`y · 0 = 0` exactly for finite `y`, NaN
    // otherwise; a NaN pivot is in `zeros` or `w_pivot` too), NaN otherwise. So
    // `check > 0` iff every check so far passed. (No select: with one, LLVM loads
    // `l` and `V` only where `W` passed, by masked loads.)
    let zeros = zero4(sg00, det_s, l0, l1) + zero4(v, u0, u1, 0.0);
    let check = min(min(sg00, det_s), w_pivot) + zeros;

    // The first failing check, in the order of `update_path` (the draw's in
    // [`lane_draw`]).
    let mut cd = if w_pivot > 0.0 { 0 } else { CODE_NOT_PD };
    cd = if v.is_infinite() { CODE_DOMAIN } else { cd };
    cd = if v.is_nan() | !l_finite {
        CODE_NON_FINITE
    } else {
        cd
    };
    let out_finite =
        xp0 * 0.0 + xp1 * 0.0 + pp00 * 0.0 + pp01 * 0.0 + pp11 * 0.0 + u0 * 0.0 + u1 * 0.0 == 0.0;
    let cd = first_failure(cd, !s_pd, CODE_NOT_PD);
    let code = first_failure(cd, !out_finite, CODE_NON_FINITE);
    LaneMid {
        xp: [xp0, xp1],
        pp: [pp00, pp01, pp11],
        u: [u0, u1],
        check,
        code,
    }
}

/// The smaller of `a` and `b` (`b` if either is NaN: the callers catch NaN apart).
#[inline(always)]
fn min(a: f64, b: f64) -> f64 {
    if a < b { a } else { b }
}

/// The draw of one lane after [`lane_predict`] (its `x̂⁺`, `P⁺`, `check` and `code`):
/// `x ← x̂⁺ + chol(P⁺) ε`, and every check at once.
///
/// `ok` is the conjunction of all the checks, formed with fewer operations than the
/// first-failure `code`: with `chol(P⁺)` passing, `P⁺` is finite (a non-finite `p01`
/// or `p11` makes the second pivot `−∞` or NaN), and with finite normals (they always
/// are) a finite draw means a finite `x̂⁺`, so of the non-finiteness checks only those
/// of the pivots, `l`, `V`, the draw and `u` are needed.
#[inline(always)]
fn lane_draw(xp: [f64; 2], pp: [f64; 3], check: f64, code: u64, eps: [f64; 2]) -> LaneOut {
    let [xp0, xp1] = xp;
    let [pp00, pp01, pp11] = pp;
    // chol(P⁺) = [[√p00, 0], [p01/√p00, √(p11 − p01²/p00)]], with p01/p00 and √p00
    // side by side (a shorter chain than p01/√p00 after the root).
    let q = pp01 / pp00;
    let r00 = pp00.sqrt();
    let piv1 = (-pp01).mul_add(q, pp11);
    let r10 = q * r00;
    let r11 = piv1.sqrt();
    let p_pd = pivot_ok(pp00) & pivot_ok(piv1);
    let [ea, eb] = eps;
    let xn0 = r00.mul_add(ea, xp0);
    let xn1 = r11.mul_add(eb, r10.mul_add(ea, xp1));

    // A NaN `check` makes the minimum NaN (`min` gives its second argument then); a NaN
    // pivot of `P⁺` is caught by the zeros.
    let ok = (min(min(pp00, piv1), check) > 0.0) & (zero4(pp00, piv1, xn0, xn1) == 0.0);
    let xn_finite = xn0 * 0.0 + xn1 * 0.0 == 0.0;
    let cd = first_failure(code, !p_pd, CODE_NOT_PD);
    let code = first_failure(cd, !xn_finite, CODE_NON_FINITE);
    LaneOut {
        xn: [xn0, xn1],
        ok,
        code,
    }
}

cito_paths::multiversion! {
    /// Every lane of a chunk through [`lane_update`] in two loops: [`lane_predict`],
    /// which writes `P⁺` and `u` in place (the old values and `x̂⁺` into the `mid`
    /// columns), then [`lane_draw`], which writes the new `x` (each loop's dependency
    /// chain is half the one of a fused loop, so the out-of-order window overlaps more
    /// lanes). If every lane passed every check, every `code` is 0. Otherwise (rare) the
    /// failed lanes get their old state back and the code of their first failing check
    /// from a cold second evaluation of the same lane. Dead paths are not masked here (a
    /// `bool` mask in the loop stops the vectoriser): they run on from their last good
    /// state, are never counted again (the caller only looks at the codes of live paths)
    /// and are never observed (statistics and recorded paths skip them).
    ///
    /// The specialisations drop arithmetic whose result is known: `IDENT` (`∂l/∂x = I` in
    /// every lane: `H P⁻ = −P⁻`, and `P⁺ = (Σ_ν/Δt) S⁻¹ P⁻`, which rounds differently from
    /// the general Joseph form), `CONST_W` (one `∇²_l V` for the chunk: `Σ_ν` once, not
    /// per lane), `UNIT_DT` (`Δt = 1`: no products with `Δt` or `1/Δt`); the last two give
    /// the general kernel's values.
    ///
    /// `inp` and `mid` are the chunk's [`Chunk2::buf`] and [`Chunk2::mid`]: columns of
    /// stride [`CHUNK`], so each column is a constant offset from one of two pointers and
    /// LLVM sees that they do not overlap. (A function of its own so that `inp`, `mid` and
    /// the block's state slices are separate `noalias` arguments: as locals LLVM would
    /// need a run-time alias check per pair and gives up. With every column a slice of
    /// its own, 2026-12-24, the 20 pointers did not fit the 16 registers: 11 reloads from
    /// the stack per 4 lanes, and 41.3 instructions per path-step against 34.4 now.)
    #[inline(never)]
    fn riccati_lanes<const IDENT: bool, const CONST_W: bool, const UNIT_DT: bool>(
        c: &Consts2,
        inp: &[f64],
        mid: &mut [f64],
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
    ) -> bool {
        let len = code.len();
        assert!(len <= CHUNK, "a chunk has at most CHUNK paths");
        // Columns of stride CHUNK: each at a constant offset from `inp`.
        let inp = &inp[..COLS * CHUNK];
        let at = |k: usize| &inp[k * CHUNK..k * CHUNK + len];
        let (w00s, w01s, w10s, w11s) = (at(C_W), at(C_W + 1), at(C_W + 2), at(C_W + 3));
        let lc = LaneConsts {
            dt: c.dt,
            inv_dt: c.inv_dt,
            qd: c.qd,
            g: c.g,
            const_sigma: if CONST_W && len > 0 {
                sigma_of(w00s[0], 0.5 * (w01s[0] + w10s[0]), w11s[0])
            } else {
                Sigma {
                    s: [0.0; 3],
                    pivot: f64::INFINITY,
                }
            },
        };
        let (d00s, d01s, d10s, d11s) = (at(C_DL), at(C_DL + 1), at(C_DL + 2), at(C_DL + 3));
        let (j00s, j01s, j10s, j11s) = (at(C_JAC), at(C_JAC + 1), at(C_JAC + 2), at(C_JAC + 3));
        let (l0s, l1s, vs) = (at(C_L), at(C_L + 1), at(C_V));
        let (xm0s, xm1s) = (at(C_XM), at(C_XM + 1));
        let (g0s, g1s) = (at(C_G), at(C_G + 1));
        let (ea, eb) = (&ea[..len], &eb[..len]);
        let (xa, xb, ua, ub) = (
            &mut xa[..len],
            &mut xb[..len],
            &mut ua[..len],
            &mut ub[..len],
        );
        let (c00, c01, c11) = (&mut c00[..len], &mut c01[..len], &mut c11[..len]);
        // (A macro, not a closure: the closure is called from two loops, LLVM does not
        // inline it, and the hot loop no longer vectorises.)
        macro_rules! lane_in {
            ($i:expr) => {{
                let i = $i;
                LaneIn {
                    j: [j00s[i], j01s[i], j10s[i], j11s[i]],
                    p: [c00[i], c01[i], c11[i]],
                    w: if CONST_W {
                        [0.0; 4]
                    } else {
                        [w00s[i], w01s[i], w10s[i], w11s[i]]
                    },
                    d: if IDENT {
                        [0.0; 4]
                    } else {
                        [d00s[i], d01s[i], d10s[i], d11s[i]]
                    },
                    l: [l0s[i], l1s[i]],
                    v: vs[i],
                    xm: [xm0s[i], xm1s[i]],
                    g: [g0s[i], g1s[i]],
                    eps: [ea[i], eb[i]],
                }
            }};
        }
        // The `mid` columns: `x̂⁺` and the check, and the lanes' old `P` and `u`, kept for
        // the rare failed lane (stride CHUNK, like `inp`).
        let [xp0, xp1, old_p00, old_p01, old_p11, old_u0, old_u1, check] =
            chunk_cols_mut::<MID_COLS>(mid, len);
        // Their lengths once more, where LLVM sees them: through `chunk_cols_mut` it
        // may not, and a bounds check left in a loop makes the vectoriser keep a
        // scalar tail of up to a whole vector (seen in the AVX-512 copy: 8 of every
        // 128 lanes of the first loop and 16 of the second ran scalar).
        let (xp0, xp1, check) = (&mut xp0[..len], &mut xp1[..len], &mut check[..len]);
        let (old_p00, old_p01, old_p11) = (
            &mut old_p00[..len],
            &mut old_p01[..len],
            &mut old_p11[..len],
        );
        let (old_u0, old_u1) = (&mut old_u0[..len], &mut old_u1[..len]);
        // Two passes, the prediction and update of every lane, then every draw: each
        // loop's dependency chain (through the division by `det S`, then through the
        // division and root of the draw's Cholesky factor) is half as long, so the
        // out-of-order window overlaps more lanes. Every lane's new state is written in
        // place with plain stores (keeping a failed lane's state by a select stored back
        // in place would be a masked store, `vpmaskmovq`, slow on AMD's Zen 2: a closed-loop
        // run took 1.46 times as long with them); the cold path restores the failed ones.
        for i in 0..len {
            [old_p00[i], old_p01[i], old_p11[i]] = [c00[i], c01[i], c11[i]];
            [old_u0[i], old_u1[i]] = [ua[i], ub[i]];
            let m = lane_predict::<IDENT, CONST_W, UNIT_DT>(&lc, &lane_in!(i));
            [xp0[i], xp1[i]] = m.xp;
            [c00[i], c01[i], c11[i]] = m.pp;
            [ua[i], ub[i]] = m.u;
            check[i] = m.check;
        }
        let mut any_bad = false;
        for i in 0..len {
            let (xp, pp) = ([xp0[i], xp1[i]], [c00[i], c01[i], c11[i]]);
            let o = lane_draw(xp, pp, check[i], 0, [ea[i], eb[i]]);
            [xa[i], xb[i]] = o.xn;
            any_bad |= !o.ok;
            code[i] = u64::from(!o.ok);
        }
        if !any_bad {
            return false;
        }
        // A lane failed (rare): it gets its old state back (`x` from the chunk's copy in
        // `inp`), and the same evaluation again gives the code of its first failing check.
        let (x0s, x1s) = (at(C_X), at(C_X + 1));
        for i in 0..len {
            if code[i] != 0 {
                [xa[i], xb[i]] = [x0s[i], x1s[i]];
                [c00[i], c01[i], c11[i]] = [old_p00[i], old_p01[i], old_p11[i]];
                [ua[i], ub[i]] = [old_u0[i], old_u1[i]];
                let o = lane_update::<IDENT, CONST_W, UNIT_DT>(&lc, &lane_in!(i));
                // (0 only with a non-finite normal, which the generator never gives.)
                code[i] = if o.code != 0 { o.code } else { CODE_NON_FINITE };
            }
        }
        true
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
        let c = Consts2::new(model.spec(), &setup.control, k);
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
            // Failures are rare: the codes are looked at only when a lane failed.
            if chunk_2x2(model, pot, &c, k, sc, lanes) {
                let codes = &sc.code[..r.len()];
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
