//! Models written as expressions in a scenario file: [`ExprDrift`] and
//! [`ExprPotential`], ordinary implementations of [`Drift`] and [`Potential`].
//!
//! The expressions come parsed ([`cito_expr::Expr`]) with their names already
//! resolved: the state coordinates are path inputs `0..m`, `t` is step input 0 and
//! the observations of the step (if any) are the step inputs after it; parameters are
//! numbers by then. Every derivative the moment equations and the closed-loop sampler
//! need is computed here, exactly, by symbolic differentiation, and compiled with the
//! values it shares terms with into one [`Program`] that runs over whole blocks of
//! paths (see `cito-expr`).

use crate::error::ModelError;
use crate::potential::QuadraticForm;
use crate::traits::{At, Drift, LinearizationMut, LinearizationShape, Potential};
use cito_expr::{Condition, Expr, Program};

/// A drift `f(t, x)` given by one expression per state coordinate.
#[derive(Debug, Clone, PartialEq)]
pub struct ExprDrift {
    sources: Vec<String>,
    m: usize,
    /// `f`.
    f: Program,
    /// `J_f`, row-major.
    jac: Program,
    /// `f` then `J_f`.
    f_jac: Program,
    affine: bool,
}

impl ExprDrift {
    /// The drift of the expressions `f` (one per coordinate, path inputs `0..m`, step
    /// input 0 the time), with `sources` their text (for messages and equality).
    pub fn new(sources: Vec<String>, f: &[Expr]) -> Self {
        let m = f.len();
        let jac: Vec<Expr> = f
            .iter()
            .flat_map(|fi| (0..m).map(move |b| fi.derivative(b)))
            .collect();
        let affine = jac.iter().all(|e| !e.depends_on_path());
        let both: Vec<Expr> = f.iter().chain(&jac).cloned().collect();
        ExprDrift {
            sources,
            m,
            f: Program::compile(f, m, 1),
            jac: Program::compile(&jac, m, 1),
            f_jac: Program::compile(&both, m, 1),
            affine,
        }
    }

    /// The expressions as written.
    pub fn sources(&self) -> &[String] {
        &self.sources
    }
}

impl Drift for ExprDrift {
    fn dim(&self) -> usize {
        self.m
    }
    fn eval(&self, t: f64, x: &[f64], out: &mut [f64]) {
        self.f.eval(x, &[t], out);
    }
    fn jacobian(&self, t: f64, x: &[f64], out: &mut [f64]) {
        self.jac.eval(x, &[t], out);
    }
    fn is_affine(&self) -> bool {
        self.affine
    }
    fn eval_block(&self, t: f64, xs: &[f64], n: usize, out: &mut [f64]) {
        self.f.eval_block(&[t], xs, n, &mut out[..self.m * n]);
    }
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
        // The drift over the block, then one pass per coordinate for the step, its
        // noise terms and the finiteness test: the operations of the default
        // (`x + f Δt`, then each `B_cj ε_j ≠ 0` in turn), fused.
        let m = self.m;
        self.f.eval_block(&[t], xs, n, &mut f[..m * n]);
        let mut finite = true;
        for c in 0..m {
            let mut terms = [(0usize, 0.0f64); 2];
            let mut count = 0;
            for j in 0..=c {
                let a = b[c * m + j];
                if a != 0.0 {
                    if count < 2 {
                        terms[count] = (j, a);
                    }
                    count += 1;
                }
            }
            let x = &mut xs[c * n..(c + 1) * n];
            let fc = &f[c * n..(c + 1) * n];
            match count {
                1 => {
                    let (j, a) = terms[0];
                    let e = &eps[j * n..(j + 1) * n];
                    for ((x, f), e) in x.iter_mut().zip(fc).zip(e) {
                        let y = (*x + f * dt) + a * e;
                        *x = y;
                        finite &= y.is_finite();
                    }
                }
                2 => {
                    let ((j0, a0), (j1, a1)) = (terms[0], terms[1]);
                    let (e0, e1) = (&eps[j0 * n..(j0 + 1) * n], &eps[j1 * n..(j1 + 1) * n]);
                    for (((x, f), e0), e1) in x.iter_mut().zip(fc).zip(e0).zip(e1) {
                        let y = ((*x + f * dt) + a0 * e0) + a1 * e1;
                        *x = y;
                        finite &= y.is_finite();
                    }
                }
                _ => {
                    for (x, f) in x.iter_mut().zip(fc) {
                        *x += f * dt;
                    }
                    for j in 0..=c {
                        let a = b[c * m + j];
                        if a != 0.0 {
                            for (x, e) in x.iter_mut().zip(&eps[j * n..(j + 1) * n]) {
                                *x += a * e;
                            }
                        }
                    }
                    finite &= x.iter().fold(true, |acc, v| acc & v.is_finite());
                }
            }
        }
        finite
    }
    fn eval_jacobian_block(&self, t: f64, xs: &[f64], n: usize, f: &mut [f64], jac: &mut [f64]) {
        let m = self.m;
        self.f_jac
            .eval_block_parts(&[t], xs, n, &mut [&mut f[..m * n], &mut jac[..m * m * n]]);
    }
}

