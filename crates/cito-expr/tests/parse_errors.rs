//! Parse errors name the column and say what is wrong; names resolve through the scope.

use cito_expr::{Expr, Scope, Var, parse, parse_condition};

fn scope() -> Scope {
    let mut s = Scope::new();
    s.define("x1", Expr::Var(Var::Path(0)));
    s.define("x2", Expr::Var(Var::Path(1)));
    s.define("sigma", Expr::num(10.0));
    s
}

fn err(src: &str) -> (usize, String) {
    let e = parse(src, &scope()).unwrap_err();
    (e.column, e.message)
}

#[test]
fn errors_give_the_column() {
    assert_eq!(err("x1 + * x2").0, 6);
    assert_eq!(err("sigma*(x2 - x1").0, 15);
    assert_eq!(err("x1 $ x2").0, 4);
    assert_eq!(err("x1 x2").0, 4);
    assert_eq!(err("x1)").0, 3);
    assert_eq!(err("").0, 1);
}

#[test]
fn an_unknown_name_lists_the_valid_ones() {
    let (column, message) = err("sigma * (y - x1)");
    assert_eq!(column, 10);
    assert!(message.contains("unknown name `y`"), "{message}");
    assert!(message.contains("x1, x2, sigma, pi"), "{message}");
}

#[test]
fn functions_are_checked_by_name_and_arity() {
    let (_, m) = err("sine(x1)");
    assert!(
        m.contains("unknown function `sine`") && m.contains("atan2"),
        "{m}"
    );
    let (c, m) = err("atan2(x1)");
    assert_eq!(c, 1);
    assert!(m.contains("takes 2 arguments, found 1"), "{m}");
    let (_, m) = err("sin + 1");
    assert!(m.contains("is a function"), "{m}");
}

#[test]
fn precedence_and_associativity() {
    let s = scope();
    let v = |src: &str| parse(src, &s).unwrap().eval(&[2.0, 3.0], &[]);
    assert_eq!(v("-x1^2"), -4.0);
    assert_eq!(v("x1^x2^2"), 512.0);
    assert_eq!(v("x2 - x1 - 1"), 0.0);
    assert_eq!(v("x2 / x1 / 2"), 0.75);
    assert_eq!(v("2e-1 * 10 + .5"), 2.5);
    assert_eq!(v("x1^-1"), 0.5);
    assert_eq!(v("1 + 2 * x2 ^ 2"), 19.0);
}

#[test]
fn conditions_parse_into_a_sign_test() {
    let s = scope();
    let c = parse_condition("x1 > 1", &s).unwrap();
    assert!(c.strict && c.holds(c.g.eval(&[2.0, 0.0], &[])));
    assert!(!c.holds(c.g.eval(&[1.0, 0.0], &[])));
    let c = parse_condition("x1 <= x2", &s).unwrap();
    assert!(!c.strict && c.holds(c.g.eval(&[1.0, 1.0], &[])));
    assert!(!c.holds(c.g.eval(&[2.0, 1.0], &[])));
    let e = parse_condition("x1 + 1", &s).unwrap_err();
    assert_eq!(e.column, 7);
}
