//! The Lorenz-96 drift (`kind = "lorenz96"`), any dimension `m ≥ 4`:
//!
//! ```text
//! dx_i/dt = g_i(x) = (x_{i+1} − x_{i−2}) x_{i−1} − x_i + F,   indices mod m.
//! ```
//!
//! Two integrators say what the drift `f` of the discrete step
//! `x_{k+1} = x_k + f(x_k) Δt + noise` (MODEL.md §1) is:
//!
//! * [`Integrator::Euler`] — `f = g`, the right-hand side itself.
//! * [`Integrator::Rk4`] — `x + f Δt` is one classical Runge–Kutta step of the ODE
//!   with step `Δt` (the scenario's `time.dt`, fixed at construction):
//!   `f = (k₁ + 2k₂ + 2k₃ + k₄) / 6 = (RK4_Δt(x) − x) / Δt`, with
//!   `k₁ = g(x)`, `k₂ = g(x + Δt/2 k₁)`, `k₃ = g(x + Δt/2 k₂)`, `k₄ = g(x + Δt k₃)`.
//!   Its Jacobian is exact, `(J_RK4 − I) / Δt = (J₁ + 2J₂ + 2J₃ + J₄) / 6`, the
//!   tangent linear model carried through the stages: `J₁ = J_g(x)`,
//!   `J₂ = J_g(x + Δt/2 k₁) (I + Δt/2 J₁)`, `J₃ = J_g(x + Δt/2 k₂) (I + Δt/2 J₂)`,
//!   `J₄ = J_g(x + Δt k₃) (I + Δt J₃)`.
//!
//! `J_g` has four non-zeros per row (`∂g_i/∂x_{i−2} = −x_{i−1}`,
//! `∂g_i/∂x_{i−1} = x_{i+1} − x_{i−2}`, `∂g_i/∂x_i = −1`, `∂g_i/∂x_{i+1} = x_{i−1}`),
//! so each product `J_g M` costs `4 m²`: [`Drift::eval`] is `O(m)` and
//! [`Drift::jacobian`] `O(m²)` for both integrators.
//!
//! ```
//! use cito_model::lorenz96::{Integrator, Lorenz96};
//! use cito_model::Drift;
//! let f = Lorenz96::new(4, 8.0, Integrator::Euler, 0.05)?;
//! let mut out = [0.0; 4];
//! f.eval(0.0, &[1.0, 2.0, 3.0, 4.0], &mut out);
//! // f_1 = (x_2 − x_4) x_4 − x_1 + F = (2 − 3) · 4 − 1 + 8
//! assert_eq!(out[0], 3.0);
//! assert!(!f.is_affine());
//! # Ok::<(), cito_model::ModelError>(())
//! ```

use std::cell::Cell;

use crate::error::{ModelError, check_dim, check_finite, check_positive};
use crate::traits::Drift;

/// How the Lorenz-96 ODE becomes the drift of one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Integrator {
    /// `f = g`: the Euler step of the ODE.
    Euler,
    /// `x + f Δt` is one classical RK4 step of the ODE.
    Rk4,
}

impl Integrator {
    /// The names a scenario file may give (`drift.integrator`).
    pub const NAMES: &'static [&'static str] = &["euler", "rk4"];

    /// The integrator named `name` (`"euler"` or `"rk4"`).
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "euler" => Some(Integrator::Euler),
            "rk4" => Some(Integrator::Rk4),
            _ => None,
        }
    }

    /// Its name in a scenario file.
    pub fn name(self) -> &'static str {
        match self {
            Integrator::Euler => "euler",
            Integrator::Rk4 => "rk4",
        }
    }
}

/// The Lorenz-96 drift of dimension `m ≥ 4` with forcing `F` (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Lorenz96 {
    forcing: f64,
    integrator: Integrator,
    dt: f64,
    m: usize,
}

impl Lorenz96 {
    /// `m ≥ 4` coordinates, a finite forcing `F` and the step `Δt > 0` of the
    /// scenario (used by [`Integrator::Rk4`] only, but checked for both).
    ///
    /// ```
    /// use cito_model::lorenz96::{Integrator, Lorenz96};
    /// use cito_model::ModelError;
    /// assert!(matches!(
    ///     Lorenz96::new(3, 8.0, Integrator::Rk4, 0.05),
    ///     Err(ModelError::DimensionTooSmall { min: 4, found: 3, .. })
    /// ));
    /// ```
    pub fn new(
        m: usize,
        forcing: f64,
        integrator: Integrator,
        dt: f64,
    ) -> Result<Self, ModelError> {
        check_dim("m", m, 4)?;
        check_finite("forcing", forcing)?;
        check_positive("dt", dt)?;
        Ok(Lorenz96 {
            forcing,
            integrator,
            dt,
            m,
        })
    }

    /// The forcing `F`.
    pub fn forcing(&self) -> f64 {
        self.forcing
    }

    /// The integrator.
    pub fn integrator(&self) -> Integrator {
        self.integrator
    }

