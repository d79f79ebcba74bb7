//! Small dense row-major matrix helpers: validating model input and the Cholesky
//! kernels the samplers run.
//!
//! The model crate describes problems; it does not do the moment algebra (that is
//! `cito-moments`, through faer). These helpers exist so that a scenario can be
//! checked (symmetry, positive definiteness) and the diffusion factor `L` with
//! `L Lᵀ = Q` computed once, without pulling a linear-algebra crate into the model.
//! [`cholesky_in_place`] is also the one Cholesky kernel of the workspace: the
//! closed-loop sampler's per-path Riccati update runs it on its scratch matrices, and
//! [`cholesky_lower`] is built on it (same arithmetic, so the same bits).
//!
//! # Cholesky
//!
//! For a symmetric `a` (only its lower triangle is read) the factor `L` is computed
//! column by column, `j = 0, 1, …`:
//!
//! ```text
//! d_j  = a_jj − Σ_{k<j} L_jk²          (k ascending)
//! L_jj = √d_j
//! L_ij = (a_ij − Σ_{k<j} L_ik L_jk) / L_jj,   i > j   (k ascending)
//! ```
//!
//! Each entry is the same sequence of IEEE operations whether the entries are
//! computed row by row or column by column, so every ordering gives the same bits.
//! The pivot `d_j` is the variance of coordinate `j` given coordinates `0..j`.
//! [`cholesky_in_place`] and [`cholesky_lower`] refuse a matrix whose pivot is `≤ 0`
//! or not finite; [`cholesky_lower_checked`] refuses pivots `≤ rel_tol · max_i a_ii`,
//! which is what validating user input needs: rounding makes a singular (or slightly
//! indefinite) matrix produce tiny positive pivots of order `m ε max_i a_ii` as often
//! as non-positive ones.

/// The relative pivot tolerance with which every matrix that must be positive
/// definite is validated (the scenario's `state.cov`, `diffusion.q`,
/// `potential.sigma_nu`, `control.r` and `B R⁻¹ Bᵀ`, and the validating constructors'
/// `cov0`, `q` and `w`): [`cholesky_lower_checked`] with `rel_tol = PIVOT_REL_TOL`
/// refuses a matrix with a pivot `≤ 10⁻¹² · max_i a_ii`.
///
/// A pivot is the variance of one coordinate given the earlier ones, so this refuses
/// matrices with a direction of less than `10⁻¹²` of the largest variance: singular
/// matrices, whose pivots are rounding noise of order `m ε max_i a_ii` (`ε = 2⁻⁵²`;
/// below `10⁻¹²` for `m` up to about 4500), and matrices so ill-conditioned that
/// their inverse (the weight `Σ_ν⁻¹`, the Riccati gains) keeps fewer than four
/// significant digits. The singular `Q = [[0.01, 0.02], [0.02, 0.04]]` (pivot `7e-18`)
/// is refused; `diag(1, 1e-10)` is accepted.
pub const PIVOT_REL_TOL: f64 = 1e-12;

/// A pivot refused by [`cholesky_lower_checked`].
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error(
    "not positive definite: Cholesky pivot {index} is {pivot:e}, at most the threshold {threshold:e}"
)]
pub struct NonPositivePivot {
    /// The index `j` of the refused pivot.
    pub index: usize,
    /// The pivot `d_j = a_jj − Σ_{k<j} L_jk²` (`L_jj²`); NaN or infinite when the
    /// input holds such values.
    pub pivot: f64,
    /// The smallest pivot refused: `rel_tol · max_i a_ii` (0 for the plain check).
    pub threshold: f64,
}

/// The column-by-column factorisation shared by the Cholesky functions: refuses the
/// first pivot that is NaN, infinite or `≤ min_pivot`.
#[inline(always)]
fn factor_in_place(a: &mut [f64], n: usize, min_pivot: f64) -> Result<(), (usize, f64)> {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if d.is_nan() || d <= min_pivot || d.is_infinite() {
            return Err((j, d));
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in (j + 1)..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
        for i in 0..j {
            a[i * n + j] = 0.0;
        }
    }
    Ok(())
}

/// In-place lower Cholesky factor of the symmetric `n × n` row-major matrix held in
/// `a[..n * n]` (its lower triangle is read; on success it holds `L` and the strict
/// upper triangle is set to 0). Returns `false` if `a` is not positive definite (a
/// pivot `≤ 0` or not finite); `a` is then partly overwritten.
///
/// No allocation; with `n` a constant after inlining every loop has a constant trip
/// count. The arithmetic is the [module documentation](self)'s, identical to
/// [`cholesky_lower`]'s.
///
/// # Panics
/// If `a.len() < n * n`.
#[inline(always)]
pub fn cholesky_in_place(a: &mut [f64], n: usize) -> bool {
    factor_in_place(a, n, 0.0).is_ok()
}

