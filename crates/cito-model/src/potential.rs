//! Built-in potentials (MODEL.md §2, §6).
//!
//! | type | `V(t, l)` | `l(t, x)` | `∂l/∂x` | `C = Σ g_j ∇²l_j` |
//! |---|---|---|---|---|
//! | [`QuadraticTarget`] | `½ lᵀ Σ_ν⁻¹ l` | `x − d(t)` | `I` | `0` |
//! | [`LogBarrier`] | `−aᵀ ln l` (`+∞` for `l ≤ 0`) | `x` | `I` | `0` |
//! | [`DoubleWell`] | `½ lᵀ Σ_ν⁻¹ l` | `xₘ² − dₘ(t)²` | `diag(2x)` | `diag(2g)` |
//! | [`Observation`] | `½ lᵀ Σ_ν⁻¹ l` | `y_k − h(x)` | `−∂h/∂x` | `−Σ g_j ∇²h_j` |
//!
//! For the log barrier `∇²_l V = diag(a / l²)`, so `Σ_ν = diag(l² / a)` is derived from
//! `V` as in the paper (eq:inicond07). The observation potential is the EKF case
//! (eq:06-01-01, 06-01-02): with `H = ∂h/∂x` the update of `cito-moments` is the EKF.
//! Angle components of a measurement (a bearing) have their residual wrapped into
//! `(−π, π]`.
//!
//! What each reports about itself (the properties validation decides exactness by,
//! MODEL.md §5):
//!
//! | type | [`residual_is_affine`](Potential::residual_is_affine) | [`value_is_quadratic`](Potential::value_is_quadratic) | [`sigma_nu_is_constant`](Potential::sigma_nu_is_constant) |
//! |---|---|---|---|
//! | [`QuadraticTarget`] | yes | yes | yes |
//! | [`LogBarrier`] | yes | no | no (`Σ_ν = diag(l² / a)`) |
//! | [`DoubleWell`] | no | yes | yes |
//! | [`Observation`] | when `h` is linear ([`Measurement::is_linear`]) with no angle | yes | yes |
//!
//! The constructors validate their input and return a [`ModelError`] naming the
//! offending parameter.

use crate::error::{
    ModelError, check_all_finite, check_dim, check_finite, check_len, check_positive, check_spd,
};
use crate::traits::{
    At, LinearizationMut, LinearizationShape, Potential, linearize_block_per_point,
    per_point_gradient_block,
};

/// A target `d(t)` for the quadratic and double-well potentials.
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    /// `d(t) = d`.
    Constant(Vec<f64>),
    /// The paper's schedule `d(t) = d₀ [1 + tanh(s (t − t_c))]` (double well: `d₀ = 0.2`,
    /// `s = 0.01`, `t_c = 2500`).
    Tanh {
        /// `d₀`, one per coordinate.
        scale: Vec<f64>,
        /// `s`.
        rate: f64,
        /// `t_c`.
        center: f64,
    },
}

impl Target {
    /// Dimension of `d`.
    pub fn dim(&self) -> usize {
        match self {
            Target::Constant(d) => d.len(),
            Target::Tanh { scale, .. } => scale.len(),
        }
    }

    /// Checks that `d` has at least one component and finite parameters; returns its
    /// dimension.
    fn validate(&self) -> Result<usize, ModelError> {
        check_dim("target dimension", self.dim(), 1)?;
        match self {
            Target::Constant(d) => check_all_finite("target", d)?,
            Target::Tanh {
                scale,
                rate,
                center,
            } => {
                check_all_finite("target.scale", scale)?;
                check_finite("target.rate", *rate)?;
                check_finite("target.center", *center)?;
            }
        }
        Ok(self.dim())
    }

    /// `out = d(t)`.
    pub fn eval(&self, t: f64, out: &mut [f64]) {
        match self {
            Target::Constant(d) => out.copy_from_slice(d),
            Target::Tanh {
                scale,
                rate,
                center,
            } => {
                let f = 1.0 + (rate * (t - center)).tanh();
                for (o, d0) in out.iter_mut().zip(scale) {
                    *o = d0 * f;
                }
            }
        }
    }
}

/// `½ lᵀ W l` and its derivatives, shared by the quadratic potentials (`W = Σ_ν⁻¹`).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct QuadraticForm {
    pub(crate) n: usize,
    pub(crate) w: Vec<f64>,
}

impl QuadraticForm {
    /// `W` (`n × n`) checked symmetric positive definite (eq:05-17-01).
    pub(crate) fn new(n: usize, w: Vec<f64>) -> Result<Self, ModelError> {
        check_spd("w", &w, n)?;
        Ok(QuadraticForm { n, w })
    }

    pub(crate) fn value(&self, l: &[f64]) -> f64 {
        let n = self.n;
        let mut s = 0.0;
        for i in 0..n {
            let mut wl = 0.0;
            for j in 0..n {
                wl += self.w[i * n + j] * l[j];
            }
            s += l[i] * wl;
        }
        0.5 * s
    }

