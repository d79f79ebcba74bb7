//! The model traits: what a problem must say, and nothing about how it is run.
//!
//! A discrete-time Ito process (MODEL.md §1, the paper's stnc_02)
//!
//! ```text
//! x_{k+1} = x_k + f(t_k, x_k) Δt + L ε_k √Δt,   ε_k ~ N(0, I_m),  L Lᵀ = Q
//! ```
//!
//! is constrained by a potential `V(t, l)` of a residual `l = l(t, x) ∈ Rⁿ`
//! (MODEL.md §2, eq:02-12): the weighted distribution carries the factor
//! `exp(−V(t_{k+1}, l(t_{k+1}, x)) Δt)` at every step.
//!
//! * [`Drift`] gives `f` and its Jacobian `J_f` (so `F = I + J_f Δt`).
//! * [`Potential`] gives `l`, `∂l/∂x` (note `H = −∂l/∂x`, eq:05-11), the curvature
//!   `C = Σ_j g_j ∇²_x l_j` for a given `g`, and `V`, `∇_l V`, `∇²_l V`.
//! * [`Model`] ties a drift, an optional potential and the fixed data of
//!   [`ModelSpec`] (Δt, initial moments, `Q`, control matrices) together. The
//!   samplers and the moment equations are generic over it, so a user model is a
//!   type that implements these traits; the built-ins ([`crate::drift`],
//!   [`crate::potential`]) are ordinary implementations.
//!
//! Each trait also has a few property methods with conservative defaults (`false`):
//! [`Drift::is_affine`], [`Potential::residual_is_affine`],
//! [`Potential::value_is_quadratic`] and [`Potential::sigma_nu_is_constant`]. They
//! say when the Gaussian difference equations are exact (MODEL.md §5), which is how
//! validation decides what it can test; a model that does not override them is
//! simply treated as approximate.
//!
//! All matrices are dense row-major `f64` slices: `a[i * ncols + j]`. Block methods
//! work on structure-of-arrays data: `xs[c * n + i]` is coordinate `c` of path `i`.
//! Their default implementations loop over paths; built-ins override them where a
//! vectorised loop is measurably faster.

use std::borrow::Cow;
use std::sync::Arc;

use crate::error::{
    ModelError, check_all_finite, check_dim, check_finite, check_len, check_positive, check_spd,
};

/// The time at which a potential is evaluated: the step index (observations are
/// indexed by it) and the time `t = t_0 + step · Δt`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct At {
    /// Step index `k` of the time `t_k`.
    pub step: usize,
    /// The time `t_k`.
    pub t: f64,
}

/// Scratch size for the per-path default block methods: models of larger dimension
/// fall back to one heap buffer per block call (never per path).
const STACK_DIM: usize = 64;

