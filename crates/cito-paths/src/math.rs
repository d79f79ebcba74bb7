//! Branch-free elementary functions for the Box–Muller transform.
//!
//! Everything here is straight-line IEEE-754 binary64 arithmetic (`+ - * / sqrt`
//! and the fused multiply-add `a.mul_add(b, c)`, each correctly rounded), integer bit
//! manipulation and (for `sincos`) one look-up in a constant table, with no
//! branches. Such code
//! * gives the same bits on every IEEE-754 machine and for every instruction
//!   selection (scalar SSE2, AVX2, AVX-512, NEON, ...): Rust never contracts
//!   `a * b + c` into an FMA on its own, and an explicit `mul_add` is the one
//!   correctly rounded `a b + c` everywhere (an FMA instruction with x86-64-v3 or
//!   aarch64, libm's exact `fma` on a CPU without one — the same bits, only slower),
//!   and
//! * auto-vectorises when called element by element in a counted loop.
//!
//! The polynomials of [`ln_finish`] and [`sincos_finish`] use `mul_add` (since
//! 2026-12-24: 1.8 instructions fewer per pair of normals, and at most the old error
//! bounds); the table-free reference [`sincos_2pi_poly`] keeps plain `*` and `+`.
//!
//! `ln` uses fdlibm's `e_log.c` minimax polynomial; `sincos(2πu)` reduces `u`
//! exactly to the nearest 1/1024 turn (a `const`-evaluated, correctly rounded
//! table) plus a remainder of at most π/1024 rad, handled by short Taylor
//! polynomials. The fdlibm-kernel variant [`sincos_2pi_poly`] (quadrant reduction,
//! no table) is kept as a table-free reference; it is slower in the block generator
//! (~1.75 vs ~1.5 ns per normal).
//!
//! Functions come in `*_reduce` / `*_finish` halves so the block generator can run
//! them as separate passes (shorter dependency chains per loop iteration); the
//! composed functions are bit-identical to running the halves.

use std::f64::consts::FRAC_PI_2;

use crate::table::{SINCOS_TABLE, TABLE_BITS, TABLE_LEN};

/// 2^52 as `f64`, for the exact integer <-> float bit trick.
const TWO52: f64 = 4_503_599_627_370_496.0;
/// Bits of 2^52: `from_bits(TWO52_BITS | j) == 2^52 + j` exactly for `j < 2^52`.
const TWO52_BITS: u64 = 0x4330_0000_0000_0000;
/// Bits of 1.0.
const ONE_BITS: u64 = 0x3FF0_0000_0000_0000;
/// Bits of 2^-53.
const TWO_M53_BITS: u64 = 0x3CA0_0000_0000_0000;
/// Bits of 1 − 2^-53 (the largest `f64` below 1).
const ONE_M53_BITS: u64 = 0x3FEF_FFFF_FFFF_FFFF;

/// The 53-bit uniform on (0, 1]: `((a >> 11) + 1) * 2^-53`, computed exactly.
///
/// Built from bit patterns rather than an integer-to-float conversion, because
/// x86-64-v3 has no vector `u64 -> f64` instruction.
#[inline(always)]
pub fn unit_open0(a: u64) -> f64 {
    // With j = a >> 11: v = 1 + (j >> 1) 2^-52, exact.
    let v = f64::from_bits(ONE_BITS | (a >> 12));
    // c = 1 − ((j & 1) + 1) 2^-53: 1 − 2^-53 or 1 − 2^-52 (`(a << 52) >> 63` is j & 1).
    let c = f64::from_bits(ONE_M53_BITS - ((a << 52) >> 63));
    // v − c = (j + 1) 2^-53 <= 1, a multiple of 2^-53 and hence representable: the
    // correctly rounded difference is exact. (Two operations and two constants fewer
    // than `((j >> 1) 2^-52) + ((j & 1) + 1) 2^-53`, the same value.)
    v - c
}

