//! Structure-of-arrays block pushes into [`WeightedMoments`]: the block's weights
//! ([`BlockWeights`]), the corrected two-pass block moments, and the masked maximum
//! that fixes a block's weight scale.

use super::kernels::{self as kern, LANES};
use super::{StatsLevel, WeightedMoments};
use crate::logscale::{exp_nonpos, linear_scale};

/// Sub-block length for the block variants that need a temporary weight buffer
/// (one allocation of at most this many `f64` per call).
const SUB: usize = 4096;

/// Weights of a block for [`WeightedMoments::push_block_strided`].
#[derive(Clone, Copy, Debug)]
pub enum BlockWeights<'a> {
    /// Every point has weight 1.
    Unit,
    /// Linear weights (`>= 0`, finite; `0`, negative or NaN entries are skipped).
    Linear(&'a [f64]),
    /// Log-weights: the weight is `exp(log_w)`; `-inf` (and NaN) means weight 0.
    Log(&'a [f64]),
}

/// The dimension from which a block's full covariance is gathered tile by tile
/// ([`kern::cross_pairs`]): below it the block's columns stay in cache across the
/// pairwise passes anyway.
const TILED_FROM: usize = 8;

impl WeightedMoments {
    /// Adds a structure-of-arrays block of `n` points: `coords[c * n + i]` is coordinate
    /// `c` of point `i` (`coords.len() == dim * n`). `weights == None` means all weights
    /// are 1; `live == Some(mask)` skips the points with `mask[i] == false`.
    ///
    /// # Panics
    /// On length mismatches, or if a weight is infinite.
    pub fn push_block(
        &mut self,
        coords: &[f64],
        n: usize,
        weights: Option<&[f64]>,
        live: Option<&[bool]>,
    ) {
        if n == 0 {
            return;
        }
        assert_eq!(coords.len() % n, 0, "coords.len() must be dim * n");
        let w = match weights {
            Some(w) => BlockWeights::Linear(w),
            None => BlockWeights::Unit,
        };
        self.push_block_strided(coords, coords.len() / n, n, 0, n, w, live);
    }

    /// Like [`push_block`](Self::push_block) with log-weights (`exp(log_w[i])`); `-inf`
    /// (weight 0) and NaN entries are skipped. The block is shifted by its largest
    /// log-weight, so any finite log-weights are fine.
    ///
    /// # Panics
    /// On length mismatches, or if a log-weight is `+inf`.
    pub fn push_block_log_weights(&mut self, coords: &[f64], n: usize, log_w: &[f64]) {
        if n == 0 {
            return;
        }
        assert_eq!(coords.len() % n, 0, "coords.len() must be dim * n");
        self.push_block_strided(
            coords,
            coords.len() / n,
            n,
            0,
            n,
            BlockWeights::Log(log_w),
            None,
        );
    }

    /// Like [`push_block`](Self::push_block) with the linear weights `w[i] · e^{log_scale}`:
    /// a block whose weights are given relative to a log-scale, e.g. `w[i] =
    /// exp(log_w[i] − max log_w)` with `log_scale = max log_w`, so a caller that already
    /// holds them needs no second `exp` (and no weight ever overflows). `0`, negative and
    /// NaN entries of `w` are skipped.
    ///
    /// # Panics
    /// On length mismatches, an infinite weight, or a non-finite `log_scale`.
    pub fn push_block_scaled(&mut self, coords: &[f64], n: usize, w: &[f64], log_scale: f64) {
        if n == 0 {
            return;
        }
        assert_eq!(coords.len() % n, 0, "coords.len() must be dim * n");
        assert_eq!(w.len(), n, "weights length");
        assert!(
            log_scale.is_finite(),
            "log_scale must be finite, got {log_scale}"
        );
        self.ensure_dim(coords.len() / n);
        let col = |c: usize| -> &[f64] { &coords[c * n..(c + 1) * n] };
        let wmax = masked_max(w, None, 0.0);
        if wmax > 0.0 {
            let (scale, shift) = linear_scale(wmax);
            self.block_weighted(&col, w, scale, shift + log_scale);
        }
    }

    /// General block push from a larger structure-of-arrays buffer: coordinate `c` of
    /// point `i` (for `i` in `start..start + len`) is `coords[c * stride + i]`, for
    /// `c < dim`. `weights` and `live` are indexed relative to the block (length `len`).
    ///
    /// # Panics
    /// On length mismatches, an infinite weight or a `+inf` log-weight.
    pub fn push_block_strided(
        &mut self,
        coords: &[f64],
        dim: usize,
        stride: usize,
        start: usize,
        len: usize,
        weights: BlockWeights<'_>,
        live: Option<&[bool]>,
    ) {
        if len == 0 {
            return;
        }
        self.ensure_dim(dim);
        assert!(start + len <= stride || dim <= 1, "block exceeds stride");
        if dim > 0 {
            assert!(
                coords.len() >= (dim - 1) * stride + start + len,
                "coords too short"
            );
        }
        let col = |c: usize| -> &[f64] {
            let b = c * stride + start;
            &coords[b..b + len]
        };
        if let Some(l) = live {
            assert_eq!(l.len(), len, "live mask length");
        }
        match (weights, live) {
            (BlockWeights::Unit, None) => self.block_unit(&col, len),
            (BlockWeights::Unit, Some(l)) => self.block_weighted(&col, l, 1.0, 0.0),
            (BlockWeights::Linear(w), None) => {
                assert_eq!(w.len(), len, "weights length");
                let wmax = masked_max(w, None, 0.0);
                if wmax > 0.0 {
                    let (scale, shift) = linear_scale(wmax);
                    self.block_weighted(&col, w, scale, shift);
                }
            }
            (BlockWeights::Linear(w), Some(l)) => {
                assert_eq!(w.len(), len, "weights length");
                let wmax = masked_max(w, Some(l), 0.0);
                if wmax > 0.0 {
                    let (scale, shift) = linear_scale(wmax);
                    let mut buf = Vec::with_capacity(SUB.min(len));
                    for s0 in (0..len).step_by(SUB) {
                        let s1 = (s0 + SUB).min(len);
                        buf.clear();
                        let it = w[s0..s1].iter().zip(&l[s0..s1]);
                        buf.extend(it.map(|(&w, &l)| kern::keep(l, w)));
                        let sub_col = |c: usize| &col(c)[s0..s1];
                        self.block_weighted(&sub_col, &buf, scale, shift);
                    }
                }
            }
            (BlockWeights::Log(lw), live) => {
                assert_eq!(lw.len(), len, "log-weights length");
                let lmax = masked_max(lw, live, f64::NEG_INFINITY);
                assert!(lmax != f64::INFINITY, "log-weight +inf");
                if lmax == f64::NEG_INFINITY {
                    return;
                }
                let mut buf = Vec::with_capacity(SUB.min(len));
                for s0 in (0..len).step_by(SUB) {
                    let s1 = (s0 + SUB).min(len);
                    buf.clear();
                    match live {
                        None => buf.extend(lw[s0..s1].iter().map(|&v| exp_nonpos(v - lmax))),
                        Some(l) => {
                            let it = lw[s0..s1].iter().zip(&l[s0..s1]);
                            buf.extend(it.map(|(&v, &l)| kern::keep(l, exp_nonpos(v - lmax))));
                        }
                    }
                    let sub_col = |c: usize| &col(c)[s0..s1];
                    self.block_weighted(&sub_col, &buf, 1.0, lmax);
                }
            }
        }
    }

    /// Runs `f(mean, com, s)` on scratch buffers of length `m`, `clen`, `m`.
    #[inline]
    fn with_scratch<R>(
        m: usize,
        clen: usize,
        f: impl FnOnce(&mut [f64], &mut [f64], &mut [f64]) -> R,
    ) -> R {
        let need = 2 * m + clen;
        let mut stack = [0.0f64; 64];
        let mut heap = Vec::new();
        let buf: &mut [f64] = if need <= stack.len() {
            &mut stack[..need]
        } else {
            heap.resize(need, 0.0);
            &mut heap
        };
        let (mean, rest) = buf.split_at_mut(m);
        let (com, s) = rest.split_at_mut(clen);
        f(mean, com, s)
    }

    /// Unit-weight block of `n` points.
    ///
    /// From [`TILED_FROM`] coordinates on, the cross sums of the full covariance come
    /// from [`kern::cross_pairs`] (the same bits, one pass over cached tiles instead
    /// of one pass over the block per pair).
    fn block_unit<'a>(&mut self, col: &impl Fn(usize) -> &'a [f64], n: usize) {
        let (m, level) = (self.m, self.level);
        let nf = n as f64;
        let (shift, cnt) = (0.0, n as u64);
        Self::with_scratch(m, level.com_len(m), |mean, com, s| {
            for c in 0..m {
                mean[c] = kern::sum(col(c)) / nf;
            }
            match level {
                StatsLevel::Full if m >= TILED_FROM => {
                    let mut cross = vec![0.0; m * (m - 1) / 2];
                    kern::cross_pairs::<bool>(col, mean, n, None, &mut cross);
                    let mut pairs = cross.iter();
                    let mut k = 0;
                    for c in 0..m {
                        (s[c], com[k]) = kern::dev(col(c), mean[c]);
                        k += 1;
                        for _ in c + 1..m {
                            com[k] = *pairs.next().expect("one cross sum per pair");
                            k += 1;
                        }
                    }
                }
                StatsLevel::Full => {
                    let mut k = 0;
                    for c in 0..m {
                        let xc = col(c);
                        let (sc, q) = kern::dev(xc, mean[c]);
                        s[c] = sc;
                        com[k] = q;
                        k += 1;
                        for e in c + 1..m {
                            com[k] = kern::cross(xc, mean[c], col(e), mean[e]);
                            k += 1;
                        }
                    }
                }
                StatsLevel::Diag => {
                    for c in 0..m {
                        (s[c], com[c]) = kern::dev(col(c), mean[c]);
                    }
                }
                StatsLevel::Mean => {
                    for c in 0..m {
                        s[c] = kern::dev_sum(col(c), mean[c]);
                    }
                }
            }
            finish_block(level, m, nf, com, s);
            self.merge_raw(shift, nf, nf, cnt, mean, s, com);
        });
    }

    /// Weighted block: effective weight of point `i` is `w[i].eff(scale)`.
    fn block_weighted<'a, T: kern::Wt>(
        &mut self,
        col: &impl Fn(usize) -> &'a [f64],
        w: &[T],
        scale: f64,
        shift: f64,
    ) {
        let (m, level) = (self.m, self.level);
        let (sw, sw2, cnt) = kern::weights(w, scale);
        if cnt == 0 || sw.is_nan() || sw <= 0.0 {
            return;
        }
        Self::with_scratch(m, level.com_len(m), |mean, com, s| {
            for c in 0..m {
                mean[c] = kern::wsum(w, scale, col(c)) / sw;
            }
            match level {
                StatsLevel::Full if m >= TILED_FROM => {
                    let mut cross = vec![0.0; m * (m - 1) / 2];
                    kern::cross_pairs(col, mean, w.len(), Some((w, scale)), &mut cross);
                    let mut pairs = cross.iter();
                    let mut k = 0;
                    for c in 0..m {
                        (s[c], com[k]) = kern::wdev(w, scale, col(c), mean[c]);
                        k += 1;
                        for _ in c + 1..m {
                            com[k] = *pairs.next().expect("one cross sum per pair");
                            k += 1;
                        }
                    }
                }
                StatsLevel::Full => {
                    let mut k = 0;
                    for c in 0..m {
                        let xc = col(c);
                        let (sc, q) = kern::wdev(w, scale, xc, mean[c]);
                        s[c] = sc;
                        com[k] = q;
                        k += 1;
                        for e in c + 1..m {
                            com[k] = kern::wcross(w, scale, xc, mean[c], col(e), mean[e]);
                            k += 1;
                        }
                    }
                }
                StatsLevel::Diag => {
                    for c in 0..m {
                        (s[c], com[c]) = kern::wdev(w, scale, col(c), mean[c]);
                    }
                }
                StatsLevel::Mean => {
                    for c in 0..m {
                        s[c] = kern::wdev_sum(w, scale, col(c), mean[c]);
                    }
                }
            }
            finish_block(level, m, sw, com, s);
            self.merge_raw(shift, sw, sw2, cnt, mean, s, com);
        });
    }
}

