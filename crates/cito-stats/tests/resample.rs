//! Tests of `cito_stats::resample`.

// SplitMix64 derives the per-(seed, rep, chunk) seeds.
use cito_paths::splitmix64 as mix;
use cito_stats::resample::{
    Resampler, ancestors_chunk, apply_count_offset, apply_offset, chunk_cumulative, chunk_offsets,
    chunk_sum, count_offsets, offspring_counts, resample_all, residual_ancestors_chunk,
    residual_chunk, uniform01,
};
use rand::SeedableRng;
use rand::rand_core::TryRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use statrs::distribution::{ContinuousCDF, Normal};
use std::convert::Infallible;

type Xo = Xoshiro256PlusPlus;

fn chunk_rng(seed: u64, rep: u64, chunk: usize) -> Xo {
    Xo::seed_from_u64(mix(mix(mix(seed) ^ rep) ^ chunk as u64))
}

/// A generator that always returns the same word (`u64::MAX` gives u = 1 − 2^-53).
struct ConstRng(u64);
impl TryRng for ConstRng {
    type Error = Infallible;
    fn try_next_u32(&mut self) -> Result<u32, Infallible> {
        Ok(self.0 as u32)
    }
    fn try_next_u64(&mut self) -> Result<u64, Infallible> {
        Ok(self.0)
    }
    fn try_fill_bytes(&mut self, dst: &mut [u8]) -> Result<(), Infallible> {
        dst.fill(self.0 as u8);
        Ok(())
    }
}

const U_MAX: f64 = 1.0 - 1.0 / 9_007_199_254_740_992.0;

fn run(scheme: Resampler, w: &[f64], chunk: usize, seed: u64, rep: u64, u: f64) -> Vec<u32> {
    let mut anc = vec![0u32; w.len()];
    resample_all(scheme, w, chunk, |k| chunk_rng(seed, rep, k), u, &mut anc);
    anc
}

fn counts(anc: &[u32], n: usize) -> Vec<u32> {
    let mut c = vec![0u32; n];
    offspring_counts(anc, &mut c);
    c
}

fn expected(w: &[f64], n_out: usize) -> Vec<f64> {
    let total: f64 = w.iter().sum();
    w.iter().map(|&w| n_out as f64 * w / total).collect()
}

/// Expected offspring counts used by the unbiasedness tests (sum 20, three zeros,
/// fractional parts away from 0 and 1 except the exact 1.0).
const E20: [f64; 20] = [
    0.35, 1.6, 0.0, 2.25, 0.8, 0.55, 3.15, 0.0, 1.45, 0.9, 0.65, 1.2, 0.05, 2.7, 0.3, 0.95, 0.0,
    1.5, 0.6, 1.0,
];

fn weights20() -> Vec<f64> {
    E20.iter().map(|e| e * 0.37).collect()
}

/// Result of the offspring-mean z-test.
struct ZTest {
    max_z: f64,
    threshold: f64,
    zero_weight_chosen: bool,
}

impl ZTest {
    fn passes(&self) -> bool {
        self.max_z <= self.threshold && !self.zero_weight_chosen
    }
}

/// Runs `reps` resamplings of `sample_weights` and z-tests, for every particle with
/// positive `true_weights`, that the mean offspring count equals `N w_i / W` (true
/// weights), two-sided at level `alpha` with Bonferroni over those particles. The
/// standard error uses the sample variance; a particle whose count never varied must
/// match its expectation to 1e-9.
fn z_test(
    scheme: Resampler,
    true_weights: &[f64],
    sample_weights: &[f64],
    chunk: usize,
    reps: u64,
    seed: u64,
    alpha: f64,
) -> ZTest {
    let n = true_weights.len();
    let e = expected(true_weights, n);
    let mut s1 = vec![0u64; n];
    let mut s2 = vec![0u64; n];
    let mut master = Xo::seed_from_u64(seed);
    let mut zero_weight_chosen = false;
    for rep in 0..reps {
        let u = uniform01(&mut master);
        let anc = run(scheme, sample_weights, chunk, seed, rep, u);
        let c = counts(&anc, n);
        assert_eq!(c.iter().map(|&v| v as usize).sum::<usize>(), n);
        for i in 0..n {
            s1[i] += u64::from(c[i]);
            s2[i] += u64::from(c[i]) * u64::from(c[i]);
            if true_weights[i] == 0.0 && c[i] > 0 {
                zero_weight_chosen = true;
            }
        }
    }
    let tested = true_weights.iter().filter(|&&w| w > 0.0).count();
    let threshold = Normal::new(0.0, 1.0)
        .unwrap()
        .inverse_cdf(1.0 - alpha / (2.0 * tested as f64));
    let r = reps as f64;
    let mut max_z = 0.0f64;
    for i in 0..n {
        if true_weights[i] == 0.0 {
            continue;
        }
        let mean = s1[i] as f64 / r;
        let var = (s2[i] as f64 - r * mean * mean) / (r - 1.0);
        let z = if var > 1e-12 {
            (mean - e[i]).abs() / (var / r).sqrt()
        } else if (mean - e[i]).abs() < 1e-9 {
            0.0
        } else {
            f64::INFINITY
        };
        max_z = max_z.max(z);
    }
    eprintln!("{scheme} seed {seed}: max |z| = {max_z:.3} (threshold {threshold:.3})");
    ZTest {
        max_z,
        threshold,
        zero_weight_chosen,
    }
}

