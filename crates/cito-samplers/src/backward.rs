//! Backward expectations by Monte Carlo over one block of free paths (the paper's
//! §2.3, eq:d_03): the Feynman–Kac estimate of
//!
//! ```text
//! C_0(x) = E_x[ C_N(x_N) Π_{k=1..N} exp(−V(t_k, l(x_k)) Δt) ] · Π_k N_k
//! ```
//!
//! over free paths (stnc_02) from a start point `x` (or from `x₀ ~ N(x̂₀, P₀)`). The
//! discount is the exact potential, as in the weighted sampler (MODEL.md §4.2): `+∞`
//! outside the domain, so such a path contributes zero; a path that turns non-finite
//! contributes zero too and is counted. The discount `Σ −V Δt` is carried on the log
//! scale, and each path's value `C_N(x_N) e^{Σ −VΔt}` is pushed as `(log |·|, sign)` into
//! an [`ExpectMoments`], a Welford accumulator kept relative to its largest value
//! (so neither `e^{−VΔt}` underflow nor `exp(aᵀx)` overflow can lose it) that merges
//! in block order. `Π_k N_k` is applied by the caller, on the log scale.
//!
//! Path `i` of start point `j` draws its noise from the stream
//! `(seed, DOMAIN_EXPECT, j · 2⁴⁰ + i)` (`cito-paths`); with a drawn start its first
//! draw gives `x₀`. So a path's noise depends neither on the block size nor on the
//! thread count (the block size fixes only the merge order, hence the rounding), and
//! start points are independent of each other.

use crate::em::{
    euler_maruyama, mark_non_finite, noise_factor, refresh_noise_factor, start_states,
};
use crate::log_add_exp;
use cito_model::terminal::Terminal;
use cito_model::{Model, Potential};
use cito_paths::{BlockNormals, DOMAIN_EXPECT};

/// Stream index of the first path of start point `j`: `j · 2⁴⁰`.
pub const START_STRIDE: u64 = 1 << 40;

pub use crate::em::Start;

/// Mean and variance of values `yᵢ = sᵢ e^{aᵢ}` given as `(aᵢ, sᵢ)`, all relative to
/// the largest `e^{aᵢ}` seen (`y = e^{log_scale} · v`), plus `ln Σ wᵢ` and `ln Σ wᵢ²`
/// of the discount weights `wᵢ` (for the effective sample size). A monoid: `push`,
/// `merge` (the next block in order), `finish`.
#[derive(Debug, Clone, PartialEq)]
pub struct ExpectMoments {
    /// Values pushed (zeros included).
    pub n: u64,
    /// Paths that turned non-finite (pushed as zeros).
    pub n_failed: u64,
    /// Paths of discount zero: they left the potential's domain (pushed as zeros).
    pub n_killed: u64,
    log_scale: f64,
    mean: f64,
    m2: f64,
    log_w: f64,
    log_w2: f64,
}

impl ExpectMoments {
    /// The stored floating-point fields, in order: `log_scale, mean, m2, log_w,
    /// log_w2` (what a partial file keeps so that a merge elsewhere gives the same
    /// bits; `n`, `n_failed` and `n_killed` are public).
    pub fn raw_fields(&self) -> [f64; 5] {
        [self.log_scale, self.mean, self.m2, self.log_w, self.log_w2]
    }

    /// The accumulator of stored fields ([`raw_fields`](Self::raw_fields)).
    pub fn from_raw(n: u64, n_failed: u64, n_killed: u64, fields: [f64; 5]) -> Self {
        let [log_scale, mean, m2, log_w, log_w2] = fields;
        ExpectMoments {
            n,
            n_failed,
            n_killed,
            log_scale,
            mean,
            m2,
            log_w,
            log_w2,
        }
    }
}

impl Default for ExpectMoments {
    fn default() -> Self {
        ExpectMoments {
            n: 0,
            n_failed: 0,
            n_killed: 0,
            log_scale: f64::NEG_INFINITY,
            mean: 0.0,
            m2: 0.0,
            log_w: f64::NEG_INFINITY,
            log_w2: f64::NEG_INFINITY,
        }
    }
}

