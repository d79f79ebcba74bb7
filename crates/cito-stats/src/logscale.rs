//! Log-scale weight helpers: the branch-free `eˣ` of non-positive arguments that turns
//! log-weights into linear weights relative to their maximum, and the power-of-two
//! rescaling of linear weights whose largest entry is very large or very small.
//!
//! # `exp_nonpos`: one implementation, two polynomial degrees
//!
//! Both variants compute `eˣ` for `x ≤ 0` the same way, with no libm call (so the bits
//! are the same on every platform) and no branch (so a loop over a slice vectorises):
//!
//! 1. Cody–Waite reduction `x = k ln 2 + r`, `|r| ≤ ½ ln 2`, `k = round(x log₂ e)`,
//!    with fdlibm's two-part `ln 2` (`k · LN2_HI` is exact);
//! 2. the Taylor polynomial of `eʳ` in Horner form, from the highest coefficient down;
//! 3. the scale `2ᵏ` applied as two normal powers of two `2^⌊k/2⌋ · 2^(k−⌊k/2⌋)`, so
//!    the subnormal range comes out right.
//!
//! NaN, `−∞` and `x < −745.2` give `+0`; `x > 0` is clamped to `0`.
//!
//! | function | degree | tested error vs libm | used by |
//! | --- | --- | --- | --- |
//! | [`exp_nonpos`] | 13 (truncation `< r¹⁴/14! ≈ 4e-18`) | ≤ 3 ulp (measured 1.0) | [`WeightedMoments`](crate::WeightedMoments) log-weight blocks ([`BlockWeights::Log`](crate::BlockWeights::Log), `push_block_log_weights`) |
//! | [`exp_nonpos_deg12`] | 12 (truncation `< r¹³/13! ≈ 1.7e-16`) | ≤ 4 ulp (measured 2.1) | `cito-samplers`' weighted sampler: the per-particle linear weights `exp(lw − max lw)` |
//!
//! Why two: their results differ in the last bit for some inputs, and each one's
//! results are pinned by the bytes of the program's output (the weighted sampler's
//! resampling draws and the accumulated moments). Merging them into one degree would
//! change those bytes; a future change of output format may pick one.

use std::f64::consts::LN_2;

/// Linear weights whose block maximum lies in `[SAFE_LO, SAFE_HI]` are used unscaled.
const SAFE_LO: f64 = 4.909_093_465_297_727e-91; // 2^-300
const SAFE_HI: f64 = 2.037_035_976_334_486e90; // 2^300

/// Power-of-two scale (and its log) that brings a block's largest linear weight into a
/// safe range; `(1, 0)` for the common case.
#[inline]
pub(crate) fn linear_scale(wmax: f64) -> (f64, f64) {
    assert!(wmax.is_finite(), "weights must be finite (got max {wmax})");
    if (SAFE_LO..=SAFE_HI).contains(&wmax) {
        (1.0, 0.0)
    } else {
        let e = (wmax.log2().floor() as i32).clamp(-1000, 1023);
        (2f64.powi(-e), f64::from(e) * LN_2)
    }
}

/// The Taylor coefficients `1/j!` of `eʳ`, `j = 13` down to `0` (each correctly
/// rounded). The degree-12 variant uses the last 13.
const INV_FACTORIALS: [f64; 14] = [
    1.605_904_383_682_161_3e-10,
    2.087_675_698_786_81e-9,
    2.505_210_838_544_172e-8,
    2.755_731_922_398_589e-7,
    2.755_731_922_398_589_3e-6,
    2.480_158_730_158_73e-5,
    0.000_198_412_698_412_698_4,
    0.001_388_888_888_888_889,
    0.008_333_333_333_333_333,
    0.041_666_666_666_666_664,
    0.166_666_666_666_666_66,
    0.5,
    1.0,
    1.0,
];

/// `1/j!`, `j = 12` down to `0`.
const INV_FACTORIALS_12: [f64; 13] = {
    let mut a = [0.0; 13];
    let mut i = 0;
    while i < 13 {
        a[i] = INV_FACTORIALS[i + 1];
        i += 1;
    }
    a
};