    pub(crate) fn gradient(&self, l: &[f64], out: &mut [f64]) {
        let n = self.n;
        for i in 0..n {
            out[i] = (0..n).map(|j| self.w[i * n + j] * l[j]).sum();
        }
    }

    /// `g = W l` and `v = ½ lᵀ W l` for `np` points in structure-of-arrays layout,
    /// bit for bit [`gradient`](Self::gradient) (its sums start at −0.0) and
    /// [`value`](Self::value): `value`'s inner sums start at +0.0 instead, which
    /// can change only the sign of a zero, and `s = 0.0 + Σ lᵢ (W l)ᵢ` is the same
    /// for either sign (starting at +0.0, `s` is never −0.0).
    pub(crate) fn value_gradient_block(&self, np: usize, l: &[f64], v: &mut [f64], g: &mut [f64]) {
        let r = self.n;
        let (l, g, v) = (&l[..r * np], &mut g[..r * np], &mut v[..np]);
        for j in 0..r {
            let gj = &mut g[j * np..(j + 1) * np];
            gj.fill(-0.0);
            for k in 0..r {
                let a = self.w[j * r + k];
                for (gi, li) in gj.iter_mut().zip(&l[k * np..(k + 1) * np]) {
                    *gi += a * li;
                }
            }
        }
        v.fill(0.0);
        for j in 0..r {
            for ((vi, li), gi) in v.iter_mut().zip(&l[j * np..]).zip(&g[j * np..(j + 1) * np]) {
                *vi += li * gi;
            }
        }
        for vi in v.iter_mut() {
            *vi *= 0.5;
        }
    }

    /// `g = W l`, `v = ½ lᵀ g` and the constant `w = W` for `np` points whose
    /// residuals are already in `out.l` (structure of arrays), in the order of
    /// operations of [`value`](Self::value) and [`gradient`](Self::gradient).
    pub(crate) fn finish_block(&self, np: usize, out: &mut LinearizationMut<'_>) {
        self.finish_block_as(np, out, false)
    }

    /// [`finish_block`](Self::finish_block), with `w = W` at the first point only when
    /// `lean` (see [`Potential::linearize_block_lean`]).
    pub(crate) fn finish_block_as(&self, np: usize, out: &mut LinearizationMut<'_>, lean: bool) {
        let r = self.n;
        if r == 2 {
            return self.finish_block_2d(np, out, lean);
        }
        let l = &out.l[..r * np];
        let g = &mut out.g[..r * np];
        for j in 0..r {
            let gj = &mut g[j * np..(j + 1) * np];
            gj.fill(0.0);
            for k in 0..r {
                let a = self.w[j * r + k];
                for (gi, li) in gj.iter_mut().zip(&l[k * np..(k + 1) * np]) {
                    *gi += a * li;
                }
            }
        }
        let v = &mut out.v[..np];
        v.fill(0.0);
        for j in 0..r {
            for ((vi, li), gi) in v.iter_mut().zip(&l[j * np..]).zip(&g[j * np..(j + 1) * np]) {
                *vi += li * gi;
            }
        }
        for vi in v.iter_mut() {
            *vi *= 0.5;
        }
        self.fill_hessian(np, out.w, lean);
    }
}

impl QuadraticForm {
    /// [`finish_block_as`](Self::finish_block_as) for `n = 2` in one pass.
    fn finish_block_2d(&self, np: usize, out: &mut LinearizationMut<'_>, lean: bool) {
        let w = self.w_2d();
        let (l0, l1) = out.l[..2 * np].split_at(np);
        let (g0, g1) = out.g[..2 * np].split_at_mut(np);
        quad_2d_block(w, l0, l1, g0, g1, &mut out.v[..np]);
        self.fill_hessian(np, out.w, lean);
    }

    /// `l = x − d`, then [`finish_block_2d`](Self::finish_block_2d), in one pass (`l`
    /// is written, not read back).
    fn shifted_block_2d(
        &self,
        np: usize,
        xs: &[f64],
        d: [f64; 2],
        out: &mut LinearizationMut<'_>,
        lean: bool,
    ) {
        let w = self.w_2d();
        let (x0, x1) = xs[..2 * np].split_at(np);
        let (l0, l1) = out.l[..2 * np].split_at_mut(np);
        let (g0, g1) = out.g[..2 * np].split_at_mut(np);
        shifted_quad_2d_block(w, d, x0, x1, l0, l1, g0, g1, &mut out.v[..np]);
        self.fill_hessian(np, out.w, lean);
    }

    /// `W` of an `n = 2` form, row-major.
    fn w_2d(&self) -> [f64; 4] {
        let w = &self.w;
        [w[0], w[1], w[2], w[3]]
    }

