//! Mergeable per-coordinate histograms for marginal quantiles of an ensemble.
//!
//! [`MarginalHistogram`] holds, for each coordinate `c` of `m`-dimensional points,
//! `bins` equal bins on a fixed range `[lo_c, hi_c)` given at construction, plus an
//! underflow mass (values `< lo_c`) and an overflow mass (values `≥ hi_c`). Points
//! are added in structure-of-arrays blocks with the same conventions as
//! [`WeightedMoments::push_block`](crate::WeightedMoments::push_block) /
//! [`push_block_scaled`](crate::WeightedMoments::push_block_scaled), accumulators are
//! combined with [`merge`](MarginalHistogram::merge), and
//! [`quantile`](MarginalHistogram::quantile) finishes.
//!
//! # Binning
//!
//! With `h_c = (hi_c − lo_c) / bins`, a finite value `v` goes to
//!
//! * the underflow if `v < lo_c`, the overflow if `v ≥ hi_c`,
//! * else bin `j = min(⌊(v − lo_c) · bins / (hi_c − lo_c)⌋, bins − 1)`, i.e.
//!   `[lo_c + j h_c, lo_c + (j + 1) h_c)` up to the rounding of that product.
//!
//! Non-finite values (NaN, `±∞`) are ignored, per coordinate.
//!
//! # Masses and scales
//!
//! Unweighted points add `1` to their bin: masses are then integer-valued `f64`, exact
//! up to `2^53` points, so [`merge`](MarginalHistogram::merge) is exact, commutative
//! and associative, and any split of the points into blocks, merged in any order,
//! gives the same histogram bit for bit.
//!
//! Weighted points are stored on a log scale, as in
//! [`WeightedMoments`](crate::WeightedMoments): the histogram holds a shift `s` and
//! masses `Σ w_i e^{−s}`. A block of weights `w_i e^{σ}` (`σ` = the block's log scale)
//! whose largest weight `w_max` lies outside `[2^-300, 2^300]` is first rescaled by an
//! exact power of two; then the side with the smaller shift (the accumulator or the
//! block) is multiplied by `e^{s_small − s_big}`. So log-weights of any finite size
//! never overflow, and a fixed push/merge order gives bit-identical results.
//!
//! # Quantiles
//!
//! With total mass `T` (underflow, bins and overflow) and target `t = p T`, let bin `j`
//! be the first bin with positive mass `M_j` whose cumulative mass (underflow included)
//! reaches `t`, and `B_j` the mass before it. The quantile is the linear interpolation
//! `lo_c + (j + (t − B_j) / M_j) h_c`. It is `None` when `t` falls in the underflow or
//! the overflow mass, or the coordinate has no mass. The exact (weighted) sample
//! quantile `inf {x : F(x) ≥ p}` lies in the same bin, so the two differ by at most
//! one bin width [`bin_width`](MarginalHistogram::bin_width).
//!
//! ```
//! use cito_stats::MarginalHistogram;
//!
//! // Two coordinates, 4 paths each (coordinate-major), 10 bins on [0, 10) and [-1, 1).
//! let x = [0.5, 1.5, 2.5, 3.5, /* coordinate 1: */ -0.5, 0.5, 0.25, 5.0];
//! let mut h = MarginalHistogram::new(&[(0.0, 10.0), (-1.0, 1.0)], 10).unwrap();
//! h.push_block(&x, 4, None, None);
//! assert_eq!(h.count(), 4);
//! assert_eq!(h.quantile(0, 0.5), Some(2.0)); // the median of 0.5, 1.5, 2.5, 3.5
//! assert_eq!(h.quantile(1, 0.9), None); // 5.0 is in the overflow of [-1, 1)
//! assert!((h.bin_width(1) - 0.2).abs() < 1e-15);
//! ```

use crate::logscale::linear_scale;

/// Why a [`MarginalHistogram`] could not be built, or two could not be merged.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum HistogramError {
    /// `bins == 0`.
    #[error("a histogram needs at least one bin")]
    NoBins,
    /// The range of coordinate `coord` is not `lo < hi` with `lo`, `hi` and the bin
    /// width `(hi − lo) / bins` finite and positive.
    #[error(
        "coordinate {coord}: range [{lo}, {hi}) is not finite with lo < hi (or its bins are too narrow)"
    )]
    BadRange {
        /// The coordinate.
        coord: usize,
        /// Its lower bound.
        lo: f64,
        /// Its upper bound.
        hi: f64,
    },
    /// `dim · (bins + 2)` masses do not fit in memory.
    #[error("{dim} coordinates × {bins} bins is too large")]
    TooLarge {
        /// Number of coordinates.
        dim: usize,
        /// Bins per coordinate.
        bins: usize,
    },
    /// [`MarginalHistogram::merge`] of histograms with different dimensions, bin
    /// counts or ranges.
    #[error("cannot merge histograms with different dimensions, bins or ranges")]
    LayoutMismatch,
}

