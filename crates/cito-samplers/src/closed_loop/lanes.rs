//! The batched closed-loop kernel for small dimensions, generic in `M` (state) and
//! `N` (residual) at compile time: chunks of [`LANES`] paths, one batched model call
//! per chunk ([`Drift::eval_jacobian_block`], [`Potential::linearize_block`]), then
//! the Riccati algebra with every matrix entry one value for all lanes ([`riccati_lanes`]
//! on local matrices of `V`, two 4-wide `wide::f64x4` vectors), so each arithmetic
//! operation is two vector operations. (Written as loops over plain lane arrays, the
//! compiler vectorised the unrolled loops partly across matrix entries, building each
//! vector from scalars: 1.6× slower at m = 4, 2.2× at m = 8.)
//!
//! The algebra is [`update_path`](super::general::update_path)'s, operation for
//! operation and in the same order (the sums start from 0 and add their terms in the
//! same sequence, the divisions are the same divisions), followed by the same draw,
//! so the paths and statistics are the bits of the per-path kernel, which the tests
//! check. Failures become a per-lane code with the per-path kernel's precedence
//! (the first check to fail names the failure), handled after the chunk.
//!
//! Only the algebra is generic in the dimensions; the model calls are generic in the
//! model only, so each `(M, N)` adds one copy of the algebra, not one per model.

use super::ClosedLoopBlock;
use super::failure::{CODE_DOMAIN, CODE_NON_FINITE, CODE_NOT_PD, failure_kind};
use crate::SampleError;
use crate::kernels::packed_index;
use cito_model::traits::LinearizationMut;
use cito_model::{Drift, Model, ModelSpec, Potential};
use wide::f64x4;

/// Paths per chunk.
pub(super) const LANES: usize = 8;

/// One matrix entry (or vector coordinate) for every lane of a chunk.
type Lane = [f64; LANES];

const ZERO: Lane = [0.0; LANES];

/// The lanes of one entry as two 4-wide vectors: the value type of the algebra in
/// [`riccati_lanes`]. Its operations are IEEE additions, subtractions,
/// multiplications, divisions and square roots lane by lane — the scalar operations,
/// so the bits are the scalar kernel's — but written as vector operations, so the
/// compiler cannot vectorise the unrolled matrix loops along the wrong dimension
/// (across entries instead of lanes), which it did with plain lane arrays.
#[derive(Debug, Clone, Copy)]
struct V([f64x4; 2]);

impl V {
    #[inline(always)]
    fn splat(v: f64) -> V {
        V([f64x4::splat(v); 2])
    }

    #[inline(always)]
    fn load(a: &Lane) -> V {
        V([
            f64x4::from([a[0], a[1], a[2], a[3]]),
            f64x4::from([a[4], a[5], a[6], a[7]]),
        ])
    }

    #[inline(always)]
    fn store(self) -> Lane {
        let (x, y) = (self.0[0].to_array(), self.0[1].to_array());
        [x[0], x[1], x[2], x[3], y[0], y[1], y[2], y[3]]
    }

    #[inline(always)]
    fn sqrt(self) -> V {
        V([self.0[0].sqrt(), self.0[1].sqrt()])
    }
}