/// The drift `f(t, x)` of the process and its Jacobian.
///
/// A user drift implements [`dim`](Self::dim), [`eval`](Self::eval) and
/// [`jacobian`](Self::jacobian); the block methods have defaults that loop over the
/// paths. For example the Van der Pol oscillator `ẋ₁ = x₂`, `ẋ₂ = μ (1 − x₁²) x₂ − x₁`:
///
/// ```
/// use cito_model::Drift;
///
/// struct VanDerPol {
///     mu: f64,
/// }
///
/// impl Drift for VanDerPol {
///     fn dim(&self) -> usize {
///         2
///     }
///     fn eval(&self, _t: f64, x: &[f64], out: &mut [f64]) {
///         out[0] = x[1];
///         out[1] = self.mu * (1.0 - x[0] * x[0]) * x[1] - x[0];
///     }
///     fn jacobian(&self, _t: f64, x: &[f64], out: &mut [f64]) {
///         out[0] = 0.0;
///         out[1] = 1.0;
///         out[2] = -2.0 * self.mu * x[0] * x[1] - 1.0;
///         out[3] = self.mu * (1.0 - x[0] * x[0]);
///     }
///     // Not affine: `is_affine` keeps its default `false`.
/// }
///
/// let f = VanDerPol { mu: 1.0 };
/// let mut out = [0.0; 2];
/// f.eval(0.0, &[2.0, 0.0], &mut out);
/// assert_eq!(out, [0.0, -2.0]);
/// assert!(!f.is_affine());
/// // The block methods come with the trait: two paths, x₁ of both, then x₂ of both.
/// let xs = [2.0, 1.0, 0.0, 0.5];
/// let mut fs = [0.0; 4];
/// f.eval_block(0.0, &xs, 2, &mut fs);
/// assert_eq!(fs, [0.0, 0.5, -2.0, -1.0]);
/// ```
pub trait Drift: Send + Sync {
    /// State dimension `m`.
    fn dim(&self) -> usize;
    /// `out = f(t, x)`.
    fn eval(&self, t: f64, x: &[f64], out: &mut [f64]);
    /// `out = ∂f/∂x (t, x)`, `m × m` row-major.
    fn jacobian(&self, t: f64, x: &[f64], out: &mut [f64]);
    /// Whether `f(t, x)` is affine in `x`, `f = A(t) x + b(t)`: `J_f` does not depend
    /// on `x`. Then the prediction step is exact (MODEL.md §5). The default claims
    /// nothing (`false`); a `true` must hold at every `t` and `x`.
    fn is_affine(&self) -> bool {
        false
    }
    /// `out = f(t, x)` for `n` paths in structure-of-arrays layout.
    fn eval_block(&self, t: f64, xs: &[f64], n: usize, out: &mut [f64]) {
        let m = self.dim();
        with_scratch(2 * m, |buf| {
            let (x, f) = buf.split_at_mut(m);
            for i in 0..n {
                for c in 0..m {
                    x[c] = xs[c * n + i];
                }
                self.eval(t, x, f);
                for c in 0..m {
                    out[c * n + i] = f[c];
                }
            }
        });
    }
    /// One Euler–Maruyama step (stnc_02) for `n` paths in structure-of-arrays layout:
    /// `x ← x + f(t, x) Δt + B ε`, with `B` lower triangular `m × m` (row-major; the
    /// samplers pass `L √Δt`, `L Lᵀ = Q`) and `eps` the step's standard normals in the
    /// layout of `xs`. `f` is scratch of `m n` values. Returns whether every new
    /// coordinate is finite.
    ///
    /// The default evaluates [`eval_block`](Self::eval_block) into `f`, then adds
    /// `f Δt` and each term `B_cj ε_j` (`B_cj ≠ 0`) in turn, one pass each; built-ins
    /// fuse it all into one pass over the paths.
    fn euler_block(
        &self,
        t: f64,
        dt: f64,
        b: &[f64],
        eps: &[f64],
        xs: &mut [f64],
        n: usize,
        f: &mut [f64],
    ) -> bool {
        let m = self.dim();
        self.eval_block(t, xs, n, f);
        for (x, f) in xs[..m * n].iter_mut().zip(&f[..m * n]) {
            *x += f * dt;
        }
        crate::dense::add_lower_times(xs, b, 1.0, eps, m, n);
        // A non-short-circuiting `&` reduction, which vectorises.
        xs[..m * n].iter().fold(true, |acc, v| acc & v.is_finite())
    }
    /// `f = f(t, x)` and `jac = ∂f/∂x (t, x)` for `n` paths in structure-of-arrays
    /// layout: `f[c * n + i]` is `f_c` of path `i` and `jac[(a * m + b) * n + i]` is
    /// `∂f_a/∂x_b` of path `i`. The same values as [`eval`](Self::eval) and
    /// [`jacobian`](Self::jacobian) path by path; built-ins override it to hoist the
    /// time-dependent parts out of the path loop.
    fn eval_jacobian_block(&self, t: f64, xs: &[f64], n: usize, f: &mut [f64], jac: &mut [f64]) {
        let m = self.dim();
        with_scratch(2 * m + m * m, |buf| {
            let (x, rest) = buf.split_at_mut(m);
            let (fp, jp) = rest.split_at_mut(m);
            for i in 0..n {
                for c in 0..m {
                    x[c] = xs[c * n + i];
                }
                self.eval(t, x, fp);
                self.jacobian(t, x, jp);
                for c in 0..m {
                    f[c * n + i] = fp[c];
                }
                for k in 0..m * m {
                    jac[k * n + i] = jp[k];
                }
            }
        });
    }
}

/// What [`Potential::linearize_block`] guarantees about its outputs beyond their
/// values, so that a caller may skip arithmetic whose result is known. A `false` claims
/// nothing; a `true` must hold at every point of the call.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinearizationShape {
    /// `∂l/∂x` is the identity at every point (`r = m`, entries exactly 1 and 0).
    pub identity_jacobian: bool,
    /// `∇²_l V` is the same matrix at every point.
    pub constant_hessian: bool,
}

/// The local linearisation of a potential at `n` points, structure-of-arrays outputs
/// of [`Potential::linearize_block`] (`r` the residual dimension, `m` the state
/// dimension, `i` the point).
#[derive(Debug)]
pub struct LinearizationMut<'a> {
    /// `l[j * n + i] = l_j(t, x_i)` (length `r n`).
    pub l: &'a mut [f64],
    /// `dl[(j * m + c) * n + i] = ∂l_j/∂x_c (t, x_i)` (length `r m n`; `H = −∂l/∂x`).
    pub dl: &'a mut [f64],
    /// `v[i] = V(t, l(t, x_i))` (length `n`).
    pub v: &'a mut [f64],
    /// `g[j * n + i] = ∂V/∂l_j` at `l(t, x_i)` (length `r n`).
    pub g: &'a mut [f64],
    /// `w[(j * r + k) * n + i] = ∂²V/∂l_j∂l_k` at `l(t, x_i)` (length `r r n`).
    pub w: &'a mut [f64],
}