    /// `∇²_l V = W` at every point, or with `lean` at the first point only.
    #[inline]
    fn fill_hessian(&self, np: usize, out_w: &mut [f64], lean: bool) {
        if lean {
            if np > 0 {
                for (k, a) in self.w.iter().enumerate() {
                    out_w[k * np] = *a;
                }
            }
            return;
        }
        for (k, a) in self.w.iter().enumerate() {
            out_w[k * np..(k + 1) * np].fill(*a);
        }
    }
}

/// `(W l, ½ lᵀ W l)` for `n = 2` (`w` row-major), in the order of operations of
/// [`QuadraticForm::gradient`] and [`QuadraticForm::value`] up to the sign of a zero
/// sum (see [`QuadraticForm::value_gradient_block`]).
#[inline(always)]
fn quad_2d(w: [f64; 4], a: f64, b: f64) -> (f64, f64, f64) {
    let (ga, gb) = (w[0] * a + w[1] * b, w[2] * a + w[3] * b);
    (ga, gb, 0.5 * (a * ga + b * gb))
}

cito_paths::multiversion! {
    /// [`quad_2d`] at every point `l = (l0[i], l1[i])`: `g = W l`, `v = ½ lᵀ W l`.
    fn quad_2d_block(
        w: [f64; 4],
        l0: &[f64],
        l1: &[f64],
        g0: &mut [f64],
        g1: &mut [f64],
        v: &mut [f64],
    ) {
        let n = v.len();
        let (l0, l1, g0, g1) = (&l0[..n], &l1[..n], &mut g0[..n], &mut g1[..n]);
        for i in 0..n {
            (g0[i], g1[i], v[i]) = quad_2d(w, l0[i], l1[i]);
        }
    }
}

cito_paths::multiversion! {
    /// `l = x − d` written, then [`quad_2d`] of it, at every point.
    fn shifted_quad_2d_block(
        w: [f64; 4],
        d: [f64; 2],
        x0: &[f64],
        x1: &[f64],
        l0: &mut [f64],
        l1: &mut [f64],
        g0: &mut [f64],
        g1: &mut [f64],
        v: &mut [f64],
    ) {
        let n = v.len();
        let (x0, x1, l0, l1) = (&x0[..n], &x1[..n], &mut l0[..n], &mut l1[..n]);
        let (g0, g1) = (&mut g0[..n], &mut g1[..n]);
        for i in 0..n {
            let (a, b) = (x0[i] - d[0], x1[i] - d[1]);
            (l0[i], l1[i]) = (a, b);
            (g0[i], g1[i], v[i]) = quad_2d(w, a, b);
        }
    }
}

cito_paths::multiversion! {
    /// `V = ½ (w00 a² + (w01 + w10) a b + w11 b²)` at `(a, b) = x − d`, every point,
    /// as `½ (a (w00 a + w01 b) + b (w10 a + w11 b))`.
    fn quad_value_2d_block(w: [f64; 4], d: [f64; 2], x0: &[f64], x1: &[f64], v: &mut [f64]) {
        let n = v.len();
        let (x0, x1) = (&x0[..n], &x1[..n]);
        let (w00, w01, w10, w11) = (w[0], w[1], w[2], w[3]);
        for i in 0..n {
            let (a, b) = (x0[i] - d[0], x1[i] - d[1]);
            v[i] = 0.5 * (a * (w00 * a + w01 * b) + b * (w10 * a + w11 * b));
        }
    }
}

/// Largest residual dimension of the built-ins' block overrides (a stack buffer for
/// the target); larger ones use the per-point default.
const BLOCK_DIM: usize = 16;

/// `out.dl` = the `r × m` buffer that [`identity_into`] gives, at every point.
fn identity_block(r: usize, m: usize, np: usize, dl: &mut [f64]) {
    dl[..r * m * np].fill(0.0);
    for j in 0..r {
        dl[(j * r + j) * np..(j * r + j + 1) * np].fill(1.0);
    }
}

/// `V = ½ (x − d(t))ᵀ Σ_ν⁻¹ (x − d(t))` (Figs. 2–3 of the paper).
#[derive(Debug, Clone, PartialEq)]
pub struct QuadraticTarget {
    target: Target,
    form: QuadraticForm,
}

impl QuadraticTarget {
    /// `w = Σ_ν⁻¹` (`n × n`, symmetric positive definite), target of dimension
    /// `n ≥ 1` with finite parameters.
    ///
    /// ```
    /// use cito_model::ModelError;
    /// use cito_model::potential::{QuadraticTarget, Target};
    /// let d = Target::Constant(vec![0.2, -0.1]);
    /// let p = QuadraticTarget::new(d.clone(), vec![1e3, 0.0, 0.0, 1e4])?;
    /// assert_eq!(p.weight(), &[1e3, 0.0, 0.0, 1e4]);
    /// assert!(matches!(
    ///     QuadraticTarget::new(d, vec![1.0, 2.0, 2.0, 1.0]),
    ///     Err(ModelError::NotPositiveDefinite { .. })
    /// ));
    /// # Ok::<(), ModelError>(())
    /// ```
    pub fn new(target: Target, w: Vec<f64>) -> Result<Self, ModelError> {
        let n = target.validate()?;
        Ok(QuadraticTarget {
            target,
            form: QuadraticForm::new(n, w)?,
        })
    }