/// How `V` depends on the residual.
#[derive(Debug, Clone, PartialEq)]
pub enum ExprValue {
    /// `V = ½ lᵀ Σ_ν⁻¹ l` (from `sigma_nu`).
    Quadratic(QuadraticFormOf),
    /// A general `V(t, l)`: the expression `v` in the residual names (path inputs
    /// `0..r`, step input 0 the time).
    General {
        /// `V`.
        v: Box<Program>,
        /// `V`, `∇_l V`, `∇²_l V` (row-major).
        v_grad_hess: Box<Program>,
        /// Whether `∇²_l V` does not depend on `l`.
        quadratic: bool,
    },
}

/// `½ lᵀ W l` with `W = Σ_ν⁻¹`, checked symmetric positive definite.
#[derive(Debug, Clone, PartialEq)]
pub struct QuadraticFormOf(QuadraticForm);

impl ExprValue {
    /// The quadratic `V = ½ lᵀ w l` (`w` `r × r`, symmetric positive definite).
    pub fn quadratic(r: usize, w: Vec<f64>) -> Result<ExprValue, ModelError> {
        Ok(ExprValue::Quadratic(QuadraticFormOf(QuadraticForm::new(
            r, w,
        )?)))
    }

    /// The general `V = v(t, l)` of `r` residuals, differentiated exactly.
    pub fn general(v: &Expr, r: usize) -> ExprValue {
        let grad: Vec<Expr> = (0..r).map(|j| v.derivative(j)).collect();
        let hess: Vec<Expr> = grad
            .iter()
            .flat_map(|g| (0..r).map(move |k| g.derivative(k)))
            .collect();
        let quadratic = hess.iter().all(|e| !e.depends_on_path());
        let all: Vec<Expr> = std::iter::once(v.clone()).chain(grad).chain(hess).collect();
        ExprValue::General {
            v: Box::new(Program::compile(std::slice::from_ref(v), r, 1)),
            v_grad_hess: Box::new(Program::compile(&all, r, 1)),
            quadratic,
        }
    }
}

/// The domain of a general `V`: conditions `g(t, l) > 0` (or `≥ 0`) on the residual;
/// outside it `V = +∞`.
#[derive(Debug, Clone, PartialEq)]
pub struct Domain {
    sources: Vec<String>,
    g: Program,
    strict: Vec<bool>,
}

impl Domain {
    /// The conditions (path inputs `0..r` the residual, step input 0 the time).
    pub fn new(sources: Vec<String>, conditions: &[Condition], r: usize) -> Self {
        let g: Vec<Expr> = conditions.iter().map(|c| c.g.clone()).collect();
        Domain {
            sources,
            g: Program::compile(&g, r, 1),
            strict: conditions.iter().map(|c| c.strict).collect(),
        }
    }

    /// The conditions as written.
    pub fn sources(&self) -> &[String] {
        &self.sources
    }

    /// The first condition that `l` at time `t` violates (NaN violates every one).
    pub fn violated(&self, t: f64, l: &[f64]) -> Option<usize> {
        let mut g = vec![0.0; self.strict.len()];
        self.g.eval(l, &[t], &mut g);
        (0..g.len()).find(|&i| !holds(self.strict[i], g[i]))
    }

    /// Sets `v[i] = +∞` for each of the `n` residuals `l` (structure of arrays)
    /// outside the domain.
    fn apply_block(&self, t: f64, l: &[f64], n: usize, v: &mut [f64]) {
        let c = self.strict.len();
        let mut g = vec![0.0; c * n];
        self.g.eval_block(&[t], l, n, &mut g);
        for (i, strict) in self.strict.iter().enumerate() {
            for (v, g) in v[..n].iter_mut().zip(&g[i * n..(i + 1) * n]) {
                if !holds(*strict, *g) {
                    *v = f64::INFINITY;
                }
            }
        }
    }
}

fn holds(strict: bool, g: f64) -> bool {
    if strict { g > 0.0 } else { g >= 0.0 }
}