macro_rules! lane_op {
    ($tr:ident, $f:ident, $op:tt) => {
        impl std::ops::$tr for V {
            type Output = V;
            #[inline(always)]
            fn $f(self, o: V) -> V {
                V([self.0[0] $op o.0[0], self.0[1] $op o.0[1]])
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

const VZERO: V = V([f64x4::ZERO; 2]);

/// Loads an `R × C` matrix of lane arrays.
#[inline(always)]
fn vload<const R: usize, const C: usize>(a: &[[Lane; C]; R]) -> [[V; C]; R] {
    std::array::from_fn(|i| std::array::from_fn(|j| V::load(&a[i][j])))
}

/// The per-step constants: `Δt`, `Q(t_k) Δt` and the control map `G` (`p × m`).
#[derive(Debug, Clone)]
pub(super) struct LaneConsts {
    dt: f64,
    qdt: Vec<f64>,
    g: Vec<f64>,
    p: usize,
}

impl LaneConsts {
    /// The constants of the step `k → k + 1`.
    pub(super) fn new(spec: &ModelSpec, control: &[f64], k: usize) -> Self {
        let dt = spec.dt;
        LaneConsts {
            dt,
            qdt: spec.diffusion_at(k).iter().map(|q| q * dt).collect(),
            g: control.to_vec(),
            p: spec.control_dim(),
        }
    }
}

/// The chunk's model inputs and outputs: structure-of-arrays columns of stride
/// [`LANES`], as the block methods of the model write them.
#[derive(Debug, Clone)]
struct ModelIo {
    /// `x`, `f(t_k, x)`, `∂f/∂x`, `x̂⁻`: `m`, `m`, `m²`, `m` columns.
    drift: Vec<f64>,
    /// `l`, `∂l/∂x`, `V`, `∇V`, `∇²V` at `x̂⁻`: `n`, `n m`, 1, `n`, `n²` columns.
    potential: Vec<f64>,
}

/// Scratch of one chunk: the model's columns, the Riccati inputs and results (lane
/// arrays) and the lanes' failure codes (the intermediates are locals of
/// [`riccati_lanes`]).
#[derive(Debug, Clone)]
pub(super) struct ChunkLanes {
    io: ModelIo,
    /// `P` on entry, `P⁺` on exit (`m × m`).
    p: Vec<Lane>,
    /// `x̂⁺` after [`riccati_lanes`].
    xu: Vec<Lane>,
    /// The control `u` (`p`).
    u: Vec<Lane>,
    /// The draw's normals (`m`) and the drawn state.
    eps: Vec<Lane>,
    x: Vec<Lane>,
    pub(super) code: [u64; LANES],
}

impl ChunkLanes {
    pub(super) fn new(m: usize, n: usize, p: usize) -> Self {
        let v = |k: usize| vec![ZERO; k];
        ChunkLanes {
            io: ModelIo {
                drift: vec![0.0; (3 * m + m * m) * LANES],
                potential: vec![0.0; (2 * n + n * m + 1 + n * n) * LANES],
            },
            p: v(m * m),
            xu: v(m),
            u: v(p),
            eps: v(m),
            x: v(m),
            code: [0; LANES],
        }
    }
}

/// A flat column buffer as lane arrays.
#[inline(always)]
fn lanes(flat: &[f64]) -> &[Lane] {
    flat.as_chunks::<LANES>().0
}

#[inline(always)]
fn lanes_mut(flat: &mut [f64]) -> &mut [Lane] {
    flat.as_chunks_mut::<LANES>().0
}

/// Splits the first `cols` columns off `rest`.
#[inline(always)]
fn take<'a>(rest: &mut &'a mut [f64], cols: usize) -> &'a mut [f64] {
    let (head, tail) = std::mem::take(rest).split_at_mut(cols * LANES);
    *rest = tail;
    head
}

/// The lanes `c0 .. c0 + len` of a column; a short last chunk (`len < LANES`) is
/// padded with copies of its first path.
#[inline(always)]
fn gather(col: &[f64], c0: usize, len: usize) -> Lane {
    if len == LANES {
        col[c0..c0 + LANES].try_into().expect("a full chunk")
    } else {
        std::array::from_fn(|l| col[c0 + if l < len { l } else { 0 }])
    }
}

/// Sets `code` to `fail` on the lanes that are `bad` and have no earlier failure.
#[inline(always)]
fn fail(code: &mut [u64; LANES], bad: [bool; LANES], fail: u64) {
    for l in 0..LANES {
        code[l] = if code[l] == 0 && bad[l] {
            fail
        } else {
            code[l]
        };
    }
}

/// The lanes where any of `v` is not finite.
#[inline(always)]
fn not_finite(v: &[Lane]) -> [bool; LANES] {
    let mut bad = [false; LANES];
    for e in v {
        for l in 0..LANES {
            bad[l] |= !e[l].is_finite();
        }
    }
    bad
}

/// A scratch vector of at least `R C` lane arrays as an `R × C` matrix of them.
#[inline(always)]
fn mat<const R: usize, const C: usize>(v: &[Lane]) -> &[[Lane; C]; R] {
    v[..R * C]
        .as_chunks::<C>()
        .0
        .try_into()
        .expect("R × C entries")
}

#[inline(always)]
fn mat_mut<const R: usize, const C: usize>(v: &mut [Lane]) -> &mut [[Lane; C]; R] {
    v[..R * C]
        .as_chunks_mut::<C>()
        .0
        .try_into()
        .expect("R × C entries")
}

/// `c = a b`, `a` `R × S`, `b` `S × T` ([`crate::kernels::mul`] lane-wise).
#[inline(always)]
fn mul<const R: usize, const S: usize, const T: usize>(
    a: &[[V; S]; R],
    b: &[[V; T]; S],
    c: &mut [[V; T]; R],
) {
    for i in 0..R {
        for j in 0..T {
            let mut acc = VZERO;
            for k in 0..S {
                acc = acc + a[i][k] * b[k][j];
            }
            c[i][j] = acc;
        }
    }
}

/// `c = a bᵀ`, `a` `R × S`, `b` `T × S` ([`crate::kernels::mul_t`] lane-wise).
#[inline(always)]
fn mul_t<const R: usize, const S: usize, const T: usize>(
    a: &[[V; S]; R],
    b: &[[V; S]; T],
    c: &mut [[V; T]; R],
) {
    for i in 0..R {
        for j in 0..T {
            let mut acc = VZERO;
            for k in 0..S {
                acc = acc + a[i][k] * b[j][k];
            }
            c[i][j] = acc;
        }
    }
}

/// `c = aᵀ b` with `a` `S × R` and `b` `S × T`, the sum over `S` in order.
#[inline(always)]
fn t_mul<const R: usize, const S: usize, const T: usize>(
    a: &[[V; R]; S],
    b: &[[V; T]; S],
    c: &mut [[V; T]; R],
) {
    for i in 0..R {
        for j in 0..T {
            let mut acc = VZERO;
            for r in 0..S {
                acc = acc + a[r][i] * b[r][j];
            }
            c[i][j] = acc;
        }
    }
}

/// In-place lower Cholesky factor of every lane's `N × N` matrix
/// ([`cito_model::dense::cholesky_in_place`] lane-wise); the lanes with a pivot that
/// is not positive and finite become `bad` (their values are then meaningless).
#[inline(always)]
fn cholesky<const N: usize>(a: &mut [[V; N]; N]) -> [bool; LANES] {
    let mut bad = [false; LANES];
    for j in 0..N {
        let mut d = a[j][j];
        for k in 0..j {
            let r = a[j][k];
            d = d - r * r;
        }
        let ds = d.store();
        for l in 0..LANES {
            bad[l] |= ds[l].is_nan() | (ds[l] <= 0.0) | ds[l].is_infinite();
        }
        let d = d.sqrt();
        a[j][j] = d;
        for i in (j + 1)..N {
            let mut s = a[i][j];
            for k in 0..j {
                s = s - a[i][k] * a[j][k];
            }
            a[i][j] = s / d;
        }
        for i in 0..j {
            a[i][j] = VZERO;
        }
    }
    bad
}

/// Solves `(L Lᵀ) X = B` in place for `B` `N × T` ([`crate::kernels::cholesky_solve`]
/// lane-wise).
#[inline(always)]
fn cholesky_solve<const N: usize, const T: usize>(chol: &[[V; N]; N], b: &mut [[V; T]; N]) {
    for col in 0..T {
        for i in 0..N {
            let mut s = b[i][col];
            for k in 0..i {
                s = s - chol[i][k] * b[k][col];
            }
            b[i][col] = s / chol[i][i];
        }
        for i in (0..N).rev() {
            let mut s = b[i][col];
            for k in (i + 1)..N {
                s = s - chol[k][i] * b[k][col];
            }
            b[i][col] = s / chol[i][i];
        }
    }
}

/// The Riccati algebra of one chunk after the model calls (the prediction from
/// `sc.io.drift` and `sc.p`, the update from the linearisation in `sc.io.potential`),
/// then the draw `x ← x̂⁺ + chol(P⁺) ε`: leaves `x̂⁺`, `P⁺`, `u` and the drawn `x`
/// in the scratch and each lane's failure code in `sc.code`. The intermediates are
/// local [`V`] matrices; the inputs are loaded and the results stored once.
#[inline(never)]
fn riccati_lanes<const M: usize, const N: usize>(c: &LaneConsts, sc: &mut ChunkLanes) {
    let vdt = V::splat(c.dt);
    let mut code = [0u64; LANES];
    // The drift's columns: x and f (not needed here), ∂f/∂x, x̂⁻.
    let io_d = &lanes(&sc.io.drift)[2 * M..];
    let jac = vload(mat::<M, M>(io_d));
    let xm = mat::<1, M>(&io_d[M * M..])[0];
    let io_p = lanes(&sc.io.potential);
    let l_res = mat::<1, N>(io_p)[0];
    let dl = mat::<N, M>(&io_p[N..]);
    let v = io_p[N + N * M];
    let g = vload(mat::<N, 1>(&io_p[N + N * M + 1..]));
    let mut w = vload(mat::<N, N>(&io_p[2 * N + N * M + 1..]));
    let mut p = vload(mat::<M, M>(&sc.p));
    let mut f = [[VZERO; M]; M];
    let mut pp = [[VZERO; M]; M];
    let mut tmp = [[VZERO; M]; M];
    let mut a = [[VZERO; M]; M];
    let mut hp = [[VZERO; M]; N];
    let mut sig = [[VZERO; N]; N];
    let mut s = [[VZERO; N]; N];
    let mut nu = [[VZERO; 1]; N];
    // Prediction: x̂⁻ is xm (computed before the potential's call); F = I + J Δt.
    for i in 0..M {
        for j in 0..M {
            let diag = V::splat(if i == j { 1.0 } else { 0.0 });
            f[i][j] = diag + jac[i][j] * vdt;
        }
    }
    mul::<M, M, M>(&f, &p, &mut tmp);
    mul_t::<M, M, M>(&tmp, &f, &mut pp);
    for i in 0..M {
        for j in 0..M {
            pp[i][j] = pp[i][j] + V::splat(c.qdt[i * M + j]);
        }
    }
    // The linearisation's checks, in the per-path kernel's order.
    fail(&mut code, not_finite(&l_res), CODE_NON_FINITE);
    fail(&mut code, v.map(f64::is_nan), CODE_NON_FINITE);
    fail(&mut code, v.map(f64::is_infinite), CODE_DOMAIN);
    // H = −∂l/∂x (negated lane by lane: a sign flip, as in the scalar kernel).
    let h: [[V; M]; N] =
        std::array::from_fn(|r| std::array::from_fn(|j| V::load(&dl[r][j].map(|x| -x))));
    // Σ_ν = W⁻¹.
    let bad = cholesky::<N>(&mut w);
    fail(&mut code, bad, CODE_NOT_PD);
    for (i, row) in sig.iter_mut().enumerate() {
        row[i] = V::splat(1.0);
    }
    cholesky_solve::<N, N>(&w, &mut sig);
    // S = Σ_ν/Δt + H P⁻ Hᵀ, with hp = H P⁻ (N × M).
    mul::<N, M, M>(&h, &pp, &mut hp);
    mul_t::<N, M, N>(&hp, &h, &mut s);
    for i in 0..N {
        for j in 0..N {
            s[i][j] = s[i][j] + sig[i][j] / vdt;
        }
    }
    let bad = cholesky::<N>(&mut s);
    fail(&mut code, bad, CODE_NOT_PD);
    // Kᵀ = S⁻¹ H P⁻ (N × M).
    let mut kt = hp;
    cholesky_solve::<N, M>(&s, &mut kt);
    // ν = Σ_ν g; δ = K ν; u = G δ; x̂⁺ = x̂⁻ + δ.
    mul::<N, N, 1>(&sig, &g, &mut nu);
    let delta: [V; M] = std::array::from_fn(|i| {
        let mut acc = VZERO;
        for r in 0..N {
            acc = acc + kt[r][i] * nu[r][0];
        }
        acc
    });
    for i in 0..c.p {
        let mut acc = VZERO;
        for k in 0..M {
            acc = acc + V::splat(c.g[i * M + k]) * delta[k];
        }
        sc.u[i] = acc.store();
    }
    let xu: [Lane; M] = std::array::from_fn(|i| (V::load(&xm[i]) + delta[i]).store());
    // A = I − K H;  P⁺ = A P⁻ Aᵀ + K (Σ_ν/Δt) Kᵀ.
    t_mul::<M, N, M>(&kt, &h, &mut a);
    for i in 0..M {
        for j in 0..M {
            let diag = V::splat(if i == j { 1.0 } else { 0.0 });
            a[i][j] = diag - a[i][j];
        }
    }
    mul::<M, M, M>(&a, &pp, &mut tmp);
    mul_t::<M, M, M>(&tmp, &a, &mut p);
    // hp = Σ_ν Kᵀ (N × M), then Σ_r Kᵀ[r, i] hp[r, j] into a.
    mul::<N, N, M>(&sig, &kt, &mut hp);
    t_mul::<M, N, M>(&kt, &hp, &mut a);
    for i in 0..M {
        for j in 0..M {
            p[i][j] = p[i][j] + a[i][j] / vdt;
        }
    }
    for i in 0..M {
        for j in 0..i {
            let v = V::splat(0.5) * (p[i][j] + p[j][i]);
            p[i][j] = v;
            p[j][i] = v;
        }
    }
    let p_out = mat_mut::<M, M>(&mut sc.p);
    for i in 0..M {
        for j in 0..M {
            p_out[i][j] = p[i][j].store();
        }
    }
    let mut bad = not_finite(&xu);
    let bu = not_finite(&sc.u[..c.p]);
    for row in p_out.iter() {
        let br = not_finite(row);
        for l in 0..LANES {
            bad[l] |= br[l];
        }
    }
    for l in 0..LANES {
        bad[l] |= bu[l];
    }
    fail(&mut code, bad, CODE_NON_FINITE);
    // The draw x ← x̂⁺ + chol(P⁺) ε (`add_lower_times` with scale 1, lane by lane).
    a = p;
    let bad = cholesky::<M>(&mut a);
    fail(&mut code, bad, CODE_NOT_PD);
    let eps = mat::<1, M>(&sc.eps)[0];
    let mut x = xu;
    for r in 0..M {
        for j in 0..=r {
            let (coef, e) = (a[r][j].store(), eps[j]);
            for l in 0..LANES {
                let a = coef[l] * 1.0;
                x[r][l] = if a != 0.0 {
                    x[r][l] + a * e[l]
                } else {
                    x[r][l]
                };
            }
        }
    }
    fail(&mut code, not_finite(&x), CODE_NON_FINITE);
    sc.xu[..M].copy_from_slice(&xu);
    sc.x[..M].copy_from_slice(&x);
    sc.code = code;
}

/// The model calls of one chunk whose states are in `sc.io.drift` (the first `m`
/// columns): the drift with its Jacobian at `x`, `x̂⁻ = x + f Δt`, and the
/// potential's linearisation at `x̂⁻`.
pub(super) fn model_calls<Mo: Model>(
    model: &Mo,
    pot: &Mo::Potential,
    k: usize,
    m: usize,
    sc: &mut ChunkLanes,
) {
    let spec = model.spec();
    let (dt, n) = (spec.dt, pot.residual_dim());
    let mut rest = &mut sc.io.drift[..];
    let x = take(&mut rest, m);
    let f = take(&mut rest, m);
    let jac = take(&mut rest, m * m);
    let xm = take(&mut rest, m);
    model
        .drift()
        .eval_jacobian_block(spec.time(k), x, LANES, f, jac);
    for ((xm, x), f) in xm.iter_mut().zip(&*x).zip(&*f) {
        *xm = x + f * dt;
    }
    let mut rest = &mut sc.io.potential[..];
    let l = take(&mut rest, n);
    let dl = take(&mut rest, n * m);
    let v = take(&mut rest, 1);
    let g = take(&mut rest, n);
    let w = take(&mut rest, n * n);
    pot.linearize_block(
        spec.at(k + 1),
        m,
        xm,
        LANES,
        LinearizationMut { l, dl, v, g, w },
    );
}

impl ClosedLoopBlock {
    /// [`step`](ClosedLoopBlock::step) for `m = M`, `n = N` (any `p`): chunk by chunk,
    /// the model calls (`calls`, [`model_calls`] for the model) and [`riccati_lanes`].
    /// The last chunk is padded with copies of its first path, whose results are
    /// dropped. Generic in the dimensions only: the model comes in through `calls`.
    pub(super) fn step_lanes<const M: usize, const N: usize>(
        &mut self,
        consts: &LaneConsts,
        calls: &mut dyn FnMut(&mut ChunkLanes),
        k: usize,
        strict: bool,
    ) -> Result<(), SampleError> {
        let (p, nb) = (self.p, self.range.n);
        self.normals.fill(M, &mut self.eps);
        let mut sc = self.lanes.take().expect("lane scratch");
        let mut c0 = 0;
        while c0 < nb {
            let len = LANES.min(nb - c0);
            {
                let x = lanes_mut(&mut sc.io.drift);
                for a in 0..M {
                    x[a] = gather(&self.x[a * nb..][..nb], c0, len);
                    sc.eps[a] = gather(&self.eps[a * nb..][..nb], c0, len);
                    for b in a..M {
                        let col = &self.cov[packed_index(a, b, M) * nb..][..nb];
                        let e = gather(col, c0, len);
                        sc.p[a * M + b] = e;
                        sc.p[b * M + a] = e;
                    }
                }
            }
            calls(&mut sc);
            riccati_lanes::<M, N>(consts, &mut sc);
            // A full chunk of live paths that all succeeded: whole-lane copies.
            if len == LANES && sc.code == [0; LANES] && self.live[c0..c0 + LANES].iter().all(|&l| l)
            {
                for a in 0..M {
                    self.x[a * nb + c0..][..LANES].copy_from_slice(&sc.x[a]);
                    for b in a..M {
                        let col = &mut self.cov[packed_index(a, b, M) * nb..][..nb];
                        col[c0..c0 + LANES].copy_from_slice(&sc.p[a * M + b]);
                    }
                }
                for q in 0..p {
                    self.u[q * nb + c0..][..LANES].copy_from_slice(&sc.u[q]);
                }
                c0 += len;
                continue;
            }
            for l in 0..len {
                let path = c0 + l;
                if !self.live[path] {
                    continue;
                }
                let cd = sc.code[l];
                if cd != 0 {
                    self.live[path] = false;
                    self.n_failed += 1;
                    if strict {
                        self.lanes = Some(sc);
                        return Err(SampleError::PathFailed {
                            step: k + 1,
                            path: self.range.first_path + path as u64,
                            kind: failure_kind(cd),
                        });
                    }
                    continue;
                }
                for a in 0..M {
                    self.x[a * nb + path] = sc.x[a][l];
                    for b in a..M {
                        self.cov[packed_index(a, b, M) * nb + path] = sc.p[a * M + b][l];
                    }
                }
                for q in 0..p {
                    self.u[q * nb + path] = sc.u[q][l];
                }
            }
            c0 += len;
        }
        self.lanes = Some(sc);
        Ok(())
    }
}

/// `x̂⁺`, `P⁺` (`m × m`) and `u` of one path.
pub(super) type SingleLanes = (Vec<f64>, Vec<f64>, Vec<f64>);

/// One noise-free update of a single path through [`riccati_lanes`] (the test hook
/// behind [`ClosedLoopBlock::update_single`]) from `x` and `p` (`m × m`): `x̂⁺`, `P⁺`
/// and `u`, or the lane's failure code.
pub(super) fn update_single_lanes<const M: usize, const N: usize>(
    consts: &LaneConsts,
    calls: &mut dyn FnMut(&mut ChunkLanes),
    x: &[f64],
    p: &[f64],
) -> Result<SingleLanes, crate::FailureKind> {
    let mut sc = ChunkLanes::new(M, N, consts.p);
    {
        let xs = lanes_mut(&mut sc.io.drift);
        for a in 0..M {
            xs[a] = [x[a]; LANES];
            for b in 0..M {
                sc.p[a * M + b] = [p[a * M + b]; LANES];
            }
        }
    }
    calls(&mut sc);
    riccati_lanes::<M, N>(consts, &mut sc);
    match sc.code[0] {
        0 => Ok((
            sc.xu.iter().map(|v| v[0]).collect(),
            sc.p.iter().map(|v| v[0]).collect(),
            sc.u.iter().map(|v| v[0]).collect(),
        )),
        cd => Err(failure_kind(cd)),
    }
}
