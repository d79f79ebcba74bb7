//! The samplers with a time-dependent diffusion covariance `Q(t)`
//! ([`cito_model::DiffusionSchedule`]): the step `k → k + 1` uses `Q(t_k)`.
//!
//! * A schedule that returns the constant `c Q₀` (`c = 3`) gives bit-identical
//!   per-step statistics (and states, weights, controls) to the model with the constant
//!   `q = c Q₀` and no schedule, for the free, weighted, closed-loop (batched 2-D and
//!   general 3-D kernels) samplers and the backward Monte Carlo; the twin with `q = Q₀`
//!   differs, so the comparison can fail.
//! * With `Q(t) = Q₀ (1 + 0.5 sin t)`, each step `k` of a block equals, bit for bit,
//!   the same step of a clone of the block under the constant schedule `Q(t_k)`: the
//!   schedule is read at the right time in every sampler.
//!
//! Everything here is deterministic (fixed seeds), no statistical tolerance.

use cito_model::drift::Affine;
use cito_model::potential::{QuadraticTarget, Target};
use cito_model::terminal::Terminal;
use cito_model::{DiffusionSchedule, ItoModel, Model, ModelSpec};
use cito_samplers::backward::{Start, expect_block};
use cito_samplers::closed_loop::ClosedLoop;
use cito_samplers::free::Free;
use cito_samplers::weighted::Weighted;
use cito_samplers::{BlockRange, BlockReport, Sampler};

const C: f64 = 3.0;
const SEED: u64 = 20261215;
const STEPS: usize = 30;
const N: usize = 37;

fn q0(m: usize) -> Vec<f64> {
    match m {
        2 => vec![0.3, 0.1, 0.1, 0.2],
        3 => vec![0.3, 0.1, 0.0, 0.1, 0.2, 0.05, 0.0, 0.05, 0.25],
        _ => unreachable!(),
    }
}

fn scaled(q: &[f64], c: f64) -> Vec<f64> {
    q.iter().map(|v| v * c).collect()
}

/// A spec of dimension `m` with constant `q` (and the given schedule, which must
/// return `q` at `t_0`).
fn spec(m: usize, q: Vec<f64>, schedule: Option<DiffusionSchedule>) -> ModelSpec {
    let names = (0..m).map(|i| format!("x{i}")).collect();
    let mut cov0 = vec![0.0; m * m];
    for i in 0..m {
        cov0[i * m + i] = 0.2 + 0.1 * i as f64;
    }
    let mean0 = (0..m).map(|i| 0.5 - 0.3 * i as f64).collect();
    let mut s = ModelSpec::new(names, 0.05, 0.2, STEPS, mean0, cov0, q).expect("valid spec");
    s.diffusion_schedule = schedule;
    s.check_diffusion_schedule().expect("valid schedule");
    s
}

fn constant_schedule(q: Vec<f64>) -> DiffusionSchedule {
    DiffusionSchedule::new(format!("constant {q:?}"), move |_, out: &mut [f64]| {
        out.copy_from_slice(&q)
    })
}

fn sine_schedule(m: usize) -> DiffusionSchedule {
    let q = q0(m);
    DiffusionSchedule::new("Q0 (1 + 0.5 sin t)", move |t, out: &mut [f64]| {
        let s = 1.0 + 0.5 * t.sin();
        for (o, v) in out.iter_mut().zip(&q) {
            *o = v * s;
        }
    })
}

fn drift(m: usize) -> Affine {
    match m {
        2 => Affine::new(vec![-0.4, 0.7, -0.9, -0.2], vec![0.1, -0.05]).unwrap(),
        3 => Affine::new(
            vec![-0.5, 0.2, 0.0, -0.1, -0.3, 0.4, 0.0, -0.2, -0.6],
            vec![0.05, 0.0, -0.1],
        )
        .unwrap(),
        _ => unreachable!(),
    }
}

fn target(m: usize) -> QuadraticTarget {
    let mut w = vec![0.0; m * m];
    for i in 0..m {
        w[i * m + i] = 4.0 + i as f64;
    }
    QuadraticTarget::new(
        Target::Constant((0..m).map(|i| 0.3 - 0.2 * i as f64).collect()),
        w,
    )
    .unwrap()
}