/// Weights w^1.1: a biased scheme (over-weights heavy particles).
fn pow11(w: &[f64]) -> Vec<f64> {
    w.iter().map(|w| w.powf(1.1)).collect()
}

/// Drops the last positive-weight particle.
fn drop_last(w: &[f64]) -> Vec<f64> {
    let mut v = w.to_vec();
    let i = v.iter().rposition(|&x| x > 0.0).unwrap();
    v[i] = 0.0;
    v
}

const ALPHA: f64 = 1e-3;
const REPS: u64 = 20_000;

/// Systematic is unbiased: z-test of the 17 positive-weight particles' mean offspring
/// counts, α = 1e-3 two-sided with Bonferroni, 20000 repetitions, seed 101, N = 20,
/// chunk 8.
#[test]
fn systematic_unbiased() {
    let w = weights20();
    let t = z_test(Resampler::Systematic, &w, &w, 8, REPS, 101, ALPHA);
    assert!(t.passes(), "max z {} > {}", t.max_z, t.threshold);
}

/// Twin of `systematic_unbiased` (same α = 1e-3, 20000 repetitions, seed 101): the test
/// rejects systematic resampling of the biased weights w^1.1.
#[test]
fn systematic_biased_twin_rejected() {
    let w = weights20();
    let t = z_test(Resampler::Systematic, &w, &pow11(&w), 8, REPS, 101, ALPHA);
    assert!(!t.passes(), "biased scheme not detected: max z {}", t.max_z);
}

/// Stratified is unbiased: α = 1e-3 two-sided, Bonferroni over 17 particles, 20000
/// repetitions, seed 202, N = 20, chunk 8.
#[test]
fn stratified_unbiased() {
    let w = weights20();
    let t = z_test(Resampler::Stratified, &w, &w, 8, REPS, 202, ALPHA);
    assert!(t.passes(), "max z {} > {}", t.max_z, t.threshold);
}

/// Twins of `stratified_unbiased` (α = 1e-3, 20000 repetitions, seed 202): rejects
/// stratified resampling of w^1.1 and of the weights with the last particle dropped.
#[test]
fn stratified_biased_twin_rejected() {
    let w = weights20();
    let t = z_test(Resampler::Stratified, &w, &pow11(&w), 8, REPS, 202, ALPHA);
    assert!(!t.passes(), "w^1.1 not detected: max z {}", t.max_z);
    let t = z_test(
        Resampler::Stratified,
        &w,
        &drop_last(&w),
        8,
        REPS,
        202,
        ALPHA,
    );
    assert!(!t.passes(), "dropped last not detected: max z {}", t.max_z);
}

/// Multinomial is unbiased: α = 1e-3 two-sided, Bonferroni over 17 particles, 20000
/// repetitions, seed 303, N = 20, chunk 8.
#[test]
fn multinomial_unbiased() {
    let w = weights20();
    let t = z_test(Resampler::Multinomial, &w, &w, 8, REPS, 303, ALPHA);
    assert!(t.passes(), "max z {} > {}", t.max_z, t.threshold);
}

/// Twin of `multinomial_unbiased` (α = 1e-3, 20000 repetitions, seed 303): rejects
/// multinomial resampling of w^1.1.
#[test]
fn multinomial_biased_twin_rejected() {
    let w = weights20();
    let t = z_test(Resampler::Multinomial, &w, &pow11(&w), 8, REPS, 303, ALPHA);
    assert!(!t.passes(), "biased scheme not detected: max z {}", t.max_z);
}

/// Residual is unbiased: α = 1e-3 two-sided, Bonferroni over 17 particles, 20000
/// repetitions, seed 404, N = 20, chunk 8.
#[test]
fn residual_unbiased() {
    let w = weights20();
    let t = z_test(Resampler::Residual, &w, &w, 8, REPS, 404, ALPHA);
    assert!(t.passes(), "max z {} > {}", t.max_z, t.threshold);
}

