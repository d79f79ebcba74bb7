//! Tests of `cito_stats::quantiles::MarginalHistogram`.
//!
//! The quantile checks are deterministic bounds, not statistical tests: the histogram
//! quantile and the exact (weighted) sample quantile `inf {x : F(x) ≥ p}` lie in the
//! same bin, so they differ by at most one bin width. Data come from xoshiro256++ with
//! fixed seeds (stated per test).

use cito_stats::{HistogramError, MarginalHistogram, WeightedMoments};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

fn rng(seed: u64) -> Xoshiro256PlusPlus {
    Xoshiro256PlusPlus::seed_from_u64(seed)
}

fn unif(r: &mut impl Rng) -> f64 {
    (r.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
}

fn normal(r: &mut impl Rng) -> f64 {
    let u1 = 1.0 - unif(r);
    let u2 = unif(r);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The distributions of the coordinates: uniform, normal, exponential, a bimodal
/// normal mixture (modes at ∓3, sd 0.5) and a lognormal.
fn draw(r: &mut impl Rng, c: usize) -> f64 {
    match c % 5 {
        0 => -2.0 + 5.0 * unif(r),
        1 => normal(r),
        2 => -(1.0 - unif(r)).ln(),
        3 => {
            if unif(r) < 0.3 {
                -3.0 + 0.5 * normal(r)
            } else {
                3.0 + 0.5 * normal(r)
            }
        }
        _ => normal(r).exp(),
    }
}

/// Ranges wide enough that (essentially) no mass falls outside.
const RANGES: [(f64, f64); 5] = [
    (-2.0, 3.0),
    (-6.0, 6.0),
    (0.0, 20.0),
    (-6.0, 6.0),
    (0.0, 200.0),
];

/// `m × n` coordinate-major sample.
fn sample(seed: u64, m: usize, n: usize) -> Vec<f64> {
    let mut r = rng(seed);
    let mut x = vec![0.0; m * n];
    for i in 0..n {
        for c in 0..m {
            x[c * n + i] = draw(&mut r, c);
        }
    }
    x
}

/// Exact weighted sample quantile `inf {x : Σ_{x_i ≤ x} w_i ≥ p Σ w_i}`.
fn exact_quantile(x: &[f64], w: &[f64], p: f64) -> f64 {
    let mut idx: Vec<usize> = (0..x.len()).filter(|&i| w[i] > 0.0).collect();
    idx.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let total: f64 = idx.iter().map(|&i| w[i]).sum();
    let mut cum = 0.0;
    for &i in &idx {
        cum += w[i];
        if cum >= p * total {
            return x[i];
        }
    }
    x[*idx.last().unwrap()]
}

const PS: [f64; 13] = [
    0.0, 0.001, 0.01, 0.05, 0.1, 0.25, 0.3, 0.5, 0.7, 0.75, 0.9, 0.99, 1.0,
];

fn check_quantiles(h: &MarginalHistogram, x: &[f64], w: &[f64], n: usize, what: &str) {
    for c in 0..h.dim() {
        let xc = &x[c * n..(c + 1) * n];
        let bw = h.bin_width(c);
        for &p in &PS {
            let exact = exact_quantile(xc, w, p);
            let q = h
                .quantile(c, p)
                .unwrap_or_else(|| panic!("{what}: coordinate {c}, p = {p}: None"));
            assert!(
                (q - exact).abs() <= bw * (1.0 + 1e-9),
                "{what}: coordinate {c}, p = {p}: histogram {q}, exact {exact}, bin width {bw}"
            );
        }
    }
}

/// Seed 101, n = 20 000 points of 5 coordinates, 200 bins (and 7 bins): quantiles
/// within one bin width of the exact sample quantiles, including the bimodal
/// coordinate's p = 0.3 (between the modes).
#[test]
fn unweighted_quantiles_within_one_bin_of_exact() {
    let (m, n) = (5, 20_000);
    let x = sample(101, m, n);
    let ones = vec![1.0; n];
    for bins in [200, 7] {
        let mut h = MarginalHistogram::new(&RANGES, bins).unwrap();
        h.push_block(&x, n, None, None);
        assert_eq!(h.count(), n as u64);
        let outside: f64 = (0..m).map(|c| h.masses(c)[0] + h.masses(c)[bins + 1]).sum();
        assert_eq!(outside, 0.0, "seed 101 puts no point outside the ranges");
        check_quantiles(&h, &x, &ones, n, &format!("{bins} bins"));
    }
}

/// The check is sharp enough to fail: a histogram of other data (same distributions,
/// seed 102, coordinates shifted by three bin widths) is more than one bin width off.
#[test]
fn quantile_check_detects_shifted_data() {
    let (m, n) = (5, 20_000);
    let x = sample(101, m, n);
    let mut shifted = x.clone();
    for c in 0..m {
        let bw = (RANGES[c].1 - RANGES[c].0) / 200.0;
        for v in &mut shifted[c * n..(c + 1) * n] {
            *v += 3.0 * bw;
        }
    }
    let mut h = MarginalHistogram::new(&RANGES, 200).unwrap();
    h.push_block(&shifted, n, None, None);
    let r = std::panic::catch_unwind(|| check_quantiles(&h, &x, &vec![1.0; n], n, "shifted"));
    assert!(r.is_err());
}

/// Seed 202, n = 10 007 points: every split into blocks (random sizes, live masks),
/// merged in order, in reverse and as a balanced tree, equals one push bit for bit.
#[test]
fn merge_in_any_split_equals_one_push() {
    let (m, n) = (5, 10_007);
    let x = sample(202, m, n);
    let mut r = rng(203);
    let live: Vec<bool> = (0..n).map(|_| unif(&mut r) < 0.9).collect();
    let mut whole = MarginalHistogram::new(&RANGES, 64).unwrap();
    whole.push_block(&x, n, None, Some(&live));
    assert_eq!(whole.count(), live.iter().filter(|&&l| l).count() as u64);
    for trial in 0..20 {
        // Random cut points (possibly empty blocks).
        let mut cuts: Vec<usize> = (0..1 + trial % 9)
            .map(|_| (unif(&mut r) * n as f64) as usize)
            .collect();
        cuts.extend([0, n]);
        cuts.sort_unstable();
        let parts: Vec<MarginalHistogram> = cuts
            .windows(2)
            .map(|w| {
                let (a, b) = (w[0], w[1]);
                let len = b - a;
                let mut blk = Vec::with_capacity(m * len);
                for c in 0..m {
                    blk.extend_from_slice(&x[c * n + a..c * n + b]);
                }
                let mut h = MarginalHistogram::new(&RANGES, 64).unwrap();
                h.push_block(&blk, len, None, Some(&live[a..b]));
                h
            })
            .collect();
        let mut fwd = MarginalHistogram::new(&RANGES, 64).unwrap();
        for p in &parts {
            fwd.merge(p).unwrap();
        }
        let mut rev = MarginalHistogram::new(&RANGES, 64).unwrap();
        for p in parts.iter().rev() {
            rev.merge(p).unwrap();
        }
        let mut level = parts.clone();
        while level.len() > 1 {
            level = level
                .chunks(2)
                .map(|ch| {
                    let mut a = ch[0].clone();
                    if let Some(b) = ch.get(1) {
                        a.merge(b).unwrap();
                    }
                    a
                })
                .collect();
        }
        assert_eq!(fwd, whole, "trial {trial}: forward");
        assert_eq!(rev, whole, "trial {trial}: reverse");
        assert_eq!(level[0], whole, "trial {trial}: tree");
    }
}

/// Seed 303, n = 30 000 points in 6 blocks of 5 000, log-weights `lw_i` uniform in
/// [−8, 0] plus a per-block offset of up to ±700 (so the true weights span e^±708 and
/// only the log-scale form is representable). Each block is pushed as
/// `(exp(lw − max lw), max lw)`, as the weighted sampler holds them; quantiles are
/// within one bin width of the exact weighted quantiles, whether the blocks are pushed
/// into one histogram or into six and merged.
#[test]
fn weighted_quantiles_within_one_bin_of_exact() {
    let (m, nb, blocks) = (5, 5_000, 6);
    let n = nb * blocks;
    let x = sample(303, m, n);
    let mut r = rng(304);
    let offsets = [0.0, 700.0, -700.0, 690.0, 695.0, 3.0];
    let lw: Vec<f64> = (0..n)
        .map(|i| offsets[i / nb] - 8.0 * unif(&mut r))
        .collect();
    let lmax_all = lw.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    // Exact weights relative to the global maximum (the −700 block underflows to
    // weights < e^-1390 = 0 in f64 there, as in the histogram).
    let w_rel: Vec<f64> = lw.iter().map(|&l| (l - lmax_all).exp()).collect();

    let mut one = MarginalHistogram::new(&RANGES, 200).unwrap();
    let mut merged = MarginalHistogram::new(&RANGES, 200).unwrap();
    for b in 0..blocks {
        let (a, e) = (b * nb, (b + 1) * nb);
        let mut blk = Vec::with_capacity(m * nb);
        for c in 0..m {
            blk.extend_from_slice(&x[c * n + a..c * n + e]);
        }
        let lmax = lw[a..e].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let w: Vec<f64> = lw[a..e].iter().map(|&l| (l - lmax).exp()).collect();
        one.push_block(&blk, nb, Some((&w, lmax)), None);
        let mut h = MarginalHistogram::new(&RANGES, 200).unwrap();
        h.push_block(&blk, nb, Some((&w, lmax)), None);
        merged.merge(&h).unwrap();
    }
    assert_eq!(one.count(), n as u64);
    assert_eq!(one.log_scale(), lmax_all);
    check_quantiles(&one, &x, &w_rel, n, "weighted, one");
    check_quantiles(&merged, &x, &w_rel, n, "weighted, merged");
    // Fixed order, same pushes: bit-identical.
    let mut again = MarginalHistogram::new(&RANGES, 200).unwrap();
    for b in 0..blocks {
        let (a, e) = (b * nb, (b + 1) * nb);
        let mut blk = Vec::with_capacity(m * nb);
        for c in 0..m {
            blk.extend_from_slice(&x[c * n + a..c * n + e]);
        }
        let lmax = lw[a..e].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let w: Vec<f64> = lw[a..e].iter().map(|&l| (l - lmax).exp()).collect();
        again.push_block(&blk, nb, Some((&w, lmax)), None);
    }
    assert_eq!(again, one);
}

/// Weighted and unweighted pushes of the same points agree: unit weights at scale 0
/// give the very same counts; weights 2·e^{−ln 2} give counts up to rounding.
#[test]
fn unit_weights_equal_unweighted_counts() {
    let (m, n) = (5, 3_000);
    let x = sample(404, m, n);
    let mut a = MarginalHistogram::new(&RANGES, 50).unwrap();
    a.push_block(&x, n, None, None);
    let mut b = MarginalHistogram::new(&RANGES, 50).unwrap();
    b.push_block(&x, n, Some((&vec![1.0; n], 0.0)), None);
    assert_eq!(a, b);
    let mut c = MarginalHistogram::new(&RANGES, 50).unwrap();
    c.push_block(&x, n, Some((&vec![2.0; n], -std::f64::consts::LN_2)), None);
    for k in 0..m {
        for (u, v) in a.masses(k).iter().zip(c.masses(k)) {
            let v = v * c.log_scale().exp();
            assert!((u - v).abs() <= 1e-12 * u.max(1.0), "{u} vs {v}");
        }
    }
}

/// Mass outside the range: quantiles falling in the underflow or overflow are `None`,
/// those inside are still within a bin width; empty histograms and coordinates give
/// `None`.
#[test]
fn under_and_overflow_give_none() {
    let n = 10_000;
    // Seed 505: standard normals on [−1, 1): ~15.9% below, ~15.9% above.
    let x = sample(505, 2, n)[n..].to_vec();
    let mut h = MarginalHistogram::new(&[(-1.0, 1.0)], 40).unwrap();
    assert_eq!(h.quantile(0, 0.5), None, "empty");
    h.push_block(&x, n, None, None);
    let mass = h.masses(0);
    let (under, over) = (mass[0], mass[41]);
    assert!(under > 1400.0 && over > 1400.0, "{under} {over}");
    for p in [0.0, 0.01, 0.1, 0.15] {
        assert_eq!(h.quantile(0, p), None, "p = {p} is in the underflow");
    }
    for p in [0.85, 0.9, 0.99, 1.0] {
        assert_eq!(h.quantile(0, p), None, "p = {p} is in the overflow");
    }
    let ones = vec![1.0; n];
    for p in [0.2, 0.5, 0.8] {
        let q = h.quantile(0, p).unwrap();
        assert!((q - exact_quantile(&x, &ones, p)).abs() <= h.bin_width(0));
    }
    assert_eq!(h.quantile(0, -0.1), None);
    assert_eq!(h.quantile(0, 1.1), None);
    assert_eq!(h.quantile(0, f64::NAN), None);
    // A coordinate whose values are all non-finite has no mass.
    let bad = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 0.5, 0.5, 0.5];
    let mut g = MarginalHistogram::new(&[(0.0, 1.0), (0.0, 1.0)], 4).unwrap();
    g.push_block(&bad, 3, None, None);
    assert_eq!(g.count(), 3);
    assert_eq!(g.quantile(0, 0.5), None);
    // Three points at 0.5, all in bin [0.5, 0.75): the median interpolates to its middle.
    assert_eq!(g.quantile(1, 0.5), Some(0.625));
}

/// Edges: values at `lo` go to bin 0, values at `hi` to the overflow, and points
/// that are not live or have weights that are not finite and positive are skipped.
#[test]
fn binning_edges_and_skipped_points() {
    let mut h = MarginalHistogram::new(&[(0.0, 1.0)], 4).unwrap();
    let x = [0.0, 0.25, 0.999_999_999_999_999_9, 1.0, -1e-300, 0.6];
    h.push_block(&x, 6, None, Some(&[true, true, true, true, true, false]));
    assert_eq!(h.masses(0), &[1.0, 1.0, 1.0, 0.0, 1.0, 1.0]);
    let mut g = MarginalHistogram::new(&[(0.0, 1.0)], 4).unwrap();
    let w = [1.0, 0.0, -1.0, f64::NAN, f64::INFINITY, 0.5];
    g.push_block(&x, 6, Some((&w, 0.0)), None);
    assert_eq!(g.count(), 2);
    assert_eq!(g.masses(0), &[0.0, 1.0, 0.0, 0.5, 0.0, 0.0]);
    // log_scale = −inf: nothing added.
    g.push_block(&x, 6, Some((&w, f64::NEG_INFINITY)), None);
    assert_eq!(g.count(), 2);
}

#[test]
fn constructor_and_merge_errors() {
    assert_eq!(
        MarginalHistogram::new(&[(0.0, 1.0)], 0),
        Err(HistogramError::NoBins)
    );
    for (lo, hi) in [
        (1.0, 1.0),
        (2.0, 1.0),
        (f64::NAN, 1.0),
        (0.0, f64::INFINITY),
        (-f64::MAX, f64::MAX),
    ] {
        let e = MarginalHistogram::new(&[(0.0, 1.0), (lo, hi)], 10).unwrap_err();
        let HistogramError::BadRange {
            coord,
            lo: l,
            hi: h,
        } = e
        else {
            panic!("[{lo}, {hi}): {e:?}");
        };
        assert_eq!(
            (coord, l.to_bits(), h.to_bits()),
            (1, lo.to_bits(), hi.to_bits())
        );
    }
    assert!(matches!(
        MarginalHistogram::new(&[(0.0, 1.0); 4], usize::MAX),
        Err(HistogramError::TooLarge { .. })
    ));
    let mut a = MarginalHistogram::new(&[(0.0, 1.0)], 10).unwrap();
    let b = MarginalHistogram::new(&[(0.0, 2.0)], 10).unwrap();
    let c = MarginalHistogram::new(&[(0.0, 1.0)], 11).unwrap();
    assert_eq!(a.merge(&b), Err(HistogramError::LayoutMismatch));
    assert_eq!(a.merge(&c), Err(HistogramError::LayoutMismatch));
    assert!(HistogramError::NoBins.to_string().contains("bin"));
}

/// The histogram follows `WeightedMoments`' block conventions: the same block, mask
/// and scaled weights are accepted by both and give the same count.
#[test]
fn same_call_shape_as_weighted_moments() {
    let (m, n) = (2, 1_000);
    let x = sample(606, m, n);
    let w: Vec<f64> = (0..n).map(|i| ((i % 7) as f64) / 7.0).collect();
    let mut wm = WeightedMoments::new(m);
    wm.push_block_scaled(&x, n, &w, 12.5);
    let mut h = MarginalHistogram::new(&RANGES[..m], 30).unwrap();
    h.push_block(&x, n, Some((&w, 12.5)), None);
    assert_eq!(h.count(), wm.count());
    let live: Vec<bool> = (0..n).map(|i| i % 3 != 0).collect();
    let mut wm = WeightedMoments::new(m);
    wm.push_block(&x, n, None, Some(&live));
    let mut h = MarginalHistogram::new(&RANGES[..m], 30).unwrap();
    h.push_block(&x, n, None, Some(&live));
    assert_eq!(h.count(), wm.count());
}