/// The 53-bit uniform on [0, 1): `(b >> 11) * 2^-53`, computed exactly.
#[inline(always)]
pub fn unit_closed0(b: u64) -> f64 {
    let hi = f64::from_bits(ONE_BITS | (b >> 12)) - 1.0;
    let mask = 0u64.wrapping_sub((b >> 11) & 1);
    hi + f64::from_bits(mask & TWO_M53_BITS)
}

const LN2_HI: f64 = f64::from_bits(0x3FE62E42_FEE00000); // 6.93147180369123816490e-01
const LN2_LO: f64 = f64::from_bits(0x3DEA39EF_35793C76); // 1.90821492927058770002e-10
const LG1: f64 = f64::from_bits(0x3FE55555_55555593); // 6.666666666666735130e-01
const LG2: f64 = f64::from_bits(0x3FD99999_9997FA04); // 3.999999999940941908e-01
const LG3: f64 = f64::from_bits(0x3FD24924_94229359); // 2.857142874366239149e-01
const LG4: f64 = f64::from_bits(0x3FCC71C5_1D8E78AF); // 2.222219843214978396e-01
const LG5: f64 = f64::from_bits(0x3FC74664_96CB03DE); // 1.818357216161805012e-01
const LG6: f64 = f64::from_bits(0x3FC39A09_D078C69F); // 1.531383769920937332e-01
const LG7: f64 = f64::from_bits(0x3FC2F112_DF3E5244); // 1.479819860511658591e-01

/// Natural logarithm of a positive, normal, finite `x` (no special-case handling).
///
/// Reduction `x = 2^k * m` with `m` in [sqrt(2)/2, sqrt(2)) by pure bit arithmetic
/// (exact), then `ln m = 2 atanh(s)`, `s = (m - 1) / (m + 1)`, with fdlibm's degree-14
/// minimax polynomial (evaluated in Estrin form for a short dependency chain).
/// Measured error < 0.9 ulp (see the crate's tests); `ln(1) = +0` exactly. Zero,
/// negative, subnormal, infinite or NaN inputs give meaningless results.
#[inline(always)]
pub fn ln(x: f64) -> f64 {
    let (k, f, s) = ln_reduce(x);
    ln_finish(k, f, s)
}

/// First half of [`ln`]: `x = 2^k (1 + f)` with `1 + f` in [sqrt(2)/2, sqrt(2)), and
/// `s = f / (2 + f)`. Returns `(k, f, s)`; `k` and `f` are exact.
///
/// [`ln`] is split in two so that block code can run the halves as separate passes:
/// shorter dependency chains per loop iteration keep more iterations in flight.
#[inline(always)]
pub fn ln_reduce(x: f64) -> (f64, f64, f64) {
    // Shift the exponent boundary from 1.0 down to sqrt(2)/2 (high word 0x3fe6a09e).
    let bits = x.to_bits().wrapping_add((0x3FF0_0000 - 0x3FE6_A09E) << 32);
    // k = biased exponent - 1023, as an exact float without an int -> float convert.
    let k = f64::from_bits(TWO52_BITS | (bits >> 52)) - (TWO52 + 1023.0);
    let m = f64::from_bits((bits & 0x000F_FFFF_FFFF_FFFF) + (0x3FE6_A09E_u64 << 32));
    let f = m - 1.0;
    (k, f, f / (2.0 + f))
}