    /// The target `d(t)`.
    pub fn target(&self) -> &Target {
        &self.target
    }

    /// The weight `Σ_ν⁻¹` (`n × n`, row-major).
    pub fn weight(&self) -> &[f64] {
        &self.form.w
    }
}

impl Potential for QuadraticTarget {
    fn residual_dim(&self) -> usize {
        self.form.n
    }
    fn residual(&self, at: At, x: &[f64], l: &mut [f64]) {
        self.target.eval(at.t, l);
        for (l, x) in l.iter_mut().zip(x) {
            *l = x - *l;
        }
    }
    fn residual_jacobian(&self, _: At, _: &[f64], out: &mut [f64]) {
        identity_into(self.form.n, out);
    }
    fn residual_curvature(&self, _: At, _: &[f64], _: &[f64], out: &mut [f64]) {
        out.fill(0.0);
    }
    fn value(&self, _: At, l: &[f64]) -> f64 {
        self.form.value(l)
    }
    fn gradient(&self, _: At, l: &[f64], out: &mut [f64]) {
        self.form.gradient(l, out);
    }
    fn hessian(&self, _: At, _: &[f64], out: &mut [f64]) {
        out.copy_from_slice(&self.form.w);
    }
    fn residual_is_affine(&self) -> bool {
        true
    }
    fn value_is_quadratic(&self) -> bool {
        true
    }
    fn gradient_block(
        &self,
        at: At,
        m: usize,
        xs: &[f64],
        np: usize,
        l: &mut [f64],
        v: &mut [f64],
        g: &mut [f64],
    ) {
        let r = self.form.n;
        if r > BLOCK_DIM || r > m {
            return per_point_gradient_block(self, at, m, xs, np, l, v, g);
        }
        let mut d = [0.0; BLOCK_DIM];
        self.target.eval(at.t, &mut d[..r]);
        for j in 0..r {
            for (l, x) in l[j * np..(j + 1) * np].iter_mut().zip(&xs[j * np..]) {
                *l = x - d[j];
            }
        }
        self.form.value_gradient_block(np, l, v, g);
    }
    fn value_block(&self, at: At, m: usize, xs: &[f64], n: usize, out: &mut [f64]) {
        if m != 2 {
            return default_value_block(self, at, m, xs, n, out);
        }
        // The 2-D case vectorises: V = ½ (w00 a² + 2 w01 a b + w11 b²).
        let mut d = [0.0; 2];
        self.target.eval(at.t, &mut d);
        let w = &self.form.w;
        let (x1, x2) = xs.split_at(n);
        quad_value_2d_block([w[0], w[1], w[2], w[3]], d, x1, x2, &mut out[..n]);
    }
    fn linearize_block(
        &self,
        at: At,
        m: usize,
        xs: &[f64],
        n: usize,
        out: LinearizationMut<'_>,
    ) -> LinearizationShape {
        self.linearize_as(at, m, xs, n, out, false)
    }
    fn linearize_block_lean(
        &self,
        at: At,
        m: usize,
        xs: &[f64],
        n: usize,
        out: LinearizationMut<'_>,
    ) -> LinearizationShape {
        self.linearize_as(at, m, xs, n, out, true)
    }
}

impl QuadraticTarget {
    /// [`Potential::linearize_block`], or with `lean` its lean form
    /// ([`Potential::linearize_block_lean`]): the identity `∂l/∂x` (when `r = m`) not
    /// written, the constant `∇²_l V` only at the first point.
    fn linearize_as(
        &self,
        at: At,
        m: usize,
        xs: &[f64],
        n: usize,
        mut out: LinearizationMut<'_>,
        lean: bool,
    ) -> LinearizationShape {
        let r = self.form.n;
        if r > BLOCK_DIM || r > m {
            linearize_block_per_point(self, at, m, xs, n, out);
            return LinearizationShape::default();
        }
        // d(t) once per call; l = x − d coordinate by coordinate.
        let mut d = [0.0; BLOCK_DIM];
        self.target.eval(at.t, &mut d[..r]);
        if r == 2 {
            self.form
                .shifted_block_2d(n, xs, [d[0], d[1]], &mut out, lean);
        } else {
            for j in 0..r {
                let lj = &mut out.l[j * n..(j + 1) * n];
                for (l, x) in lj.iter_mut().zip(&xs[j * n..(j + 1) * n]) {
                    *l = x - d[j];
                }
            }
            self.form.finish_block_as(n, &mut out, lean);
        }
        if !(lean && r == m) {
            identity_block(r, m, n, out.dl);
        }
        LinearizationShape {
            identity_jacobian: r == m,
            constant_hessian: true,
        }
    }
}

/// `V = −Σᵢ aᵢ ln lᵢ` with `l = x`, defined for `l > 0` (Figs. 4–5 of the paper).
#[derive(Debug, Clone, PartialEq)]
pub struct LogBarrier {
    a: Vec<f64>,
}

