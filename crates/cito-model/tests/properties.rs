//! The model properties every built-in reports (MODEL.md §5: affine drift, affine
//! residual, quadratic `V`, constant `Σ_ν`) checked numerically at sample points: a
//! `true` must hold everywhere (a constant Jacobian that predicts every difference, a
//! constant Hessian that gives `V` exactly), and the built-ins' `false` must be a real
//! failure somewhere (not just the conservative default). Tolerances are relative
//! 1e-9: exact properties hold to rounding (~1e-13), the failures differ at O(1).

use cito_model::drift::{Affine, LimitCycle};
use cito_model::potential::{
    DoubleWell, LinearMeasurement, LogBarrier, Observation, QuadraticTarget, RangeBearing, Ranges,
    Target,
};
use cito_model::{At, Drift, ItoModel, LoadOptions, Model, ModelSpec, Potential, Scenario};
use std::path::Path;

const TOL: f64 = 1e-9;

fn close(a: &[f64], b: &[f64]) -> bool {
    let scale = a.iter().chain(b).fold(1.0f64, |s, v| s.max(v.abs()));
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= TOL * scale)
}

/// States of dimension `m` (all coordinates positive, inside the barrier's domain).
fn states(m: usize) -> Vec<Vec<f64>> {
    [0.5, 1.7, 0.05, 3.0]
        .iter()
        .enumerate()
        .map(|(i, s)| (0..m).map(|c| s + 0.3 * (c * (i + 1)) as f64).collect())
        .collect()
}

/// Whether `J_f` is the same at every state and time and predicts `f(x₂) − f(x₁)`.
fn drift_is_affine(d: &impl Drift) -> bool {
    let m = d.dim();
    let xs = states(m);
    let mut affine = true;
    for t in [0.0, 314.0] {
        let (mut j0, mut j, mut f0, mut f) = (
            vec![0.0; m * m],
            vec![0.0; m * m],
            vec![0.0; m],
            vec![0.0; m],
        );
        d.jacobian(t, &xs[0], &mut j0);
        d.eval(t, &xs[0], &mut f0);
        for x in &xs[1..] {
            d.jacobian(t, x, &mut j);
            d.eval(t, x, &mut f);
            let predicted: Vec<f64> = (0..m)
                .map(|a| {
                    f0[a]
                        + (0..m)
                            .map(|b| j0[a * m + b] * (x[b] - xs[0][b]))
                            .sum::<f64>()
                })
                .collect();
            affine &= close(&j, &j0) && close(&f, &predicted);
        }
    }
    affine
}

/// The three potential properties measured at `at` over `states(m)`: (affine
/// residual, quadratic V, constant Σ_ν).
fn measured(p: &impl Potential, m: usize, at: At) -> (bool, bool, bool) {
    let n = p.residual_dim();
    let xs = states(m);
    let residual = |x: &[f64]| {
        let mut l = vec![0.0; n];
        p.residual(at, x, &mut l);
        l
    };
    let jac = |x: &[f64]| {
        let mut j = vec![0.0; n * m];
        p.residual_jacobian(at, x, &mut j);
        j
    };
    let hess = |l: &[f64]| {
        let mut w = vec![0.0; n * n];
        p.hessian(at, l, &mut w);
        w
    };
    // Affine residual: one ∂l/∂x predicts every difference, and C = 0 for any g.
    let (l0, j0) = (residual(&xs[0]), jac(&xs[0]));
    let mut affine = true;
    for x in &xs[1..] {
        let predicted: Vec<f64> = (0..n)
            .map(|a| {
                l0[a]
                    + (0..m)
                        .map(|b| j0[a * m + b] * (x[b] - xs[0][b]))
                        .sum::<f64>()
            })
            .collect();
        let mut c = vec![0.0; m * m];
        p.residual_curvature(at, x, &vec![1.0; n], &mut c);
        affine &= close(&jac(x), &j0) && close(&residual(x), &predicted);
        affine &= c.iter().all(|v| *v == 0.0);
    }
    // Quadratic V: one Hessian at every l, and V(l) = V(l₀) + gᵀδ + ½ δᵀ W δ exactly.
    let ls: Vec<Vec<f64>> = xs.iter().map(|x| residual(x)).collect();
    let (w0, v0) = (hess(&ls[0]), p.value(at, &ls[0]));
    let mut g0 = vec![0.0; n];
    p.gradient(at, &ls[0], &mut g0);
    let mut quadratic = true;
    for l in &ls[1..] {
        let d: Vec<f64> = l.iter().zip(&ls[0]).map(|(a, b)| a - b).collect();
        let mut q = v0;
        for a in 0..n {
            q += g0[a] * d[a];
            for b in 0..n {
                q += 0.5 * d[a] * w0[a * n + b] * d[b];
            }
        }
        quadratic &= close(&hess(l), &w0) && close(&[p.value(at, l)], &[q]);
    }
    // Constant Σ_ν: the Hessian at the residual of every state is the same.
    let constant = ls.iter().all(|l| close(&hess(l), &w0));
    (affine, quadratic, constant)
}

