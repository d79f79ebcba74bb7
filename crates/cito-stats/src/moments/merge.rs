//! The Chan, Golub & LeVeque merge of two [`WeightedMoments`], and the alignment of
//! their log-scale weight shifts.

use super::{StatsLevel, WeightedMoments};

impl WeightedMoments {
    /// Merges `other` into `self` (Chan et al.). Merging an empty accumulator is the
    /// identity (bit for bit), in either direction.
    ///
    /// # Panics
    /// If both are non-empty (or have non-zero dimension) with different dimensions or
    /// different [levels](StatsLevel) (an empty dimension-0 accumulator adopts both).
    pub fn merge(&mut self, other: &Self) {
        if other.count == 0 {
            if other.m != 0 {
                self.ensure_shape(other.m, other.level);
            }
            return;
        }
        if self.count == 0 {
            self.ensure_shape(other.m, other.level);
            self.clone_from(other);
            return;
        }
        assert_eq!(self.m, other.m, "dimension mismatch in merge");
        assert_eq!(self.level, other.level, "level mismatch in merge");
        self.merge_raw(
            other.log_shift,
            other.sum_w,
            other.sum_w2,
            other.count,
            &other.pivot,
            &other.mean,
            &other.com,
        );
    }

    /// Rescales `self` to shift `shift` if that is larger; returns the factor to apply
    /// to incoming weights at shift `shift`.
    #[inline]
    pub(super) fn align(&mut self, shift: f64) -> f64 {
        if shift > self.log_shift {
            let f = (self.log_shift - shift).exp();
            self.sum_w *= f;
            self.sum_w2 *= f * f;
            for v in &mut self.com {
                *v *= f;
            }
            self.log_shift = shift;
            1.0
        } else if shift < self.log_shift {
            (shift - self.log_shift).exp()
        } else {
            1.0
        }
    }

    /// Chan merge of raw block moments (at shift `shift`) into `self`.
    pub(super) fn merge_raw(
        &mut self,
        shift: f64,
        sw: f64,
        sw2: f64,
        cnt: u64,
        pivot_b: &[f64],
        mean_b: &[f64],
        com_b: &[f64],
    ) {
        if cnt == 0 {
            return;
        }
        if self.count == 0 {
            self.log_shift = shift;
            self.sum_w = sw;
            self.sum_w2 = sw2;
            self.count = cnt;
            self.pivot.copy_from_slice(pivot_b);
            self.mean.copy_from_slice(mean_b);
            self.com.copy_from_slice(com_b);
            return;
        }
        let fb = self.align(shift);
        let swb = sw * fb;
        let sw2b = sw2 * fb * fb;
        self.count += cnt;
        if swb == 0.0 {
            return;
        }
        let m = self.m;
        let w = self.sum_w + swb;
        let f = self.sum_w * swb / w;
        let r = swb / w;
        // The diag update is the full one's `e == c` term, the same operations.
        match self.level {
            StatsLevel::Full => {
                let mut k = 0;
                for c in 0..m {
                    let dc = (pivot_b[c] - self.pivot[c]) + (mean_b[c] - self.mean[c]);
                    for e in c..m {
                        let de = (pivot_b[e] - self.pivot[e]) + (mean_b[e] - self.mean[e]);
                        self.com[k] += com_b[k] * fb + (dc * de) * f;
                        k += 1;
                    }
                }
            }
            StatsLevel::Diag => {
                for c in 0..m {
                    let dc = (pivot_b[c] - self.pivot[c]) + (mean_b[c] - self.mean[c]);
                    self.com[c] += com_b[c] * fb + (dc * dc) * f;
                }
            }
            StatsLevel::Mean => {}
        }
        for c in 0..m {
            self.mean[c] += ((pivot_b[c] - self.pivot[c]) + (mean_b[c] - self.mean[c])) * r;
        }
        self.sum_w = w;
        self.sum_w2 += sw2b;
    }
}