impl LogBarrier {
    /// `a`, at least one weight, all finite and positive.
    pub fn new(a: Vec<f64>) -> Result<Self, ModelError> {
        check_dim("a.len()", a.len(), 1)?;
        for (i, v) in a.iter().enumerate() {
            check_positive(&format!("a[{i}]"), *v)?;
        }
        Ok(LogBarrier { a })
    }

    /// The barrier weights `a`.
    pub fn a(&self) -> &[f64] {
        &self.a
    }
}

impl Potential for LogBarrier {
    fn residual_dim(&self) -> usize {
        self.a.len()
    }
    fn residual(&self, _: At, x: &[f64], l: &mut [f64]) {
        l.copy_from_slice(x);
    }
    fn residual_jacobian(&self, _: At, _: &[f64], out: &mut [f64]) {
        identity_into(self.a.len(), out);
    }
    fn residual_curvature(&self, _: At, _: &[f64], _: &[f64], out: &mut [f64]) {
        out.fill(0.0);
    }
    fn value(&self, _: At, l: &[f64]) -> f64 {
        let mut v = 0.0;
        for (a, l) in self.a.iter().zip(l) {
            if l.is_nan() || *l <= 0.0 {
                return f64::INFINITY;
            }
            v -= a * l.ln();
        }
        v
    }
    fn gradient(&self, _: At, l: &[f64], out: &mut [f64]) {
        for ((o, a), l) in out.iter_mut().zip(&self.a).zip(l) {
            *o = -a / l;
        }
    }
    fn hessian(&self, _: At, l: &[f64], out: &mut [f64]) {
        let n = self.a.len();
        out.fill(0.0);
        for i in 0..n {
            out[i * n + i] = self.a[i] / (l[i] * l[i]);
        }
    }
    fn residual_is_affine(&self) -> bool {
        true
    }
    fn linearize_block(
        &self,
        at: At,
        m: usize,
        xs: &[f64],
        n: usize,
        out: LinearizationMut<'_>,
    ) -> LinearizationShape {
        let r = self.a.len();
        if r != m {
            linearize_block_per_point(self, at, m, xs, n, out);
            return LinearizationShape::default();
        }
        out.l[..r * n].copy_from_slice(&xs[..r * n]);
        identity_block(r, m, n, out.dl);
        // V = −Σ aⱼ ln lⱼ in the order of `value`, +∞ as soon as an lⱼ is ≤ 0 or NaN.
        let v = &mut out.v[..n];
        v.fill(0.0);
        for (j, a) in self.a.iter().enumerate() {
            for (vi, l) in v.iter_mut().zip(&xs[j * n..(j + 1) * n]) {
                *vi = if l.is_nan() || *l <= 0.0 || *vi == f64::INFINITY {
                    f64::INFINITY
                } else {
                    *vi - a * l.ln()
                };
            }
        }
        out.w[..r * r * n].fill(0.0);
        for (j, a) in self.a.iter().enumerate() {
            let l = &xs[j * n..(j + 1) * n];
            for (g, l) in out.g[j * n..(j + 1) * n].iter_mut().zip(l) {
                *g = -a / l;
            }
            let wjj = &mut out.w[(j * r + j) * n..(j * r + j + 1) * n];
            for (w, l) in wjj.iter_mut().zip(l) {
                *w = a / (l * l);
            }
        }
        LinearizationShape {
            identity_jacobian: true,
            constant_hessian: false,
        }
    }
}

/// `V = ½ lᵀ Σ_ν⁻¹ l` with `lₘ = xₘ² − dₘ(t)²` (Figs. 6–7 of the paper).
#[derive(Debug, Clone, PartialEq)]
pub struct DoubleWell {
    target: Target,
    form: QuadraticForm,
}

impl DoubleWell {
    /// `w = Σ_ν⁻¹` (`n × n`, symmetric positive definite), target of dimension
    /// `n ≥ 1` with finite parameters.
    pub fn new(target: Target, w: Vec<f64>) -> Result<Self, ModelError> {
        let n = target.validate()?;
        Ok(DoubleWell {
            target,
            form: QuadraticForm::new(n, w)?,
        })
    }

    /// The target `d(t)`.
    pub fn target(&self) -> &Target {
        &self.target
    }

    /// The weight `Σ_ν⁻¹` (`n × n`, row-major).
    pub fn weight(&self) -> &[f64] {
        &self.form.w
    }
}