/// Twins of `residual_unbiased` (α = 1e-3, 20000 repetitions, seed 404): rejects
/// residual resampling of w^1.1 and of the weights with the last particle dropped.
#[test]
fn residual_biased_twin_rejected() {
    let w = weights20();
    let t = z_test(Resampler::Residual, &w, &pow11(&w), 8, REPS, 404, ALPHA);
    assert!(!t.passes(), "w^1.1 not detected: max z {}", t.max_z);
    let t = z_test(Resampler::Residual, &w, &drop_last(&w), 8, REPS, 404, ALPHA);
    assert!(!t.passes(), "dropped last not detected: max z {}", t.max_z);
}

/// Unbiasedness with lognormal weights, N = 300 and chunk 64 (several chunks):
/// α = 1e-3 two-sided, Bonferroni over 300 particles, 4000 repetitions, seed 505; the
/// twin with w^1.1 (same α, repetitions and seed) is rejected.
#[test]
fn all_schemes_unbiased_lognormal_weights() {
    let mut r = Xo::seed_from_u64(505);
    let w: Vec<f64> = (0..300)
        .map(|_| {
            let u1 = 1.0 - uniform01(&mut r);
            let u2 = uniform01(&mut r);
            ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()).exp()
        })
        .collect();
    for scheme in Resampler::ALL {
        let t = z_test(scheme, &w, &w, 64, 4000, 505, ALPHA);
        assert!(t.passes(), "{scheme}: max z {} > {}", t.max_z, t.threshold);
        let t = z_test(scheme, &w, &pow11(&w), 64, 4000, 505, ALPHA);
        assert!(
            !t.passes(),
            "{scheme}: twin not rejected, max z {}",
            t.max_z
        );
    }
}

fn lognormal_weights(seed: u64, n: usize, sigma: f64, zero_frac: f64) -> Vec<f64> {
    let mut r = Xo::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let u1 = 1.0 - uniform01(&mut r);
            let u2 = uniform01(&mut r);
            let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
            if uniform01(&mut r) < zero_frac {
                0.0
            } else {
                (sigma * z).exp()
            }
        })
        .collect()
}

/// Offspring counts sum to N and ancestors are in range, for all schemes and various
/// chunk sizes; and the per-scheme count bounds hold: systematic ∈ {⌊e⌋, ⌈e⌉},
/// stratified |count − e| < 2, residual ⌊e⌋ ≤ count ≤ ⌊e⌋ + R.
#[test]
fn count_bounds() {
    let mut master = Xo::seed_from_u64(606);
    for trial in 0..200u64 {
        let n = 1 + (trial as usize * 37) % 700;
        let w = lognormal_weights(trial, n, 2.0, 0.2);
        if w.iter().all(|&v| v == 0.0) {
            continue;
        }
        let e = expected(&w, n);
        let chunk = [1usize, 5, 64, 4096][trial as usize % 4];
        for scheme in Resampler::ALL {
            let u = uniform01(&mut master);
            let anc = run(scheme, &w, chunk, 606, trial, u);
            assert!(anc.iter().all(|&a| (a as usize) < n));
            let c = counts(&anc, n);
            assert_eq!(c.iter().map(|&v| v as usize).sum::<usize>(), n);
            let floor_sum: f64 = e.iter().map(|e| e.floor()).sum();
            for i in 0..n {
                let (ci, ei) = (f64::from(c[i]), e[i]);
                if w[i] == 0.0 {
                    assert_eq!(c[i], 0, "{scheme}: zero-weight particle chosen");
                }
                match scheme {
                    Resampler::Systematic => assert!(
                        ci >= (ei - 1e-9).floor() && ci <= (ei + 1e-9).ceil(),
                        "systematic count {ci} vs {ei}"
                    ),
                    Resampler::Stratified => {
                        assert!((ci - ei).abs() < 2.0, "stratified count {ci} vs {ei}")
                    }
                    Resampler::Residual => assert!(
                        ci >= (ei - 1e-9).floor() && ci <= ei.floor() + (n as f64 - floor_sum),
                        "residual count {ci} vs {ei}"
                    ),
                    Resampler::Multinomial => {}
                }
            }
        }
    }
}

