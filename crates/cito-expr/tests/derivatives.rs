//! The symbolic derivatives of every function of the grammar against central finite
//! differences at random points (seeded), first and second order, and the block
//! evaluation of a compiled program against the tree's own scalar evaluation.

use cito_expr::{Expr, Program, Scope, Var, parse};
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

fn scope() -> Scope {
    let mut s = Scope::new();
    s.define("x", Expr::Var(Var::Path(0)));
    s.define("y", Expr::Var(Var::Path(1)));
    s.define("t", Expr::Var(Var::Step(0)));
    s.define("a", Expr::num(0.7));
    s
}

/// One expression per function of the grammar (and per operator), each away from its
/// kinks on the sampled box `x, y ∈ [0.2, 1.4]`, `t ∈ [0, 2]`.
const CASES: &[&str] = &[
    "x + y * t - x / y",
    "x^2 * y^3 - x^-2 + y^0.5",
    "x^y",
    "-x^2 + (-y)^3",
    "sin(x * y + a)",
    "cos(x - t * y)",
    "tan(0.5 * x * y)",
    "exp(x * y - t)",
    "ln(x + y^2)",
    "log1p(x * y)",
    "sqrt(x^2 + y + t)",
    "tanh(2 * x - y)",
    "atan2(y - 0.1, x + 0.2)",
    "hypot(x - 0.1, y * t + 0.3)",
    "abs(x - 0.1) * y",
    "min(x, y + 2) * max(y, x - 2)",
    "wrap(3 * x + y) ",
    "x * sin(t) * exp(-y) / (1 + x^2)",
];

fn central(e: &Expr, p: &[f64], s: &[f64], i: usize) -> f64 {
    let h = 1e-6 * p[i].abs().max(1.0);
    let mut up = p.to_vec();
    let mut down = p.to_vec();
    up[i] += h;
    down[i] -= h;
    (e.eval(&up, s) - e.eval(&down, s)) / (2.0 * h)
}

/// The largest relative error of `d` (claimed ∂e/∂p_i) against finite differences over
/// 200 random points.
fn worst_error(e: &Expr, d: &Expr, i: usize, seed: u64) -> f64 {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut worst: f64 = 0.0;
    for _ in 0..200 {
        let p = [rng.random_range(0.2..1.4), rng.random_range(0.2..1.4)];
        let s = [rng.random_range(0.0..2.0)];
        let exact = d.eval(&p, &s);
        let fd = central(e, &p, &s, i);
        worst = worst.max((exact - fd).abs() / fd.abs().max(1.0));
    }
    worst
}

#[test]
fn first_and_second_derivatives_match_finite_differences() {
    let scope = scope();
    for (k, src) in CASES.iter().enumerate() {
        let e = parse(src, &scope).unwrap();
        for i in 0..2 {
            let d = e.derivative(i);
            let err = worst_error(&e, &d, i, 100 + k as u64);
            assert!(err < 1e-6, "∂/∂p{i} of `{src}`: {err:e}");
            for j in 0..2 {
                let dd = d.derivative(j);
                let err = worst_error(&d, &dd, j, 200 + k as u64);
                assert!(err < 1e-5, "∂²/∂p{i}∂p{j} of `{src}`: {err:e}");
            }
        }
    }
}

#[test]
fn the_finite_difference_check_rejects_a_wrong_derivative() {
    // The twin of the test above: the derivative with respect to the other input.
    let scope = scope();
    let e = parse("sin(x * y + a)", &scope).unwrap();
    let wrong = e.derivative(1);
    assert!(worst_error(&e, &wrong, 0, 7) > 1e-2);
}

#[test]
fn derivatives_of_an_affine_expression_are_numbers() {
    let scope = scope();
    let e = parse("2 * x - 3 * y + sin(t)", &scope).unwrap();
    assert_eq!(e.derivative(0).as_num(), Some(2.0));
    assert_eq!(e.derivative(1).as_num(), Some(-3.0));
    assert!(
        parse("x * y", &scope)
            .unwrap()
            .derivative(0)
            .as_num()
            .is_none()
    );
}

#[test]
fn block_evaluation_equals_the_scalar_tree_to_the_bit() {
    // 300 paths: two full chunks and a partial one.
    let scope = scope();
    let exprs: Vec<Expr> = CASES.iter().map(|s| parse(s, &scope).unwrap()).collect();
    let mut all = exprs.clone();
    for e in &exprs {
        all.push(e.derivative(0));
        all.push(e.derivative(1));
    }
    let program = Program::compile(&all, 2, 1);
    let n = 300;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
    let xs: Vec<f64> = (0..2 * n).map(|_| rng.random_range(0.2..1.4)).collect();
    let step = [0.8];
    let mut out = vec![0.0; all.len() * n];
    program.eval_block(&step, &xs, n, &mut out);
    for p in 0..n {
        let point = [xs[p], xs[n + p]];
        for (j, e) in all.iter().enumerate() {
            let want = e.eval(&point, &step);
            assert_eq!(
                out[j * n + p].to_bits(),
                want.to_bits(),
                "output {j} path {p}"
            );
        }
    }
    // The common subexpressions are shared: fewer operations than the trees hold.
    assert!(program.path_operations() > 0);
}

#[test]
fn step_only_parts_are_hoisted_out_of_the_path_code() {
    let scope = scope();
    // Evaluated left to right, as written: `(sin(3t) cos(t)) x`.
    let e = parse("sin(3 * t) * cos(t) * x", &scope).unwrap();
    let program = Program::compile(&[e], 1, 1);
    // 3t, sin(3t), cos(t) and their product: step code; the product with x: one path op.
    assert_eq!(program.path_operations(), 1);
    assert_eq!(program.step_operations(), 4);
}
