//! The open engine from the outside (issue 9): a sampler and a collector written only
//! in this file run through `cito::engine`, and the quantile collector checked against
//! exact quantiles of stored paths.

use cito::engine::{PathRecord, QUANTILE_LEVELS};
use cito::model::drift::Affine;
use cito::prelude::*;
use cito::stats::MarginalHistogram;
use std::path::Path;

// ---------------------------------------------------------------------------------
// Helpers
// ---------------------------------------------------------------------------------

/// Every number of a run's per-step summaries as bits (so `-0.0 ≠ 0.0` and NaN is
/// compared too), `None` as a marker.
fn bits<A>(out: &RunOutput<A>) -> Vec<u64> {
    fn opt(v: &mut Vec<u64>, x: &Option<Vec<f64>>) {
        match x {
            Some(x) => v.extend(x.iter().map(|f| f.to_bits())),
            None => v.push(u64::MAX),
        }
    }
    let mut v = Vec::new();
    for s in &out.steps {
        v.extend([
            s.step as u64,
            s.t.to_bits(),
            s.n_paths,
            s.n_failed,
            s.ess.to_bits(),
        ]);
        opt(&mut v, &s.mean);
        opt(&mut v, &s.cov);
        opt(&mut v, &s.u_mean);
        opt(&mut v, &s.u_cov);
        for z in [s.log_z_step, s.log_z] {
            v.push(z.map_or(u64::MAX, f64::to_bits));
        }
        v.push(s.resampled.map_or(2, u64::from));
    }
    v
}

/// A 2-D affine model: a damped rotation with a constant push, correlated noise.
/// `Δt = 0.05`, `K = 100`, `x̂₀ = (1, −1)`, `Q = [[0.3, 0.1], [0.1, 0.2]]`.
fn affine_parts() -> (ModelSpec, Affine) {
    let spec = ModelSpec::new(
        vec!["x1".into(), "x2".into()],
        0.05,
        0.0,
        100,
        vec![1.0, -1.0],
        vec![0.5, 0.0, 0.0, 0.5],
        vec![0.3, 0.1, 0.1, 0.2],
    )
    .unwrap();
    let drift = Affine::new(vec![-0.5, 1.0, -1.0, -0.5], vec![0.1, 0.0]).unwrap();
    (spec, drift)
}

// ---------------------------------------------------------------------------------
// (a) A sampler written here: antithetic pairs
// ---------------------------------------------------------------------------------

/// Free paths in antithetic pairs: paths `2j` and `2j + 1` start at `x̂₀` and are
/// driven by `ε` and `−ε`, where `ε` is the stream of pair `j` (so the noise of a path
/// depends on `(seed, path)` only, whatever the block size, even when a block boundary
/// splits a pair). With `flip = false` both paths of a pair get `+ε` (the twin).
struct Antithetic {
    flip: bool,
}

struct PairBlock {
    range: BlockRange,
    m: usize,
    x: Vec<f64>,
    f: Vec<f64>,
    eps: Vec<f64>,
    pair_eps: Vec<f64>,
    /// `L √Δt`.
    b: Vec<f64>,
    first_pair: u64,
    normals: BlockNormals,
}

static ANTITHETIC: SamplerInfo = SamplerInfo {
    name: "antithetic",
    about: "free paths in antithetic pairs, started at x̂₀",
    reference: Reference::Prediction,
    interacting: false,
    control: false,
};

impl<M: Model> Sampler<M> for Antithetic {
    type Block = PairBlock;