/// Zero-weight particles (first, last, at chunk boundaries, in runs) are never chosen,
/// including with the extreme uniforms u = 0 and u = 1 − 2^-53.
#[test]
fn zero_weight_never_chosen() {
    let n = 64;
    let mut w = lognormal_weights(7, n, 1.0, 0.0);
    for i in [
        0usize, 1, 7, 8, 15, 16, 17, 31, 32, 40, 41, 42, 43, 60, 61, 62, 63,
    ] {
        w[i] = 0.0;
    }
    for chunk in [1usize, 3, 8, 16, 64] {
        for rep in 0..200u64 {
            for u in [0.0, 0.5, U_MAX, (rep as f64 + 0.5) / 200.0] {
                for scheme in Resampler::ALL {
                    let anc = run(scheme, &w, chunk, 77, rep, u);
                    for &a in &anc {
                        assert!(w[a as usize] > 0.0, "{scheme} chunk {chunk}: chose {a}");
                    }
                }
            }
        }
    }
    // Generators at the top end (every uniform = 1 − 2^-53) and the bottom (0).
    let mut cum = vec![0.0; n];
    chunk_cumulative(&w, &mut cum);
    for word in [u64::MAX, 0] {
        for scheme in [Resampler::Stratified, Resampler::Multinomial] {
            let mut anc = vec![0u32; n];
            ancestors_chunk(scheme, &cum, 0, &mut anc, 0.0, &mut ConstRng(word));
            assert!(anc.iter().all(|&a| w[a as usize] > 0.0), "{scheme} {word}");
        }
    }
    let mut anc = vec![0u32; n];
    ancestors_chunk(
        Resampler::Systematic,
        &cum,
        0,
        &mut anc,
        U_MAX,
        &mut ConstRng(0),
    );
    assert_eq!(
        anc[n - 1],
        59,
        "top-end rounding clamps to the last positive weight"
    );
}

/// Extreme weights: one particle with all the weight; weights spanning 1e-300..1;
/// all weights tiny (1e-305) or huge (1e300).
#[test]
fn extreme_weights() {
    let n = 100;
    for hot in [0usize, 37, 63, 64, 99] {
        let mut w = vec![0.0; n];
        w[hot] = 1.0;
        for scheme in Resampler::ALL {
            for chunk in [1usize, 64, 100] {
                let anc = run(scheme, &w, chunk, 1, hot as u64, U_MAX);
                assert!(anc.iter().all(|&a| a as usize == hot), "{scheme}");
            }
        }
    }
    // Weights spanning 1e-300 .. 1 (log-uniform exponents), plus zeros.
    let mut r = Xo::seed_from_u64(2);
    let w: Vec<f64> = (0..1000)
        .map(|i| {
            if i % 97 == 0 {
                0.0
            } else {
                10f64.powf(-300.0 * uniform01(&mut r))
            }
        })
        .collect();
    let e = expected(&w, w.len());
    for scheme in Resampler::ALL {
        for rep in 0..20 {
            let anc = run(scheme, &w, 128, 3, rep, uniform01(&mut r));
            let c = counts(&anc, w.len());
            for i in 0..w.len() {
                assert!(w[i] > 0.0 || c[i] == 0);
                if scheme == Resampler::Systematic {
                    assert!(f64::from(c[i]) >= e[i].floor() && f64::from(c[i]) <= e[i].ceil());
                }
                if scheme == Resampler::Residual {
                    assert!(f64::from(c[i]) >= e[i].floor());
                }
            }
        }
    }
    // Uniformly tiny and huge weights: same ancestors as the unit weights for the
    // deterministic parts (equal weights give one copy each).
    for scale in [1e-305, 1e300, 0.1] {
        let w = vec![scale; 1000];
        for scheme in [Resampler::Systematic, Resampler::Residual] {
            let anc = run(scheme, &w, 100, 4, 0, 0.5);
            let want: Vec<u32> = (0..1000).collect();
            assert_eq!(anc, want, "{scheme} scale {scale}");
        }
    }
}

/// Systematic ancestors and residual deterministic copies do not depend on the chunk
/// size: bit-identical for integer weights (exact sums), and in practice for random
/// real weights too.
#[test]
fn chunk_size_independence() {
    let n = 5000;
    let mut r = Xo::seed_from_u64(8);
    let int_w: Vec<f64> = (0..n).map(|_| (uniform01(&mut r) * 6.0).floor()).collect();
    let real_w = lognormal_weights(9, n, 1.5, 0.1);
    for w in [&int_w, &real_w] {
        for u in [0.0, 0.3, U_MAX] {
            let reference = run(Resampler::Systematic, w, n, 0, 0, u);
            for chunk in [1usize, 2, 3, 7, 64, 1000, 4096] {
                assert_eq!(
                    run(Resampler::Systematic, w, chunk, 0, 0, u),
                    reference,
                    "systematic chunk {chunk}"
                );
            }
        }
        // Residual: the deterministic slots 0..D are chunk-size independent.
        let e = expected(w, n);
        let d: usize = e.iter().map(|e| e.floor() as usize).sum();
        let reference = run(Resampler::Residual, w, n, 0, 0, 0.0);
        for chunk in [1usize, 2, 3, 7, 64, 1000, 4096] {
            let anc = run(Resampler::Residual, w, chunk, 5, 6, 0.0);
            assert_eq!(&anc[..d], &reference[..d], "residual chunk {chunk}");
        }
    }
}