    /// The step `Δt` of the RK4 integrator.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// `out = g(x)`, the ODE right-hand side.
    fn rhs(&self, x: &[f64], out: &mut [f64]) {
        let m = self.m;
        let f = self.forcing;
        for i in 0..m {
            let (im2, im1, ip1) = neighbours(i, m);
            out[i] = (x[ip1] - x[im2]) * x[im1] - x[i] + f;
        }
    }

    /// `out = J_g(x)`, dense `m × m` (the four non-zeros of each row written, the
    /// rest zero).
    fn rhs_jacobian(&self, x: &[f64], out: &mut [f64]) {
        let m = self.m;
        out[..m * m].fill(0.0);
        for i in 0..m {
            let (im2, im1, ip1) = neighbours(i, m);
            let row = &mut out[i * m..(i + 1) * m];
            row[im2] = -x[im1];
            row[im1] = x[ip1] - x[im2];
            row[i] = -1.0;
            row[ip1] = x[im1];
        }
    }

    /// `out = J_g(y) a` for a dense `m × m` matrix `a`, using the four non-zeros of
    /// each row of `J_g`.
    fn rhs_jacobian_times(&self, y: &[f64], a: &[f64], out: &mut [f64]) {
        let m = self.m;
        for i in 0..m {
            let (im2, im1, ip1) = neighbours(i, m);
            let (c2, c1, c0, cp) = (-y[im1], y[ip1] - y[im2], -1.0, y[im1]);
            let (r2, r1) = (&a[im2 * m..(im2 + 1) * m], &a[im1 * m..(im1 + 1) * m]);
            let (r0, rp) = (&a[i * m..(i + 1) * m], &a[ip1 * m..(ip1 + 1) * m]);
            let row = &mut out[i * m..(i + 1) * m];
            for j in 0..m {
                row[j] = c2 * r2[j] + c1 * r1[j] + c0 * r0[j] + cp * rp[j];
            }
        }
    }

    /// The RK4 drift `out = (k₁ + 2k₂ + 2k₃ + k₄) / 6` at one point; `y` and `k` are
    /// scratch of `m` values each. The order of operations is that of
    /// [`rk4_block`](Self::rk4_block), path by path.
    fn rk4_point(&self, x: &[f64], out: &mut [f64], y: &mut [f64], k: &mut [f64]) {
        let m = self.m;
        let h = self.dt;
        let half = 0.5 * h;
        self.rhs(x, k);
        out[..m].copy_from_slice(&k[..m]);
        for (step, weight) in [(half, 2.0), (half, 2.0), (h, 1.0)] {
            for c in 0..m {
                y[c] = x[c] + step * k[c];
            }
            self.rhs(y, k);
            for c in 0..m {
                out[c] += weight * k[c];
            }
        }
        for v in &mut out[..m] {
            *v /= 6.0;
        }
    }

    /// `out = g(xs)` for `n` paths in structure-of-arrays layout, the path index
    /// innermost so the loop vectorises; the same operations as [`rhs`](Self::rhs).
    fn rhs_block(&self, xs: &[f64], n: usize, out: &mut [f64]) {
        self.rhs_tile(xs, n, 0, n, out);
    }

    /// [`rhs_block`](Self::rhs_block) for the `c` paths from `first` of a block whose
    /// rows have stride `stride`, into `out` with row stride `c`.
    fn rhs_tile(&self, xs: &[f64], stride: usize, first: usize, c: usize, out: &mut [f64]) {
        let (m, f) = (self.m, self.forcing);
        let row = |j: usize| &xs[j * stride + first..j * stride + first + c];
        for i in 0..m {
            let (im2, im1, ip1) = neighbours(i, m);
            let (xp, x2, x1, x0) = (row(ip1), row(im2), row(im1), row(i));
            let o = &mut out[i * c..(i + 1) * c];
            for ((((o, p), a), b), c) in o.iter_mut().zip(xp).zip(x2).zip(x1).zip(x0) {
                *o = (p - a) * b - c + f;
            }
        }
    }

    /// The RK4 drift of [`rk4_point`](Self::rk4_point) for `n` paths, [`RK4_TILE`]
    /// paths at a time so that the stages stay in cache (each value's operations are
    /// those of the whole-block form); `y` and `k` are scratch of `m · RK4_TILE`
    /// values each.
    fn rk4_block(&self, xs: &[f64], n: usize, out: &mut [f64], y: &mut [f64], k: &mut [f64]) {
        let m = self.m;
        let h = self.dt;
        let half = 0.5 * h;
        for first in (0..n).step_by(RK4_TILE) {
            let c = RK4_TILE.min(n - first);
            let (y, k) = (&mut y[..m * c], &mut k[..m * c]);
            self.rhs_tile(xs, n, first, c, k);
            for i in 0..m {
                out[i * n + first..i * n + first + c].copy_from_slice(&k[i * c..(i + 1) * c]);
            }
            for (step, weight) in [(half, 2.0), (half, 2.0), (h, 1.0)] {
                for i in 0..m {
                    let x = &xs[i * n + first..i * n + first + c];
                    for ((y, x), k) in y[i * c..(i + 1) * c].iter_mut().zip(x).zip(&k[i * c..]) {
                        *y = x + step * k;
                    }
                }
                self.rhs_tile(y, c, 0, c, k);
                for i in 0..m {
                    let o = &mut out[i * n + first..i * n + first + c];
                    for (o, k) in o.iter_mut().zip(&k[i * c..(i + 1) * c]) {
                        *o += weight * k;
                    }
                }
            }
            for i in 0..m {
                for v in &mut out[i * n + first..i * n + first + c] {
                    *v /= 6.0;
                }
            }
        }
    }

