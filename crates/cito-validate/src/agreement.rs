//! Agreement of independent runs with each other (`cito compare`): no reference
//! equations, only the runs' own numbers.
//!
//! Where the difference equations are only approximate (any non-Gaussian model), the
//! samplers can still be checked against each other: the bootstrap, guided and
//! tempered weighted samplers estimate the same Feynman–Kac quantities, and two runs
//! of one setting with different seeds are independent draws of one estimator. Three
//! tests, each per entry (a statistic at a step), family-wise controlled with Holm:
//!
//! * [`pair_test`], two runs: `z = (a − b) / √(se_a² + se_b²)` with each run's own
//!   standard error, `N(0, 1)` if those are right;
//! * [`dispersion_test`], `R ≥ 3` runs of one setting: `X = Σᵢ (aᵢ − ā)² / se²`, with
//!   `se²` the runs' mean own squared standard error, `χ²(R − 1)` if those are right
//!   (the upper tail is tested: the runs scatter more than they claim);
//! * [`welch_test`], two sets of runs: Welch's `t` of the two sets' means with the
//!   spread of each set's runs as its standard error (replicate-based on both sides,
//!   so it does not lean on any run's own error).
//!
//! A run's own standard error is what its file implies for independent draws, and
//! only a mean has one: `√(var / ESS)`. (A variance's would need the fourth moment,
//! which a statistics file does not keep; the Gaussian `√(2 var² / ESS)` is too small
//! for a skewed or heavy-tailed ensemble, so `cito compare` gives variances and
//! `log Ẑ` no own error and tests them only by Welch's `t`.) For free and closed-loop
//! paths, which are independent, `√(var / ESS)` is right; for a particle system
//! after resampling and moves it is optimistic, and [`dispersion_test`] measures by
//! how much (its `ratio`, the inflation `X / (R − 1)`).

use crate::dist::{chi2_sf, normal_sf, t_two_sided};
use crate::holm::holm;

/// One run's entries: `values[e][k]` is entry `e` at compared step `k`, and
/// `own_var[e][k]` its own squared standard error (`None` where the file gives
/// none, e.g. `log_z`). A missing value (a null in the file) is `NaN`.
#[derive(Clone, Debug)]
pub struct RunEntries {
    /// Per entry, per step.
    pub values: Vec<Vec<f64>>,
    /// Per entry, per step; `None` for an entry without an own standard error.
    pub own_var: Vec<Option<Vec<f64>>>,
}

/// One test of one entry at one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EntryTest {
    /// Entry index.
    pub entry: usize,
    /// Compared step index (0 = the first compared step).
    pub step: usize,
    /// `|z|`, `X` or `|t|`.
    pub statistic: f64,
    /// Degrees of freedom (`None` for `z`).
    pub df: Option<f64>,
    /// Raw p-value.
    pub p: f64,
    /// Dispersion: the inflation `X / (R − 1)`; Welch: the ratio of the two sets'
    /// spreads; pair: `None`.
    pub ratio: Option<f64>,
}

/// The tests of a comparison and their Holm-adjusted p-values.
#[derive(Clone, Debug)]
pub struct Comparison {
    /// Every test that could be made, entry-major.
    pub tests: Vec<EntryTest>,
    /// Holm-adjusted p-values, in the order of `tests`.
    pub adjusted: Vec<f64>,
    /// Entry-steps left out: a value missing in some run, or every value equal and
    /// no spread to test (e.g. `log_z` at step 0).
    pub skipped: usize,
}

impl Comparison {
    fn new(tests: Vec<EntryTest>, skipped: usize) -> Self {
        let p: Vec<f64> = tests.iter().map(|t| t.p).collect();
        let adjusted = holm(&p);
        Self {
            tests,
            adjusted,
            skipped,
        }
    }

    /// The tests rejected at family-wise level `alpha`.
    pub fn rejected(&self, alpha: f64) -> usize {
        self.adjusted.iter().filter(|&&p| p <= alpha).count()
    }

