//! Built-in drifts.
//!
//! * [`LimitCycle`] — the paper's forced limit cycle (eq:07-27):
//!   `f₁ = ε x₂`, `f₂ = ε [(1 − x₁² − x₂²) x₂ − x₁ + a x₂ sin(ω t)]`,
//!   with `ε = 0.005`, `a = 3`, `ω = 0.005` in the paper.
//! * [`Affine`] — `f = A x + b`, any dimension: the exact validation cases. It is
//!   the built-in that reports [`Drift::is_affine`].

use crate::error::{ModelError, check_all_finite, check_dim, check_len};
use crate::traits::Drift;

/// The paper's limit-cycle drift (eq:07-27), two-dimensional.
#[derive(Debug, Clone, PartialEq)]
pub struct LimitCycle {
    /// `ε`, the overall rate (paper: 0.005).
    pub rate: f64,
    /// `a`, the amplitude of the forcing (paper: 3).
    pub forcing: f64,
    /// `ω`, the angular frequency of the forcing (paper: 0.005).
    pub frequency: f64,
}

impl LimitCycle {
    /// The paper's constants.
    pub fn paper() -> Self {
        LimitCycle {
            rate: 0.005,
            forcing: 3.0,
            frequency: 0.005,
        }
    }
}

impl Drift for LimitCycle {
    fn dim(&self) -> usize {
        2
    }

    fn eval(&self, t: f64, x: &[f64], out: &mut [f64]) {
        let s = self.forcing * (self.frequency * t).sin();
        let (x1, x2) = (x[0], x[1]);
        out[0] = self.rate * x2;
        out[1] = self.rate * ((1.0 - x1 * x1 - x2 * x2) * x2 - x1 + s * x2);
    }

    fn jacobian(&self, t: f64, x: &[f64], out: &mut [f64]) {
        let s = self.forcing * (self.frequency * t).sin();
        let (x1, x2) = (x[0], x[1]);
        out[0] = 0.0;
        out[1] = self.rate;
        out[2] = self.rate * (-2.0 * x1 * x2 - 1.0);
        out[3] = self.rate * (1.0 - x1 * x1 - 3.0 * x2 * x2 + s);
    }

    fn eval_block(&self, t: f64, xs: &[f64], n: usize, out: &mut [f64]) {
        // One sin per step, then a loop the compiler vectorises.
        let s = self.forcing * (self.frequency * t).sin();
        let (x1, x2) = xs.split_at(n);
        let (f1, f2) = out.split_at_mut(n);
        for (((a, b), o1), o2) in x1.iter().zip(&x2[..n]).zip(f1.iter_mut()).zip(&mut f2[..n]) {
            *o1 = self.rate * b;
            *o2 = self.rate * ((1.0 - a * a - b * b) * b - a + s * b);
        }
    }

    fn euler_block(
        &self,
        t: f64,
        dt: f64,
        b: &[f64],
        eps: &[f64],
        xs: &mut [f64],
        n: usize,
        _f: &mut [f64],
    ) -> bool {
        // One fused pass: the drift of `eval`, the step, the noise and the finiteness
        // test, with no intermediate array.
        let s = self.forcing * (self.frequency * t).sin();
        let e = self.rate;
        let (b00, b10, b11) = (b[0], b[2], b[3]);
        let (x1, x2) = xs[..2 * n].split_at_mut(n);
        let (e1, e2) = (&eps[..n], &eps[n..2 * n]);
        limit_cycle_euler(s, e, dt, [b00, b10, b11], x1, x2, e1, e2)
    }

    fn eval_jacobian_block(&self, t: f64, xs: &[f64], n: usize, f: &mut [f64], jac: &mut [f64]) {
        // One sin per call; the same expressions as `eval` and `jacobian`.
        let s = self.forcing * (self.frequency * t).sin();
        let e = self.rate;
        let (x1, x2) = (&xs[..n], &xs[n..2 * n]);
        let (f1, f2) = f[..2 * n].split_at_mut(n);
        let (j00, rest) = jac[..4 * n].split_at_mut(n);
        let (j01, rest) = rest.split_at_mut(n);
        let (j10, j11) = rest.split_at_mut(n);
        limit_cycle_drift_jacobian(s, e, x1, x2, f1, f2, j00, j01, j10, j11);
    }
}