/// A potential `V(t, l(t, x))` with its residual `l`.
///
/// Requirements: `∇²_l V` must be positive definite wherever the moment equations
/// evaluate it (eq:05-17-01); outside the potential's domain `value` returns `+∞`
/// and the other methods may return anything (callers check the domain first).
///
/// A user potential implements the scalar methods; the block methods have defaults.
/// For example `V = ½ w l²` of the distance `l = x₁ − c` of the first coordinate
/// from `c`, which is quadratic in an affine residual and says so:
///
/// ```
/// use cito_model::{At, Potential};
///
/// struct Pull {
///     c: f64,
///     w: f64,
/// }
///
/// impl Potential for Pull {
///     fn residual_dim(&self) -> usize {
///         1
///     }
///     fn residual(&self, _: At, x: &[f64], l: &mut [f64]) {
///         l[0] = x[0] - self.c;
///     }
///     fn residual_jacobian(&self, _: At, _: &[f64], out: &mut [f64]) {
///         // ∂l/∂x is 1 × m: only the first coordinate counts.
///         out.fill(0.0);
///         out[0] = 1.0;
///     }
///     fn residual_curvature(&self, _: At, _: &[f64], _: &[f64], out: &mut [f64]) {
///         out.fill(0.0);
///     }
///     fn value(&self, _: At, l: &[f64]) -> f64 {
///         0.5 * self.w * l[0] * l[0]
///     }
///     fn gradient(&self, _: At, l: &[f64], out: &mut [f64]) {
///         out[0] = self.w * l[0];
///     }
///     fn hessian(&self, _: At, _: &[f64], out: &mut [f64]) {
///         out[0] = self.w;
///     }
///     fn residual_is_affine(&self) -> bool {
///         true
///     }
///     fn value_is_quadratic(&self) -> bool {
///         true
///     }
/// }
///
/// let p = Pull { c: 1.0, w: 4.0 };
/// let at = At { step: 1, t: 1.0 };
/// let mut l = [0.0];
/// p.residual(at, &[1.5, -3.0], &mut l);
/// assert_eq!(p.value(at, &l), 0.5);
/// // A quadratic V has a constant Σ_ν: the default of `sigma_nu_is_constant` follows.
/// assert!(p.sigma_nu_is_constant());
/// // The block methods come with the trait (two points, structure of arrays).
/// let mut v = [0.0; 2];
/// p.value_block(at, 2, &[1.5, 0.0, -3.0, 7.0], 2, &mut v);
/// assert_eq!(v, [0.5, 2.0]);
/// ```
pub trait Potential: Send + Sync {
    /// Residual dimension `n`.
    fn residual_dim(&self) -> usize;
    /// `l = l(t, x)`.
    fn residual(&self, at: At, x: &[f64], l: &mut [f64]);
    /// `∂l/∂x`, `n × m` row-major (`H = −∂l/∂x`).
    fn residual_jacobian(&self, at: At, x: &[f64], out: &mut [f64]);
    /// `C = Σ_j g_j ∇²_x l_j` (`m × m`), the curvature term that the counter term
    /// cancels (eq:05-17-02). Zero for an affine residual.
    fn residual_curvature(&self, at: At, x: &[f64], g: &[f64], out: &mut [f64]);
    /// `V(t, l)`; `+∞` outside the domain.
    fn value(&self, at: At, l: &[f64]) -> f64;
    /// `∇_l V(t, l)` (length `n`).
    fn gradient(&self, at: At, l: &[f64], out: &mut [f64]);
    /// `∇²_l V(t, l)`, `n × n` row-major.
    fn hessian(&self, at: At, l: &[f64], out: &mut [f64]);
    /// Whether the residual `l(t, x)` is affine in `x`: `∂l/∂x` does not depend on
    /// `x` and the curvature `C` is zero. The default claims nothing (`false`); a
    /// `true` must hold at every `t` and `x`.
    fn residual_is_affine(&self) -> bool {
        false
    }
    /// Whether `V(t, l)` is quadratic in `l` (`V = ½ lᵀ Σ_ν⁻¹ l` up to terms of
    /// lower degree): `∇²_l V` does not depend on `l`. With an affine residual and an
    /// affine drift the update is the Kalman filter's and exact (MODEL.md §5). The
    /// default claims nothing (`false`).
    fn value_is_quadratic(&self) -> bool {
        false
    }
    /// Whether `Σ_ν = (∇²_l V)⁻¹` at the linearisation point does not depend on the
    /// state (it may depend on `t`), as the closed-loop reference needs (MODEL.md §5).
    /// The default is [`value_is_quadratic`](Self::value_is_quadratic): the Hessian of
    /// a quadratic `V` is the same at every `l`, so it implies this; anything else
    /// claims nothing.
    fn sigma_nu_is_constant(&self) -> bool {
        self.value_is_quadratic()
    }
    /// `out_i = V(t, l(t, x_i))` for `n` paths in structure-of-arrays layout
    /// (`+∞` outside the domain). `m` is the state dimension.
    fn value_block(&self, at: At, m: usize, xs: &[f64], n: usize, out: &mut [f64]) {
        let r = self.residual_dim();
        with_scratch(m + r, |buf| {
            let (x, l) = buf.split_at_mut(m);
            for i in 0..n {
                for c in 0..m {
                    x[c] = xs[c * n + i];
                }
                self.residual(at, x, l);
                out[i] = self.value(at, l);
            }
        });
    }
    /// `l`, `V` and `∇_l V` at `n` points in structure-of-arrays layout (`xs[c * n + i]`,
    /// `m` the state dimension; `l[j * n + i]`, `v[i]`, `g[j * n + i]`): the values of
    /// [`residual`](Self::residual), [`value`](Self::value) and
    /// [`gradient`](Self::gradient) point by point, without the Jacobian and Hessian
    /// of [`linearize_block`](Self::linearize_block) (the shared-covariance
    /// closed-loop sampler needs only these). Where `l` is not finite `v` and `g` are
    /// unspecified, and where `V` is not finite `g` is: callers check `l`, then `V`.
    /// The default goes point by point (storing NaN in the unspecified places);
    /// built-ins override it to vectorise across the points.
    #[allow(clippy::too_many_arguments)]
    fn gradient_block(
        &self,
        at: At,
        m: usize,
        xs: &[f64],
        n: usize,
        l: &mut [f64],
        v: &mut [f64],
        g: &mut [f64],
    ) {
        per_point_gradient_block(self, at, m, xs, n, l, v, g);
    }
    /// The linearisation of the potential at `n` points in structure-of-arrays
    /// layout (`xs[c * n + i]`, `m` the state dimension): `l`, `∂l/∂x`, `V`, `∇_l V`
    /// and `∇²_l V` of every point, into `out` (see [`LinearizationMut`]).
    ///
    /// The same values as [`residual`](Self::residual), [`value`](Self::value),
    /// [`residual_jacobian`](Self::residual_jacobian), [`gradient`](Self::gradient)
    /// and [`hessian`](Self::hessian) point by point. Where `l` is not finite the
    /// other outputs are unspecified, and where `V` is not finite (outside the
    /// domain) the derivatives are: callers check `l` and `V` first. The default
    /// implementation then does not call `value` (it stores NaN) or the derivative
    /// methods (NaN too), as [`Potential`] allows them to assume the domain.
    /// Built-ins override it to hoist the time-dependent parts (the target `d(t)`)
    /// out of the point loop.
    ///
    /// Returns what the outputs are known to be beyond their values (the default
    /// claims nothing).
    fn linearize_block(
        &self,
        at: At,
        m: usize,
        xs: &[f64],
        n: usize,
        out: LinearizationMut<'_>,
    ) -> LinearizationShape {
        linearize_block_per_point(self, at, m, xs, n, out);
        LinearizationShape::default()
    }
    /// [`linearize_block`](Self::linearize_block) for a caller that reads `∂l/∂x` only
    /// when the returned shape does not claim [`identity_jacobian`], and `∇²_l V` only
    /// at the first point when it claims [`constant_hessian`] (the 2-D closed-loop
    /// kernel, which fills the same chunk buffer every step): an implementation may
    /// leave the rest of those two outputs as they were. `l`, `V` and `∇_l V` are
    /// written as by `linearize_block`, with the same values. The default is
    /// `linearize_block`; the quadratic target skips its identity and constant
    /// columns.
    ///
    /// [`identity_jacobian`]: LinearizationShape::identity_jacobian
    /// [`constant_hessian`]: LinearizationShape::constant_hessian
    fn linearize_block_lean(
        &self,
        at: At,
        m: usize,
        xs: &[f64],
        n: usize,
        out: LinearizationMut<'_>,
    ) -> LinearizationShape {
        self.linearize_block(at, m, xs, n, out)
    }
}