    /// The tests of entry `e` with their adjusted p-values.
    pub fn of_entry(&self, e: usize) -> impl Iterator<Item = (&EntryTest, f64)> {
        self.tests
            .iter()
            .zip(self.adjusted.iter().copied())
            .filter(move |(t, _)| t.entry == e)
    }
}

/// Two-sided p-value of a standard normal `z` (exact 0 for an infinite `z`).
fn normal_two_sided(z: f64) -> f64 {
    (2.0 * normal_sf(z.abs())).min(1.0)
}

/// Sample mean and (ddof 1) variance.
fn mean_var(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let ss = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>();
    (mean, ss / (n - 1.0))
}

/// The number of entries and steps of a set of runs (all equal: the caller checked).
fn shape(runs: &[&RunEntries]) -> (usize, usize) {
    let e = runs[0].values.len();
    let k = runs[0].values.first().map_or(0, Vec::len);
    debug_assert!(runs.iter().all(|r| r.values.len() == e));
    (e, k)
}

/// Two runs against each other with their own standard errors (entries without one
/// are left out; they are not counted as skipped).
pub fn pair_test(a: &RunEntries, b: &RunEntries) -> Comparison {
    let (entries, steps) = shape(&[a, b]);
    let mut tests = Vec::new();
    let mut skipped = 0;
    for e in 0..entries {
        let (Some(va), Some(vb)) = (&a.own_var[e], &b.own_var[e]) else {
            continue;
        };
        for k in 0..steps {
            let (x, y) = (a.values[e][k], b.values[e][k]);
            let var = va[k] + vb[k];
            if !(x.is_finite() && y.is_finite() && var.is_finite() && var >= 0.0) {
                skipped += 1;
                continue;
            }
            if x == y && var == 0.0 {
                skipped += 1;
                continue;
            }
            // A run that claims no error (var = 0) and disagrees: z = ∞, p = 0.
            let z = (x - y).abs() / var.sqrt();
            if z.is_nan() {
                // The difference overflowed against an infinite error: nothing to say.
                skipped += 1;
                continue;
            }
            tests.push(EntryTest {
                entry: e,
                step: k,
                statistic: z,
                df: None,
                p: normal_two_sided(z),
                ratio: None,
            });
        }
    }
    Comparison::new(tests, skipped)
}

/// `R ≥ 3` runs of one setting: does their spread match their own standard errors?
/// Entries without own standard errors are left out.
///
/// # Panics
/// With fewer than three runs.
pub fn dispersion_test(runs: &[RunEntries]) -> Comparison {
    assert!(runs.len() >= 3, "dispersion_test needs three runs or more");
    let refs: Vec<&RunEntries> = runs.iter().collect();
    let (entries, steps) = shape(&refs);
    let df = (runs.len() - 1) as f64;
    let mut tests = Vec::new();
    let mut skipped = 0;
    let mut x = vec![0.0; runs.len()];
    for e in 0..entries {
        if runs.iter().any(|r| r.own_var[e].is_none()) {
            continue;
        }
        for k in 0..steps {
            for (xi, r) in x.iter_mut().zip(runs) {
                *xi = r.values[e][k];
            }
            let own = runs
                .iter()
                .map(|r| r.own_var[e].as_ref().expect("checked")[k])
                .sum::<f64>()
                / runs.len() as f64;
            if !(x.iter().all(|v| v.is_finite()) && own.is_finite() && own >= 0.0) {
                skipped += 1;
                continue;
            }
            let (_, s2) = mean_var(&x);
            // No spread to test, or one too large for binary64 (values near 1e154).
            if s2 == 0.0 || !s2.is_finite() {
                skipped += 1;
                continue;
            }
            let stat = df * s2 / own;
            tests.push(EntryTest {
                entry: e,
                step: k,
                statistic: stat,
                df: Some(df),
                p: chi2_sf(stat, df),
                ratio: Some(s2 / own),
            });
        }
    }
    Comparison::new(tests, skipped)
}

