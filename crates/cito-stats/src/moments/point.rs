//! Single-point pushes into [`WeightedMoments`]: the weighted Welford update.

use super::{StatsLevel, WeightedMoments};
use crate::logscale::linear_scale;

impl WeightedMoments {
    /// Adds one point with weight 1 (weighted Welford update).
    ///
    /// # Panics
    /// If `x.len() != self.dim()` (unless the accumulator is an empty dimension-0 one).
    pub fn push(&mut self, x: &[f64]) {
        self.ensure_dim(x.len());
        self.add_point(0.0, 1.0, x);
    }

    /// Adds one point with weight `w >= 0`; `w == 0` (and NaN) is ignored.
    ///
    /// # Panics
    /// If `w` is infinite, or on a dimension mismatch.
    pub fn push_weighted(&mut self, w: f64, x: &[f64]) {
        self.ensure_dim(x.len());
        debug_assert!(w >= 0.0 || w.is_nan(), "negative weight {w}");
        if w.is_nan() || w <= 0.0 {
            return;
        }
        let (scale, shift) = linear_scale(w);
        self.add_point(shift, w * scale, x);
    }

    /// Adds one point with log-weight `log_w` (weight `exp(log_w)`); `-inf` is ignored.
    ///
    /// # Panics
    /// If `log_w == +inf`, or on a dimension mismatch.
    pub fn push_log_weighted(&mut self, log_w: f64, x: &[f64]) {
        self.ensure_dim(x.len());
        assert!(log_w != f64::INFINITY, "log-weight +inf");
        if log_w.is_nan() || log_w == f64::NEG_INFINITY {
            return;
        }
        self.add_point(log_w, 1.0, x);
    }

    /// Adds one point of stored weight `wr > 0` at shift `shift`.
    fn add_point(&mut self, shift: f64, wr: f64, x: &[f64]) {
        let m = self.m;
        if self.count == 0 {
            self.log_shift = shift;
            self.sum_w = wr;
            self.sum_w2 = wr * wr;
            self.count = 1;
            self.pivot.copy_from_slice(x);
            self.mean.fill(0.0);
            self.com.fill(0.0);
            return;
        }
        let wr = wr * self.align(shift);
        self.count += 1;
        if wr == 0.0 {
            return;
        }
        let w_new = self.sum_w + wr;
        let f = self.sum_w * wr / w_new;
        let r = wr / w_new;
        // The diag update is the full one's `e == c` term, the same operations.
        match self.level {
            StatsLevel::Full => {
                let mut k = 0;
                for c in 0..m {
                    let dc = (x[c] - self.pivot[c]) - self.mean[c];
                    for e in c..m {
                        let de = (x[e] - self.pivot[e]) - self.mean[e];
                        self.com[k] += (dc * de) * f;
                        k += 1;
                    }
                }
            }
            StatsLevel::Diag => {
                for c in 0..m {
                    let dc = (x[c] - self.pivot[c]) - self.mean[c];
                    self.com[c] += (dc * dc) * f;
                }
            }
            StatsLevel::Mean => {}
        }
        for c in 0..m {
            self.mean[c] += ((x[c] - self.pivot[c]) - self.mean[c]) * r;
        }
        self.sum_w = w_new;
        self.sum_w2 += wr * wr;
    }
}