/// `e^{from − to}`, 0 for `from = −∞`.
fn rescale(from: f64, to: f64) -> f64 {
    if from == f64::NEG_INFINITY {
        0.0
    } else {
        (from - to).exp()
    }
}

/// The estimate of a mean from an [`ExpectMoments`], times `e^{log_factor}`.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// The number of paths.
    pub n: u64,
    /// The estimate (`None` if it overflows `f64`).
    pub value: Option<f64>,
    /// Its standard error `s/√n` (`None` with fewer than two paths or on overflow).
    pub std_error: Option<f64>,
    /// `log` of the estimate (`None` unless it is positive).
    pub log_value: Option<f64>,
    /// Kish effective sample size of the discount weights, `(Σw)²/Σw²` (0 if all are zero).
    pub ess: f64,
    /// Paths that turned non-finite.
    pub n_failed: u64,
    /// Paths of discount zero (outside the potential's domain).
    pub n_killed: u64,
}

impl ExpectMoments {
    /// Adds the value `sign · e^{log_abs}` of a path whose discount weight is `e^{log_w}`.
    pub fn push(&mut self, log_abs: f64, sign: f64, log_w: f64) {
        self.log_w = log_add_exp(self.log_w, log_w);
        self.log_w2 = log_add_exp(self.log_w2, 2.0 * log_w);
        self.n += 1;
        let v = if sign == 0.0 || log_abs == f64::NEG_INFINITY {
            0.0
        } else {
            if log_abs > self.log_scale {
                let r = rescale(self.log_scale, log_abs);
                self.mean *= r;
                self.m2 *= r * r;
                self.log_scale = log_abs;
            }
            sign * (log_abs - self.log_scale).exp()
        };
        let d = v - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (v - self.mean);
    }

    /// Adds `other`, the statistics of the next paths in order (Chan's merge).
    pub fn merge(&mut self, other: &ExpectMoments) {
        self.n_failed += other.n_failed;
        self.n_killed += other.n_killed;
        if other.n == 0 {
            return;
        }
        self.log_w = log_add_exp(self.log_w, other.log_w);
        self.log_w2 = log_add_exp(self.log_w2, other.log_w2);
        let s = self.log_scale.max(other.log_scale);
        let (ra, rb) = if s == f64::NEG_INFINITY {
            (0.0, 0.0)
        } else {
            (rescale(self.log_scale, s), rescale(other.log_scale, s))
        };
        let (na, nb) = (self.n as f64, other.n as f64);
        let (ma, mb) = (self.mean * ra, other.mean * rb);
        let n = na + nb;
        let d = mb - ma;
        self.mean = ma + d * nb / n;
        self.m2 = self.m2 * ra * ra + other.m2 * rb * rb + d * d * na * nb / n;
        self.n += other.n;
        self.log_scale = s;
    }

    /// The mean's estimate and standard error, both times `e^{log_factor}`.
    pub fn finish(&self, log_factor: f64) -> Estimate {
        let ess = if self.log_w == f64::NEG_INFINITY {
            0.0
        } else {
            (2.0 * self.log_w - self.log_w2).exp()
        };
        let mut e = Estimate {
            n: self.n,
            value: None,
            std_error: None,
            log_value: None,
            ess,
            n_failed: self.n_failed,
            n_killed: self.n_killed,
        };
        if self.n == 0 {
            return e;
        }
        if self.log_scale == f64::NEG_INFINITY {
            e.value = Some(0.0);
            e.std_error = (self.n > 1).then_some(0.0);
            return e;
        }
        let s = self.log_scale + log_factor;
        let finite = |v: f64| v.is_finite().then_some(v);
        e.value = finite(self.mean * s.exp());
        if self.mean > 0.0 {
            e.log_value = Some(s + self.mean.ln());
        }
        if self.n > 1 {
            let sd = (self.m2.max(0.0) / (self.n - 1) as f64 / self.n as f64).sqrt();
            e.std_error = finite(sd * s.exp());
        }
        e
    }
}