/// Cholesky factor of the symmetric `m × m` row-major matrix `a`: the lower
/// triangular `L` (row-major) with `L Lᵀ = a`, or `None` when `a` is not positive
/// definite (a pivot ≤ 0 or non-finite). [`cholesky_in_place`] on a copy.
///
/// For validating user matrices prefer [`cholesky_lower_checked`], which also refuses
/// pivots that are positive only through rounding.
///
/// # Panics
/// If `a.len() != m * m`.
pub fn cholesky_lower(a: &[f64], m: usize) -> Option<Vec<f64>> {
    assert_eq!(a.len(), m * m, "cholesky_lower: matrix of wrong size");
    let mut l = a.to_vec();
    cholesky_in_place(&mut l, m).then_some(l)
}

/// [`cholesky_lower`] with a relative pivot tolerance: refuses `a` unless every pivot
/// `d_j = L_jj²` is finite and `> rel_tol · max_i a_ii` (the maximum over the finite
/// diagonal entries, at least 0). `rel_tol = 0` is exactly [`cholesky_lower`]'s check.
///
/// A pivot is the variance of a coordinate given the earlier ones, so this refuses
/// matrices in which some direction holds less than a fraction `rel_tol` of the
/// largest variance. The factorisation's rounding error in a pivot is of order
/// `m ε max_i a_ii` (`ε = 2^-52`), so tolerances below that cannot tell a singular
/// matrix from a definite one; `rel_tol = 1e-12` refuses only matrices that are
/// singular to working accuracy for `m` up to a few thousand. On success the factor
/// is bit-identical to [`cholesky_lower`]'s.
///
/// # Errors
/// The first refused pivot, as [`NonPositivePivot`].
///
/// # Panics
/// If `a.len() != m * m`, or `rel_tol` is negative or not finite.
pub fn cholesky_lower_checked(
    a: &[f64],
    m: usize,
    rel_tol: f64,
) -> Result<Vec<f64>, NonPositivePivot> {
    assert_eq!(
        a.len(),
        m * m,
        "cholesky_lower_checked: matrix of wrong size"
    );
    assert!(
        rel_tol >= 0.0 && rel_tol.is_finite(),
        "cholesky_lower_checked: rel_tol must be finite and >= 0, got {rel_tol}"
    );
    let max_diag = (0..m)
        .map(|i| a[i * m + i])
        .filter(|d| d.is_finite())
        .fold(0.0f64, f64::max);
    let threshold = rel_tol * max_diag;
    let mut l = a.to_vec();
    match factor_in_place(&mut l, m, threshold) {
        Ok(()) => Ok(l),
        Err((index, pivot)) => Err(NonPositivePivot {
            index,
            pivot,
            threshold,
        }),
    }
}

/// Largest `|a_ij − a_ji|` relative to the largest `|a_ij|` (0 for a symmetric matrix).
pub fn asymmetry(a: &[f64], m: usize) -> f64 {
    let scale = a
        .iter()
        .fold(0.0f64, |s, v| s.max(v.abs()))
        .max(f64::MIN_POSITIVE);
    let mut worst = 0.0f64;
    for i in 0..m {
        for j in 0..i {
            worst = worst.max((a[i * m + j] - a[j * m + i]).abs());
        }
    }
    worst / scale
}

/// Inverse of a symmetric positive-definite matrix from its lower Cholesky factor.
pub fn spd_inverse_from_cholesky(l: &[f64], m: usize) -> Vec<f64> {
    // Invert L (lower triangular), then A⁻¹ = L⁻ᵀ L⁻¹.
    let mut li = vec![0.0; m * m];
    for j in 0..m {
        li[j * m + j] = 1.0 / l[j * m + j];
        for i in (j + 1)..m {
            let mut s = 0.0;
            for k in j..i {
                s -= l[i * m + k] * li[k * m + j];
            }
            li[i * m + j] = s / l[i * m + i];
        }
    }
    let mut inv = vec![0.0; m * m];
    for i in 0..m {
        for j in 0..=i {
            let mut s = 0.0;
            for k in i..m {
                s += li[k * m + i] * li[k * m + j];
            }
            inv[i * m + j] = s;
            inv[j * m + i] = s;
        }
    }
    inv
}