cito_paths::multiversion! {
    /// The limit cycle's Euler step over a block (`s` the step's forcing, `e` the
    /// rate, `b` the lower triangle of the noise factor): new states in place, and
    /// whether all are finite.
    fn limit_cycle_euler(
        s: f64,
        e: f64,
        dt: f64,
        b: [f64; 3],
        x1: &mut [f64],
        x2: &mut [f64],
        e1: &[f64],
        e2: &[f64],
    ) -> bool {
        let n = x1.len();
        let (x2, e1, e2) = (&mut x2[..n], &e1[..n], &e2[..n]);
        let [b00, b10, b11] = b;
        // The bits of `y1 · 0 + y2 · 0` are those of ±0 iff both are finite (NaN
        // otherwise), so their OR over the block, the sign bit dropped, is 0 iff every
        // new state is finite: 3 operations per 4 lanes where `is_finite` took 8.
        let mut not_finite = 0u64;
        for i in 0..n {
            let (a, c) = (x1[i], x2[i]);
            let f1 = e * c;
            let f2 = e * ((1.0 - a * a - c * c) * c - a + s * c);
            let y1 = (a + f1 * dt) + b00 * e1[i];
            let y2 = ((c + f2 * dt) + b10 * e1[i]) + b11 * e2[i];
            x1[i] = y1;
            x2[i] = y2;
            not_finite |= y1.mul_add(0.0, y2 * 0.0).to_bits();
        }
        not_finite << 1 == 0
    }
}

cito_paths::multiversion! {
    /// The limit cycle's drift and Jacobian over a block (the expressions of `eval`
    /// and `jacobian`).
    fn limit_cycle_drift_jacobian(
        s: f64,
        e: f64,
        x1: &[f64],
        x2: &[f64],
        f1: &mut [f64],
        f2: &mut [f64],
        j00: &mut [f64],
        j01: &mut [f64],
        j10: &mut [f64],
        j11: &mut [f64],
    ) {
        let n = x1.len();
        let (x2, f1, f2) = (&x2[..n], &mut f1[..n], &mut f2[..n]);
        let (j00, j01, j10, j11) = (&mut j00[..n], &mut j01[..n], &mut j10[..n], &mut j11[..n]);
        for i in 0..n {
            let (a, b) = (x1[i], x2[i]);
            f1[i] = e * b;
            f2[i] = e * ((1.0 - a * a - b * b) * b - a + s * b);
            j00[i] = 0.0;
            j01[i] = e;
            j10[i] = e * (-2.0 * a * b - 1.0);
            j11[i] = e * (1.0 - a * a - 3.0 * b * b + s);
        }
    }
}

/// The affine drift `f(t, x) = A x + b`.
#[derive(Debug, Clone, PartialEq)]
pub struct Affine {
    m: usize,
    a: Vec<f64>,
    b: Vec<f64>,
}

impl Affine {
    /// `A` is `m × m` row-major, `b` has length `m ≥ 1`, all entries finite.
    ///
    /// ```
    /// use cito_model::{Drift, ModelError, drift::Affine};
    /// let f = Affine::new(vec![-0.5, 0.0, 0.0, -0.5], vec![0.1, 0.0])?;
    /// assert!(f.is_affine());
    /// assert!(matches!(
    ///     Affine::new(vec![1.0, 0.0, 0.0], vec![0.0, 0.0]),
    ///     Err(ModelError::WrongLength { expected: 4, found: 3, .. })
    /// ));
    /// # Ok::<(), ModelError>(())
    /// ```
    pub fn new(a: Vec<f64>, b: Vec<f64>) -> Result<Self, ModelError> {
        let m = b.len();
        check_dim("b.len()", m, 1)?;
        check_len("a", &a, m * m)?;
        check_all_finite("a", &a)?;
        check_all_finite("b", &b)?;
        Ok(Affine { m, a, b })
    }

    /// The matrix `A`.
    pub fn a(&self) -> &[f64] {
        &self.a
    }

    /// The offset `b`.
    pub fn b(&self) -> &[f64] {
        &self.b
    }
}

impl Drift for Affine {
    fn dim(&self) -> usize {
        self.m
    }

    fn eval(&self, _t: f64, x: &[f64], out: &mut [f64]) {
        let m = self.m;
        // The same order of operations as `eval_block`: b, then each term in turn.
        for i in 0..m {
            let mut s = self.b[i];
            for j in 0..m {
                let a = self.a[i * m + j];
                if a != 0.0 {
                    s += a * x[j];
                }
            }
            out[i] = s;
        }
    }

    fn jacobian(&self, _t: f64, _x: &[f64], out: &mut [f64]) {
        out.copy_from_slice(&self.a);
    }

    fn is_affine(&self) -> bool {
        true
    }

    fn eval_block(&self, _t: f64, xs: &[f64], n: usize, out: &mut [f64]) {
        let m = self.m;
        for i in 0..m {
            let o = &mut out[i * n..(i + 1) * n];
            o.fill(self.b[i]);
            for j in 0..m {
                let a = self.a[i * m + j];
                if a != 0.0 {
                    for (o, x) in o.iter_mut().zip(&xs[j * n..(j + 1) * n]) {
                        *o += a * x;
                    }
                }
            }
        }
    }

    fn eval_jacobian_block(&self, t: f64, xs: &[f64], n: usize, f: &mut [f64], jac: &mut [f64]) {
        self.eval_block(t, xs, n, f);
        for (k, a) in self.a.iter().enumerate() {
            jac[k * n..(k + 1) * n].fill(*a);
        }
    }
}
