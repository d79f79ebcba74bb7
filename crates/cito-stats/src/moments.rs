//! Mergeable, numerically stable ensemble moments of `m`-dimensional states.
//!
//! [`WeightedMoments`] is a monoid: [`WeightedMoments::new`] (or [`Default`]) is the
//! identity, `push*` adds points, [`WeightedMoments::merge`] combines two accumulators,
//! and the accessors ([`mean`](WeightedMoments::mean),
//! [`covariance`](WeightedMoments::covariance), [`ess`](WeightedMoments::ess), ...)
//! "finish" it. Every operation is a fixed sequence of floating-point operations, so
//! the same pushes and merges in the same order give bit-identical results (a parallel
//! caller merges its per-block accumulators in block order).
//!
//! # State
//!
//! For points `x_i` with weights `w_i > 0` the accumulator holds
//!
//! * `W = Σ w_i`, `W2 = Σ w_i²`, `count` (number of points with `w_i > 0`),
//! * the weighted mean `μ = Σ w_i x_i / W`,
//! * the co-moment (upper triangle of the symmetric `m × m` matrix)
//!   `C = Σ w_i (x_i − μ)(x_i − μ)ᵀ`.
//!
//! The mean is stored as a pivot `K` (the first point, or a block's plain mean `μ̂`)
//! plus an offset `μ − K`, so that the differences `δ = (K_b − K_a) + (off_b − off_a)`
//! used by the updates below keep full precision even for data with a large offset
//! (mean `1e8`, spread `1`): the subtraction of nearby pivots is exact.
//!
//! Weights are stored relative to a log-scale shift `s`: the stored values are
//! `w_i e^{−s}`. Blocks given as log-weights use `s = max_i ln w_i`; blocks of linear
//! weights use `s = 0` unless their largest weight lies outside `[2^-300, 2^300]`, in
//! which case they are rescaled by an exact power of two. Merging rescales the
//! accumulator with the smaller shift by `e^{s_small − s_big}`. Hence weights such as
//! `e^{±700}` (or log-weights of any finite size) never overflow `W2`, and unit weights
//! are stored exactly (`s = 0`, `W = W2 = count`).
//!
//! # Merge (Chan, Golub & LeVeque)
//!
//! For two accumulators `a`, `b` (after aligning their shifts), with `δ = μ_b − μ_a`:
//!
//! ```text
//! W   = W_a + W_b
//! μ   = μ_a + δ · W_b / W
//! C   = C_a + C_b + δ δᵀ · W_a W_b / W
//! W2  = W2_a + W2_b
//! ```
//!
//! A single point is the special case `W_b = w`, `C_b = 0` (weighted Welford update).
//!
//! # Blocks
//!
//! [`WeightedMoments::push_block`] takes a structure-of-arrays block
//! (`coords[c * n + i]` = coordinate `c` of path `i`) and computes the block's moments
//! with the corrected two-pass algorithm, then merges them in with the formula above:
//!
//! ```text
//! μ̂_c  = Σ w_i x_ci / W
//! s_c  = Σ w_i (x_ci − μ̂_c)
//! μ_c  = μ̂_c + s_c / W
//! C_cd = Σ w_i (x_ci − μ̂_c)(x_di − μ̂_d) − s_c s_d / W
//! ```
//!
//! Log-weights are exponentiated relative to the block maximum with a built-in
//! branch-free `exp` ([`crate::logscale::exp_nonpos`], relative error ≤ 2^-52, no libm), so that loop vectorises and its results do not
//! depend on the platform.
//!
//! The sums use sixteen independent lanes (reduced in a fixed order), so they vectorise
//! and stay deterministic. Points that are masked out (`live[i] == false`) or have zero
//! weight are skipped: their terms are masked out of the sums bit-wise, so their
//! coordinates may hold NaN or garbage. [`WeightedMoments::push_block_strided`] reads a
//! block out of a larger structure-of-arrays buffer. `count` counts the points whose
//! weight is positive after the block's rescaling (for log-weights: `exp(lw − max) > 0`,
//! i.e. within ~745 of the block's largest log-weight).
//!
//! # Finishing
//!
//! * Kish effective sample size: `ESS = W² / W2` (equal to `count` for equal weights).
//! * Covariance with the reliability-weights correction:
//!   `Σ̂ = C / (W − W2 / W)`, which is the usual `(n − 1)` sample covariance for equal
//!   weights. It is `None` when `count < 2` or `ESS ≤ 1`.
//!
//! # Levels
//!
//! An accumulator keeps the statistics of one [`StatsLevel`]:
//!
//! * [`StatsLevel::Full`] (what [`WeightedMoments::new`] makes): the whole upper
//!   triangle of `C`, `m(m+1)/2` entries;
//! * [`StatsLevel::Diag`]: only the diagonal `C_cc` (`m` entries), so the block pushes
//!   run no cross products and the merges update `m` entries, not `m(m+1)/2`;
//! * [`StatsLevel::Mean`]: no co-moment at all, only `W`, `W2`, `count` and `μ`.
//!
//! Every quantity a lower level keeps is computed by the same floating-point
//! operations, in the same order, as at the full level, so a diag accumulator's
//! variances and a mean accumulator's means, counts, weight sums and ESS are the full
//! accumulator's bits. Merging accumulators of different levels is a programming
//! error (it panics), as is asking a diag accumulator for a covariance or a mean one
//! for a variance.
//!
//! # Layout
//!
//! * this module: the accumulator's state ([`WeightedMoments`], constructor, dimension,
//!   [`StatsLevel`]);
//! * `point`: single-point pushes (the weighted Welford update);
//! * `block`: structure-of-arrays block pushes ([`BlockWeights`], the corrected
//!   two-pass block moments);
//! * `kernels`: the lane-parallel summation kernels those block pushes run;
//! * `merge`: the Chan et al. merge and the alignment of log-scale shifts;
//! * `finish`: counts, weight sums, ESS, mean and covariance accessors;
//! * [`crate::logscale`]: the branch-free `exp` of log-weights and the power-of-two
//!   rescaling of linear weights, shared with [`crate::quantiles`].
//!
//! # Example
//!
//! ```
//! use cito_stats::moments::WeightedMoments;
//!
//! // Two blocks of 3 paths in 2 dimensions, structure-of-arrays layout.
//! let block_a = [1.0, 2.0, 3.0, /* coordinate 1: */ 10.0, 20.0, 30.0];
//! let block_b = [4.0, 5.0, 6.0, /* coordinate 1: */ 40.0, 50.0, 60.0];
//!
//! let mut a = WeightedMoments::new(2);
//! a.push_block(&block_a, 3, None, None);
//! let mut b = WeightedMoments::new(2);
//! b.push_block(&block_b, 3, None, None);
//! a.merge(&b); // block order
//!
//! assert_eq!(a.count(), 6);
//! assert!((a.mean()[0] - 3.5).abs() < 1e-12);
//! let cov = a.covariance().unwrap(); // row-major 2×2
//! assert!((cov[0] - 3.5).abs() < 1e-12); // sample variance of 1..=6
//! assert!((cov[1] - 35.0).abs() < 1e-9);
//! assert!((a.ess() - 6.0).abs() < 1e-12);
//! ```