/// Simulates the `n` free paths `first_path .. first_path + n` of start point `start_index`
/// over the model's `K` steps and returns the statistics of `C_N(x_K) e^{Σ −VΔt}`
/// (without `Π N_k`).
pub fn expect_block<M: Model>(
    model: &M,
    terminal: &Terminal,
    start: Start<'_>,
    seed: u64,
    start_index: u64,
    first_path: u64,
    n: usize,
) -> ExpectMoments {
    let spec = model.spec();
    let m = spec.dim();
    let mut normals = BlockNormals::in_domain(
        seed,
        DOMAIN_EXPECT,
        start_index * START_STRIDE + first_path,
        n,
    );
    let (mut x, mut eps) = start_states(spec, &mut normals, start, n);
    let mut b = noise_factor(spec);
    let mut f = vec![0.0; m * n];
    let mut v = vec![0.0; n];
    let mut log_w = vec![0.0; n];
    let mut live = vec![true; n];
    let mut n_failed = 0;
    for k in 0..spec.steps {
        normals.fill(m, &mut eps);
        refresh_noise_factor(spec, k, &mut b);
        let finite = euler_maruyama(model.drift(), spec, &b, k, &mut x, &mut f, &eps, n);
        if !finite {
            n_failed += mark_non_finite(&x, m, n, &mut live).0;
        }
        if let Some(pot) = model.potential() {
            pot.value_block(spec.at(k + 1), m, &x, n, &mut v);
            crate::kernels::reweight_max(&mut log_w, &v, spec.dt);
        }
    }
    let mut log_abs = vec![0.0; n];
    let mut sign = vec![0.0; n];
    terminal.log_abs_block(m, &x, n, &mut log_abs, &mut sign);
    let mut acc = ExpectMoments {
        n_failed,
        ..ExpectMoments::default()
    };
    for i in 0..n {
        if !live[i] {
            acc.push(f64::NEG_INFINITY, 0.0, f64::NEG_INFINITY);
            continue;
        }
        let lw = log_w[i];
        if lw == f64::NEG_INFINITY {
            acc.n_killed += 1;
            acc.push(f64::NEG_INFINITY, 0.0, f64::NEG_INFINITY);
            continue;
        }
        let a = log_abs[i] + lw;
        if a.is_nan() || a == f64::INFINITY {
            // A finite state with a non-finite terminal value.
            acc.n_failed += 1;
            acc.push(f64::NEG_INFINITY, 0.0, f64::NEG_INFINITY);
            continue;
        }
        acc.push(a, sign[i], lw);
    }
    acc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moments_match_direct_and_merge_in_any_split() {
        let vals: Vec<f64> = (0..50)
            .map(|i| ((i * 37 % 11) as f64 - 4.0) * 0.3)
            .collect();
        let mut all = ExpectMoments::default();
        for &y in &vals {
            all.push(y.abs().ln(), y.signum(), 0.0);
        }
        let mean = vals.iter().sum::<f64>() / 50.0;
        let var = vals.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / 49.0;
        let e = all.finish(0.0);
        assert!((e.value.unwrap() - mean).abs() < 1e-14);
        assert!((e.std_error.unwrap() - (var / 50.0).sqrt()).abs() < 1e-14);
        assert!((e.ess - 50.0).abs() < 1e-9);
        let (mut a, mut b) = (ExpectMoments::default(), ExpectMoments::default());
        for &y in &vals[..17] {
            a.push(y.abs().ln(), y.signum(), 0.0);
        }
        for &y in &vals[17..] {
            b.push(y.abs().ln(), y.signum(), 0.0);
        }
        a.merge(&b);
        let m = a.finish(0.0);
        assert!((m.value.unwrap() - mean).abs() < 1e-14);
        assert!((m.std_error.unwrap() - e.std_error.unwrap()).abs() < 1e-14);
    }

    #[test]
    fn tiny_and_huge_values_survive_on_the_log_scale() {
        let mut a = ExpectMoments::default();
        a.push(-2000.0, 1.0, -2000.0);
        a.push(-2000.0 + 2f64.ln(), 1.0, -2000.0);
        let e = a.finish(2000.0);
        assert!((e.value.unwrap() - 1.5).abs() < 1e-12);
        assert!((e.log_value.unwrap() - 1.5f64.ln()).abs() < 1e-12);
    }
}