    fn info(&self) -> &'static SamplerInfo {
        &ANTITHETIC
    }

    fn init(&self, model: &M, range: BlockRange) -> PairBlock {
        let spec = model.spec();
        let (m, n) = (spec.dim(), range.n);
        let first_pair = range.first_path / 2;
        let last_pair = (range.first_path + n as u64 - 1) / 2;
        let n_pairs = (last_pair - first_pair + 1) as usize;
        let x = (0..m)
            .flat_map(|c| std::iter::repeat_n(spec.mean0[c], n))
            .collect();
        let sq = spec.dt.sqrt();
        PairBlock {
            range,
            m,
            x,
            f: vec![0.0; m * n],
            eps: vec![0.0; m * n],
            pair_eps: vec![0.0; m * n_pairs],
            b: spec.q_chol.iter().map(|l| l * sq).collect(),
            first_pair,
            normals: BlockNormals::new(range.seed, first_pair, n_pairs),
        }
    }

    fn step(&self, model: &M, b: &mut PairBlock, k: usize, _: bool) -> Result<(), SampleError> {
        let (m, n) = (b.m, b.range.n);
        let n_pairs = b.normals.n_paths();
        b.normals.fill(m, &mut b.pair_eps);
        for i in 0..n {
            let path = b.range.first_path + i as u64;
            let j = (path / 2 - b.first_pair) as usize;
            let sign = if self.flip && path % 2 == 1 {
                -1.0
            } else {
                1.0
            };
            for c in 0..m {
                b.eps[c * n + i] = sign * b.pair_eps[c * n_pairs + j];
            }
        }
        let spec = model.spec();
        let finite =
            model
                .drift()
                .euler_block(spec.time(k), spec.dt, &b.b, &b.eps, &mut b.x, n, &mut b.f);
        assert!(finite, "the affine test model stays finite");
        Ok(())
    }

    fn report<'a>(&self, b: &'a PairBlock, _: usize) -> BlockReport<'a> {
        BlockReport::states(b.range, b.m, &b.x)
    }
}

/// The largest deviation of the ensemble mean from the noise-free Euler path
/// `x_{k+1} = x_k + f(t_k, x_k) Δt` over all steps and coordinates.
fn deviation_from_noise_free<A>(spec: &ModelSpec, drift: &Affine, out: &RunOutput<A>) -> f64 {
    let mut x = spec.mean0.clone();
    let mut f = vec![0.0; x.len()];
    let mut worst: f64 = 0.0;
    for (k, s) in out.steps.iter().enumerate() {
        let mean = s.mean.as_ref().expect("all paths live");
        for c in 0..x.len() {
            worst = worst.max((mean[c] - x[c]).abs());
        }
        drift.eval(spec.time(k), &x, &mut f);
        for c in 0..x.len() {
            x[c] += f[c] * spec.dt;
        }
    }
    worst
}

/// A sampler of this file through `run_sampler`: N = 2000 paths in blocks of 37 (odd,
/// so blocks split pairs), seed 31, K = 100, the 2-D affine model above. 1 and 2
/// threads give the same bits; the antithetic mean is the noise-free Euler path to
/// 1e-12 (exact in exact arithmetic for an affine drift started at a point); the twin
/// without the sign flip is off by far more than that (its mean is a Monte Carlo
/// estimate, sd ≈ 0.01 at the end).
#[test]
fn a_user_sampler_runs_through_the_engine() {
    let (spec, drift) = affine_parts();
    let model: ItoModel<'_, Affine, NoPotential> = ItoModel {
        spec: &spec,
        drift: &drift,
        potential: None,
    };
    let cfg = RunConfig {
        block: 37,
        ..RunConfig::new(&ANTITHETIC, 2000, 31)
    };
    let sampler = Antithetic { flip: true };
    let run_on = |t| {
        with_threads(Some(t), || {
            run_sampler(&model, &sampler, &cfg, &(), &Silent).unwrap()
        })
        .unwrap()
    };
    let one = run_on(1);
    let two = run_on(2);
    assert_eq!(one.steps.len(), 101);
    assert_eq!(bits(&one), bits(&two), "1 vs 2 threads");
    assert!(one.steps.iter().all(|s| s.n_paths == 2000));

    let dev = deviation_from_noise_free(&spec, &drift, &one);
    assert!(
        dev < 1e-12,
        "antithetic mean off the noise-free path by {dev:e}"
    );
    // The paths do spread: the covariance at the end is of order Q t.
    let cov = one.steps[100].cov.as_ref().unwrap();
    assert!(cov[0] > 0.05 && cov[3] > 0.05, "{cov:?}");

    let twin = run_sampler(&model, &Antithetic { flip: false }, &cfg, &(), &Silent).unwrap();
    let dev_twin = deviation_from_noise_free(&spec, &drift, &twin);
    assert!(
        dev_twin > 1e-4,
        "without the sign flip the mean is a Monte Carlo estimate: {dev_twin:e}"
    );
}