/// Second half of [`ln`]: `k ln 2 + ln(1 + f)` from `(k, f, s)` of [`ln_reduce`].
#[inline(always)]
pub fn ln_finish(k: f64, f: f64, s: f64) -> f64 {
    let hfsq = 0.5 * f * f;
    let z = s * s;
    let z2 = z * z;
    let z4 = z2 * z2;
    // R(z) = LG1 z + LG2 z^2 + ... + LG7 z^7, Estrin scheme.
    let p12 = z.mul_add(LG2, LG1);
    let p34 = z.mul_add(LG4, LG3);
    let p567 = z2.mul_add(LG7, z.mul_add(LG6, LG5));
    let r = z * z4.mul_add(p567, z2.mul_add(p34, p12));
    // ln(1 + f) = f - hfsq + s (hfsq + R); the k ln2 terms and the exact parts are
    // summed off the critical path (`k LN2_HI` is exact: LN2_HI has 21 trailing zero
    // bits and |k| < 2^11).
    let small = k.mul_add(LN2_LO, -hfsq);
    let big = k.mul_add(LN2_HI, f);
    s.mul_add(hfsq + r, small) + big
}

const S1: f64 = f64::from_bits(0xBFC55555_55555549); // -1.66666666666666324348e-01
const S2: f64 = f64::from_bits(0x3F811111_1110F8A6); // 8.33333333332248946124e-03
const S3: f64 = f64::from_bits(0xBF2A01A0_19C161D5); // -1.98412698298579493134e-04
const S4: f64 = f64::from_bits(0x3EC71DE3_57B1FE7D); // 2.75573137070700676789e-06
const S5: f64 = f64::from_bits(0xBE5AE5E6_8A2B9CEB); // -2.50507602534068634195e-08
const S6: f64 = f64::from_bits(0x3DE5D93A_5ACFD57C); // 1.58969099521155010221e-10

const C1: f64 = f64::from_bits(0x3FA55555_5555554C); // 4.16666666666666019037e-02
const C2: f64 = f64::from_bits(0xBF56C16C_16C15177); // -1.38888888888741095749e-03
const C3: f64 = f64::from_bits(0x3EFA01A0_19CB1590); // 2.48015872894767294178e-05
const C4: f64 = f64::from_bits(0xBE927E4F_809C52AD); // -2.75573143513906633035e-07
const C5: f64 = f64::from_bits(0x3E21EE9E_BDB4B1C4); // 2.08757232129817482790e-09
const C6: f64 = f64::from_bits(0xBDA8FAE9_BE8838D4); // -1.13596475577881948265e-11

/// `(π/2) * 2^-51`: the rounding of this constant is that of `π/2` (power-of-two scale).
const PIO2_2M51: f64 = FRAC_PI_2 / 2_251_799_813_685_248.0;

/// Table-free `(sin 2πu, cos 2πu)` for `u = (b >> 11) * 2^-53` in [0, 1).
///
/// Same contract as [`sincos_2pi`] but different (equally reproducible) bits.
/// The reduction works on `u` itself and is exact: with `k = b >> 11` (so `4u = k 2^-51`)
/// the quadrant is `q = round(4u) mod 4` and the remainder `f = 4u - round(4u)` in
/// [-1/2, 1/2) is an exact 51-bit integer multiple of 2^-51. Only `x = f π/2` in
/// [-π/4, π/4) is rounded (once), then fdlibm's kernel polynomials give `sin x`,
/// `cos x`, and the quadrant is applied by swapping/negating bit patterns.
/// Measured error < 1.9 ulp relative to the true `sin(2πu)`, `cos(2πu)` (see tests).
#[inline(always)]
pub fn sincos_2pi_poly(b: u64) -> (f64, f64) {
    let (x, t) = sincos_poly_reduce(b);
    sincos_poly_finish(x, t)
}

/// First half of [`sincos_2pi_poly`]: the reduced argument `x = f π/2` in [-π/4, π/4) and
/// the integer `t = (b >> 11) + 2^50`, whose bits 51 and 52 are the quadrant.
#[inline(always)]
pub fn sincos_poly_reduce(b: u64) -> (f64, u64) {
    let k = b >> 11;
    let t = k + (1 << 50);
    // r = f * 2^51 + 2^50, an integer in [0, 2^51).
    let r = t & ((1 << 51) - 1);
    // f * 2^51 as an exact float, then x = f * π/2.
    let fi = f64::from_bits(TWO52_BITS | r) - (TWO52 + 1_125_899_906_842_624.0);
    (fi * PIO2_2M51, t)
}