mod block;
mod finish;
mod kernels;
mod merge;
mod point;

pub use block::BlockWeights;

/// Which second moments an accumulator keeps (see the [module docs](self#levels)).
///
/// The names are those of `cito run --stats` and of the `cito.stats` metadata:
/// `full`, `diag`, `mean`.
///
/// ```
/// use cito_stats::StatsLevel;
///
/// assert_eq!("diag".parse::<StatsLevel>(), Ok(StatsLevel::Diag));
/// assert_eq!(StatsLevel::default_for(40), StatsLevel::Full);
/// assert_eq!(StatsLevel::default_for(41), StatsLevel::Diag);
/// let err = "bogus".parse::<StatsLevel>().unwrap_err().to_string();
/// assert!(err.contains("full, diag or mean"), "{err}");
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum StatsLevel {
    /// Means and the full covariance (the upper triangle, `m(m+1)/2` entries).
    #[default]
    Full,
    /// Means and the variances (the covariance's diagonal, `m` entries).
    Diag,
    /// Means only.
    Mean,
}

impl StatsLevel {
    /// Every level, from the most to the least kept.
    pub const ALL: [StatsLevel; 3] = [StatsLevel::Full, StatsLevel::Diag, StatsLevel::Mean];

    /// The largest dimension whose default is [`Full`](StatsLevel::Full): at `m = 40`
    /// a full covariance is 820 entries per step, at `m = 100` it would be 5050.
    pub const FULL_MAX_DIM: usize = 40;