// ---------------------------------------------------------------------------------
// (b) A collector written here
// ---------------------------------------------------------------------------------

/// Per step: the first path of every block observed, in merge order (order-sensitive),
/// the number of blocks, and `Σ x₁²` over the live paths.
struct BlockTrace;

#[derive(Debug, Default)]
struct Trace {
    first_paths: Vec<u64>,
    blocks: u64,
    sum_x1_sq: f64,
}

impl Collector for BlockTrace {
    type Acc = Trace;
    fn empty(&self, _: usize) -> Trace {
        Trace::default()
    }
    fn observe(&self, acc: &mut Trace, _: usize, r: &BlockReport<'_>) {
        acc.first_paths.push(r.range.first_path);
        acc.blocks += 1;
        for i in 0..r.n() {
            if r.live.is_none_or(|l| l[i]) {
                acc.sum_x1_sq += r.x[i] * r.x[i];
            }
        }
    }
    fn merge(&self, acc: &mut Trace, next: Trace) {
        acc.first_paths.extend(next.first_paths);
        acc.blocks += next.blocks;
        acc.sum_x1_sq += next.sum_x1_sq;
    }
}

/// A collector of this file through `run_collecting` (the registered free sampler):
/// N = 2000 paths in blocks of 64 (32 blocks, more than one wave of 8 or 16), seed 9,
/// K = 100, the 2-D affine model. 1 and 2 threads give the same bits, the order record
/// is `0, 64, 128, …, 1984` at every step (merged in block order), and `Σ x₁²` agrees
/// with the paths kept (all of them) to 1e-9 relative.
#[test]
fn a_user_collector_is_merged_in_block_order() {
    let (spec, drift) = affine_parts();
    let model: ItoModel<'_, Affine, NoPotential> = ItoModel {
        spec: &spec,
        drift: &drift,
        potential: None,
    };
    let cfg = RunConfig {
        block: 64,
        keep_paths: 2000,
        ..RunConfig::new(registry::FREE, 2000, 9)
    };
    let run_on = |t| {
        with_threads(Some(t), || {
            run_collecting(&model, &cfg, &BlockTrace, &Silent).unwrap()
        })
        .unwrap()
    };
    let one = run_on(1);
    let two = run_on(2);
    assert_eq!(bits(&one), bits(&two));
    let expected: Vec<u64> = (0..32).map(|b| b * 64).collect();
    assert_eq!(one.collected.len(), 101);
    for (a, b) in one.collected.iter().zip(&two.collected) {
        assert_eq!(a.first_paths, expected);
        assert_eq!(a.blocks, 32);
        assert_eq!(a.first_paths, b.first_paths);
        assert_eq!(a.sum_x1_sq.to_bits(), b.sum_x1_sq.to_bits());
    }
    // The collector saw the same states as the path record.
    let rec = one.paths.as_ref().unwrap();
    let mut sums = vec![0.0; 101];
    for row in 0..rec.len() {
        let v = rec.x[0][row].unwrap();
        sums[rec.step[row] as usize] += v * v;
    }
    for (k, t) in one.collected.iter().enumerate() {
        let rel = (t.sum_x1_sq - sums[k]).abs() / sums[k];
        assert!(rel < 1e-9, "step {k}: {} vs {}", t.sum_x1_sq, sums[k]);
    }
}

// ---------------------------------------------------------------------------------
// (c) Quantiles against exact quantiles of the stored paths
// ---------------------------------------------------------------------------------

/// Runs `cfg` on a scenario's model with the quantile collector (100 bins).
struct WithQuantiles<'a>(&'a RunConfig);

impl ModelVisitor for WithQuantiles<'_> {
    type Output = (Vec<MarginalHistogram>, PathRecord);
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        let q = quantile_collector(model, self.0, 100).unwrap();
        let out = run_collecting(model, self.0, &q, &Silent).unwrap();
        (out.collected, out.paths.expect("paths kept"))
    }
}