/// Second half of [`sincos_2pi_poly`]: kernels on `x` and the quadrant from `t`.
#[inline(always)]
pub fn sincos_poly_finish(x: f64, t: u64) -> (f64, f64) {
    let q = (t >> 51) & 3;
    let z = x * x;
    let w = z * z;
    // k_sin (tail y = 0)
    let rs = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
    let sin_x = x + (z * x) * (S1 + z * rs);
    // k_cos (tail y = 0)
    let rc = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let one_m_hz = 1.0 - hz;
    let cos_x = one_m_hz + (((1.0 - one_m_hz) - hz) + z * rc);

    // Quadrant: q = 1 swaps, q in {2, 3} negates sin, q in {1, 2} negates cos.
    let swap = 0u64.wrapping_sub(q & 1);
    let sb = sin_x.to_bits();
    let cb = cos_x.to_bits();
    let sin_bits = ((sb & !swap) | (cb & swap)) ^ ((q & 2) << 62);
    let cos_bits = ((cb & !swap) | (sb & swap)) ^ (((q + 1) & 2) << 62);
    (f64::from_bits(sin_bits), f64::from_bits(cos_bits))
}

/// `2π * 2^-53`: rounds like `2π` (power-of-two scale).
const TAU_2M53: f64 = std::f64::consts::TAU / 9_007_199_254_740_992.0;
/// Remainder bits below the table index: `53 - TABLE_BITS`.
const REM_BITS: u32 = 53 - TABLE_BITS;
// Taylor coefficients for |x| <= π/1024 (truncation error < 2^-59 relative).
const T_S3: f64 = -1.0 / 6.0;
const T_S5: f64 = 1.0 / 120.0;
const T_C2: f64 = -0.5;
const T_C4: f64 = 1.0 / 24.0;

/// `(sin 2πu, cos 2πu)` for `u = (b >> 11) * 2^-53` in [0, 1).
///
/// Exact reduction on `u` itself: with `k = b >> 11` (`u = k 2^-53`), the nearest
/// table point is `i = round(1024 u) mod 1024` and the remainder `u - i/1024` is an
/// exact integer multiple of 2^-53 in [-1/2048, 1/2048); only `x = 2π (u - i/1024)`,
/// |x| <= π/1024, is rounded (once). Then `sin x`, `cos x - 1` by Taylor polynomials
/// of degree 5 / 4 (truncation < 2^-59 relative) and the angle-addition formulas with
/// the correctly rounded table entry `(sin, cos)(2π i/1024)`. Quarter turns give
/// exact `0` / `±1`. Measured error < 2.1 ulp (see the crate's tests).
#[inline(always)]
pub fn sincos_2pi(b: u64) -> (f64, f64) {
    let (x, i) = sincos_reduce(b);
    sincos_finish(x, i)
}

/// First half of [`sincos_2pi`]: `(x, j)`, the remainder angle `x` in
/// [-π/1024, π/1024) and `j = 2i`, where `i` in [0, 1024) is the table index: the
/// offset of entry `i` in the flattened table (one shift and mask less per look-up
/// than `i`, which x86's addressing cannot scale by 16).
#[inline(always)]
pub fn sincos_reduce(b: u64) -> (f64, u64) {
    let k = b >> 11;
    let t = k + (1 << (REM_BITS - 1));
    let j = (t >> (REM_BITS - 1)) & FLAT_MASK;
    // r = (u - i/1024) 2^53 + 2^(REM_BITS-1), an integer in [0, 2^REM_BITS).
    let r = t & ((1 << REM_BITS) - 1);
    let fi = f64::from_bits(TWO52_BITS | r) - (TWO52 + (1u64 << (REM_BITS - 1)) as f64);
    (fi * TAU_2M53, j)
}