    /// The default level for points of dimension `dim`: [`Full`](StatsLevel::Full)
    /// up to [`FULL_MAX_DIM`](Self::FULL_MAX_DIM), [`Diag`](StatsLevel::Diag) above.
    pub fn default_for(dim: usize) -> StatsLevel {
        if dim <= Self::FULL_MAX_DIM {
            StatsLevel::Full
        } else {
            StatsLevel::Diag
        }
    }

    /// The name: `full`, `diag` or `mean`.
    pub fn name(self) -> &'static str {
        match self {
            StatsLevel::Full => "full",
            StatsLevel::Diag => "diag",
            StatsLevel::Mean => "mean",
        }
    }

    /// Number of co-moment entries kept for dimension `m`.
    pub fn com_len(self, m: usize) -> usize {
        match self {
            StatsLevel::Full => tri_len(m),
            StatsLevel::Diag => m,
            StatsLevel::Mean => 0,
        }
    }
}

impl std::fmt::Display for StatsLevel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is not a [`StatsLevel`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown statistics level `{found}`: expected full, diag or mean")]
pub struct ParseStatsLevelError {
    /// The name given.
    pub found: String,
}

impl std::str::FromStr for StatsLevel {
    type Err = ParseStatsLevelError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|l| l.name() == s)
            .ok_or_else(|| ParseStatsLevelError {
                found: s.to_string(),
            })
    }
}

/// Mergeable accumulator of count, weight sums, mean and co-moment of `m`-dimensional
/// points. See the [module documentation](self) for the formulas.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct WeightedMoments {
    m: usize,
    /// Natural-log shift `s`: stored weights are `w e^{-s}`.
    log_shift: f64,
    sum_w: f64,
    sum_w2: f64,
    count: u64,
    /// Pivot `K` (a point near the mean): the mean is `pivot + mean`, so that merges
    /// see mean differences without the rounding of large offsets.
    pivot: Vec<f64>,
    /// Mean offset from the pivot.
    mean: Vec<f64>,
    /// Which co-moments `com` keeps.
    level: StatsLevel,
    /// Full: the upper triangle, row-major: (0,0), (0,1), .., (0,m-1), (1,1), ..,
    /// (m-1,m-1). Diag: the diagonal (0,0), (1,1), .., (m-1,m-1). Mean: empty.
    com: Vec<f64>,
}

/// Length of the upper triangle of an `m × m` matrix.
#[inline]
fn tri_len(m: usize) -> usize {
    m * (m + 1) / 2
}

impl WeightedMoments {
    /// An empty accumulator for `m`-dimensional points.
    ///
    /// `m == 0` (also what [`Default`] gives) is an "unset" dimension: an empty
    /// accumulator of dimension 0 adopts the dimension of the first point, block or
    /// accumulator merged into it, so `Default::default()` is a universal identity.
    pub fn new(m: usize) -> Self {
        Self::with_level(m, StatsLevel::Full)
    }

    /// An empty accumulator for `m`-dimensional points keeping the second moments of
    /// `level` (see the [module docs](self#levels)).
    pub fn with_level(m: usize, level: StatsLevel) -> Self {
        Self {
            m,
            log_shift: 0.0,
            sum_w: 0.0,
            sum_w2: 0.0,
            count: 0,
            pivot: vec![0.0; m],
            mean: vec![0.0; m],
            level,
            com: vec![0.0; level.com_len(m)],
        }
    }