/// What the statistics see of a block at one step, as bits: per coordinate the
/// weighted sums of `x` and `x²` over live paths, the total weight, the controls' sums,
/// the failure count, then every state, weight and control themselves.
fn statistics(r: &BlockReport<'_>) -> Vec<u64> {
    let (m, n) = (r.m, r.n());
    let live = |i: usize| r.live.is_none_or(|l| l[i]);
    let w = |i: usize| r.weights.map_or(1.0, |w| w.linear[i]);
    let mut out = Vec::new();
    let mut total = 0.0;
    for i in (0..n).filter(|&i| live(i)) {
        total += w(i);
    }
    out.push(total);
    for c in 0..m {
        let (mut s1, mut s2) = (0.0, 0.0);
        for i in (0..n).filter(|&i| live(i)) {
            let x = r.x[c * n + i];
            s1 += w(i) * x;
            s2 += w(i) * x * x;
        }
        out.extend([s1 / total, s2 / total]);
    }
    if let Some(u) = r.control {
        for c in 0..u.len() / n {
            out.push((0..n).filter(|&i| live(i)).map(|i| u[c * n + i]).sum());
        }
        out.extend_from_slice(u);
    }
    if let Some(w) = r.weights {
        out.push(w.log_max);
        out.push(w.log_sum_in);
        out.extend_from_slice(w.log);
        out.extend_from_slice(w.linear);
    }
    out.push(r.n_failed as f64);
    out.extend_from_slice(r.x);
    out.into_iter().map(f64::to_bits).collect()
}

/// The statistics of every step `0 … K` of one block.
fn run<M: Model, S: Sampler<M>>(sampler: &S, model: &M) -> Vec<Vec<u64>> {
    let range = BlockRange {
        seed: SEED,
        first_path: 5,
        n: N,
    };
    let mut block = sampler.init(model, range);
    let mut rows = vec![statistics(&sampler.report(&block, 0))];
    for k in 0..model.spec().steps {
        sampler.step(model, &mut block, k, false).unwrap();
        rows.push(statistics(&sampler.report(&block, k + 1)));
    }
    rows
}

/// The three specs of the identity test: schedule `c Q₀`, constant `c Q₀`, constant `Q₀`.
fn three_specs(m: usize) -> [ModelSpec; 3] {
    let cq = scaled(&q0(m), C);
    [
        spec(m, cq.clone(), Some(constant_schedule(cq.clone()))),
        spec(m, cq, None),
        spec(m, q0(m), None),
    ]
}