/// The reported properties of `p` equal the measured ones, at two times.
fn check_potential(name: &str, p: &impl Potential, m: usize) {
    let reported = (
        p.residual_is_affine(),
        p.value_is_quadratic(),
        p.sigma_nu_is_constant(),
    );
    for at in [At { step: 1, t: 1.0 }, At { step: 2, t: 2600.0 }] {
        assert_eq!(
            reported,
            measured(p, m, at),
            "{name} at t = {}: reported (affine l, quadratic V, constant Σ_ν) vs measured",
            at.t
        );
    }
}

#[test]
fn drifts_report_whether_they_are_affine() {
    let affine = Affine::new(
        vec![-0.5, 0.2, 0.1, 0.3, -0.4, 0.0, 0.0, 0.7, -1.0],
        vec![0.1, -0.2, 0.3],
    )
    .unwrap();
    assert!(affine.is_affine());
    assert!(drift_is_affine(&affine));
    let cycle = LimitCycle::paper();
    assert!(!cycle.is_affine());
    assert!(!drift_is_affine(&cycle), "the limit cycle's J_f varies");
}

fn y() -> Vec<f64> {
    // Steps 0, 1, 2 observed (2 components).
    vec![0.0, 0.0, 3.4, 0.1, 2.0, -0.3]
}

#[test]
fn potentials_report_their_properties() {
    let w = vec![400.0, 30.0, 30.0, 1000.0];
    let tanh = Target::Tanh {
        scale: vec![0.2, 0.3],
        rate: 0.01,
        center: 2500.0,
    };
    let target = QuadraticTarget::new(Target::Constant(vec![0.2, -0.1]), w.clone()).unwrap();
    check_potential("quadratic target", &target, 2);
    let moving = QuadraticTarget::new(tanh.clone(), w.clone()).unwrap();
    check_potential("quadratic target (tanh)", &moving, 2);
    assert_eq!(
        (target.residual_is_affine(), target.value_is_quadratic()),
        (true, true)
    );

    let barrier = LogBarrier::new(vec![10.0, 4.0]).unwrap();
    check_potential("log barrier", &barrier, 2);
    assert!(barrier.residual_is_affine() && !barrier.value_is_quadratic());
    assert!(!barrier.sigma_nu_is_constant(), "Σ_ν = diag(l² / a)");

    let well = DoubleWell::new(tanh, w.clone()).unwrap();
    check_potential("double well", &well, 2);
    assert!(!well.residual_is_affine(), "l = x² − d² is not affine");
    assert!(well.value_is_quadratic() && well.sigma_nu_is_constant());

    let linear = Observation::new(
        LinearMeasurement::new(2, 3, vec![1.0, 0.0, 0.5, 0.0, 2.0, -1.0]).unwrap(),
        w.clone(),
        y(),
    )
    .unwrap();
    check_potential("linear observation", &linear, 3);
    assert!(linear.residual_is_affine() && linear.value_is_quadratic());

    let bearing =
        Observation::new(RangeBearing::new(2, [-3.0, 0.0]).unwrap(), w.clone(), y()).unwrap();
    check_potential("range-bearing observation", &bearing, 2);
    assert!(!bearing.residual_is_affine() && bearing.sigma_nu_is_constant());

    let ranges = Observation::new(
        Ranges::new(3, vec![[-3.0, 0.0], [0.0, 4.0]]).unwrap(),
        w,
        y(),
    )
    .unwrap();
    check_potential("range observation", &ranges, 3);
    assert!(!ranges.residual_is_affine());
}