/// `x += s · L e` for every path of a structure-of-arrays block: `L` lower triangular
/// `m × m` row-major, `e` and `x` coordinate-major (`x[c * n + i]`). Each nonzero
/// `s·L_cj` is one pass over the block (it vectorises). The one home of this product:
/// the default [`crate::Drift::euler_block`], the samplers' starting draws and the
/// closed-loop draw (`n = 1`) all use it.
pub fn add_lower_times(x: &mut [f64], l: &[f64], s: f64, e: &[f64], m: usize, n: usize) {
    for c in 0..m {
        let xc = &mut x[c * n..(c + 1) * n];
        for j in 0..=c {
            let a = l[c * m + j] * s;
            if a != 0.0 {
                for (x, e) in xc.iter_mut().zip(&e[j * n..(j + 1) * n]) {
                    *x += a * e;
                }
            }
        }
    }
}

/// `x += s · (L e)` for one vector, the sum `Σ_j L_ij e_j` taken before the scaling:
/// the rounding `cito observe` has always had, kept so the shipped observation series
/// stay reproducible to the bit (the block form above scales `L` first).
pub fn add_scaled_lower_product(l: &[f64], e: &[f64], s: f64, x: &mut [f64]) {
    let m = e.len();
    for i in 0..m {
        let v: f64 = (0..=i).map(|j| l[i * m + j] * e[j]).sum();
        x[i] += s * v;
    }
}