/// The exact (weighted) sample quantile `inf {x : F(x) ≥ p}` of `(value, weight)`.
fn exact_quantile(points: &mut [(f64, f64)], p: f64) -> f64 {
    points.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = points.iter().map(|v| v.1).sum();
    let target = p * total;
    let mut cum = 0.0;
    for &(x, w) in points.iter() {
        cum += w;
        if w > 0.0 && cum >= target {
            return x;
        }
    }
    points.last().expect("non-empty").0
}

/// `(quantiles read, quantiles missing, quantiles off by more than a bin width)` of the
/// histograms against the record with every state value shifted by `shift` bin widths.
fn compare(hists: &[MarginalHistogram], rec: &PathRecord, shift: f64) -> (usize, usize, usize) {
    let m = rec.dim();
    // Per step, per coordinate: (value, relative weight) of every live path.
    let mut points = vec![vec![Vec::new(); m]; hists.len()];
    for row in 0..rec.len() {
        let k = rec.step[row] as usize;
        let log_w = rec.log_w.as_ref().map_or(Some(0.0), |w| w[row]);
        let Some(log_w) = log_w else { continue };
        for c in 0..m {
            if let Some(v) = rec.x[c][row] {
                points[k][c].push((v + shift * hists[k].bin_width(c), log_w));
            }
        }
    }
    let (mut read, mut missing, mut bad) = (0, 0, 0);
    for (k, h) in hists.iter().enumerate() {
        let q = Quantiles::read(h);
        for c in 0..m {
            let pts = &mut points[k][c];
            let max = pts.iter().map(|v| v.1).fold(f64::NEG_INFINITY, f64::max);
            for v in pts.iter_mut() {
                v.1 = (v.1 - max).exp();
            }
            for (l, &p) in QUANTILE_LEVELS.iter().enumerate() {
                let Some(hq) = q[c][l] else {
                    missing += 1;
                    continue;
                };
                read += 1;
                let exact = exact_quantile(pts, p);
                let tol = h.bin_width(c) * (1.0 + 1e-9);
                if (hq - exact).abs() > tol {
                    bad += 1;
                }
            }
        }
    }
    (read, missing, bad)
}

fn double_well(steps: usize) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/scenarios/paper-double-well.toml");
    Scenario::load(
        &path,
        &LoadOptions {
            steps: Some(steps),
            observations: None,
            ..Default::default()
        },
    )
    .unwrap()
}

/// The quantile collector on `data/scenarios/paper-double-well.toml` cut to K = 200
/// steps, N = 3000 paths in blocks of 1000 (the bins come from block 0 only), every
/// path kept. Free (seed 5) and weighted (seed 6, the double well's weights, resampled
/// at ESS < N/2): at every step and coordinate each quantile read lies within one bin
/// width of the exact (weighted) quantile of the stored paths, and at least 90 % are
/// read (not in the pilot's underflow or overflow). The twin: against the record
/// shifted by 3 bin widths, every quantile read is off.
#[test]
fn quantiles_agree_with_the_stored_paths() {
    let scenario = double_well(200);
    for (sampler, seed) in [(registry::FREE, 5), (registry::WEIGHTED, 6)] {
        let cfg = RunConfig {
            block: 1000,
            keep_paths: 3000,
            ..RunConfig::new(sampler, 3000, seed)
        };
        let (hists, rec) = scenario.visit(WithQuantiles(&cfg));
        assert_eq!(hists.len(), 201);
        let (read, missing, bad) = compare(&hists, &rec, 0.0);
        let total = read + missing;
        assert_eq!(total, 201 * 2 * 5);
        assert_eq!(bad, 0, "{}: {bad} of {read} quantiles off", sampler.name);
        assert!(
            read as f64 >= 0.9 * total as f64,
            "{}: only {read} of {total} quantiles read",
            sampler.name
        );
        let (read_s, _, bad_s) = compare(&hists, &rec, 3.0);
        assert_eq!(
            bad_s, read_s,
            "{}: a shifted record must not match",
            sampler.name
        );
    }
}