/// A linear measurement with an angle component is wrapped, so not affine.
#[test]
fn a_wrapped_linear_measurement_is_not_affine() {
    struct Heading;
    impl cito_model::potential::Measurement for Heading {
        fn dim(&self) -> usize {
            1
        }
        fn eval(&self, x: &[f64], out: &mut [f64]) {
            out[0] = x[0];
        }
        fn jacobian(&self, _: &[f64], out: &mut [f64]) {
            out[0] = 1.0;
        }
        fn curvature(&self, _: &[f64], _: &[f64], out: &mut [f64]) {
            out[0] = 0.0;
        }
        fn is_angle(&self, _: usize) -> bool {
            true
        }
        fn is_linear(&self) -> bool {
            true
        }
    }
    let p = Observation::new(Heading, vec![1.0], vec![0.0, 0.0]).unwrap();
    assert!(!p.residual_is_affine());
    assert!(p.value_is_quadratic());
}

#[test]
fn linear_gaussian_models_are_recognised() {
    let spec = ModelSpec::new(
        vec!["a".into(), "b".into()],
        1.0,
        0.0,
        10,
        vec![0.5, 0.5],
        vec![1.0, 0.0, 0.0, 1.0],
        vec![1e-3, 0.0, 0.0, 1e-3],
    )
    .unwrap();
    let affine = Affine::new(vec![-0.1, 0.0, 0.0, -0.1], vec![0.0, 0.0]).unwrap();
    let cycle = LimitCycle::paper();
    let target =
        QuadraticTarget::new(Target::Constant(vec![0.2, -0.1]), vec![1e3, 0.0, 0.0, 1e4]).unwrap();
    let barrier = LogBarrier::new(vec![10.0, 10.0]).unwrap();
    fn model<'a, D: Drift, P: Potential>(
        spec: &'a ModelSpec,
        drift: &'a D,
        potential: Option<&'a P>,
    ) -> ItoModel<'a, D, P> {
        ItoModel {
            spec,
            drift,
            potential,
        }
    }
    assert!(model(&spec, &affine, Some(&target)).is_linear_gaussian());
    assert!(model(&spec, &affine, None::<&QuadraticTarget>).is_linear_gaussian());
    assert!(!model(&spec, &affine, Some(&barrier)).is_linear_gaussian());
    assert!(!model(&spec, &cycle, Some(&target)).is_linear_gaussian());
}

/// `Scenario::is_linear_gaussian` from the properties gives the table it gave when it
/// matched on the built-in enums (affine drift with no potential, a quadratic target
/// or a linear observation).
#[test]
fn scenario_files_linear_gaussian() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/scenarios");
    for (file, want) in [
        ("linear-free.toml", true),
        ("linear-target.toml", true),
        ("linear-4d-target.toml", true),
        ("paper-free.toml", false),
        ("paper-quadratic-target.toml", false),
        ("paper-log-barrier.toml", false),
        ("paper-double-well.toml", false),
        ("paper-ekf.toml", false),
    ] {
        let s = Scenario::load(&dir.join(file), &LoadOptions::default()).unwrap();
        assert_eq!(s.is_linear_gaussian(), want, "{file}");
    }
}