/// The point-by-point loop of the block defaults: point `i` of `xs` (`m`
/// coordinates, structure of arrays over `n` points) gathered into `x`, its residual
/// `l`, and `V` where `l` is finite (NaN elsewhere), handed to `each(i, x, l, V)`.
fn each_point<P: Potential + ?Sized>(
    p: &P,
    at: At,
    m: usize,
    xs: &[f64],
    n: usize,
    mut each: impl FnMut(usize, &[f64], &[f64], f64),
) {
    let r = p.residual_dim();
    with_scratch(m + r, |buf| {
        let (x, lp) = buf.split_at_mut(m);
        for i in 0..n {
            for c in 0..m {
                x[c] = xs[c * n + i];
            }
            p.residual(at, x, lp);
            let mut vi = f64::NAN;
            if lp.iter().all(|c| c.is_finite()) {
                vi = p.value(at, lp);
            }
            each(i, x, lp, vi);
        }
    });
}

/// The default [`Potential::gradient_block`]: the scalar methods point by point.
#[allow(clippy::too_many_arguments)]
pub(crate) fn per_point_gradient_block<P: Potential + ?Sized>(
    p: &P,
    at: At,
    m: usize,
    xs: &[f64],
    n: usize,
    l: &mut [f64],
    v: &mut [f64],
    g: &mut [f64],
) {
    let r = p.residual_dim();
    with_scratch(r, |gp| {
        each_point(p, at, m, xs, n, |i, _, lp, vi| {
            if vi.is_finite() {
                p.gradient(at, lp, gp);
            } else {
                gp.fill(f64::NAN);
            }
            v[i] = vi;
            for j in 0..r {
                l[j * n + i] = lp[j];
                g[j * n + i] = gp[j];
            }
        });
    });
}