impl Potential for DoubleWell {
    fn residual_dim(&self) -> usize {
        self.form.n
    }
    fn residual(&self, at: At, x: &[f64], l: &mut [f64]) {
        self.target.eval(at.t, l);
        for (l, x) in l.iter_mut().zip(x) {
            *l = x * x - *l * *l;
        }
    }
    fn residual_jacobian(&self, _: At, x: &[f64], out: &mut [f64]) {
        let n = self.form.n;
        out.fill(0.0);
        for i in 0..n {
            out[i * n + i] = 2.0 * x[i];
        }
    }
    fn residual_curvature(&self, _: At, _: &[f64], g: &[f64], out: &mut [f64]) {
        let n = self.form.n;
        out.fill(0.0);
        for i in 0..n {
            out[i * n + i] = 2.0 * g[i];
        }
    }
    fn value(&self, _: At, l: &[f64]) -> f64 {
        self.form.value(l)
    }
    fn gradient(&self, _: At, l: &[f64], out: &mut [f64]) {
        self.form.gradient(l, out);
    }
    fn hessian(&self, _: At, _: &[f64], out: &mut [f64]) {
        out.copy_from_slice(&self.form.w);
    }
    fn value_is_quadratic(&self) -> bool {
        true
    }
    fn linearize_block(
        &self,
        at: At,
        m: usize,
        xs: &[f64],
        n: usize,
        mut out: LinearizationMut<'_>,
    ) -> LinearizationShape {
        let r = self.form.n;
        if r > BLOCK_DIM || r > m {
            linearize_block_per_point(self, at, m, xs, n, out);
            return LinearizationShape::default();
        }
        // d(t) once per call (one tanh); lⱼ = xⱼ² − dⱼ², ∂lⱼ/∂xⱼ = 2 xⱼ.
        let mut d = [0.0; BLOCK_DIM];
        self.target.eval(at.t, &mut d[..r]);
        out.dl[..r * m * n].fill(0.0);
        for j in 0..r {
            let dd = d[j] * d[j];
            let x = &xs[j * n..(j + 1) * n];
            for (l, x) in out.l[j * n..(j + 1) * n].iter_mut().zip(x) {
                *l = x * x - dd;
            }
            let k = j * r + j;
            for (h, x) in out.dl[k * n..(k + 1) * n].iter_mut().zip(x) {
                *h = 2.0 * x;
            }
        }
        self.form.finish_block(n, &mut out);
        LinearizationShape {
            identity_jacobian: false,
            constant_hessian: true,
        }
    }
}

/// A measurement function `h(x)` for the EKF potential.
pub trait Measurement: Send + Sync {
    /// Output dimension `n`.
    fn dim(&self) -> usize;
    /// `out = h(x)`.
    fn eval(&self, x: &[f64], out: &mut [f64]);
    /// `∂h/∂x`, `n × m` row-major.
    fn jacobian(&self, x: &[f64], out: &mut [f64]);
    /// `Σ_j g_j ∇²h_j` (`m × m`).
    fn curvature(&self, x: &[f64], g: &[f64], out: &mut [f64]);
    /// Whether output component `j` is an angle (its residual is wrapped to `(−π, π]`).
    fn is_angle(&self, _j: usize) -> bool {
        false
    }
    /// Whether `h` is affine in `x` (`∂h/∂x` the same everywhere, zero curvature).
    /// The default claims nothing.
    fn is_linear(&self) -> bool {
        false
    }
    /// `out[j * np + i] = h_j(x_i)` for `np` points in structure-of-arrays layout
    /// (`xs[c * np + i]`, `m` the state dimension): the values of
    /// [`eval`](Self::eval) point by point (the default).
    fn eval_block(&self, m: usize, xs: &[f64], np: usize, out: &mut [f64]) {
        let n = self.dim();
        let (mut x, mut h) = (vec![0.0; m], vec![0.0; n]);
        for i in 0..np {
            for c in 0..m {
                x[c] = xs[c * np + i];
            }
            self.eval(&x, &mut h);
            for j in 0..n {
                out[j * np + i] = h[j];
            }
        }
    }
}

/// `h(x) = C x` (`C` is `n × m`).
#[derive(Debug, Clone, PartialEq)]
pub struct LinearMeasurement {
    n: usize,
    m: usize,
    c: Vec<f64>,
}

impl LinearMeasurement {
    /// `c` is `n × m` row-major (`n, m ≥ 1`), all entries finite.
    pub fn new(n: usize, m: usize, c: Vec<f64>) -> Result<Self, ModelError> {
        check_dim("n", n, 1)?;
        check_dim("m", m, 1)?;
        check_len("c", &c, n * m)?;
        check_all_finite("c", &c)?;
        Ok(LinearMeasurement { n, m, c })
    }
}

impl Measurement for LinearMeasurement {
    fn dim(&self) -> usize {
        self.n
    }
    fn eval(&self, x: &[f64], out: &mut [f64]) {
        for i in 0..self.n {
            out[i] = (0..self.m).map(|j| self.c[i * self.m + j] * x[j]).sum();
        }
    }
    fn jacobian(&self, _: &[f64], out: &mut [f64]) {
        out.copy_from_slice(&self.c);
    }
    /// `C x` across the points, each sum in the order of [`eval`](Measurement::eval)
    /// (a float `sum` starts at −0.0).
    fn eval_block(&self, _: usize, xs: &[f64], np: usize, out: &mut [f64]) {
        for i in 0..self.n {
            let oi = &mut out[i * np..(i + 1) * np];
            oi.fill(-0.0);
            for j in 0..self.m {
                let c = self.c[i * self.m + j];
                for (o, x) in oi.iter_mut().zip(&xs[j * np..(j + 1) * np]) {
                    *o += c * x;
                }
            }
        }
    }
    fn curvature(&self, _: &[f64], _: &[f64], out: &mut [f64]) {
        out.fill(0.0);
    }
    fn is_linear(&self) -> bool {
        true
    }
}

