//! Every hand-written Jacobian and Hessian of the built-ins against central finite
//! differences (relative tolerance 1e-6 with step 1e-6; the truncation error is
//! O(h²) ≈ 1e-12 and rounding ≈ 1e-10, so a wrong sign or factor of 2 fails).

use cito_model::drift::{Affine, LimitCycle};
use cito_model::potential::{
    DoubleWell, LinearMeasurement, LogBarrier, Measurement, Observation, QuadraticTarget,
    RangeBearing, Ranges, Target,
};
use cito_model::{At, Drift, Potential};

const H: f64 = 1e-6;

fn assert_close(what: &str, got: &[f64], want: &[f64]) {
    let scale = want.iter().fold(1.0f64, |s, v| s.max(v.abs()));
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= 1e-6 * scale,
            "{what}[{i}]: analytic {g}, finite differences {w}"
        );
    }
}

/// Central differences of `f: Rᵐ → Rⁿ` at `x`, `n × m` row-major.
fn fd_jacobian(m: usize, n: usize, x: &[f64], f: impl Fn(&[f64], &mut [f64])) -> Vec<f64> {
    let mut out = vec![0.0; n * m];
    let (mut xp, mut fp, mut fm) = (x.to_vec(), vec![0.0; n], vec![0.0; n]);
    for j in 0..m {
        xp[j] = x[j] + H;
        f(&xp, &mut fp);
        xp[j] = x[j] - H;
        f(&xp, &mut fm);
        xp[j] = x[j];
        for i in 0..n {
            out[i * m + j] = (fp[i] - fm[i]) / (2.0 * H);
        }
    }
    out
}

fn check_drift(d: &impl Drift, t: f64, x: &[f64]) {
    let m = d.dim();
    let mut jac = vec![0.0; m * m];
    d.jacobian(t, x, &mut jac);
    assert_close(
        "drift Jacobian",
        &jac,
        &fd_jacobian(m, m, x, |x, o| d.eval(t, x, o)),
    );
    // The block evaluation agrees with the point evaluation bit for bit.
    let n = 3;
    let mut xs = vec![0.0; m * n];
    for i in 0..n {
        for c in 0..m {
            xs[c * n + i] = x[c] + 0.1 * i as f64;
        }
    }
    let mut block = vec![0.0; m * n];
    d.eval_block(t, &xs, n, &mut block);
    for i in 0..n {
        let xi: Vec<f64> = (0..m).map(|c| xs[c * n + i]).collect();
        let mut f = vec![0.0; m];
        d.eval(t, &xi, &mut f);
        for c in 0..m {
            assert_eq!(
                block[c * n + i].to_bits(),
                f[c].to_bits(),
                "eval_block path {i} coordinate {c}"
            );
        }
    }
}

/// ∂l/∂x, ∇V, ∇²V and the curvature C = Σ g_j ∇²l_j of a potential at `x`.
fn check_potential(p: &impl Potential, m: usize, at: At, x: &[f64]) {
    let n = p.residual_dim();
    let mut jac = vec![0.0; n * m];
    p.residual_jacobian(at, x, &mut jac);
    assert_close(
        "∂l/∂x",
        &jac,
        &fd_jacobian(m, n, x, |x, o| p.residual(at, x, o)),
    );

    let mut l = vec![0.0; n];
    p.residual(at, x, &mut l);
    let mut g = vec![0.0; n];
    p.gradient(at, &l, &mut g);
    let fd_g = fd_jacobian(n, 1, &l, |l, o| o[0] = p.value(at, l));
    assert_close("∇_l V", &g, &fd_g);
    let mut w = vec![0.0; n * n];
    p.hessian(at, &l, &mut w);
    assert_close(
        "∇²_l V",
        &w,
        &fd_jacobian(n, n, &l, |l, o| p.gradient(at, l, o)),
    );

    // C = Σ_j g_j ∇²_x l_j: the Jacobian of x ↦ (∂l/∂x)ᵀ g at fixed g.
    let mut c = vec![0.0; m * m];
    p.residual_curvature(at, x, &g, &mut c);
    let fd_c = fd_jacobian(m, m, x, |x, o| {
        let mut j = vec![0.0; n * m];
        p.residual_jacobian(at, x, &mut j);
        for a in 0..m {
            o[a] = (0..n).map(|i| j[i * m + a] * g[i]).sum();
        }
    });
    assert_close("C", &c, &fd_c);
    // The block potential agrees with the point evaluation.
    let xs = x.to_vec();
    let mut v = [0.0];
    p.value_block(at, m, &xs, 1, &mut v);
    assert_eq!(v[0].to_bits(), p.value(at, &l).to_bits(), "value_block");
}