/// The default [`Potential::linearize_block`]: the scalar methods point by point.
pub(crate) fn linearize_block_per_point<P: Potential + ?Sized>(
    p: &P,
    at: At,
    m: usize,
    xs: &[f64],
    n: usize,
    out: LinearizationMut<'_>,
) {
    let r = p.residual_dim();
    let LinearizationMut { l, dl, v, g, w } = out;
    with_scratch(r + r * m + r * r, |buf| {
        let (gp, rest) = buf.split_at_mut(r);
        let (dp, wp) = rest.split_at_mut(r * m);
        each_point(p, at, m, xs, n, |i, x, lp, vi| {
            if vi.is_finite() {
                p.residual_jacobian(at, x, dp);
                p.gradient(at, lp, gp);
                p.hessian(at, lp, wp);
            } else {
                dp.fill(f64::NAN);
                gp.fill(f64::NAN);
                wp.fill(f64::NAN);
            }
            v[i] = vi;
            for j in 0..r {
                l[j * n + i] = lp[j];
                g[j * n + i] = gp[j];
            }
            for k in 0..r * m {
                dl[k * n + i] = dp[k];
            }
            for k in 0..r * r {
                w[k * n + i] = wp[k];
            }
        });
    });
}

/// The potential type of a model that has none. It has no values, so a
/// `Model<Potential = NoPotential>` can only ever return `None` from
/// [`Model::potential`].
#[derive(Debug, Clone, Copy)]
pub enum NoPotential {}

impl Potential for NoPotential {
    fn residual_dim(&self) -> usize {
        match *self {}
    }
    fn residual(&self, _: At, _: &[f64], _: &mut [f64]) {
        match *self {}
    }
    fn residual_jacobian(&self, _: At, _: &[f64], _: &mut [f64]) {
        match *self {}
    }
    fn residual_curvature(&self, _: At, _: &[f64], _: &[f64], _: &mut [f64]) {
        match *self {}
    }
    fn value(&self, _: At, _: &[f64]) -> f64 {
        match *self {}
    }
    fn gradient(&self, _: At, _: &[f64], _: &mut [f64]) {
        match *self {}
    }
    fn hessian(&self, _: At, _: &[f64], _: &mut [f64]) {
        match *self {}
    }
}

/// A diffusion covariance that depends on time: `Q(t)`, `m × m` row-major.
///
/// The step `k → k + 1` of the process uses `Q(t_k)` (see
/// [`ModelSpec::diffusion_at`]); samplers and moment equations evaluate it once per
/// step, never per path.
///
/// Two schedules compare equal when their labels are equal (a closure cannot be
/// compared), and `Debug` prints the label: the label must identify the schedule,
/// e.g. be its source text.
///
/// ```
/// use cito_model::DiffusionSchedule;
/// let s = DiffusionSchedule::new("(1 + t) I", |t, out: &mut [f64]| {
///     out.copy_from_slice(&[1.0 + t, 0.0, 0.0, 1.0 + t]);
/// });
/// let mut q = [0.0; 4];
/// s.eval(2.0, &mut q);
/// assert_eq!(q, [3.0, 0.0, 0.0, 3.0]);
/// assert_eq!(format!("{s:?}"), "DiffusionSchedule(\"(1 + t) I\")");
/// ```
#[derive(Clone)]
pub struct DiffusionSchedule {
    label: String,
    eval: Arc<ScheduleFn>,
}

/// The function of a [`DiffusionSchedule`]: `(t, out)` ↦ `out = Q(t)`.
type ScheduleFn = dyn Fn(f64, &mut [f64]) + Send + Sync;

impl DiffusionSchedule {
    /// A schedule named `label` with `eval(t, out)` writing `Q(t)` into `out`
    /// (`m × m` row-major). The label must identify the schedule (it is what
    /// equality compares).
    pub fn new(
        label: impl Into<String>,
        eval: impl Fn(f64, &mut [f64]) + Send + Sync + 'static,
    ) -> Self {
        DiffusionSchedule {
            label: label.into(),
            eval: Arc::new(eval),
        }
    }

    /// The label that identifies the schedule.
    pub fn label(&self) -> &str {
        &self.label
    }

    /// `out = Q(t)`.
    pub fn eval(&self, t: f64, out: &mut [f64]) {
        (self.eval)(t, out)
    }
}

impl std::fmt::Debug for DiffusionSchedule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("DiffusionSchedule")
            .field(&self.label)
            .finish()
    }
}

impl PartialEq for DiffusionSchedule {
    /// Equal labels: the label identifies the schedule.
    fn eq(&self, other: &Self) -> bool {
        self.label == other.label
    }
}