/// Two sets of runs (two settings that should estimate the same quantities), each of
/// at least two runs: Welch's `t` per entry with replicate-based standard errors.
/// Every entry is tested, `log_z` included.
///
/// # Panics
/// With fewer than two runs in a set.
pub fn welch_test(a: &[RunEntries], b: &[RunEntries]) -> Comparison {
    assert!(
        a.len() >= 2 && b.len() >= 2,
        "welch_test needs two runs or more in each set"
    );
    let all: Vec<&RunEntries> = a.iter().chain(b).collect();
    let (entries, steps) = shape(&all);
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let mut tests = Vec::new();
    let mut skipped = 0;
    let (mut xa, mut xb) = (vec![0.0; a.len()], vec![0.0; b.len()]);
    for e in 0..entries {
        for k in 0..steps {
            for (v, r) in xa.iter_mut().zip(a) {
                *v = r.values[e][k];
            }
            for (v, r) in xb.iter_mut().zip(b) {
                *v = r.values[e][k];
            }
            if !(xa.iter().chain(&xb).all(|v| v.is_finite())) {
                skipped += 1;
                continue;
            }
            // `t` and its df do not depend on the unit: scale by a power of two (exact)
            // so that the squares of values near 1e-200 or 1e200 neither underflow
            // nor overflow.
            let big = xa.iter().chain(&xb).fold(0.0f64, |m, v| m.max(v.abs()));
            if big > 0.0 {
                let e = big.log2().floor().clamp(-1000.0, 1000.0) as i32;
                let unit = 2f64.powi(-e);
                xa.iter_mut().chain(xb.iter_mut()).for_each(|v| *v *= unit);
            }
            let ((ma, sa), (mb, sb)) = (mean_var(&xa), mean_var(&xb));
            let (ua, ub) = (sa / na, sb / nb);
            let se2 = ua + ub;
            if !se2.is_finite() {
                // A spread too large for binary64 (values near 1e154).
                skipped += 1;
                continue;
            }
            if se2 == 0.0 {
                if ma == mb {
                    skipped += 1;
                    continue;
                }
                tests.push(EntryTest {
                    entry: e,
                    step: k,
                    statistic: f64::INFINITY,
                    df: None,
                    p: 0.0,
                    ratio: None,
                });
                continue;
            }
            // Welch–Satterthwaite degrees of freedom (a zero side drops out), in the
            // scale-free form: the squares of `ua`, `ub` would underflow near 1e-160.
            let r = ua / se2;
            let df = 1.0 / (r * r / (na - 1.0) + (1.0 - r) * (1.0 - r) / (nb - 1.0));
            let t = (ma - mb).abs() / se2.sqrt();
            if t.is_nan() {
                skipped += 1;
                continue;
            }
            tests.push(EntryTest {
                entry: e,
                step: k,
                statistic: t,
                df: Some(df),
                p: t_two_sided(t, df),
                ratio: (sb > 0.0).then(|| (sa / sb).sqrt()),
            });
        }
    }
    Comparison::new(tests, skipped)
}