/// Range and bearing of `(x₁, x₂)` from a sensor at `origin`: `h = (r, θ)`,
/// `r = |x − o|`, `θ = atan2(x₂ − o₂, x₁ − o₁)`. Further state coordinates are not
/// observed.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeBearing {
    m: usize,
    origin: [f64; 2],
}

impl RangeBearing {
    /// A sensor at a finite `origin` observing the first two of `m ≥ 2` coordinates.
    pub fn new(m: usize, origin: [f64; 2]) -> Result<Self, ModelError> {
        check_dim("m", m, 2)?;
        check_all_finite("origin", &origin)?;
        Ok(RangeBearing { m, origin })
    }
}

impl Measurement for RangeBearing {
    fn dim(&self) -> usize {
        2
    }
    fn eval(&self, x: &[f64], out: &mut [f64]) {
        let (dx, dy) = (x[0] - self.origin[0], x[1] - self.origin[1]);
        out[0] = dx.hypot(dy);
        out[1] = dy.atan2(dx);
    }
    fn jacobian(&self, x: &[f64], out: &mut [f64]) {
        let m = self.m;
        let (dx, dy) = (x[0] - self.origin[0], x[1] - self.origin[1]);
        let r2 = dx * dx + dy * dy;
        let r = r2.sqrt();
        out.fill(0.0);
        out[0] = dx / r;
        out[1] = dy / r;
        out[m] = -dy / r2;
        out[m + 1] = dx / r2;
    }
    fn curvature(&self, x: &[f64], g: &[f64], out: &mut [f64]) {
        let m = self.m;
        let (dx, dy) = (x[0] - self.origin[0], x[1] - self.origin[1]);
        let r2 = dx * dx + dy * dy;
        let r3 = r2 * r2.sqrt();
        let r4 = r2 * r2;
        // ∇²r = [[dy², −dx dy], [−dx dy, dx²]] / r³;
        // ∇²θ = [[2 dx dy, dy² − dx²], [dy² − dx², −2 dx dy]] / r⁴.
        out.fill(0.0);
        out[0] = g[0] * dy * dy / r3 + g[1] * 2.0 * dx * dy / r4;
        let off = -g[0] * dx * dy / r3 + g[1] * (dy * dy - dx * dx) / r4;
        out[1] = off;
        out[m] = off;
        out[m + 1] = g[0] * dx * dx / r3 - g[1] * 2.0 * dx * dy / r4;
    }
    fn is_angle(&self, j: usize) -> bool {
        j == 1
    }
}

/// Ranges of `(x₁, x₂)` from several beacons: `h_j = |x − o_j|`.
#[derive(Debug, Clone, PartialEq)]
pub struct Ranges {
    m: usize,
    origins: Vec<[f64; 2]>,
}

impl Ranges {
    /// At least one beacon at finite `origins`, observing the first two of `m ≥ 2`
    /// coordinates.
    pub fn new(m: usize, origins: Vec<[f64; 2]>) -> Result<Self, ModelError> {
        check_dim("m", m, 2)?;
        check_dim("origins.len()", origins.len(), 1)?;
        for (j, o) in origins.iter().enumerate() {
            check_all_finite(&format!("origins[{j}]"), o)?;
        }
        Ok(Ranges { m, origins })
    }
}

impl Measurement for Ranges {
    fn dim(&self) -> usize {
        self.origins.len()
    }
    fn eval(&self, x: &[f64], out: &mut [f64]) {
        for (o, c) in out.iter_mut().zip(&self.origins) {
            *o = (x[0] - c[0]).hypot(x[1] - c[1]);
        }
    }
    fn jacobian(&self, x: &[f64], out: &mut [f64]) {
        let m = self.m;
        out.fill(0.0);
        for (j, c) in self.origins.iter().enumerate() {
            let (dx, dy) = (x[0] - c[0], x[1] - c[1]);
            let r = dx.hypot(dy);
            out[j * m] = dx / r;
            out[j * m + 1] = dy / r;
        }
    }
    fn curvature(&self, x: &[f64], g: &[f64], out: &mut [f64]) {
        let m = self.m;
        out.fill(0.0);
        for (j, c) in self.origins.iter().enumerate() {
            let (dx, dy) = (x[0] - c[0], x[1] - c[1]);
            let r2 = dx * dx + dy * dy;
            let r3 = r2 * r2.sqrt();
            out[0] += g[j] * dy * dy / r3;
            out[1] -= g[j] * dx * dy / r3;
            out[m] -= g[j] * dx * dy / r3;
            out[m + 1] += g[j] * dx * dx / r3;
        }
    }
}

