//! Finishing a [`WeightedMoments`]: count, weight sums, effective sample size, mean,
//! covariance and co-moment accessors.

use super::{StatsLevel, WeightedMoments};

impl WeightedMoments {
    /// Number of points with positive weight.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// `ln Σ w` (`-inf` when empty).
    pub fn sum_weights_log(&self) -> f64 {
        if self.count == 0 {
            f64::NEG_INFINITY
        } else {
            self.sum_w.ln() + self.log_shift
        }
    }

    /// `Σ w` (may overflow to `inf` for huge weights; see
    /// [`sum_weights_log`](Self::sum_weights_log)).
    pub fn sum_weights(&self) -> f64 {
        self.sum_weights_log().exp()
    }

    /// `ln Σ w²` (`-inf` when empty).
    pub fn sum_weights_sq_log(&self) -> f64 {
        if self.count == 0 {
            f64::NEG_INFINITY
        } else {
            self.sum_w2.ln() + 2.0 * self.log_shift
        }
    }

    /// Kish effective sample size `(Σw)² / Σw²`; equals [`count`](Self::count) for equal
    /// weights; 0 when empty.
    pub fn ess(&self) -> f64 {
        if self.count == 0 || self.sum_w2 <= 0.0 {
            0.0
        } else {
            (self.sum_w / self.sum_w2) * self.sum_w
        }
    }

    /// Weighted mean (NaN-filled when empty).
    pub fn mean(&self) -> Vec<f64> {
        let mut out = vec![0.0; self.m];
        self.write_mean(&mut out);
        out
    }

    /// Writes the weighted mean into `out` (NaN-filled when empty).
    ///
    /// # Panics
    /// If `out.len() != self.dim()`.
    pub fn write_mean(&self, out: &mut [f64]) {
        assert_eq!(out.len(), self.m, "output length");
        if self.count == 0 {
            out.fill(f64::NAN);
        } else {
            for ((o, &k), &d) in out.iter_mut().zip(&self.pivot).zip(&self.mean) {
                *o = k + d;
            }
        }
    }

    /// Denominator `W − W2/W` of the covariance (in stored units), if usable.
    fn cov_denominator(&self) -> Option<f64> {
        if self.count < 2 || self.ess() <= 1.0 {
            return None;
        }
        let d = self.sum_w - self.sum_w2 / self.sum_w;
        (d > 0.0).then_some(d)
    }

    /// Covariance `C / (W − Σw²/W)` as a row-major `m × m` symmetric matrix; the usual
    /// `(n − 1)` sample covariance for equal weights. `None` if `count < 2` or
    /// `ESS ≤ 1`.
    ///
    /// # Panics
    /// If the accumulator is not of [level](StatsLevel) `Full`.
    pub fn covariance(&self) -> Option<Vec<f64>> {
        let mut out = vec![0.0; self.m * self.m];
        self.write_covariance(&mut out).then_some(out)
    }

    /// Writes the covariance (row-major, `m × m`) into `out` and returns `true`, or
    /// returns `false` (leaving `out` untouched) when it is undefined.
    ///
    /// # Panics
    /// If `out.len() != dim * dim`, or if the accumulator is not of level `Full`.
    pub fn write_covariance(&self, out: &mut [f64]) -> bool {
        self.assert_full("a covariance");
        let m = self.m;
        assert_eq!(out.len(), m * m, "output length");
        let Some(d) = self.cov_denominator() else {
            return false;
        };
        let mut k = 0;
        for c in 0..m {
            for e in c..m {
                let v = self.com[k] / d;
                out[c * m + e] = v;
                out[e * m + c] = v;
                k += 1;
            }
        }
        true
    }

    /// Raw co-moment `C = Σ w (x − μ)(x − μ)ᵀ` (row-major `m × m`, in units of the
    /// actual weights, so it may overflow for huge weights; zeros when empty).
    ///
    /// # Panics
    /// If the accumulator is not of level `Full`.
    pub fn comoment(&self) -> Vec<f64> {
        let f = self.log_shift.exp();
        self.full_matrix(|v| v * f)
    }

    /// Population (frequency-normalised) covariance `C / W` (row-major `m × m`); for
    /// integer weights this equals the biased covariance of the repeated points.
    /// `None` when empty.
    ///
    /// # Panics
    /// If the accumulator is not of level `Full`.
    pub fn population_covariance(&self) -> Option<Vec<f64>> {
        (self.count > 0 && self.sum_w > 0.0).then(|| self.full_matrix(|v| v / self.sum_w))
    }

    /// Expands the upper triangle to a full row-major matrix, mapping each entry.
    fn full_matrix(&self, f: impl Fn(f64) -> f64) -> Vec<f64> {
        self.assert_full("a co-moment matrix");
        let m = self.m;
        let mut out = vec![0.0; m * m];
        let mut k = 0;
        for c in 0..m {
            for e in c..m {
                let v = f(self.com[k]);
                out[c * m + e] = v;
                out[e * m + c] = v;
                k += 1;
            }
        }
        out
    }

    /// Diagonal of the covariance (per-coordinate variances), if defined: the same
    /// bits at level `Full` and `Diag`.
    ///
    /// # Panics
    /// If the accumulator is of level `Mean`.
    pub fn variance(&self) -> Option<Vec<f64>> {
        assert!(
            self.level != StatsLevel::Mean,
            "a mean-level accumulator keeps no variance"
        );
        let d = self.cov_denominator()?;
        let m = self.m;
        Some(match self.level {
            StatsLevel::Full => (0..m).map(|c| self.com[self.tri_index(c, c)] / d).collect(),
            _ => self.com.iter().map(|&v| v / d).collect(),
        })
    }

    /// Standard error of the weighted mean per coordinate, `sqrt(var_c / ESS)`, if
    /// defined.
    ///
    /// # Panics
    /// If the accumulator is of level `Mean`.
    pub fn mean_std_error(&self) -> Option<Vec<f64>> {
        let ess = self.ess();
        self.variance()
            .map(|v| v.into_iter().map(|v| (v / ess).sqrt()).collect())
    }

    /// Refuses an accumulator without the off-diagonal co-moments.
    fn assert_full(&self, what: &str) {
        assert!(
            self.level == StatsLevel::Full,
            "a {}-level accumulator keeps no off-diagonal co-moments, so it has no {what}",
            self.level
        );
    }

    /// Upper-triangle index of entry `(c, e)`, `c <= e`.
    fn tri_index(&self, c: usize, e: usize) -> usize {
        debug_assert!(c <= e && e < self.m);
        c * (2 * self.m - c + 1) / 2 + (e - c)
    }
}