/// A potential `V(t, l(t, x))` whose residual `l` is one expression per component
/// (path inputs `0..m` the state, step input 0 the time, then the observations of the
/// step) and whose `V` is quadratic or a general expression of `l` with a domain.
#[derive(Debug, Clone, PartialEq)]
pub struct ExprPotential {
    sources: Vec<String>,
    m: usize,
    r: usize,
    /// Observations: row `k` (length `ny`) holds the step inputs after `t` at step `k`.
    y: Vec<f64>,
    ny: usize,
    residual: Program,
    jacobian: Program,
    residual_and_jacobian: Program,
    /// `∂²l_j/∂x_a∂x_b`, `j`-major; `None` when every one is zero.
    second: Option<Program>,
    value: ExprValue,
    domain: Option<Domain>,
    identity_jacobian: bool,
    affine: bool,
}

impl ExprPotential {
    /// The potential of the residual `l` (state dimension `m`, `ny` observation
    /// inputs whose values by step are the rows of `y`), `V` as given and an optional
    /// domain. `sources` is the text of the residual (for messages and equality).
    pub fn new(
        sources: Vec<String>,
        l: &[Expr],
        m: usize,
        ny: usize,
        y: Vec<f64>,
        value: ExprValue,
        domain: Option<Domain>,
    ) -> Self {
        let r = l.len();
        let steps_in = 1 + ny;
        let dl: Vec<Expr> = l
            .iter()
            .flat_map(|lj| (0..m).map(move |c| lj.derivative(c)))
            .collect();
        let d2: Vec<Expr> = dl
            .iter()
            .flat_map(|d| (0..m).map(move |b| d.derivative(b)))
            .collect();
        let affine = dl.iter().all(|e| !e.depends_on_path());
        let second = d2
            .iter()
            .any(|e| e.as_num() != Some(0.0))
            .then(|| Program::compile(&d2, m, steps_in));
        let identity_jacobian = r == m
            && dl.iter().enumerate().all(|(k, e)| {
                let (j, c) = (k / m, k % m);
                e.as_num() == Some(if j == c { 1.0 } else { 0.0 })
            });
        let both: Vec<Expr> = l.iter().chain(&dl).cloned().collect();
        ExprPotential {
            sources,
            m,
            r,
            y,
            ny,
            residual: Program::compile(l, m, steps_in),
            jacobian: Program::compile(&dl, m, steps_in),
            residual_and_jacobian: Program::compile(&both, m, steps_in),
            second,
            value,
            domain,
            identity_jacobian,
            affine,
        }
    }

    /// The residual expressions as written.
    pub fn sources(&self) -> &[String] {
        &self.sources
    }

    /// The domain, if `V` has one.
    pub fn domain(&self) -> Option<&Domain> {
        self.domain.as_ref()
    }

    /// The step inputs at `at`: the time, then the observations (NaN where the step
    /// has none, which makes the residual non-finite, as for the built-in).
    fn step_inputs(&self, at: At, out: &mut [f64; STEP_INPUTS]) -> usize {
        out[0] = at.t;
        let row = self.y.get(at.step * self.ny..(at.step + 1) * self.ny);
        for j in 0..self.ny {
            out[1 + j] = row.map_or(f64::NAN, |r| r[j]);
        }
        1 + self.ny
    }
}

/// The most step inputs a potential takes (`t` and up to 63 observations).
pub const STEP_INPUTS: usize = 64;

