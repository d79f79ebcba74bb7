//! The levels of `WeightedMoments` (`StatsLevel::{Full, Diag, Mean}`): a diag
//! accumulator's variances and a mean accumulator's means, counts, weight sums and ESS
//! are the full accumulator's bits, through every push and merge; levels do not mix.
//!
//! Deterministic (fixed seeds, no tolerance): the comparisons are of bits, so any
//! change of the order of operations in one level's path makes them fail.

use cito_stats::moments::{BlockWeights, StatsLevel, WeightedMoments};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

fn unif(r: &mut impl Rng) -> f64 {
    (r.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
}

/// Structure-of-arrays block of `n` points in `m` dimensions, correlated coordinates
/// around a large offset (so the pivots and the two-pass corrections matter).
fn block(seed: u64, n: usize, m: usize) -> Vec<f64> {
    let mut r = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut out = vec![0.0; m * n];
    for i in 0..n {
        let z0 = unif(&mut r) - 0.5;
        for c in 0..m {
            out[c * n + i] = 1e3 * (c as f64 + 1.0) + z0 + (unif(&mut r) - 0.5) * (c as f64 + 1.0);
        }
    }
    out
}

/// Everything a run reads of an accumulator at `level`, as bits.
fn kept_bits(a: &WeightedMoments, level: StatsLevel) -> Vec<u64> {
    let mut v = vec![
        a.count(),
        a.sum_weights_log().to_bits(),
        a.sum_weights_sq_log().to_bits(),
        a.ess().to_bits(),
    ];
    v.extend(a.mean().iter().map(|x| x.to_bits()));
    if level != StatsLevel::Mean {
        v.extend(a.variance().unwrap().iter().map(|x| x.to_bits()));
    }
    v
}

/// Feeds the same data, in the same order, to an accumulator of `level`: unit,
/// masked, linear, scaled and log-weighted blocks (lengths not multiples of the 16
/// lanes, and one longer than the 4096-point sub-block), single points of every kind,
/// and merges of accumulators built apart.
fn feed(m: usize, level: StatsLevel) -> WeightedMoments {
    let n = 1237;
    let x = block(1, n, m);
    let mut r = Xoshiro256PlusPlus::seed_from_u64(2);
    let w: Vec<f64> = (0..n)
        .map(|i| if i % 7 == 3 { 0.0 } else { unif(&mut r) * 3.0 })
        .collect();
    let lw: Vec<f64> = (0..n)
        .map(|i| {
            if i % 11 == 5 {
                f64::NEG_INFINITY
            } else {
                -40.0 * unif(&mut r)
            }
        })
        .collect();
    let live: Vec<bool> = (0..n).map(|i| i % 5 != 1).collect();

    let mut a = WeightedMoments::with_level(m, level);
    a.push_block(&x, n, None, None);
    a.push_block(&x, n, None, Some(&live));
    a.push_block(&x, n, Some(&w), None);
    a.push_block(&x, n, Some(&w), Some(&live));
    a.push_block_scaled(&x, n, &w, 12.5);
    a.push_block_log_weights(&x, n, &lw);
    let mut b = WeightedMoments::with_level(m, level);
    b.push_block_strided(&x, m, n, 100, 500, BlockWeights::Log(&lw[100..600]), None);
    b.push_block_strided(
        &x,
        m,
        n,
        7,
        300,
        BlockWeights::Linear(&w[7..307]),
        Some(&live[7..307]),
    );
    let long = block(3, 5000, m);
    b.push_block(&long, 5000, None, None);
    let mut c = WeightedMoments::with_level(m, level);
    let p: Vec<f64> = (0..m).map(|k| x[k * n + 17]).collect();
    c.push(&p);
    c.push_weighted(2.5, &p);
    c.push_log_weighted(-3.0, &x[..m]);
    c.push_log_weighted(14.0, &p);
    // Merge in both directions, and merge an empty one of the same level.
    b.merge(&c);
    a.merge(&b);
    a.merge(&WeightedMoments::with_level(m, level));
    let mut d = WeightedMoments::default();
    d.merge(&a);
    d
}

#[test]
fn lower_levels_keep_the_full_bits() {
    for m in [1, 2, 3, 7, 12] {
        let full = feed(m, StatsLevel::Full);
        let diag = feed(m, StatsLevel::Diag);
        let mean = feed(m, StatsLevel::Mean);
        assert_eq!(diag.level(), StatsLevel::Diag, "a Default adopts the level");
        assert_eq!(mean.level(), StatsLevel::Mean);
        assert_eq!(
            kept_bits(&full, StatsLevel::Diag),
            kept_bits(&diag, StatsLevel::Diag),
            "m = {m}: diag"
        );
        assert_eq!(
            kept_bits(&full, StatsLevel::Mean),
            kept_bits(&mean, StatsLevel::Mean),
            "m = {m}: mean"
        );
        // The variances are the covariance's diagonal, bit for bit.
        let cov = full.covariance().unwrap();
        let var: Vec<u64> = (0..m).map(|c| cov[c * m + c].to_bits()).collect();
        let dvar: Vec<u64> = diag
            .variance()
            .unwrap()
            .iter()
            .map(|v| v.to_bits())
            .collect();
        assert_eq!(var, dvar, "m = {m}");
    }
}

/// The twin: the comparison above is of bits, not within a tolerance: moving one
/// coordinate of one of 999 points by a relative 1e-12 (which a 1e-10 tolerance would
/// accept) makes it fail.
#[test]
fn the_bit_comparison_sees_a_tiny_change() {
    let (m, n) = (3, 999);
    let x = block(5, n, m);
    let mut y = x.clone();
    y[n + 17] *= 1.0 + 1e-12;
    let mut full = WeightedMoments::new(m);
    full.push_block(&x, n, None, None);
    let mut diag = WeightedMoments::with_level(m, StatsLevel::Diag);
    diag.push_block(&y, n, None, None);
    let (a, b) = (
        kept_bits(&full, StatsLevel::Diag),
        kept_bits(&diag, StatsLevel::Diag),
    );
    assert_ne!(a, b);
    let close = |u: u64, v: u64| {
        let (u, v) = (f64::from_bits(u), f64::from_bits(v));
        (u - v).abs() <= 1e-10 * u.abs().max(v.abs())
    };
    assert!(a[1..].iter().zip(&b[1..]).all(|(&u, &v)| close(u, v)));
    let mut same = WeightedMoments::with_level(m, StatsLevel::Diag);
    same.push_block(&x, n, None, None);
    assert_eq!(a, kept_bits(&same, StatsLevel::Diag));
}

#[test]
fn levels_are_kept_through_clear_and_adoption() {
    let x = block(7, 40, 2);
    let mut a = WeightedMoments::with_level(0, StatsLevel::Mean);
    a.push_block(&x, 40, None, None);
    assert_eq!((a.dim(), a.level()), (2, StatsLevel::Mean));
    a.clear();
    assert_eq!((a.dim(), a.level(), a.count()), (2, StatsLevel::Mean, 0));
    // An empty default accumulator adopts dimension and level from an empty one too.
    let mut d = WeightedMoments::default();
    d.merge(&WeightedMoments::with_level(2, StatsLevel::Diag));
    assert_eq!((d.dim(), d.level()), (2, StatsLevel::Diag));
    // Merging a default (dimension 0) empty accumulator changes nothing.
    let mut f = WeightedMoments::with_level(2, StatsLevel::Diag);
    f.push_block(&x, 40, None, None);
    let before = format!("{f:?}");
    f.merge(&WeightedMoments::default());
    assert_eq!(before, format!("{f:?}"));
}

#[test]
#[should_panic(expected = "level mismatch")]
fn merging_different_levels_panics() {
    let x = block(8, 20, 2);
    let mut a = WeightedMoments::with_level(2, StatsLevel::Full);
    a.push_block(&x, 20, None, None);
    let mut b = WeightedMoments::with_level(2, StatsLevel::Diag);
    b.push_block(&x, 20, None, None);
    a.merge(&b);
}

#[test]
#[should_panic(expected = "level mismatch")]
fn merging_an_empty_accumulator_of_another_level_panics() {
    let mut a = WeightedMoments::with_level(2, StatsLevel::Diag);
    a.merge(&WeightedMoments::with_level(2, StatsLevel::Mean));
}

#[test]
#[should_panic(expected = "no off-diagonal co-moments")]
fn a_diag_accumulator_has_no_covariance() {
    let x = block(9, 20, 2);
    let mut a = WeightedMoments::with_level(2, StatsLevel::Diag);
    a.push_block(&x, 20, None, None);
    let _ = a.covariance();
}

#[test]
#[should_panic(expected = "keeps no variance")]
fn a_mean_accumulator_has_no_variance() {
    let x = block(10, 20, 2);
    let mut a = WeightedMoments::with_level(2, StatsLevel::Mean);
    a.push_block(&x, 20, None, None);
    let _ = a.variance();
}

#[test]
fn names_and_defaults() {
    for l in StatsLevel::ALL {
        assert_eq!(l.name().parse::<StatsLevel>(), Ok(l));
        assert_eq!(l.to_string(), l.name());
    }
    let err = "Full".parse::<StatsLevel>().unwrap_err();
    assert_eq!(
        err.to_string(),
        "unknown statistics level `Full`: expected full, diag or mean"
    );
    assert_eq!(StatsLevel::FULL_MAX_DIM, 40);
    assert_eq!(StatsLevel::default_for(1), StatsLevel::Full);
    assert_eq!(StatsLevel::default_for(40), StatsLevel::Full);
    assert_eq!(StatsLevel::default_for(41), StatsLevel::Diag);
    assert_eq!(StatsLevel::default_for(100), StatsLevel::Diag);
    assert_eq!(WeightedMoments::new(3).level(), StatsLevel::Full);
    assert_eq!(WeightedMoments::default().level(), StatsLevel::Full);
}