/// The fixed data of a model: names, time grid, initial moments, diffusion and the
/// control matrices. Constructed validated by the scenario loader (or by hand with
/// [`ModelSpec::new`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ModelSpec {
    /// State coordinate names (length `m`), used for column names.
    pub state_names: Vec<String>,
    /// Control input names (length `p`).
    pub control_names: Vec<String>,
    /// Step `Δt > 0`.
    pub dt: f64,
    /// Initial time `t_0`.
    pub t0: f64,
    /// Number of steps `K` (times `t_0 … t_K`).
    pub steps: usize,
    /// Initial mean `x̂_0`.
    pub mean0: Vec<f64>,
    /// Initial covariance `P_0`, `m × m`.
    pub cov0: Vec<f64>,
    /// Diffusion covariance per unit time `Q`, `m × m` (with a
    /// [`diffusion_schedule`](Self::diffusion_schedule), `Q(t_0)`).
    pub q: Vec<f64>,
    /// Lower Cholesky factor `L` of `Q` (with a schedule, of `Q(t_0)`).
    pub q_chol: Vec<f64>,
    /// A time-dependent `Q(t)`; `None` means the constant [`q`](Self::q) at every
    /// time. Read it through [`diffusion_at`](Self::diffusion_at) and
    /// [`diffusion_chol_at`](Self::diffusion_chol_at).
    pub diffusion_schedule: Option<DiffusionSchedule>,
    /// Control matrix `B`, `m × p`.
    pub b: Vec<f64>,
    /// Control weight `R`, `p × p`.
    pub r: Vec<f64>,
}

impl ModelSpec {
    /// A spec with `B = R = I` and the state names as control names, checked: at
    /// least one state name, `Δt` finite and positive, `t_0` finite, `x̂_0` of
    /// length `m` and finite, `P_0` and `Q` `m × m`, symmetric and positive definite.
    ///
    /// ```
    /// use cito_model::{ModelError, ModelSpec};
    /// let spec = ModelSpec::new(vec!["x".into()], 0.1, 0.0, 10, vec![1.0], vec![1.0], vec![0.5])?;
    /// assert_eq!(spec.time(10), 1.0);
    /// let bad = ModelSpec::new(vec!["x".into()], 0.0, 0.0, 10, vec![1.0], vec![1.0], vec![0.5]);
    /// assert!(matches!(bad, Err(ModelError::NotPositive { .. })));
    /// # Ok::<(), ModelError>(())
    /// ```
    pub fn new(
        state_names: Vec<String>,
        dt: f64,
        t0: f64,
        steps: usize,
        mean0: Vec<f64>,
        cov0: Vec<f64>,
        q: Vec<f64>,
    ) -> Result<Self, ModelError> {
        let m = state_names.len();
        check_dim("state_names.len()", m, 1)?;
        check_positive("dt", dt)?;
        check_finite("t0", t0)?;
        check_len("mean0", &mean0, m)?;
        check_all_finite("mean0", &mean0)?;
        check_spd("cov0", &cov0, m)?;
        let q_chol = check_spd("q", &q, m)?;
        Ok(ModelSpec {
            control_names: state_names.clone(),
            state_names,
            dt,
            t0,
            steps,
            mean0,
            cov0,
            q,
            q_chol,
            diffusion_schedule: None,
            b: crate::dense::identity(m),
            r: crate::dense::identity(m),
        })
    }

    /// State dimension `m`.
    pub fn dim(&self) -> usize {
        self.state_names.len()
    }

    /// Control dimension `p`.
    pub fn control_dim(&self) -> usize {
        self.control_names.len()
    }

    /// The time of step `k`.
    pub fn time(&self, k: usize) -> f64 {
        self.t0 + k as f64 * self.dt
    }

    /// Step `k` with its time.
    pub fn at(&self, k: usize) -> At {
        At {
            step: k,
            t: self.time(k),
        }
    }

    /// `Q(t_k)`, the diffusion covariance of the step `k → k + 1`: the constant
    /// [`q`](Self::q) (borrowed) without a schedule.
    pub fn diffusion_at(&self, k: usize) -> Cow<'_, [f64]> {
        match &self.diffusion_schedule {
            None => Cow::Borrowed(&self.q),
            Some(s) => {
                let m = self.dim();
                let mut out = vec![0.0; m * m];
                s.eval(self.time(k), &mut out);
                Cow::Owned(out)
            }
        }
    }

    /// The lower Cholesky factor of `Q(t_k)`: the constant
    /// [`q_chol`](Self::q_chol) (borrowed) without a schedule. Where `Q(t_k)` has no
    /// factor, a factor of NaNs ([`check_diffusion_schedule`](Self::check_diffusion_schedule)
    /// refuses such a schedule up front).
    pub fn diffusion_chol_at(&self, k: usize) -> Cow<'_, [f64]> {
        if self.diffusion_schedule.is_none() {
            return Cow::Borrowed(&self.q_chol);
        }
        let m = self.dim();
        let q = self.diffusion_at(k);
        Cow::Owned(crate::dense::cholesky_lower(&q, m).unwrap_or_else(|| vec![f64::NAN; m * m]))
    }

    /// Checks `Q(t_k)` for `k = 0 … K`: finite, symmetric and positive definite
    /// (the checks of [`ModelSpec::new`] for `q`). The error names the first step
    /// that fails and its time. Without a schedule there is nothing to check.
    ///
    /// ```
    /// use cito_model::{DiffusionSchedule, ModelError, ModelSpec};
    /// let mut spec = ModelSpec::new(vec!["x".into()], 1.0, 0.0, 10, vec![0.0], vec![1.0], vec![1.0])?;
    /// spec.diffusion_schedule = Some(DiffusionSchedule::new("1 - t/5", |t, q: &mut [f64]| {
    ///     q[0] = 1.0 - t / 5.0;
    /// }));
    /// let err = spec.check_diffusion_schedule().unwrap_err();
    /// assert!(matches!(err, ModelError::DiffusionAtStep { step: 5, .. }));
    /// assert!(err.to_string().starts_with("the diffusion covariance at step 5 (t = 5)"));
    /// # Ok::<(), ModelError>(())
    /// ```
    pub fn check_diffusion_schedule(&self) -> Result<(), ModelError> {
        if self.diffusion_schedule.is_none() {
            return Ok(());
        }
        let m = self.dim();
        for k in 0..=self.steps {
            let q = self.diffusion_at(k);
            check_spd("q", &q, m).map_err(|e| ModelError::DiffusionAtStep {
                param: "q".to_string(),
                step: k,
                t: self.time(k),
                reason: Box::new(e),
            })?;
        }
        Ok(())
    }
}

