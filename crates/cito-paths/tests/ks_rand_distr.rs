//! Two-sample Kolmogorov–Smirnov tests of the SIMD block normal generator against
//! `rand_distr`'s ziggurat `StandardNormal`, an independent implementation.
//!
//! * Sample sizes: `N = 10^6` SIMD normals ([`BlockNormals`], seed [`SEED_SIMD`],
//!   paths `0..10^4`, 25 steps of dimension 4) and `N = 10^6` `rand_distr` normals
//!   (xoshiro256++ [`scalar_stream`]`(SEED_REF, DOMAIN_AUX, 0)`).
//! * Level α = 1e-3. Critical value from the asymptotic Kolmogorov distribution,
//!   `P(sup|B| > c) ≈ 2 e^{−2c²}`, i.e. `c = sqrt(−ln(α/2) / 2) = 1.9495`, and
//!   `D_crit = c · sqrt((N + N) / (N · N)) = 2.757e-3`. (The first term of the
//!   alternating series; the next one, `2 e^{−8c²} ≈ 1.3e-13`, is negligible.)
//! * The twin test feeds the same statistic and threshold `rand_distr` normals scaled
//!   by 1.03, and must reject.

use cito_paths::{BlockNormals, DOMAIN_AUX, scalar_stream};
use rand_distr::{Distribution, StandardNormal};
use statrs::distribution::{ContinuousCDF, Normal};

/// Level of the tests.
const ALPHA: f64 = 1e-3;
/// Sample size of each of the two samples.
const N: usize = 1_000_000;
/// Seed of the SIMD normals.
const SEED_SIMD: u64 = 0x5EED_0009;
/// Seed of the `rand_distr` normals.
const SEED_REF: u64 = 0x5EED_0010;
/// Scale of the perturbed reference sample of the twin test.
const SCALE: f64 = 1.03;

/// `N` SIMD normals: 10^4 paths × 25 steps × 4 coordinates.
fn simd_normals() -> Vec<f64> {
    let paths = 10_000;
    let (m, steps) = (4, N / (4 * 10_000));
    let mut g = BlockNormals::new(SEED_SIMD, 0, paths);
    let mut all = Vec::with_capacity(N);
    let mut out = vec![0.0; m * paths];
    for _ in 0..steps {
        g.fill(m, &mut out);
        all.extend_from_slice(&out);
    }
    assert_eq!(all.len(), N);
    all
}

/// `N` `rand_distr` ziggurat normals.
fn reference_normals() -> Vec<f64> {
    let mut rng = scalar_stream(SEED_REF, DOMAIN_AUX, 0);
    (0..N).map(|_| StandardNormal.sample(&mut rng)).collect()
}

/// Two-sample KS statistic `sup_x |F_a(x) − F_b(x)|` (sorts both samples).
fn ks_two_sample(a: &mut [f64], b: &mut [f64]) -> f64 {
    a.sort_by(f64::total_cmp);
    b.sort_by(f64::total_cmp);
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let (mut i, mut j, mut d) = (0usize, 0usize, 0.0f64);
    while i < a.len() && j < b.len() {
        // Step past every copy of the smaller value in both samples (ties).
        let x = a[i].min(b[j]);
        while i < a.len() && a[i] == x {
            i += 1;
        }
        while j < b.len() && b[j] == x {
            j += 1;
        }
        d = d.max((i as f64 / na - j as f64 / nb).abs());
    }
    d
}

/// `c(α)` of the asymptotic Kolmogorov distribution: `sqrt(−ln(α/2) / 2)`.
fn c_alpha() -> f64 {
    (-(ALPHA / 2.0).ln() / 2.0).sqrt()
}

/// Critical value of `D` for two samples of sizes `n`, `m` at level `ALPHA`.
fn d_crit(n: usize, m: usize) -> f64 {
    let (n, m) = (n as f64, m as f64);
    c_alpha() * ((n + m) / (n * m)).sqrt()
}

#[test]
fn critical_value_is_the_stated_one() {
    assert!((c_alpha() - 1.949_474_6).abs() < 1e-6);
    assert!((d_crit(N, N) - 2.757e-3).abs() < 1e-6);
    // Kolmogorov's series at c(α): 2 Σ (−1)^{k−1} e^{−2k²c²} = α up to ~1e-13.
    let c = c_alpha();
    let p: f64 = (1..=5)
        .map(|k: i32| 2.0 * (-1f64).powi(k - 1) * (-2.0 * f64::from(k * k) * c * c).exp())
        .sum();
    assert!((p - ALPHA).abs() < 1e-12, "{p}");
}

#[test]
fn simd_normals_match_rand_distr_two_sample_ks() {
    let (mut a, mut b) = (simd_normals(), reference_normals());
    let d = ks_two_sample(&mut a, &mut b);
    let crit = d_crit(N, N);
    eprintln!("two-sample KS, N = {N} each: D = {d:.3e}, D_crit(α = {ALPHA}) = {crit:.3e}");
    assert!(d < crit, "SIMD vs rand_distr: D = {d} ≥ {crit}");
}

/// Twin: the same statistic and threshold reject `rand_distr` normals scaled by 1.03.
///
/// Power: `sup_x |Φ(x) − Φ(x / 1.03)| = 7.15e-3` (at `x ≈ 1.015`); there the empirical
/// difference has standard deviation `sqrt(2 F (1 − F) / N) = 5.1e-4` (`F = 0.845`), so
/// `D < D_crit = 2.76e-3` has probability `< Φ(−8.5) ≈ 1e-17`: power > 1 − 1e-16.
/// (A scale of 1.01 or a shift of 0.005 would move `D` by only 2.4e-3 or 2.0e-3, below
/// `D_crit` at this `N`: powers of about 25% and 5%.)
#[test]
fn two_sample_ks_rejects_scaled_rand_distr_normals() {
    let n01 = Normal::new(0.0, 1.0).unwrap();
    let shift_sup = (0..5000)
        .map(|i| {
            let x = i as f64 * 1e-3;
            (n01.cdf(x) - n01.cdf(x / SCALE)).abs()
        })
        .fold(0.0f64, f64::max);
    assert!(shift_sup > d_crit(N, N) + 8.0 * 5.2e-4, "{shift_sup}");

    let mut a = simd_normals();
    let mut b: Vec<f64> = reference_normals().into_iter().map(|z| z * SCALE).collect();
    let d = ks_two_sample(&mut a, &mut b);
    let crit = d_crit(N, N);
    eprintln!("two-sample KS vs rand_distr × {SCALE}: D = {d:.3e}, D_crit = {crit:.3e}");
    assert!(d >= crit, "scaled sample not rejected: D = {d} < {crit}");
}

/// The statistic itself on tiny samples with known values.
#[test]
fn ks_statistic_on_small_samples() {
    let mut a = vec![1.0, 2.0, 3.0];
    let mut b = vec![1.0, 2.0, 3.0];
    assert_eq!(ks_two_sample(&mut a, &mut b), 0.0);
    let mut a = vec![0.0, 1.0];
    let mut b = vec![2.0, 3.0];
    assert_eq!(ks_two_sample(&mut a, &mut b), 1.0);
    let mut a = vec![3.0, 1.0, 2.0, 4.0];
    let mut b = vec![2.5, 0.5];
    // At x = 0.5: 0 − 1/2; at 1: 1/4 − 1/2; at 2: 1/2 − 1/2; at 2.5: 1/2 − 1.
    assert_eq!(ks_two_sample(&mut a, &mut b), 0.5);
}