/// The EKF potential `V = ½ lᵀ Σ_ν⁻¹ l`, `l = y_k − h(x)` (eq:06-01-01, 06-01-02),
/// with the observations `y_k` indexed by step.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation<H> {
    h: H,
    form: QuadraticForm,
    /// Row `k` holds `y_k`; steps without an observation hold NaN.
    y: Vec<f64>,
}

impl<H: Measurement> Observation<H> {
    /// `w = Σ_ν⁻¹` (`n × n`, symmetric positive definite, `n = h.dim() ≥ 1`); `y`
    /// has one row of length `n` per step, `y[k·n..]` is `y_k` (a row with a
    /// non-finite value is a step without an observation).
    pub fn new(h: H, w: Vec<f64>, y: Vec<f64>) -> Result<Self, ModelError> {
        let n = h.dim();
        check_dim("h.dim()", n, 1)?;
        let form = QuadraticForm::new(n, w)?;
        if !y.len().is_multiple_of(n) {
            return Err(ModelError::NotMultiple {
                param: "y".to_string(),
                of: n,
                found: y.len(),
            });
        }
        Ok(Observation { h, form, y })
    }

    /// The measurement function.
    pub fn measurement(&self) -> &H {
        &self.h
    }

    /// `y_k`, or `None` when step `k` has no observation.
    pub fn observation(&self, k: usize) -> Option<&[f64]> {
        let n = self.form.n;
        let row = self.y.get(k * n..(k + 1) * n)?;
        row.iter().all(|v| v.is_finite()).then_some(row)
    }
}

impl<H: Measurement> Potential for Observation<H> {
    fn residual_dim(&self) -> usize {
        self.form.n
    }
    fn residual(&self, at: At, x: &[f64], l: &mut [f64]) {
        self.h.eval(x, l);
        match self.observation(at.step) {
            Some(y) => {
                for (j, (l, y)) in l.iter_mut().zip(y).enumerate() {
                    let r = y - *l;
                    *l = if self.h.is_angle(j) { wrap_angle(r) } else { r };
                }
            }
            // No observation: a non-finite residual, which callers report as such.
            None => l.fill(f64::NAN),
        }
    }
    fn residual_jacobian(&self, _: At, x: &[f64], out: &mut [f64]) {
        self.h.jacobian(x, out);
        for v in out.iter_mut() {
            *v = -*v;
        }
    }
    fn residual_curvature(&self, _: At, x: &[f64], g: &[f64], out: &mut [f64]) {
        self.h.curvature(x, g, out);
        for v in out.iter_mut() {
            *v = -*v;
        }
    }
    fn value(&self, _: At, l: &[f64]) -> f64 {
        self.form.value(l)
    }
    fn gradient(&self, _: At, l: &[f64], out: &mut [f64]) {
        self.form.gradient(l, out);
    }
    fn hessian(&self, _: At, _: &[f64], out: &mut [f64]) {
        out.copy_from_slice(&self.form.w);
    }
    fn gradient_block(
        &self,
        at: At,
        m: usize,
        xs: &[f64],
        np: usize,
        l: &mut [f64],
        v: &mut [f64],
        g: &mut [f64],
    ) {
        let n = self.form.n;
        let l = &mut l[..n * np];
        self.h.eval_block(m, xs, np, l);
        let Some(y) = self.observation(at.step) else {
            l.fill(f64::NAN);
            return;
        };
        for (j, y) in y.iter().enumerate() {
            let angle = self.h.is_angle(j);
            for l in &mut l[j * np..(j + 1) * np] {
                let r = y - *l;
                *l = if angle { wrap_angle(r) } else { r };
            }
        }
        self.form.value_gradient_block(np, l, v, g);
    }
    fn residual_is_affine(&self) -> bool {
        // A wrapped angle is not affine, even of a linear `h`.
        self.h.is_linear() && (0..self.form.n).all(|j| !self.h.is_angle(j))
    }
    fn value_is_quadratic(&self) -> bool {
        true
    }
}

/// `a` wrapped into `(−π, π]` (the function `wrap` of scenario expressions too).
pub use cito_expr::wrap_angle;

fn identity_into(n: usize, out: &mut [f64]) {
    out.fill(0.0);
    for i in 0..n {
        out[i * n + i] = 1.0;
    }
}

fn default_value_block<P: Potential + ?Sized>(
    p: &P,
    at: At,
    m: usize,
    xs: &[f64],
    n: usize,
    out: &mut [f64],
) {
    let r = p.residual_dim();
    let mut x = vec![0.0; m];
    let mut l = vec![0.0; r];
    for i in 0..n {
        for c in 0..m {
            x[c] = xs[c * n + i];
        }
        p.residual(at, &x, &mut l);
        out[i] = p.value(at, &l);
    }
}