/// A constrained Ito process: a drift, an optional potential and the fixed data.
///
/// [`ItoModel`] composes any drift and potential by reference; a user type can also
/// own its parts. For example a damped scalar process pulled towards `c`:
///
/// ```
/// use cito_model::drift::Affine;
/// use cito_model::potential::{QuadraticTarget, Target};
/// use cito_model::{Model, ModelError, ModelSpec};
///
/// struct Pulled {
///     spec: ModelSpec,
///     drift: Affine,
///     pull: QuadraticTarget,
/// }
///
/// impl Model for Pulled {
///     type Drift = Affine;
///     type Potential = QuadraticTarget;
///     fn spec(&self) -> &ModelSpec {
///         &self.spec
///     }
///     fn drift(&self) -> &Affine {
///         &self.drift
///     }
///     fn potential(&self) -> Option<&QuadraticTarget> {
///         Some(&self.pull)
///     }
/// }
///
/// let model = Pulled {
///     spec: ModelSpec::new(vec!["x".into()], 0.1, 0.0, 50, vec![0.0], vec![1.0], vec![0.2])?,
///     drift: Affine::new(vec![-0.5], vec![0.0])?,
///     pull: QuadraticTarget::new(Target::Constant(vec![1.0]), vec![10.0])?,
/// };
/// assert_eq!(model.spec().dim(), 1);
/// // An affine drift and a quadratic potential of an affine residual: the moment
/// // equations are exact for this model.
/// assert!(model.is_linear_gaussian());
/// # Ok::<(), ModelError>(())
/// ```
pub trait Model: Send + Sync {
    /// The drift type.
    type Drift: Drift;
    /// The potential type ([`NoPotential`] for a free model).
    type Potential: Potential;
    /// Names, time grid, initial moments, `Q`, control matrices.
    fn spec(&self) -> &ModelSpec;
    /// The drift.
    fn drift(&self) -> &Self::Drift;
    /// The potential, if the process is constrained.
    fn potential(&self) -> Option<&Self::Potential>;
    /// Whether the model is linear-Gaussian, from the properties its parts report:
    /// an affine drift, and no potential or a quadratic `V` of an affine residual with
    /// constant `Σ_ν`. Then the Gaussian difference equations, `log Z` and the
    /// backward recursion are exact (MODEL.md §5).
    fn is_linear_gaussian(&self) -> bool {
        self.drift().is_affine()
            && self.potential().is_none_or(|p| {
                p.residual_is_affine() && p.value_is_quadratic() && p.sigma_nu_is_constant()
            })
    }
}

/// The plain composition of a spec, a drift and an optional potential, by reference.
#[derive(Debug, Clone, Copy)]
pub struct ItoModel<'a, D, P> {
    /// Fixed data.
    pub spec: &'a ModelSpec,
    /// Drift.
    pub drift: &'a D,
    /// Potential.
    pub potential: Option<&'a P>,
}

impl<D: Drift, P: Potential> Model for ItoModel<'_, D, P> {
    type Drift = D;
    type Potential = P;
    fn spec(&self) -> &ModelSpec {
        self.spec
    }
    fn drift(&self) -> &D {
        self.drift
    }
    fn potential(&self) -> Option<&P> {
        self.potential
    }
}

/// Runs `f` with a zeroed scratch buffer of `len` values: on the stack when small.
fn with_scratch<R>(len: usize, f: impl FnOnce(&mut [f64]) -> R) -> R {
    if len <= 2 * STACK_DIM {
        let mut buf = [0.0; 2 * STACK_DIM];
        f(&mut buf[..len])
    } else {
        let mut buf = vec![0.0; len];
        f(&mut buf)
    }
}

