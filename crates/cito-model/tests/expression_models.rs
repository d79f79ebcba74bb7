//! Expression models read from scenario text: their errors name the file, the field,
//! the expression's index and the column; their derivatives (`J_f`, `∂l/∂x`, `∇_l V`,
//! `∇²_l V`, the curvature `Σ_j g_j ∇²_x l_j`) match central finite differences at
//! seeded random points; the block methods equal the per-point ones; `--set` and
//! `Q(t)` work as documented.

use cito_model::traits::LinearizationMut;
use cito_model::{At, BuiltinDrift, BuiltinPotential, Drift, LoadOptions, Potential, Scenario};
use std::path::Path;

const VDP: &str = include_str!("../../../data/scenarios/van-der-pol.toml");

fn load_with(text: &str, parameters: Vec<(String, f64)>) -> Result<Scenario, String> {
    Scenario::from_toml(
        text,
        Path::new("dir/model.toml"),
        &LoadOptions {
            parameters,
            ..Default::default()
        },
    )
    .map_err(|e| e.to_string())
}

fn load(text: &str) -> Result<Scenario, String> {
    load_with(text, Vec::new())
}

fn refused(text: &str, needles: &[&str]) {
    let e = load(text).expect_err("refused");
    assert!(e.contains("dir/model.toml"), "{e}");
    for n in needles {
        assert!(e.contains(n), "`{e}` lacks `{n}`");
    }
}

/// A general potential with a nonlinear residual, for the derivative tests.
const GENERAL: &str = r#"
[parameters]
a = 1.5
[time]
dt = 0.1
steps = 10
[state]
names = ["x1", "x2"]
mean = [0.7, 0.4]
cov = [[0.1, 0.0], [0.0, 0.1]]
[drift]
kind = "expression"
f = ["x2 * cos(x1) - a * tanh(x1)", "exp(-x1^2) * x2 + atan2(x2, 1 + x1^2) + t"]
[diffusion]
q = [[0.01, 0.0], [0.0, 0.01]]
[potential]
kind = "expression"
l = ["x1 * x2 + sin(t)", "hypot(x1, x2) - 1", "x1^3 - x2"]
v = "-ln(l2 + 2) + 0.5 * l1^2 + a * l1 * l3 + exp(0.3 * l3)"
domain = ["l2 > -2"]
"#;

#[test]
fn syntax_errors_name_file_field_index_and_column() {
    let bad = VDP.replace("\"mu * (1 - x^2) * v - x\"", "\"mu * (1 - x^2) * v -\"");
    refused(
        &bad,
        &["drift.f[1]", "column 21", "ends where a value is expected"],
    );
    let bad = VDP.replace("\"mu * (1 - x^2) * v - x\"", "\"mu * (1 - y^2) * v - x\"");
    refused(
        &bad,
        &[
            "drift.f[1]",
            "column 11",
            "unknown name `y`",
            "x, v, t, mu, q, radius, pi",
        ],
    );
}

#[test]
fn dimension_mismatches_name_both_sizes() {
    let bad = VDP.replace("f = [\"v\", ", "f = [\"v\", \"x\", ");
    refused(
        &bad,
        &["drift.f", "the state has 2 coordinates, but 3 expressions"],
    );
    let bad = VDP.replace(
        "sigma_nu = [[0.05]]",
        "sigma_nu = [[0.05, 0.0], [0.0, 0.05]]",
    );
    refused(
        &bad,
        &["potential.sigma_nu", "residual has 1 components", "1 × 1"],
    );
}

#[test]
fn a_state_dependent_diffusion_is_refused() {
    let bad = VDP.replace("\"q * (1 + 0.5 * sin(t))\"", "\"q * (1 + x^2)\"");
    refused(&bad, &["diffusion.q[1][1]", "depends on the state"]);
}

#[test]
fn a_diffusion_that_stops_being_positive_definite_names_the_step() {
    let bad = VDP.replace("\"q * (1 + 0.5 * sin(t))\"", "\"q * (1 - t)\"");
    refused(&bad, &["diffusion.q", "step 100", "positive definite"]);
}