    /// The exact Jacobian of the RK4 drift, `(J₁ + 2J₂ + 2J₃ + J₄) / 6`, into `out`;
    /// `scratch` holds `2 m² + 2 m` values.
    fn rk4_jacobian(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) {
        let m = self.m;
        let h = self.dt;
        let half = 0.5 * h;
        let (a, rest) = scratch.split_at_mut(m * m);
        let (b, rest) = rest.split_at_mut(m * m);
        let (y, rest) = rest.split_at_mut(m);
        let k = &mut rest[..m];
        let out = &mut out[..m * m];
        // Stage 1: k₁ = g(x), J₁ = J_g(x).
        self.rhs(x, k);
        self.rhs_jacobian(x, a);
        out.copy_from_slice(a);
        // Stages 2–4: J_s = J_g(y_s) (I + c J_{s−1}), y_s = x + c k_{s−1}; `a` holds
        // J_{s−1} and becomes I + c J_{s−1} in place, `b` receives J_s.
        let (mut prev, mut next) = (a, b);
        for (step, weight) in [(half, 2.0), (half, 2.0), (h, 1.0)] {
            for c in 0..m {
                y[c] = x[c] + step * k[c];
            }
            for v in prev.iter_mut() {
                *v *= step;
            }
            for c in 0..m {
                prev[c * m + c] += 1.0;
            }
            self.rhs_jacobian_times(y, prev, next);
            for (o, j) in out.iter_mut().zip(next.iter()) {
                *o += weight * j;
            }
            // k_s = g(y_s) for the next stage's point.
            self.rhs(y, k);
            std::mem::swap(&mut prev, &mut next);
        }
        for v in out.iter_mut() {
            *v /= 6.0;
        }
    }
}

/// The cyclic neighbours `(i − 2, i − 1, i + 1) mod m` of `i < m`.
#[inline]
fn neighbours(i: usize, m: usize) -> (usize, usize, usize) {
    ((i + m - 2) % m, (i + m - 1) % m, (i + 1) % m)
}

/// Paths per tile of the RK4 block drift: the stages of a tile (`2 m · RK4_TILE`
/// values) stay in the L1/L2 cache at m = 40.
const RK4_TILE: usize = 64;

thread_local! {
    /// Grown-only scratch of the RK4 stages, so that a call allocates only when the
    /// thread has never needed that much.
    static SCRATCH: Cell<Vec<f64>> = const { Cell::new(Vec::new()) };
}

/// Runs `f` with a scratch slice of at least `len` values (contents unspecified),
/// taken from the thread-local buffer. A nested call finds the buffer taken and
/// works on a fresh one, so re-entrancy is safe (and merely allocates).
fn with_scratch<R>(len: usize, f: impl FnOnce(&mut [f64]) -> R) -> R {
    let mut buf = SCRATCH.with(Cell::take);
    if buf.len() < len {
        buf.resize(len, 0.0);
    }
    let r = f(&mut buf[..len]);
    SCRATCH.with(|s| {
        // Keep the larger buffer if a nested call left one behind.
        let other = s.take();
        s.set(if other.len() > buf.len() { other } else { buf });
    });
    r
}

impl Drift for Lorenz96 {
    fn dim(&self) -> usize {
        self.m
    }

    fn eval(&self, _t: f64, x: &[f64], out: &mut [f64]) {
        match self.integrator {
            Integrator::Euler => self.rhs(x, out),
            Integrator::Rk4 => {
                let m = self.m;
                with_scratch(2 * m, |s| {
                    let (y, k) = s.split_at_mut(m);
                    self.rk4_point(x, out, y, k);
                });
            }
        }
    }

    fn jacobian(&self, _t: f64, x: &[f64], out: &mut [f64]) {
        match self.integrator {
            Integrator::Euler => self.rhs_jacobian(x, out),
            Integrator::Rk4 => {
                let m = self.m;
                with_scratch(2 * m * m + 2 * m, |s| self.rk4_jacobian(x, out, s));
            }
        }
    }

    fn eval_block(&self, _t: f64, xs: &[f64], n: usize, out: &mut [f64]) {
        match self.integrator {
            Integrator::Euler => self.rhs_block(xs, n, out),
            Integrator::Rk4 => {
                let len = self.m * RK4_TILE;
                with_scratch(2 * len, |s| {
                    let (y, k) = s.split_at_mut(len);
                    self.rk4_block(xs, n, out, y, k);
                });
            }
        }
    }
}