/// Mergeable per-coordinate histograms on fixed ranges, with underflow and overflow
/// masses and log-scale weights. See the [module documentation](self).
#[derive(Clone, Debug, PartialEq)]
pub struct MarginalHistogram {
    bins: usize,
    /// Per coordinate `(lo, hi)`.
    range: Vec<(f64, f64)>,
    /// Per coordinate `bins / (hi − lo)`.
    inv_width: Vec<f64>,
    /// Natural-log shift `s`: stored masses are `Σ w e^{−s}`.
    log_shift: f64,
    /// Points added with positive weight.
    count: u64,
    /// Coordinate-major, `bins + 2` per coordinate: underflow, bins `0..bins`, overflow.
    mass: Vec<f64>,
}

impl MarginalHistogram {
    /// An empty histogram of `ranges.len()` coordinates: coordinate `c` gets `bins`
    /// equal bins on `[ranges[c].0, ranges[c].1)`.
    ///
    /// # Errors
    /// [`HistogramError::NoBins`] if `bins == 0`; [`HistogramError::BadRange`] if a
    /// bound is not finite, `lo ≥ hi`, or the width `hi − lo` or the bin width is not
    /// finite and positive; [`HistogramError::TooLarge`] if the masses would not fit.
    pub fn new(ranges: &[(f64, f64)], bins: usize) -> Result<Self, HistogramError> {
        if bins == 0 {
            return Err(HistogramError::NoBins);
        }
        let dim = ranges.len();
        let len = bins
            .checked_add(2)
            .and_then(|b| b.checked_mul(dim))
            .filter(|&l| l <= isize::MAX as usize / std::mem::size_of::<f64>())
            .ok_or(HistogramError::TooLarge { dim, bins })?;
        let mut inv_width = Vec::with_capacity(dim);
        for (coord, &(lo, hi)) in ranges.iter().enumerate() {
            let span = hi - lo;
            let width = span / bins as f64;
            let inv = bins as f64 / span;
            let ok = lo.is_finite()
                && hi.is_finite()
                && lo < hi
                && span.is_finite()
                && width > 0.0
                && inv.is_finite();
            if !ok {
                return Err(HistogramError::BadRange { coord, lo, hi });
            }
            inv_width.push(inv);
        }
        Ok(Self {
            bins,
            range: ranges.to_vec(),
            inv_width,
            log_shift: 0.0,
            count: 0,
            mass: vec![0.0; len],
        })
    }

    /// Number of coordinates `m`.
    pub fn dim(&self) -> usize {
        self.range.len()
    }

    /// Bins per coordinate.
    pub fn bins(&self) -> usize {
        self.bins
    }

    /// The range `[lo, hi)` of coordinate `c`.
    ///
    /// # Panics
    /// If `c >= self.dim()`.
    pub fn range(&self, c: usize) -> (f64, f64) {
        self.range[c]
    }

    /// Bin width `(hi_c − lo_c) / bins` of coordinate `c`.
    ///
    /// # Panics
    /// If `c >= self.dim()`.
    pub fn bin_width(&self, c: usize) -> f64 {
        let (lo, hi) = self.range[c];
        (hi - lo) / self.bins as f64
    }

    /// Number of points added with positive weight (whatever their coordinates).
    pub fn count(&self) -> u64 {
        self.count
    }

    /// True when no point with positive weight has been added.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Removes all points, keeping the layout.
    pub fn clear(&mut self) {
        self.log_shift = 0.0;
        self.count = 0;
        self.mass.fill(0.0);
    }

    /// The log-scale shift `s` of the stored masses (true mass = stored mass · `e^s`);
    /// 0 for unweighted points.
    pub fn log_scale(&self) -> f64 {
        self.log_shift
    }

    /// Stored masses of coordinate `c`: `[underflow, bin 0, …, bin bins−1, overflow]`,
    /// relative to [`log_scale`](Self::log_scale) (counts for unweighted points).
    ///
    /// # Panics
    /// If `c >= self.dim()`.
    pub fn masses(&self, c: usize) -> &[f64] {
        let w = self.bins + 2;
        &self.mass[c * w..(c + 1) * w]
    }