/// `2 (TABLE_LEN − 1)`: the mask of an even offset into the flattened table.
const FLAT_MASK: u64 = 2 * (TABLE_LEN as u64 - 1);

/// Second half of [`sincos_2pi`]: table look-up, polynomials, angle addition (`j`:
/// the offset of [`sincos_reduce`]).
#[inline(always)]
pub fn sincos_finish(x: f64, j: u64) -> (f64, f64) {
    let table = SINCOS_TABLE.as_flattened();
    // The mask keeps `j` and `j + 1` in bounds (no check in the loop).
    let j = (j & FLAT_MASK) as usize;
    let (sa, ca) = (table[j], table[j + 1]);
    let z = x * x;
    let sx = x.mul_add(z * z.mul_add(T_S5, T_S3), x);
    let cm = z * z.mul_add(T_C4, T_C2); // cos x - 1
    (
        sa + sa.mul_add(cm, ca * sx),
        ca + ca.mul_add(cm, -(sa * sx)),
    )
}

/// Box–Muller from two raw 64-bit words.
///
/// `u1 = ((a >> 11) + 1) 2^-53` in (0, 1], `u2 = (b >> 11) 2^-53` in [0, 1),
/// `r = sqrt(-2 ln u1)`; returns `(r cos 2πu2, r sin 2πu2)`, two independent N(0, 1)
/// draws (up to the 53-bit discretisation: |z| <= sqrt(106 ln 2) ≈ 8.57).
#[inline(always)]
pub fn box_muller(a: u64, b: u64) -> (f64, f64) {
    let r = radius(a);
    let (s, c) = sincos_2pi(b);
    (r * c, r * s)
}

/// The Box–Muller radius `sqrt(-2 ln u1)`, `u1 = ((a >> 11) + 1) 2^-53`.
#[inline(always)]
pub fn radius(a: u64) -> f64 {
    (-2.0 * ln(unit_open0(a))).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniforms_are_exact() {
        for a in [
            0u64,
            1,
            2047,
            2048,
            4095,
            4096,
            u64::MAX,
            u64::MAX - 2048,
            0x8000_0000_0000_0000,
        ] {
            let j = a >> 11;
            assert_eq!(unit_open0(a), (j + 1) as f64 * 2f64.powi(-53));
            assert_eq!(unit_closed0(a), j as f64 * 2f64.powi(-53));
        }
        assert_eq!(unit_open0(u64::MAX), 1.0);
        assert_eq!(unit_open0(0), 2f64.powi(-53));
        assert_eq!(unit_closed0(0), 0.0);
    }

    #[test]
    fn ln_exact_points() {
        assert_eq!(ln(1.0).to_bits(), 0.0f64.to_bits());
        assert_eq!(ln(2.0), std::f64::consts::LN_2);
        assert_eq!(ln(0.5), -std::f64::consts::LN_2);
    }

    #[test]
    fn sincos_quadrant_points() {
        let at = |quarter: u64| sincos_2pi(quarter << 62);
        let at_poly = |quarter: u64| sincos_2pi_poly(quarter << 62);
        for q in 0..4 {
            assert_eq!(at(q).0.abs(), at_poly(q).0.abs());
            assert_eq!(at(q).1.abs(), at_poly(q).1.abs());
        }
        assert_eq!(at(0), (0.0, 1.0));
        assert_eq!(at(1), (1.0, 0.0));
        assert_eq!(at(2), (0.0, -1.0));
        let (s, c) = at(3);
        assert_eq!((s, c.abs()), (-1.0, 0.0));
        // Eighth of a turn: sin = cos = sqrt(2)/2 (within an ulp).
        let (s, c) = sincos_2pi(1 << 61);
        assert!((s - std::f64::consts::FRAC_1_SQRT_2).abs() <= 1.2e-16);
        assert!((c - std::f64::consts::FRAC_1_SQRT_2).abs() <= 1.2e-16);
    }
}