/// `run` of `sampler` on the three specs: the scheduled run equals the constant `c Q₀`
/// run bit for bit and differs from the `Q₀` run.
fn assert_schedule_is_constant_q<S>(
    name: &str,
    m: usize,
    with_potential: bool,
    make: impl Fn(&ItoModel<'_, Affine, QuadraticTarget>) -> S,
) where
    S: for<'a> Sampler<ItoModel<'a, Affine, QuadraticTarget>>,
{
    let specs = three_specs(m);
    let (d, p) = (drift(m), target(m));
    let rows: Vec<_> = specs
        .iter()
        .map(|spec| {
            let model = ItoModel {
                spec,
                drift: &d,
                potential: with_potential.then_some(&p),
            };
            run(&make(&model), &model)
        })
        .collect();
    assert_eq!(rows[0].len(), STEPS + 1);
    for k in 0..=STEPS {
        assert!(
            rows[0][k] == rows[1][k],
            "{name}: step {k}: the schedule c Q0 differs from the constant q = c Q0"
        );
    }
    assert!(
        rows[0] != rows[2],
        "{name}: the twin with q = Q0 should differ"
    );
    // The first step already differs (the paths start alike).
    assert_eq!(rows[0][0], rows[2][0], "{name}: step 0");
    assert_ne!(rows[0][1], rows[2][1], "{name}: step 1");
}

#[test]
fn free_constant_schedule_equals_constant_q() {
    assert_schedule_is_constant_q("free", 2, false, |_| Free);
    assert_schedule_is_constant_q("free 3-D", 3, false, |_| Free);
}

#[test]
fn weighted_constant_schedule_equals_constant_q() {
    assert_schedule_is_constant_q("weighted", 2, true, |_| Weighted);
}

#[test]
fn closed_loop_constant_schedule_equals_constant_q() {
    // m = n = p = 2: the batched kernel; m = 3: the general per-path kernel.
    assert_schedule_is_constant_q("closed-loop 2-D", 2, true, |model| {
        ClosedLoop::new(model, false).unwrap()
    });
    assert_schedule_is_constant_q("closed-loop 3-D", 3, true, |model| {
        ClosedLoop::new(model, false).unwrap()
    });
}

#[test]
fn backward_constant_schedule_equals_constant_q() {
    let specs = three_specs(2);
    let (d, p) = (drift(2), target(2));
    let terminal = Terminal::Product(vec![0, 1]);
    let est: Vec<_> = specs
        .iter()
        .map(|spec| {
            let model = ItoModel {
                spec,
                drift: &d,
                potential: Some(&p),
            };
            expect_block(&model, &terminal, Start::Point(&[0.3, -0.2]), SEED, 1, 0, N)
        })
        .collect();
    assert_eq!(est[0], est[1], "the schedule c Q0 vs the constant q = c Q0");
    assert_ne!(est[0], est[1 + 1], "the twin with q = Q0 should differ");
}

/// Step `k` of a block under `Q(t) = Q₀ (1 + 0.5 sin t)` equals step `k` of a clone
/// of the block under the model whose schedule is the constant `Q(t_k)`, bit for bit,
/// at every `k`; and differs from the clone under the constant `Q(t_{k+1})` (the
/// schedule is read at `t_k`). The clones' models have a schedule too because the free
/// and weighted blocks keep the noise factor `B` of the last step: a model without a
/// schedule would keep using it.
fn assert_step_uses_q_at_t_k<S, B>(
    name: &str,
    m: usize,
    with_potential: bool,
    make: impl Fn(&ItoModel<'_, Affine, QuadraticTarget>) -> S,
) where
    S: for<'a> Sampler<ItoModel<'a, Affine, QuadraticTarget>, Block = B>,
    B: Clone,
{
    let schedule = sine_schedule(m);
    let (d, p) = (drift(m), target(m));
    let potential = with_potential.then_some(&p);
    let at = |k: usize, base: &ModelSpec| {
        let mut q = vec![0.0; m * m];
        schedule.eval(base.time(k), &mut q);
        q
    };
    let probe = spec(m, q0(m), None);
    let scheduled = spec(m, at(0, &probe), Some(schedule.clone()));
    let model = ItoModel {
        spec: &scheduled,
        drift: &d,
        potential,
    };
    let sampler = make(&model);
    let range = BlockRange {
        seed: SEED,
        first_path: 0,
        n: N,
    };
    let mut block = sampler.init(&model, range);
    for k in 0..STEPS {
        let (mut same, mut later) = (block.clone(), block.clone());
        sampler.step(&model, &mut block, k, false).unwrap();
        let got = statistics(&sampler.report(&block, k + 1));
        for (b, j, equal) in [(&mut same, k, true), (&mut later, k + 1, false)] {
            let q = at(j, &scheduled);
            let fixed = spec(m, q.clone(), Some(constant_schedule(q)));
            let model_j = ItoModel {
                spec: &fixed,
                drift: &d,
                potential,
            };
            // The sampler's per-run constants do not depend on Q.
            sampler.step(&model_j, b, k, false).unwrap();
            let want = statistics(&sampler.report(b, k + 1));
            assert_eq!(
                got == want,
                equal,
                "{name}: step {k} against the constant Q(t_{j}): expected equal = {equal}"
            );
        }
    }
}

#[test]
fn every_sampler_step_uses_q_at_t_k() {
    assert_step_uses_q_at_t_k("free", 2, false, |_| Free);
    assert_step_uses_q_at_t_k("weighted", 2, true, |_| Weighted);
    assert_step_uses_q_at_t_k("closed-loop 2-D", 2, true, |model| {
        ClosedLoop::new(model, false).unwrap()
    });
    assert_step_uses_q_at_t_k("closed-loop 3-D", 3, true, |model| {
        ClosedLoop::new(model, false).unwrap()
    });
}