/// The shared body of the `exp_nonpos` variants: `coeffs` are the Taylor coefficients
/// from the highest degree down to `1/0! = 1`.
#[inline(always)]
fn exp_nonpos_taylor<const N: usize>(x: f64, coeffs: &[f64; N]) -> f64 {
    // fdlibm's split of ln 2: LN2_HI has 32 significant bits, so k · LN2_HI is exact.
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    // 1.5 · 2⁵²: adding it puts a small integer-valued float into the low mantissa bits.
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    let live = x >= -745.2; // false for NaN and -inf
    // Not `clamp`: that returns NaN for NaN, while `max` maps NaN to -746.
    #[allow(clippy::manual_clamp)]
    let x = x.max(-746.0).min(0.0);
    let kf = (x * std::f64::consts::LOG2_E).round_ties_even();
    let r = (x - kf * LN2_HI) - kf * LN2_LO;
    let mut p = coeffs[0];
    for c in &coeffs[1..] {
        p = p * r + c;
    }
    // k = kf as an integer (|kf| < 2^51), via the magic-number trick.
    let k = ((kf + MAGIC).to_bits() as i64).wrapping_sub(MAGIC.to_bits() as i64);
    let k1 = k >> 1;
    let k2 = k.wrapping_sub(k1);
    let s1 = f64::from_bits((k1.wrapping_add(1023) as u64) << 52);
    let s2 = f64::from_bits((k2.wrapping_add(1023) as u64) << 52);
    let v = (p * s1) * s2;
    f64::from_bits(v.to_bits() & 0u64.wrapping_sub(u64::from(live)))
}

/// `eˣ` for `x ≤ 0` with the degree-13 Taylor polynomial (see the
/// [module documentation](self)): relative error ≤ 3 ulp against libm's `exp`
/// (tested), `+0` for NaN, `−∞` and `x < −745.2`, the same bits on every platform.
///
/// Used by [`WeightedMoments`](crate::WeightedMoments) to exponentiate log-weights
/// relative to their block maximum. For the variant the weighted sampler uses, see
/// [`exp_nonpos_deg12`].
#[inline(always)]
pub fn exp_nonpos(x: f64) -> f64 {
    exp_nonpos_taylor(x, &INV_FACTORIALS)
}

/// `eˣ` for `x ≤ 0` with the degree-12 Taylor polynomial (see the
/// [module documentation](self)): one multiply-add fewer than [`exp_nonpos`], relative
/// error ≤ 4 ulp against libm's `exp` (tested), `+0` for NaN, `−∞` and `x < −745.2`,
/// the same bits on every platform.
///
/// Used by `cito-samplers`' weighted sampler for the per-particle linear weights
/// `exp(lw − max lw)`; its results (which differ from [`exp_nonpos`]'s in the last bit
/// for some inputs) are pinned by the sampler's output bytes.
#[inline(always)]
pub fn exp_nonpos_deg12(x: f64) -> f64 {
    exp_nonpos_taylor(x, &INV_FACTORIALS_12)
}

#[cfg(test)]
mod tests {
    use super::{INV_FACTORIALS, exp_nonpos, exp_nonpos_deg12};

    /// Verbatim copy of the degree-13 `exp_nonpos` that lived in `moments.rs`.
    fn old_moments_exp(x: f64) -> f64 {
        const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
        const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
        const MAGIC: f64 = 6_755_399_441_055_744.0;
        const C: [f64; 14] = [
            1.0,
            1.0,
            0.5,
            0.166_666_666_666_666_66,
            0.041_666_666_666_666_664,
            0.008_333_333_333_333_333,
            0.001_388_888_888_888_889,
            0.000_198_412_698_412_698_4,
            2.480_158_730_158_73e-5,
            2.755_731_922_398_589_3e-6,
            2.755_731_922_398_589e-7,
            2.505_210_838_544_172e-8,
            2.087_675_698_786_81e-9,
            1.605_904_383_682_161_3e-10,
        ];
        let live = x >= -745.2;
        #[allow(clippy::manual_clamp)]
        let x = x.max(-746.0).min(0.0);
        let kf = (x * std::f64::consts::LOG2_E).round_ties_even();
        let r = (x - kf * LN2_HI) - kf * LN2_LO;
        let mut p = C[13];
        for c in C[..13].iter().rev() {
            p = p * r + c;
        }
        let k = ((kf + MAGIC).to_bits() as i64).wrapping_sub(MAGIC.to_bits() as i64);
        let k1 = k >> 1;
        let k2 = k.wrapping_sub(k1);
        let s1 = f64::from_bits((k1.wrapping_add(1023) as u64) << 52);
        let s2 = f64::from_bits((k2.wrapping_add(1023) as u64) << 52);
        let v = (p * s1) * s2;
        f64::from_bits(v.to_bits() & 0u64.wrapping_sub(u64::from(live)))
    }