/// The `m × m` identity, row-major.
pub fn identity(m: usize) -> Vec<f64> {
    let mut a = vec![0.0; m * m];
    for i in 0..m {
        a[i * m + i] = 1.0;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_reconstructs_and_rejects_indefinite() {
        let a = [4.0, 2.0, 0.4, 2.0, 3.0, 0.5, 0.4, 0.5, 2.0];
        let l = cholesky_lower(&a, 3).unwrap();
        for i in 0..3 {
            for j in 0..3 {
                let s: f64 = (0..3).map(|k| l[i * 3 + k] * l[j * 3 + k]).sum();
                assert!((s - a[i * 3 + j]).abs() < 1e-14);
            }
        }
        let inv = spd_inverse_from_cholesky(&l, 3);
        for i in 0..3 {
            for j in 0..3 {
                let s: f64 = (0..3).map(|k| a[i * 3 + k] * inv[k * 3 + j]).sum();
                assert!((s - if i == j { 1.0 } else { 0.0 }).abs() < 1e-14);
            }
        }
        assert!(cholesky_lower(&[1.0, 2.0, 2.0, 1.0], 2).is_none());
        assert!(cholesky_lower(&[0.0], 1).is_none());
        assert!(cholesky_lower(&[f64::NAN], 1).is_none());
        assert!(asymmetry(&[1.0, 0.5, 0.4, 1.0], 2) > 0.09);
        assert_eq!(asymmetry(&a, 3), 0.0);
    }

    /// The former row-by-row `cholesky_lower`, verbatim.
    fn old_cholesky_lower(a: &[f64], m: usize) -> Option<Vec<f64>> {
        let mut l = vec![0.0; m * m];
        for i in 0..m {
            for j in 0..=i {
                let mut s = a[i * m + j];
                for k in 0..j {
                    s -= l[i * m + k] * l[j * m + k];
                }
                if i == j {
                    if s.is_nan() || s <= 0.0 || s.is_infinite() {
                        return None;
                    }
                    l[i * m + i] = s.sqrt();
                } else {
                    l[i * m + j] = s / l[j * m + j];
                }
            }
        }
        Some(l)
    }

    /// `cito-samplers`' former `kernels::cholesky_in_place`, verbatim.
    fn old_kernels_cholesky_in_place(a: &mut [f64], n: usize) -> bool {
        for j in 0..n {
            let mut d = a[j * n + j];
            for k in 0..j {
                d -= a[j * n + k] * a[j * n + k];
            }
            if d.is_nan() || d <= 0.0 || d.is_infinite() {
                return false;
            }
            let d = d.sqrt();
            a[j * n + j] = d;
            for i in (j + 1)..n {
                let mut s = a[i * n + j];
                for k in 0..j {
                    s -= a[i * n + k] * a[j * n + k];
                }
                a[i * n + j] = s / d;
            }
            for i in 0..j {
                a[i * n + j] = 0.0;
            }
        }
        true
    }

    /// A random symmetric matrix `B Bᵀ + shift I` (entries of `B` uniform in
    /// [-1, 1), from a fixed LCG), with the upper triangle filled with garbage when
    /// `garbage` (the factorisations read only the lower triangle).
    fn random_matrix(state: &mut u64, m: usize, shift: f64, garbage: bool) -> Vec<f64> {
        let mut next = || {
            *state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((*state >> 11) as f64) * 2f64.powi(-52) - 1.0
        };
        let b: Vec<f64> = (0..m * m).map(|_| next()).collect();
        let mut a = vec![0.0; m * m];
        for i in 0..m {
            for j in 0..=i {
                let s: f64 = (0..m).map(|k| b[i * m + k] * b[j * m + k]).sum();
                a[i * m + j] = s + if i == j { shift } else { 0.0 };
                a[j * m + i] = if garbage { next() * 1e3 } else { a[i * m + j] };
            }
        }
        a
    }

    /// The one in-place kernel gives the bits of both former implementations, on
    /// definite, singular and indefinite matrices alike.
    #[test]
    fn in_place_matches_former_implementations_bit_for_bit() {
        let mut st = 0x00C1_7000_0000_0001u64;
        let mut seen = [0usize; 2];
        for trial in 0..3000 {
            let m = 1 + trial % 9;
            // Shifts from clearly definite to indefinite.
            let shift = [1.0, 1e-3, 0.0, -1e-3, -0.5][trial % 5];
            let a = random_matrix(&mut st, m, shift, trial % 2 == 0);
            let mut l = a.clone();
            let ok = cholesky_in_place(&mut l, m);
            let mut l_old = a.clone();
            let ok_old = old_kernels_cholesky_in_place(&mut l_old, m);
            assert_eq!(ok, ok_old, "trial {trial}");
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&l), bits(&l_old), "trial {trial}");
            let new = cholesky_lower(&a, m);
            let old = old_cholesky_lower(&a, m);
            assert_eq!(new.is_some(), ok, "trial {trial}");
            assert_eq!(
                new.as_deref().map(bits),
                old.as_deref().map(bits),
                "trial {trial}"
            );
            if let Some(l0) = &new {
                assert_eq!(bits(l0), bits(&l), "trial {trial}");
                // Checked with rel_tol = 0 is the plain check; small tolerances
                // return the same factor.
                let c = cholesky_lower_checked(&a, m, 0.0).unwrap();
                assert_eq!(bits(&c), bits(l0));
            } else {
                let e = cholesky_lower_checked(&a, m, 0.0).unwrap_err();
                assert_eq!(e.threshold, 0.0);
                assert!(e.pivot.is_nan() || e.pivot <= 0.0 || e.pivot.is_infinite());
            }
            seen[usize::from(ok)] += 1;
        }
        // Both outcomes were exercised.
        assert!(seen[0] > 300 && seen[1] > 300, "{seen:?}");
    }

    /// The relative tolerance refuses pivots that are positive but negligible, which
    /// the plain `pivot > 0` check accepts (`diag(1, 1e-13)`), and singular matrices.
    #[test]
    fn checked_refuses_pivots_below_the_relative_tolerance() {
        // Rank one, v vᵀ with v = (1, 1/3, 1/7): the last two pivots are rounding-level.
        let v = [1.0, 1.0 / 3.0, 1.0 / 7.0];
        let a: Vec<f64> = (0..9).map(|k| v[k / 3] * v[k % 3]).collect();
        let plain = cholesky_lower(&a, 3);
        let e = cholesky_lower_checked(&a, 3, 1e-12).unwrap_err();
        assert!(e.index == 1 || e.index == 2, "{e:?}");
        assert_eq!(e.threshold, 1e-12);
        assert!(e.pivot <= 1e-12, "{e:?}");
        eprintln!("rank-one 3×3: plain check gives {plain:?}, checked refuses {e}");

        // diag(1, 1e-10): definite and well above 1e-12 · 1.
        let a = [1.0, 0.0, 0.0, 1e-10];
        assert!(cholesky_lower_checked(&a, 2, 1e-12).is_ok());
        // diag(1, 1e-13): accepted by the plain check, refused at rel_tol = 1e-12.
        let a = [1.0, 0.0, 0.0, 1e-13];
        assert!(cholesky_lower(&a, 2).is_some());
        let e = cholesky_lower_checked(&a, 2, 1e-12).unwrap_err();
        assert_eq!((e.index, e.pivot, e.threshold), (1, 1e-13, 1e-12));
        // The threshold scales with the largest diagonal entry.
        let a = [1e6, 0.0, 0.0, 1e-7];
        assert_eq!(cholesky_lower_checked(&a, 2, 1e-12).unwrap_err().index, 1);
        assert!(cholesky_lower_checked(&a, 2, 1e-14).is_ok());
        // Non-finite input is refused whatever the tolerance.
        assert!(cholesky_lower_checked(&[f64::NAN], 1, 1e-12).is_err());
        assert!(cholesky_lower_checked(&[f64::INFINITY], 1, 0.0).is_err());
        assert_eq!(cholesky_lower_checked(&[], 0, 1e-12), Ok(vec![]));
    }
}