    /// Dimension `m` of the points.
    pub fn dim(&self) -> usize {
        self.m
    }

    /// The second moments kept.
    pub fn level(&self) -> StatsLevel {
        self.level
    }

    /// Removes all points, keeping the dimension (and the allocations).
    pub fn clear(&mut self) {
        self.log_shift = 0.0;
        self.sum_w = 0.0;
        self.sum_w2 = 0.0;
        self.count = 0;
        self.pivot.fill(0.0);
        self.mean.fill(0.0);
        self.com.fill(0.0);
    }

    /// True when no point with positive weight has been added.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Makes the dimension `m`, adopting it if this is an empty dimension-0 accumulator.
    fn ensure_dim(&mut self, m: usize) {
        if self.m != m {
            assert!(
                self.m == 0 && self.count == 0,
                "dimension mismatch: accumulator has dimension {}, got {}",
                self.m,
                m
            );
            *self = Self::with_level(m, self.level);
        }
    }

    /// Makes the dimension `m` and the level `level`, adopting both if this is an
    /// empty dimension-0 accumulator.
    fn ensure_shape(&mut self, m: usize, level: StatsLevel) {
        if self.m == 0 && self.count == 0 && self.level != level {
            *self = Self::with_level(0, level);
        }
        self.ensure_dim(m);
        assert_eq!(
            self.level, level,
            "level mismatch: accumulator keeps {} statistics, got {}",
            self.level, level
        );
    }
}

/// The stored state of a [`WeightedMoments`], field by field: what a partial
/// statistics file keeps so that a merge elsewhere gives the same bits.
#[derive(Debug, Clone, PartialEq)]
pub struct RawMoments {
    /// Dimension `m`.
    pub m: usize,
    /// The second moments kept.
    pub level: StatsLevel,
    /// Natural-log shift `s` of the stored weights.
    pub log_shift: f64,
    /// `Σ w e^{-s}`.
    pub sum_w: f64,
    /// `Σ (w e^{-s})²`.
    pub sum_w2: f64,
    /// Points added.
    pub count: u64,
    /// The pivot (`m`).
    pub pivot: Vec<f64>,
    /// The mean's offset from the pivot (`m`).
    pub mean: Vec<f64>,
    /// The co-moments the level keeps ([`StatsLevel::com_len`] of `m`).
    pub com: Vec<f64>,
}

impl WeightedMoments {
    /// The accumulator's stored state.
    pub fn to_raw(&self) -> RawMoments {
        RawMoments {
            m: self.m,
            level: self.level,
            log_shift: self.log_shift,
            sum_w: self.sum_w,
            sum_w2: self.sum_w2,
            count: self.count,
            pivot: self.pivot.clone(),
            mean: self.mean.clone(),
            com: self.com.clone(),
        }
    }

    /// The accumulator of a stored state ([`to_raw`](Self::to_raw)); refuses vectors
    /// of the wrong length.
    pub fn from_raw(raw: RawMoments) -> Result<Self, String> {
        let com = raw.level.com_len(raw.m);
        if raw.pivot.len() != raw.m || raw.mean.len() != raw.m || raw.com.len() != com {
            return Err(format!(
                "moments of dimension {} at level {} need {} pivot, {} mean and {com} \
                 co-moment entries, found {}, {} and {}",
                raw.m,
                raw.level,
                raw.m,
                raw.m,
                raw.pivot.len(),
                raw.mean.len(),
                raw.com.len()
            ));
        }
        Ok(WeightedMoments {
            m: raw.m,
            log_shift: raw.log_shift,
            sum_w: raw.sum_w,
            sum_w2: raw.sum_w2,
            count: raw.count,
            pivot: raw.pivot,
            mean: raw.mean,
            level: raw.level,
            com: raw.com,
        })
    }
}
