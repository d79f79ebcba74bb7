//! The closed-loop lane kernel (const-generic in `(m, n)`, chunks of paths) against
//! the per-path kernel, bit for bit: the same block stepped by both gives the same
//! states, path covariances, controls and live paths at every step, including the
//! padded last chunk (blocks whose size is not a multiple of the chunk), failed paths
//! (a log barrier that some paths leave) and `m = 2` with a scalar residual.
//!
//! Not statistical: the two kernels run the same arithmetic in the same order, so any
//! difference in any bit fails the test.

use cito_model::drift::Affine;
use cito_model::potential::{LogBarrier, QuadraticTarget, Target};
use cito_model::{At, ItoModel, Model, ModelSpec, Potential};
use cito_samplers::closed_loop::{ClosedLoop, ClosedLoopBlock};
use cito_samplers::{BlockRange, Sampler};

/// SplitMix64: the test's reproducible numbers in `[-1, 1)`.
struct Numbers(u64);

impl Numbers {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// A random symmetric positive-definite `m × m` matrix `B Bᵀ / m + floor I`, scaled.
fn spd(r: &mut Numbers, m: usize, scale: f64, floor: f64) -> Vec<f64> {
    let b: Vec<f64> = (0..m * m).map(|_| r.next()).collect();
    let mut a = vec![0.0; m * m];
    for i in 0..m {
        for j in 0..m {
            let s: f64 = (0..m).map(|k| b[i * m + k] * b[j * m + k]).sum();
            a[i * m + j] = scale * (s / m as f64 + if i == j { floor } else { 0.0 });
        }
    }
    a
}

fn spec(r: &mut Numbers, m: usize, dt: f64, mean: f64) -> ModelSpec {
    let names = (1..=m).map(|i| format!("x{i}")).collect();
    let mean0 = (0..m).map(|_| mean + 0.3 * r.next()).collect();
    let cov0 = spd(r, m, 0.2, 0.5);
    let q = spd(r, m, 0.02, 0.3);
    ModelSpec::new(names, dt, 0.0, 100, mean0, cov0, q).unwrap()
}

/// A stable random affine drift.
fn drift(r: &mut Numbers, m: usize) -> Affine {
    let a = (0..m * m)
        .map(|k| 0.08 * r.next() - if k % (m + 1) == 0 { 0.15 } else { 0.0 })
        .collect();
    let b = (0..m).map(|_| 0.02 * r.next()).collect();
    Affine::new(a, b).unwrap()
}

/// Steps a block of `n` paths with the batched kernel and a copy of it with the
/// per-path kernel, comparing every bit after every step; returns the failed paths.
fn compare<M: Model>(label: &str, model: &M, n: usize, steps: usize) -> u64 {
    let sampler = ClosedLoop::new(model, true).unwrap();
    let range = BlockRange {
        seed: 20261220,
        first_path: 1000,
        n,
    };
    let mut batched: ClosedLoopBlock = sampler.init(model, range);
    let mut per_path = batched.clone();
    per_path.use_per_path_kernel();
    for k in 0..steps {
        sampler.step(model, &mut batched, k, false).unwrap();
        sampler.step(model, &mut per_path, k, false).unwrap();
        let (a, b) = (batched.raw_state(), per_path.raw_state());
        assert_eq!(a.3, b.3, "{label}: live paths after step {k}");
        for (what, x, y) in [("x", a.0, b.0), ("P", a.1, b.1), ("u", a.2, b.2)] {
            for (i, (u, v)) in x.iter().zip(y).enumerate() {
                assert!(
                    u.to_bits() == v.to_bits() || (u.is_nan() && v.is_nan()),
                    "{label}: {what}[{i}] after step {k}: batched {u:e}, per path {v:e}"
                );
            }
        }
    }
    let failed = Sampler::<M>::report(&sampler, &batched, steps).n_failed;
    assert_eq!(
        failed,
        Sampler::<M>::report(&sampler, &per_path, steps).n_failed
    );
    failed
}

#[test]
fn lane_kernel_is_the_per_path_kernel_bit_for_bit_for_every_small_dimension() {
    let mut r = Numbers(7);
    for m in 3..=8 {
        for dt in [1.0, 0.3] {
            let spec = spec(&mut r, m, dt, 0.4);
            let f = drift(&mut r, m);
            let target = (0..m).map(|_| r.next()).collect();
            let pot =
                QuadraticTarget::new(Target::Constant(target), spd(&mut r, m, 5.0, 1.0)).unwrap();
            let model = ItoModel {
                spec: &spec,
                drift: &f,
                potential: Some(&pot),
            };
            // 37 paths: four full chunks and a padded one.
            compare(&format!("m = {m}, Δt = {dt}"), &model, 37, 30);
        }
    }
}

#[test]
fn lane_kernel_fails_the_same_paths_as_the_per_path_kernel() {
    // A strong log barrier −aᵀ ln x near the boundary: paths that step out of the
    // positive orthant fail (domain), at the same step in both kernels.
    let mut r = Numbers(11);
    for m in [3, 5] {
        let spec = spec(&mut r, m, 1.0, 0.6);
        let f = drift(&mut r, m);
        let pot = LogBarrier::new(vec![0.2; m]).unwrap();
        let model = ItoModel {
            spec: &spec,
            drift: &f,
            potential: Some(&pot),
        };
        let failed = compare(&format!("log barrier, m = {m}"), &model, 61, 4);
        assert!(
            failed > 0 && failed < 61,
            "m = {m}: the case should fail some paths, not {failed} of 61"
        );
    }
}

/// `l = c·x − d`, `V = ½ w l²`: a scalar residual of a 2-D state.
#[derive(Debug)]
struct Line {
    c: [f64; 2],
    d: f64,
    w: f64,
}

impl Potential for Line {
    fn residual_dim(&self) -> usize {
        1
    }
    fn residual(&self, _: At, x: &[f64], l: &mut [f64]) {
        l[0] = self.c[0] * x[0] + self.c[1] * x[1] - self.d;
    }
    fn residual_jacobian(&self, _: At, _: &[f64], out: &mut [f64]) {
        out.copy_from_slice(&self.c);
    }
    fn residual_curvature(&self, _: At, _: &[f64], _: &[f64], out: &mut [f64]) {
        out.fill(0.0);
    }
    fn value(&self, _: At, l: &[f64]) -> f64 {
        0.5 * self.w * l[0] * l[0]
    }
    fn gradient(&self, _: At, l: &[f64], out: &mut [f64]) {
        out[0] = self.w * l[0];
    }
    fn hessian(&self, _: At, _: &[f64], out: &mut [f64]) {
        out[0] = self.w;
    }
}

#[test]
fn lane_kernel_with_a_scalar_residual_is_the_per_path_kernel() {
    let mut r = Numbers(13);
    let spec = spec(&mut r, 2, 0.5, 0.0);
    let f = drift(&mut r, 2);
    let pot = Line {
        c: [0.7, -1.2],
        d: 0.3,
        w: 40.0,
    };
    let model = ItoModel {
        spec: &spec,
        drift: &f,
        potential: Some(&pot),
    };
    compare("m = 2, n = 1", &model, 19, 40);
}

/// The batched 2-D kernel (`m = n = p = 2`, `closed_loop/riccati2.rs`) writes every
/// lane's new state in place and restores the lanes that failed: a path that fails a
/// step keeps the state, covariance and control it had before it, bit for bit, while
/// the paths that stay live move. (Its rounding is not the per-path kernel's, so this
/// is checked against the block itself, step by step.)
#[test]
fn two_dimensional_kernel_keeps_the_state_of_the_paths_that_fail() {
    let mut r = Numbers(17);
    let spec = spec(&mut r, 2, 1.0, 0.6);
    let f = drift(&mut r, 2);
    let pot = LogBarrier::new(vec![0.2; 2]).unwrap();
    let model = ItoModel {
        spec: &spec,
        drift: &f,
        potential: Some(&pot),
    };
    let sampler = ClosedLoop::new(&model, true).unwrap();
    // 300 paths: two full chunks of 128 and a short one.
    let n = 300;
    let range = BlockRange {
        seed: 20261224,
        first_path: 0,
        n,
    };
    let mut block: ClosedLoopBlock = sampler.init(&model, range);
    let (mut failed, mut moved) = (0, 0);
    for k in 0..6 {
        let before: Vec<Vec<f64>> = {
            let s = block.raw_state();
            vec![s.0.to_vec(), s.1.to_vec(), s.2.to_vec()]
        };
        let live_before = block.raw_state().3.to_vec();
        sampler.step(&model, &mut block, k, false).unwrap();
        let s = block.raw_state();
        for i in (0..n).filter(|&i| live_before[i]) {
            let same = [s.0, s.1, s.2].iter().zip(&before).all(|(now, was)| {
                (0..now.len() / n).all(|c| now[c * n + i].to_bits() == was[c * n + i].to_bits())
            });
            if s.3[i] {
                moved += usize::from(!same);
            } else {
                assert!(same, "path {i} failed at step {k} but its state changed");
                failed += 1;
            }
        }
    }
    assert!(
        failed > 0 && failed < n,
        "the case should fail some paths, not {failed} of {n}"
    );
    assert!(moved > 0, "the live paths should move");
}