/// A drift behind a trait object: the drift type of the one model type that
/// [`Scenario::visit`](crate::Scenario::visit) hands every scenario on as, whatever
/// its built-in drift, so the engine is compiled once and not once per pair of a
/// built-in drift and potential (32 pairs: most of a release build's time).
///
/// Every method forwards to the drift's own (its overrides, or the trait's defaults
/// compiled for its type), so the values are those of the concrete drift, bit for
/// bit. The cost is one indirect call per call: the samplers call the block methods
/// once per block or chunk of paths, and the per-point ones only in the per-path
/// kernels of larger dimensions, where one call is dwarfed by the `O(m³)` algebra
/// around it.
#[derive(Clone, Copy)]
pub struct DynDrift<'a>(pub &'a dyn Drift);

impl std::fmt::Debug for DynDrift<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "DynDrift(m = {})", self.0.dim())
    }
}

impl Drift for DynDrift<'_> {
    #[inline]
    fn dim(&self) -> usize {
        self.0.dim()
    }
    #[inline]
    fn eval(&self, t: f64, x: &[f64], out: &mut [f64]) {
        self.0.eval(t, x, out)
    }
    #[inline]
    fn jacobian(&self, t: f64, x: &[f64], out: &mut [f64]) {
        self.0.jacobian(t, x, out)
    }
    #[inline]
    fn is_affine(&self) -> bool {
        self.0.is_affine()
    }
    #[inline]
    fn eval_block(&self, t: f64, xs: &[f64], n: usize, out: &mut [f64]) {
        self.0.eval_block(t, xs, n, out)
    }
    #[inline]
    fn euler_block(
        &self,
        t: f64,
        dt: f64,
        b: &[f64],
        eps: &[f64],
        xs: &mut [f64],
        n: usize,
        f: &mut [f64],
    ) -> bool {
        self.0.euler_block(t, dt, b, eps, xs, n, f)
    }
    #[inline]
    fn eval_jacobian_block(&self, t: f64, xs: &[f64], n: usize, f: &mut [f64], jac: &mut [f64]) {
        self.0.eval_jacobian_block(t, xs, n, f, jac)
    }
}

/// A potential behind a trait object: the potential type of the one model type of
/// [`Scenario::visit`](crate::Scenario::visit) (see [`DynDrift`]). Every method
/// forwards to the potential's own, so the values are bit for bit the concrete
/// potential's.
#[derive(Clone, Copy)]
pub struct DynPotential<'a>(pub &'a dyn Potential);

impl std::fmt::Debug for DynPotential<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "DynPotential(n = {})", self.0.residual_dim())
    }
}

impl Potential for DynPotential<'_> {
    #[inline]
    fn residual_dim(&self) -> usize {
        self.0.residual_dim()
    }
    #[inline]
    fn residual(&self, at: At, x: &[f64], l: &mut [f64]) {
        self.0.residual(at, x, l)
    }
    #[inline]
    fn residual_jacobian(&self, at: At, x: &[f64], out: &mut [f64]) {
        self.0.residual_jacobian(at, x, out)
    }
    #[inline]
    fn residual_curvature(&self, at: At, x: &[f64], g: &[f64], out: &mut [f64]) {
        self.0.residual_curvature(at, x, g, out)
    }
    #[inline]
    fn value(&self, at: At, l: &[f64]) -> f64 {
        self.0.value(at, l)
    }
    #[inline]
    fn gradient(&self, at: At, l: &[f64], out: &mut [f64]) {
        self.0.gradient(at, l, out)
    }
    #[inline]
    fn hessian(&self, at: At, l: &[f64], out: &mut [f64]) {
        self.0.hessian(at, l, out)
    }
    #[inline]
    fn residual_is_affine(&self) -> bool {
        self.0.residual_is_affine()
    }
    #[inline]
    fn value_is_quadratic(&self) -> bool {
        self.0.value_is_quadratic()
    }
    #[inline]
    fn sigma_nu_is_constant(&self) -> bool {
        self.0.sigma_nu_is_constant()
    }
    #[inline]
    fn value_block(&self, at: At, m: usize, xs: &[f64], n: usize, out: &mut [f64]) {
        self.0.value_block(at, m, xs, n, out)
    }
    #[inline]
    fn gradient_block(
        &self,
        at: At,
        m: usize,
        xs: &[f64],
        n: usize,
        l: &mut [f64],
        v: &mut [f64],
        g: &mut [f64],
    ) {
        self.0.gradient_block(at, m, xs, n, l, v, g)
    }
    #[inline]
    fn linearize_block(
        &self,
        at: At,
        m: usize,
        xs: &[f64],
        n: usize,
        out: LinearizationMut<'_>,
    ) -> LinearizationShape {
        self.0.linearize_block(at, m, xs, n, out)
    }
    #[inline]
    fn linearize_block_lean(
        &self,
        at: At,
        m: usize,
        xs: &[f64],
        n: usize,
        out: LinearizationMut<'_>,
    ) -> LinearizationShape {
        self.0.linearize_block_lean(at, m, xs, n, out)
    }
}