/// Applies the two-pass corrections `C_cd −= s_c s_d / W` (to the entries `level`
/// keeps) and turns `s` into the mean offset `s / W` from the pivot `μ̂` (the block
/// mean is `μ̂ + s / W`).
#[inline]
fn finish_block(level: StatsLevel, m: usize, sw: f64, com: &mut [f64], s: &mut [f64]) {
    match level {
        StatsLevel::Full => {
            let mut k = 0;
            for c in 0..m {
                for e in c..m {
                    com[k] -= s[c] * s[e] / sw;
                    if e == c && com[k] < 0.0 {
                        com[k] = 0.0;
                    }
                    k += 1;
                }
            }
        }
        // The full correction's `e == c` term, the same operations.
        StatsLevel::Diag => {
            for c in 0..m {
                com[c] -= s[c] * s[c] / sw;
                if com[c] < 0.0 {
                    com[c] = 0.0;
                }
            }
        }
        StatsLevel::Mean => {}
    }
    for c in 0..m {
        s[c] /= sw;
    }
}

/// Largest entry of `v` over the live points, at least `floor` (NaN entries ignored).
fn masked_max(v: &[f64], live: Option<&[bool]>, floor: f64) -> f64 {
    let fb = floor.to_bits();
    let mut acc = [floor; LANES];
    let mut m = floor;
    match live {
        None => {
            let mut it = v.chunks_exact(LANES);
            for ch in &mut it {
                for l in 0..LANES {
                    acc[l] = if ch[l] > acc[l] { ch[l] } else { acc[l] };
                }
            }
            for &x in it.remainder() {
                m = if x > m { x } else { m };
            }
        }
        Some(live) => {
            let live = &live[..v.len()];
            let mut it = v.chunks_exact(LANES);
            let mut il = live.chunks_exact(LANES);
            for (ch, cl) in (&mut it).zip(&mut il) {
                for l in 0..LANES {
                    let k = 0u64.wrapping_sub(u64::from(cl[l]));
                    let x = f64::from_bits((ch[l].to_bits() & k) | (fb & !k));
                    acc[l] = if x > acc[l] { x } else { acc[l] };
                }
            }
            for (&x, &l) in it.remainder().iter().zip(il.remainder()) {
                if l && x > m {
                    m = x;
                }
            }
        }
    }
    acc.iter().fold(m, |a, &x| if x > a { x } else { a })
}