#[test]
fn unknown_keys_and_parameters_are_errors() {
    let bad = VDP.replace("sigma_nu = [[0.05]]", "sigma_nu = [[0.05]]\nsigma = 1.0");
    refused(&bad, &["sigma"]);
    let e = load_with(VDP, vec![("nu".into(), 1.0)]).unwrap_err();
    assert!(e.contains("--set nu") && e.contains("mu, q, radius"), "{e}");
    let bad = VDP.replace("mu = 0.5 ", "t = 0.5 ");
    refused(&bad, &["parameters.t", "reserved"]);
    let bad = VDP.replace("sigma_nu = [[0.05]]", "v = \"l1^2\"\nsigma_nu = [[0.05]]");
    refused(&bad, &["either `sigma_nu`", "not both"]);
}

#[test]
fn set_overrides_a_parameter() {
    let s = load_with(VDP, vec![("mu".into(), 0.0)]).unwrap();
    assert!(s.parameters.contains(&("mu".to_string(), 0.0)));
    let BuiltinDrift::Expression(f) = &s.drift else {
        panic!("an expression drift")
    };
    // μ = 0: the linear oscillator, whose drift is affine.
    assert!(f.is_affine());
    let s = load(VDP).unwrap();
    let BuiltinDrift::Expression(f) = &s.drift else {
        panic!("an expression drift")
    };
    assert!(!f.is_affine());
}

#[test]
fn diffusion_expressions_are_evaluated_per_step() {
    let s = load(VDP).unwrap();
    let q = 0.02;
    for k in [0, 1, 17, 999] {
        let t = s.spec.time(k);
        let want = [q, 0.0, 0.0, q * (1.0 + 0.5 * t.sin())];
        assert_eq!(&*s.spec.diffusion_at(k), &want[..], "step {k}");
    }
}

#[test]
fn a_domain_refuses_an_initial_mean_outside_it() {
    let bad = GENERAL.replace("domain = [\"l2 > -2\"]", "domain = [\"l2 > 0\"]");
    refused(&bad, &["potential.domain[0]", "initial mean"]);
}

fn central(f: &dyn Fn(&[f64]) -> Vec<f64>, x: &[f64], c: usize) -> Vec<f64> {
    let h = 1e-6;
    let (mut up, mut down) = (x.to_vec(), x.to_vec());
    up[c] += h;
    down[c] -= h;
    f(&up)
        .iter()
        .zip(f(&down))
        .map(|(a, b)| (a - b) / (2.0 * h))
        .collect()
}

fn close(what: &str, exact: f64, fd: f64) {
    let err = (exact - fd).abs() / fd.abs().max(1.0);
    assert!(err < 1e-6, "{what}: exact {exact}, finite differences {fd}");
}

/// Seeded points of a small box (a linear congruential sequence: no RNG needed).
fn points(seed: u64, count: usize) -> Vec<[f64; 2]> {
    let mut s = seed;
    let mut next = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..count).map(|_| [0.2 + next(), -0.5 + next()]).collect()
}

#[test]
fn derivatives_match_finite_differences() {
    let s = load(GENERAL).unwrap();
    let (BuiltinDrift::Expression(f), Some(BuiltinPotential::Expression(p))) =
        (&s.drift, &s.potential)
    else {
        panic!("expression model")
    };
    let at = At { step: 3, t: 0.3 };
    for x in points(11, 50) {
        // J_f.
        let mut jac = [0.0; 4];
        f.jacobian(at.t, &x, &mut jac);
        for c in 0..2 {
            let fd = central(
                &|y| {
                    let mut o = vec![0.0; 2];
                    f.eval(at.t, y, &mut o);
                    o
                },
                &x,
                c,
            );
            for a in 0..2 {
                close(&format!("J_f[{a}][{c}]"), jac[a * 2 + c], fd[a]);
            }
        }
        // ∂l/∂x and the curvature Σ_j g_j ∇²_x l_j for a fixed g.
        let mut dl = [0.0; 6];
        p.residual_jacobian(at, &x, &mut dl);
        let g = [0.3, -1.2, 0.7];
        let mut curv = [0.0; 4];
        p.residual_curvature(at, &x, &g, &mut curv);
        for c in 0..2 {
            let fd = central(
                &|y| {
                    let mut o = vec![0.0; 3];
                    p.residual(at, y, &mut o);
                    o
                },
                &x,
                c,
            );
            for j in 0..3 {
                close(&format!("dl[{j}][{c}]"), dl[j * 2 + c], fd[j]);
            }
            // ∂/∂x_c of Σ_j g_j ∂l_j/∂x_a.
            let fd = central(
                &|y| {
                    let mut d = vec![0.0; 6];
                    p.residual_jacobian(at, y, &mut d);
                    (0..2)
                        .map(|a| (0..3).map(|j| g[j] * d[j * 2 + a]).sum())
                        .collect()
                },
                &x,
                c,
            );
            for a in 0..2 {
                close(&format!("curvature[{a}][{c}]"), curv[a * 2 + c], fd[a]);
            }
        }
        // ∇_l V and ∇²_l V at l(x).
        let mut l = vec![0.0; 3];
        p.residual(at, &x, &mut l);
        let mut grad = [0.0; 3];
        let mut hess = [0.0; 9];
        p.gradient(at, &l, &mut grad);
        p.hessian(at, &l, &mut hess);
        for j in 0..3 {
            let fd = central(&|y| vec![p.value(at, y)], &l, j);
            close(&format!("grad V[{j}]"), grad[j], fd[0]);
            let fd = central(
                &|y| {
                    let mut o = vec![0.0; 3];
                    p.gradient(at, y, &mut o);
                    o
                },
                &l,
                j,
            );
            for k in 0..3 {
                close(&format!("hess V[{k}][{j}]"), hess[k * 3 + j], fd[k]);
            }
        }
    }
}