/// A "parallel" caller running the chunk functions out of order (here: reverse chunk
/// order) reproduces `resample_all` bit for bit, for every scheme.
#[test]
fn chunk_functions_reproduce_resample_all() {
    let n = 10_000;
    let chunk = 4096;
    let w = lognormal_weights(10, n, 1.0, 0.05);
    let nc = n.div_ceil(chunk);
    let range = |k: usize| k * chunk..((k + 1) * chunk).min(n);
    for scheme in Resampler::ALL {
        let u = 0.6180339887;
        let want = run(scheme, &w, chunk, 11, 12, u);
        let mut anc = vec![0u32; n];
        let mut totals = vec![0.0; nc];
        let mut offsets = vec![0.0; nc];
        if scheme == Resampler::Residual {
            for k in (0..nc).rev() {
                totals[k] = chunk_sum(&w[range(k)]);
            }
            let total = chunk_offsets(&totals, &mut offsets);
            let mut cc = vec![0u64; n];
            let mut rc = vec![0.0; n];
            let mut ct = vec![0u64; nc];
            for k in (0..nc).rev() {
                let rg = range(k);
                (ct[k], totals[k]) =
                    residual_chunk(&w[rg.clone()], n, total, &mut cc[rg.clone()], &mut rc[rg]);
            }
            let mut coff = vec![0u64; nc];
            count_offsets(&ct, &mut coff);
            chunk_offsets(&totals, &mut offsets);
            for k in (0..nc).rev() {
                apply_count_offset(&mut cc[range(k)], coff[k]);
                apply_offset(&mut rc[range(k)], offsets[k]);
            }
            for k in (0..nc).rev() {
                let mut rng = chunk_rng(11, 12, k);
                residual_ancestors_chunk(&cc, &rc, k * chunk, &mut anc[range(k)], &mut rng);
            }
        } else {
            let mut cum = vec![0.0; n];
            for k in (0..nc).rev() {
                totals[k] = chunk_cumulative(&w[range(k)], &mut cum[range(k)]);
            }
            chunk_offsets(&totals, &mut offsets);
            for k in (0..nc).rev() {
                apply_offset(&mut cum[range(k)], offsets[k]);
            }
            for k in (0..nc).rev() {
                let mut rng = chunk_rng(11, 12, k);
                ancestors_chunk(scheme, &cum, k * chunk, &mut anc[range(k)], u, &mut rng);
            }
        }
        assert_eq!(anc, want, "{scheme}");
        // And resample_all itself is deterministic.
        assert_eq!(run(scheme, &w, chunk, 11, 12, u), want);
    }
}

/// Names: round trip, case-insensitivity, and an error listing the valid names.
#[test]
fn names() {
    for s in Resampler::ALL {
        assert_eq!(s.to_string().parse::<Resampler>().unwrap(), s);
    }
    assert_eq!(
        " Systematic ".parse::<Resampler>(),
        Ok(Resampler::Systematic)
    );
    assert_eq!(Resampler::Residual.to_string(), "residual");
    let err = "bootstrap".parse::<Resampler>().unwrap_err().to_string();
    assert!(err.contains("bootstrap"), "{err}");
    for s in ["systematic", "stratified", "multinomial", "residual"] {
        assert!(err.contains(s), "{err}");
    }
}

/// `ancestors_chunk` refuses the residual scheme (it needs the residual stage).
#[test]
#[should_panic(expected = "residual_chunk")]
fn ancestors_chunk_rejects_residual() {
    let cum = [1.0, 2.0];
    let mut anc = [0u32; 2];
    ancestors_chunk(
        Resampler::Residual,
        &cum,
        0,
        &mut anc,
        0.5,
        &mut ConstRng(1),
    );
}

/// All-zero weights are an error, not a silent result.
#[test]
#[should_panic(expected = "positive")]
fn all_zero_weights_panic() {
    let mut anc = [0u32; 3];
    resample_all(
        Resampler::Systematic,
        &[0.0; 3],
        2,
        |_| ConstRng(0),
        0.5,
        &mut anc,
    );
}