/// The median of a non-empty list (the mean of the middle two for an even count).
pub fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(values: Vec<Vec<f64>>, own: Option<Vec<Vec<f64>>>) -> RunEntries {
        let own_var = match own {
            Some(o) => o.into_iter().map(Some).collect(),
            None => vec![None; values.len()],
        };
        RunEntries { values, own_var }
    }

    #[test]
    fn pair_z_is_the_difference_over_the_joint_error() {
        let a = run(vec![vec![1.0, 2.0]], Some(vec![vec![0.5, 0.0]]));
        let b = run(vec![vec![3.0, 2.0]], Some(vec![vec![1.5, 0.0]]));
        let c = pair_test(&a, &b);
        // Step 0: |1 − 3| / √2; step 1: equal with no error, skipped.
        assert_eq!(c.tests.len(), 1);
        assert_eq!(c.skipped, 1);
        assert!((c.tests[0].statistic - 2f64.sqrt()).abs() < 1e-15);
        assert!((c.tests[0].p - 2.0 * normal_sf(2f64.sqrt())).abs() < 1e-15);
        // A run claiming no error that disagrees is rejected outright.
        let d = run(vec![vec![1.0, 2.5]], Some(vec![vec![0.5, 0.0]]));
        let c = pair_test(&a, &d);
        assert_eq!(c.tests[1].p, 0.0);
        assert_eq!(c.rejected(0.01), 1);
    }

    #[test]
    fn dispersion_is_the_spread_over_the_claimed_error() {
        // Values 0, 1, 2 (s² = 1) with claimed variance 0.25: X = 2 · 1 / 0.25 = 8.
        let runs: Vec<RunEntries> = [0.0, 1.0, 2.0]
            .iter()
            .map(|&v| run(vec![vec![v]], Some(vec![vec![0.25]])))
            .collect();
        let c = dispersion_test(&runs);
        assert_eq!(c.tests.len(), 1);
        let t = c.tests[0];
        assert!((t.statistic - 8.0).abs() < 1e-12);
        assert!((t.ratio.unwrap() - 4.0).abs() < 1e-12);
        assert!(
            (t.p - (-4.0f64).exp()).abs() < 1e-12,
            "χ²(2) tail is e^(−x/2)"
        );
    }

    #[test]
    fn welch_matches_the_textbook_formula() {
        let a: Vec<RunEntries> = [1.0, 2.0, 3.0]
            .iter()
            .map(|&v| run(vec![vec![v]], None))
            .collect();
        let b: Vec<RunEntries> = [4.0, 6.0]
            .iter()
            .map(|&v| run(vec![vec![v]], None))
            .collect();
        let c = welch_test(&a, &b);
        // ma = 2, sa² = 1; mb = 5, sb² = 2: se² = 1/3 + 1, t = 3 / √(4/3).
        let t = c.tests[0];
        let se2: f64 = 1.0 / 3.0 + 1.0;
        assert!((t.statistic - 3.0 / se2.sqrt()).abs() < 1e-12);
        let df = se2 * se2 / ((1.0f64 / 3.0).powi(2) / 2.0 + 1.0);
        assert!((t.df.unwrap() - df).abs() < 1e-12);
        assert!((t.p - t_two_sided(t.statistic, df)).abs() < 1e-15);
    }

    #[test]
    fn extreme_scales_give_tests_or_skips_never_nan() {
        // Values of order 1e-200 (squares underflow) and 1e200 (squares overflow).
        for scale in [1e-200, 1e200] {
            let set = |vals: &[f64]| -> Vec<RunEntries> {
                vals.iter()
                    .map(|&v| run(vec![vec![v * scale]], Some(vec![vec![scale * scale]])))
                    .collect()
            };
            let (a, b) = (set(&[1.0, 2.0, 3.0]), set(&[1.5, 2.5, 4.0]));
            for c in [
                welch_test(&a, &b),
                dispersion_test(&a),
                pair_test(&a[0], &b[0]),
            ] {
                assert!(
                    c.tests
                        .iter()
                        .all(|t| !t.p.is_nan() && !t.statistic.is_nan())
                );
                assert_eq!(c.tests.len() + c.skipped, 1, "{scale}: {c:?}");
            }
            // Welch is scale-free: the same t and df as at scale 1.
            let w = welch_test(&a, &b).tests;
            let one = |vals: &[f64]| -> Vec<RunEntries> {
                vals.iter().map(|&v| run(vec![vec![v]], None)).collect()
            };
            let u = welch_test(&one(&[1.0, 2.0, 3.0]), &one(&[1.5, 2.5, 4.0])).tests;
            assert!((w[0].statistic - u[0].statistic).abs() < 1e-9, "{scale}");
            assert!(
                (w[0].df.unwrap() - u[0].df.unwrap()).abs() < 1e-9,
                "{scale}"
            );
        }
    }

    #[test]
    fn missing_values_are_skipped_not_tested() {
        let a = run(vec![vec![f64::NAN, 1.0]], Some(vec![vec![1.0, 1.0]]));
        let b = run(vec![vec![0.0, 1.0]], Some(vec![vec![1.0, 1.0]]));
        let c = pair_test(&a, &b);
        assert_eq!((c.tests.len(), c.skipped), (1, 1));
        assert_eq!(median(vec![3.0, 1.0, 2.0, 10.0]), Some(2.5));
        assert_eq!(median(vec![]), None);
    }
}