    /// Verbatim copy of the degree-12 `exp_nonpos` of `cito-samplers/src/kernels.rs`.
    fn old_samplers_exp(x: f64) -> f64 {
        const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
        const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
        const SHIFTER: f64 = 6_755_399_441_055_744.0;
        const P: [f64; 13] = [
            2.087_675_698_786_81e-9,
            2.505_210_838_544_172e-8,
            2.755_731_922_398_589e-7,
            2.755_731_922_398_589_3e-6,
            2.480_158_730_158_73e-5,
            1.984_126_984_126_984e-4,
            1.388_888_888_888_889e-3,
            8.333_333_333_333_333e-3,
            4.166_666_666_666_666_4e-2,
            1.666_666_666_666_666_6e-1,
            0.5,
            1.0,
            1.0,
        ];
        let keep = x >= -745.2;
        #[allow(clippy::manual_clamp)]
        let x = x.max(-746.0).min(0.0);
        let kf = (x * std::f64::consts::LOG2_E).round_ties_even();
        let r = (x - kf * LN2_HI) - kf * LN2_LO;
        let mut p = P[0];
        for c in &P[1..] {
            p = p * r + c;
        }
        let k = ((kf + SHIFTER).to_bits() as i64).wrapping_sub(SHIFTER.to_bits() as i64);
        let k1 = k >> 1;
        let k2 = k - k1;
        let s1 = f64::from_bits(((k1 + 1023) as u64) << 52);
        let s2 = f64::from_bits(((k2 + 1023) as u64) << 52);
        let v = (p * s1) * s2;
        if keep { v } else { 0.0 }
    }

    /// Inputs: a dense grid over the whole range, the special values, every
    /// reduction boundary `(k ± ½) ln 2` and its neighbours, and random bit patterns.
    fn inputs() -> Vec<f64> {
        let mut xs = vec![
            0.0,
            -0.0,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NAN,
            -f64::NAN,
            1.0,
            f64::MAX,
            -f64::MAX,
            -745.2,
            -745.2f64.next_up(),
            -745.2f64.next_down(),
            -746.0,
            -1e300,
            -f64::MIN_POSITIVE,
            -5e-324,
        ];
        let n = 1_000_000;
        for i in 0..=n {
            xs.push(-750.0 * (i as f64 / n as f64).powi(2));
        }
        for k in 0..1080 {
            let b = -(k as f64 + 0.5) * std::f64::consts::LN_2;
            xs.extend([b, b.next_up(), b.next_down()]);
        }
        let mut z = 0x1234_5678_9abc_def0u64;
        for _ in 0..200_000 {
            z = z.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            // Negative doubles with exponents up to 2^10.
            let bits = (1u64 << 63) | ((z >> 12) % (0x409u64 << 52));
            xs.push(f64::from_bits(bits));
        }
        xs
    }

    /// The shared implementation reproduces both former copies bit for bit.
    #[test]
    fn variants_equal_the_former_copies_bit_for_bit() {
        for x in inputs() {
            assert_eq!(
                exp_nonpos(x).to_bits(),
                old_moments_exp(x).to_bits(),
                "deg 13 at {x:e}"
            );
            assert_eq!(
                exp_nonpos_deg12(x).to_bits(),
                old_samplers_exp(x).to_bits(),
                "deg 12 at {x:e}"
            );
        }
    }

    /// The two degrees really differ somewhere (so both must be kept), and the
    /// coefficient table holds the correctly rounded `1/j!`.
    #[test]
    fn degrees_differ_and_coefficients_are_inverse_factorials() {
        let differ = inputs()
            .into_iter()
            .filter(|&x| exp_nonpos(x).to_bits() != exp_nonpos_deg12(x).to_bits())
            .count();
        eprintln!("degree 12 and 13 differ on {differ} inputs");
        assert!(differ > 0);
        let mut f = 1.0f64;
        for j in 0..=13usize {
            if j > 0 {
                f *= j as f64; // exact: 13! < 2^53
            }
            assert_eq!(INV_FACTORIALS[13 - j], 1.0 / f, "1/{j}!");
        }
    }

    /// Both variants agree with libm's `exp` to a few ulp over their whole range.
    #[test]
    fn exp_nonpos_accuracy() {
        for (name, f, tol) in [
            ("deg13", exp_nonpos as fn(f64) -> f64, 3.0),
            ("deg12", exp_nonpos_deg12, 4.0),
        ] {
            assert_eq!(f(0.0), 1.0);
            assert_eq!(f(-0.0), 1.0);
            assert_eq!(f(f64::NEG_INFINITY), 0.0);
            assert_eq!(f(f64::NAN), 0.0);
            assert_eq!(f(-746.0), 0.0);
            assert_eq!(f(-1e300), 0.0);
            let mut worst = 0.0f64;
            let n = 2_000_000;
            for i in 0..=n {
                let x = -708.0 * (i as f64 / n as f64).powi(2);
                let (a, b) = (f(x), x.exp());
                worst = worst.max(((a - b) / b).abs() / f64::EPSILON);
            }
            eprintln!("{name} worst relative error: {worst:.3} ulp");
            assert!(worst <= tol, "{name}: worst error {worst} ulp");
            // Subnormal range: absolute error within a few subnormal ulps.
            for i in 0..=10_000 {
                let x = -708.0 - 37.0 * (i as f64 / 10_000.0);
                let (a, b) = (f(x), x.exp());
                assert!(
                    (a - b).abs() <= tol * 4.9e-324 + tol * f64::EPSILON * b,
                    "{name} at {x}"
                );
            }
        }
    }
}