#[test]
fn limit_cycle_jacobian() {
    let d = LimitCycle::paper();
    for (t, x) in [
        (0.0, [0.5, 0.5]),
        (314.0, [-1.2, 0.7]),
        (2500.0, [2.0, -3.0]),
    ] {
        check_drift(&d, t, &x);
    }
}

#[test]
fn affine_jacobian() {
    let d = Affine::new(
        vec![-0.5, 0.2, 0.1, 0.3, -0.4, 0.0, 0.0, 0.7, -1.0],
        vec![0.1, -0.2, 0.3],
    )
    .unwrap();
    check_drift(&d, 1.0, &[0.3, -0.7, 1.1]);
}

#[test]
fn quadratic_target_derivatives() {
    let at = At { step: 3, t: 3.0 };
    let p = QuadraticTarget::new(
        Target::Constant(vec![0.2, -0.1]),
        vec![1000.0, 50.0, 50.0, 10000.0],
    )
    .unwrap();
    check_potential(&p, 2, at, &[0.5, 0.4]);
    let p = QuadraticTarget::new(
        Target::Tanh {
            scale: vec![0.2, 0.3],
            rate: 0.01,
            center: 2500.0,
        },
        vec![3.0, 0.5, 0.5, 2.0],
    )
    .unwrap();
    check_potential(
        &p,
        2,
        At {
            step: 2400,
            t: 2400.0,
        },
        &[0.5, 0.4],
    );
}

#[test]
fn log_barrier_derivatives() {
    let p = LogBarrier::new(vec![10.0, 10.0]).unwrap();
    check_potential(&p, 2, At { step: 1, t: 1.0 }, &[0.5, 1.7]);
    assert_eq!(
        p.value(At { step: 1, t: 1.0 }, &[0.5, -1e-9]),
        f64::INFINITY
    );
    assert_eq!(p.value(At { step: 1, t: 1.0 }, &[0.0, 1.0]), f64::INFINITY);
}

#[test]
fn double_well_derivatives() {
    let p = DoubleWell::new(
        Target::Tanh {
            scale: vec![0.2, 0.2],
            rate: 0.01,
            center: 2500.0,
        },
        vec![1000.0, 0.0, 0.0, 1000.0],
    )
    .unwrap();
    for x in [[0.5, 0.4], [-0.3, 0.05], [0.01, -0.6]] {
        check_potential(
            &p,
            2,
            At {
                step: 2600,
                t: 2600.0,
            },
            &x,
        );
    }
}

#[test]
fn observation_potentials_derivatives() {
    let at = At { step: 1, t: 1.0 };
    let w = vec![400.0, 0.0, 0.0, 10000.0];
    let y = vec![f64::NAN, f64::NAN, 3.4, 0.1];
    let p = Observation::new(
        RangeBearing::new(2, [-3.0, 0.0]).unwrap(),
        w.clone(),
        y.clone(),
    )
    .unwrap();
    for x in [[0.5, 0.4], [-1.0, 1.5], [0.2, -2.0]] {
        check_potential(&p, 2, at, &x);
    }
    let p = Observation::new(
        Ranges::new(3, vec![[-3.0, 0.0], [0.0, 4.0]]).unwrap(),
        w.clone(),
        y.clone(),
    )
    .unwrap();
    check_potential(&p, 3, at, &[0.5, 0.4, 9.0]);
    let p = Observation::new(
        LinearMeasurement::new(2, 3, vec![1.0, 0.0, 0.5, 0.0, 2.0, -1.0]).unwrap(),
        w,
        y,
    )
    .unwrap();
    check_potential(&p, 3, at, &[0.5, 0.4, -0.2]);
}

#[test]
fn bearing_residual_is_wrapped() {
    // Observed bearing just below +π, predicted just above −π: the residual is small.
    let h = RangeBearing::new(2, [0.0, 0.0]).unwrap();
    let mut hx = [0.0; 2];
    let x = [-1.0, -1e-3];
    h.eval(&x, &mut hx);
    let y = vec![0.0, 0.0, 1.0, std::f64::consts::PI - 1e-3];
    let p = Observation::new(h, vec![1.0, 0.0, 0.0, 1.0], y).unwrap();
    let mut l = [0.0; 2];
    p.residual(At { step: 1, t: 1.0 }, &x, &mut l);
    assert!(
        l[1].abs() < 3e-3,
        "bearing residual {} should be wrapped",
        l[1]
    );
    // A step without an observation gives a non-finite residual, never a silent zero.
    p.residual(At { step: 5, t: 5.0 }, &x, &mut l);
    assert!(l.iter().all(|v| v.is_nan()));
}