#[test]
fn the_finite_difference_check_can_fail() {
    // The twin: J_f against the differences of the other coordinate is refused.
    let s = load(GENERAL).unwrap();
    let BuiltinDrift::Expression(f) = &s.drift else {
        panic!()
    };
    let x = [0.6, 0.1];
    let mut jac = [0.0; 4];
    f.jacobian(0.3, &x, &mut jac);
    let fd = central(
        &|y| {
            let mut o = vec![0.0; 2];
            f.eval(0.3, y, &mut o);
            o
        },
        &x,
        1,
    );
    let err = (jac[0] - fd[0]).abs() / fd[0].abs().max(1.0);
    assert!(err > 1e-3, "{err}");
}

#[test]
fn block_methods_equal_the_per_point_methods_to_the_bit() {
    let s = load(GENERAL).unwrap();
    let (BuiltinDrift::Expression(f), Some(BuiltinPotential::Expression(p))) =
        (&s.drift, &s.potential)
    else {
        panic!("expression model")
    };
    let at = At { step: 2, t: 0.2 };
    let pts = points(5, 300);
    let n = pts.len();
    let mut xs = vec![0.0; 2 * n];
    for (i, x) in pts.iter().enumerate() {
        xs[i] = x[0];
        xs[n + i] = x[1];
    }
    let (mut fb, mut jb) = (vec![0.0; 2 * n], vec![0.0; 4 * n]);
    f.eval_jacobian_block(at.t, &xs, n, &mut fb, &mut jb);
    let (mut l, mut dl, mut v, mut g, mut w) = (
        vec![0.0; 3 * n],
        vec![0.0; 6 * n],
        vec![0.0; n],
        vec![0.0; 3 * n],
        vec![0.0; 9 * n],
    );
    p.linearize_block(
        at,
        2,
        &xs,
        n,
        LinearizationMut {
            l: &mut l,
            dl: &mut dl,
            v: &mut v,
            g: &mut g,
            w: &mut w,
        },
    );
    let mut vb = vec![0.0; n];
    p.value_block(at, 2, &xs, n, &mut vb);
    for (i, x) in pts.iter().enumerate() {
        let (mut fp, mut jp) = ([0.0; 2], [0.0; 4]);
        f.eval(at.t, x, &mut fp);
        f.jacobian(at.t, x, &mut jp);
        for a in 0..2 {
            assert_eq!(fb[a * n + i].to_bits(), fp[a].to_bits());
        }
        for k in 0..4 {
            assert_eq!(jb[k * n + i].to_bits(), jp[k].to_bits());
        }
        let mut lp = [0.0; 3];
        p.residual(at, x, &mut lp);
        let vp = p.value(at, &lp);
        assert_eq!(v[i].to_bits(), vp.to_bits());
        assert_eq!(vb[i].to_bits(), vp.to_bits());
        let mut gp = [0.0; 3];
        p.gradient(at, &lp, &mut gp);
        for j in 0..3 {
            assert_eq!(l[j * n + i].to_bits(), lp[j].to_bits());
            assert_eq!(g[j * n + i].to_bits(), gp[j].to_bits());
        }
    }
}