    /// Adds a structure-of-arrays block of `n` points: `x[c * n + i]` is coordinate `c`
    /// of point `i` (`x.len() == dim · n`).
    ///
    /// * `weights == None`: every point has weight 1.
    /// * `weights == Some((w, log_scale))`: point `i` has weight `w[i] · e^{log_scale}`
    ///   (as in [`WeightedMoments::push_block_scaled`](crate::WeightedMoments::push_block_scaled),
    ///   e.g. `w[i] = exp(log_w[i] − max log_w)` with `log_scale = max log_w`); entries
    ///   of `w` that are not finite and positive are skipped; `log_scale == −∞` adds
    ///   nothing.
    /// * `live == Some(mask)` skips the points with `mask[i] == false`.
    ///
    /// Non-finite coordinates are ignored (for that coordinate only).
    ///
    /// # Panics
    /// If `x.len() != dim · n`, `w.len() != n` or `mask.len() != n`, or if
    /// `log_scale` is NaN or `+∞`.
    pub fn push_block(
        &mut self,
        x: &[f64],
        n: usize,
        weights: Option<(&[f64], f64)>,
        live: Option<&[bool]>,
    ) {
        let m = self.dim();
        assert_eq!(Some(x.len()), m.checked_mul(n), "x.len() must be dim * n");
        if let Some(l) = live {
            assert_eq!(l.len(), n, "live mask length");
        }
        let is_live = |i: usize| live.is_none_or(|l| l[i]);
        match weights {
            None => {
                let cnt = (0..n).filter(|&i| is_live(i)).count() as u64;
                if cnt == 0 {
                    return;
                }
                let f = self.align(0.0);
                for c in 0..m {
                    let xc = &x[c * n..(c + 1) * n];
                    for (i, &v) in xc.iter().enumerate() {
                        if is_live(i) {
                            self.add(c, v, f);
                        }
                    }
                }
                self.count += cnt;
            }
            Some((w, log_scale)) => {
                assert_eq!(w.len(), n, "weights length");
                assert!(
                    !log_scale.is_nan() && log_scale != f64::INFINITY,
                    "log_scale must be finite or -inf, got {log_scale}"
                );
                if log_scale == f64::NEG_INFINITY {
                    return;
                }
                let usable = |i: usize| is_live(i) && w[i].is_finite() && w[i] > 0.0;
                let mut cnt = 0u64;
                let mut wmax = 0.0f64;
                for i in 0..n {
                    if usable(i) {
                        cnt += 1;
                        wmax = wmax.max(w[i]);
                    }
                }
                if cnt == 0 {
                    return;
                }
                let (scale, shift) = linear_scale(wmax);
                let f = self.align(shift + log_scale);
                let scale = scale * f;
                for c in 0..m {
                    let xc = &x[c * n..(c + 1) * n];
                    for (i, &v) in xc.iter().enumerate() {
                        if usable(i) {
                            self.add(c, v, w[i] * scale);
                        }
                    }
                }
                self.count += cnt;
            }
        }
    }

    /// Merges `other` into `self`. Merging an empty histogram is the identity (bit for
    /// bit), in either direction; unweighted histograms merge exactly.
    ///
    /// # Errors
    /// [`HistogramError::LayoutMismatch`] (leaving `self` unchanged) if the
    /// dimensions, bin counts or ranges differ.
    pub fn merge(&mut self, other: &Self) -> Result<(), HistogramError> {
        if self.bins != other.bins || self.range != other.range {
            return Err(HistogramError::LayoutMismatch);
        }
        if other.count == 0 {
            return Ok(());
        }
        if self.count == 0 {
            self.clone_from(other);
            return Ok(());
        }
        let f = self.align(other.log_shift);
        if f == 1.0 {
            for (a, &b) in self.mass.iter_mut().zip(&other.mass) {
                *a += b;
            }
        } else {
            for (a, &b) in self.mass.iter_mut().zip(&other.mass) {
                *a += b * f;
            }
        }
        self.count += other.count;
        Ok(())
    }

    /// The `p`-quantile of coordinate `c` by linear interpolation inside its bin (see
    /// the [module documentation](self)); `None` if `p` is not in `[0, 1]`, the
    /// coordinate has no mass, or the quantile falls in the underflow or overflow mass.
    ///
    /// # Panics
    /// If `c >= self.dim()`.
    pub fn quantile(&self, c: usize, p: f64) -> Option<f64> {
        let mass = self.masses(c);
        if !(0.0..=1.0).contains(&p) {
            return None;
        }
        let total: f64 = mass.iter().sum();
        if total.is_nan() || total <= 0.0 {
            return None;
        }
        let target = p * total;
        let mut before = mass[0];
        if target < before {
            return None;
        }
        let (lo, _) = self.range[c];
        let h = self.bin_width(c);
        for (j, &mj) in mass[1..=self.bins].iter().enumerate() {
            if mj > 0.0 && target <= before + mj {
                let frac = ((target - before) / mj).clamp(0.0, 1.0);
                return Some(lo + (j as f64 + frac) * h);
            }
            before += mj;
        }
        None
    }

    /// Rescales `self` to shift `shift` if that is larger (or adopts it when empty);
    /// returns the factor to apply to incoming masses at shift `shift`.
    fn align(&mut self, shift: f64) -> f64 {
        if self.count == 0 {
            self.log_shift = shift;
            1.0
        } else if shift > self.log_shift {
            let f = (self.log_shift - shift).exp();
            for v in &mut self.mass {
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

    /// Adds stored mass `w` at value `v` of coordinate `c` (non-finite `v` ignored).
    #[inline]
    fn add(&mut self, c: usize, v: f64, w: f64) {
        if !v.is_finite() {
            return;
        }
        let (lo, hi) = self.range[c];
        let k = if v < lo {
            0
        } else if v >= hi {
            self.bins + 1
        } else {
            // `as` saturates; the product is in [0, bins] up to rounding.
            let j = ((v - lo) * self.inv_width[c]) as usize;
            1 + j.min(self.bins - 1)
        };
        self.mass[c * (self.bins + 2) + k] += w;
    }
}