impl Potential for ExprPotential {
    fn residual_dim(&self) -> usize {
        self.r
    }
    fn residual(&self, at: At, x: &[f64], l: &mut [f64]) {
        let mut s = [0.0; STEP_INPUTS];
        let k = self.step_inputs(at, &mut s);
        self.residual.eval(x, &s[..k], l);
    }
    fn residual_jacobian(&self, at: At, x: &[f64], out: &mut [f64]) {
        let mut s = [0.0; STEP_INPUTS];
        let k = self.step_inputs(at, &mut s);
        self.jacobian.eval(x, &s[..k], out);
    }
    fn residual_curvature(&self, at: At, x: &[f64], g: &[f64], out: &mut [f64]) {
        let m = self.m;
        out[..m * m].fill(0.0);
        let Some(second) = &self.second else {
            return;
        };
        let mut s = [0.0; STEP_INPUTS];
        let k = self.step_inputs(at, &mut s);
        let mut d2 = vec![0.0; self.r * m * m];
        second.eval(x, &s[..k], &mut d2);
        for (j, gj) in g[..self.r].iter().enumerate() {
            for (o, d) in out[..m * m].iter_mut().zip(&d2[j * m * m..(j + 1) * m * m]) {
                *o += gj * d;
            }
        }
    }
    fn value(&self, at: At, l: &[f64]) -> f64 {
        if let Some(d) = &self.domain
            && d.violated(at.t, l).is_some()
        {
            return f64::INFINITY;
        }
        match &self.value {
            ExprValue::Quadratic(q) => q.0.value(l),
            ExprValue::General { v, .. } => {
                let mut out = [0.0];
                v.eval(l, &[at.t], &mut out);
                out[0]
            }
        }
    }
    fn gradient(&self, at: At, l: &[f64], out: &mut [f64]) {
        match &self.value {
            ExprValue::Quadratic(q) => q.0.gradient(l, out),
            ExprValue::General { v_grad_hess, .. } => {
                let mut all = vec![0.0; 1 + self.r + self.r * self.r];
                v_grad_hess.eval(l, &[at.t], &mut all);
                out[..self.r].copy_from_slice(&all[1..1 + self.r]);
            }
        }
    }
    fn hessian(&self, at: At, l: &[f64], out: &mut [f64]) {
        let r = self.r;
        match &self.value {
            ExprValue::Quadratic(q) => out[..r * r].copy_from_slice(&q.0.w),
            ExprValue::General { v_grad_hess, .. } => {
                let mut all = vec![0.0; 1 + r + r * r];
                v_grad_hess.eval(l, &[at.t], &mut all);
                out[..r * r].copy_from_slice(&all[1 + r..]);
            }
        }
    }
    fn residual_is_affine(&self) -> bool {
        self.affine
    }
    fn value_is_quadratic(&self) -> bool {
        match &self.value {
            ExprValue::Quadratic(_) => true,
            ExprValue::General { quadratic, .. } => *quadratic && self.domain.is_none(),
        }
    }
    fn value_block(&self, at: At, m: usize, xs: &[f64], n: usize, out: &mut [f64]) {
        debug_assert_eq!(m, self.m);
        let r = self.r;
        let mut s = [0.0; STEP_INPUTS];
        let k = self.step_inputs(at, &mut s);
        let mut l = vec![0.0; r * n];
        self.residual.eval_block(&s[..k], xs, n, &mut l);
        let v = &mut out[..n];
        match &self.value {
            ExprValue::Quadratic(q) => {
                // ½ Σᵢ lᵢ (Σⱼ wᵢⱼ lⱼ), in the order of the scalar `value`.
                let w = &q.0.w;
                v.fill(0.0);
                let mut wl = vec![0.0; n];
                for i in 0..r {
                    wl.fill(0.0);
                    for j in 0..r {
                        let a = w[i * r + j];
                        for (s, lj) in wl.iter_mut().zip(&l[j * n..(j + 1) * n]) {
                            *s += a * lj;
                        }
                    }
                    for ((vi, li), s) in v.iter_mut().zip(&l[i * n..(i + 1) * n]).zip(&wl) {
                        *vi += li * s;
                    }
                }
                for vi in v.iter_mut() {
                    *vi *= 0.5;
                }
            }
            ExprValue::General { v: prog, .. } => prog.eval_block(&[at.t], &l, n, v),
        }
        if let Some(d) = &self.domain {
            d.apply_block(at.t, &l, n, v);
        }
    }
    fn linearize_block(
        &self,
        at: At,
        m: usize,
        xs: &[f64],
        n: usize,
        mut out: LinearizationMut<'_>,
    ) -> LinearizationShape {
        debug_assert_eq!(m, self.m);
        let r = self.r;
        let mut s = [0.0; STEP_INPUTS];
        let k = self.step_inputs(at, &mut s);
        self.residual_and_jacobian.eval_block_parts(
            &s[..k],
            xs,
            n,
            &mut [&mut out.l[..r * n], &mut out.dl[..r * m * n]],
        );
        let constant_hessian = match &self.value {
            ExprValue::Quadratic(q) => {
                q.0.finish_block(n, &mut out);
                true
            }
            ExprValue::General {
                v_grad_hess,
                quadratic,
                ..
            } => {
                v_grad_hess.eval_block_parts(
                    &[at.t],
                    &out.l[..r * n],
                    n,
                    &mut [
                        &mut out.v[..n],
                        &mut out.g[..r * n],
                        &mut out.w[..r * r * n],
                    ],
                );
                *quadratic
            }
        };
        if let Some(d) = &self.domain {
            d.apply_block(at.t, &out.l[..r * n], n, out.v);
        }
        LinearizationShape {
            identity_jacobian: self.identity_jacobian,
            constant_hessian,
        }
    }
}
