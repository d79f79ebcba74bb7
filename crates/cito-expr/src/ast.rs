//! The expression tree: [`Expr`], its functions ([`Func`]), the simplifying
//! constructors every transformation goes through, and exact symbolic
//! differentiation ([`Expr::derivative`]).
//!
//! The constructors fold constants and drop neutral terms (`0 + a`, `1 · a`,
//! `0 · a`, `a^1`), so a derivative comes out about as small as one written by hand
//! and an affine drift has constant Jacobian entries that [`Expr::depends_on_path`]
//! can see.

use std::fmt;
use std::rc::Rc;

/// A leaf the expression reads: a value of the path (a state coordinate, a
/// residual component), or a value of the step shared by every path (`t`, an
/// observation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Var {
    /// Input `i` of the path (evaluated per path).
    Path(usize),
    /// Input `i` of the step (evaluated once per step).
    Step(usize),
}

/// A function of the grammar, or one of the few internal ones derivatives need.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Func {
    /// `sin`.
    Sin,
    /// `cos`.
    Cos,
    /// `tan`.
    Tan,
    /// `exp`.
    Exp,
    /// `ln`, the natural logarithm.
    Ln,
    /// `log1p(a) = ln(1 + a)`.
    Log1p,
    /// `sqrt`.
    Sqrt,
    /// `tanh`.
    Tanh,
    /// `atan2(y, x)`.
    Atan2,
    /// `hypot(a, b) = √(a² + b²)` without overflow.
    Hypot,
    /// `abs`.
    Abs,
    /// `min(a, b)`.
    Min,
    /// `max(a, b)`.
    Max,
    /// `wrap(a)`: `a` wrapped into `(−π, π]` (angle residuals); derivative 1.
    Wrap,
    /// Internal: the sign of `a` (`0` at `0`), the derivative of `abs`.
    Sign,
    /// Internal: `1` where `a ≤ b`, else `0` (the derivatives of `min`, `max`).
    LessEq,
}

impl Func {
    /// The functions a user may call, by name, with their number of arguments.
    pub const GRAMMAR: [(&'static str, Func, usize); 14] = [
        ("sin", Func::Sin, 1),
        ("cos", Func::Cos, 1),
        ("tan", Func::Tan, 1),
        ("exp", Func::Exp, 1),
        ("ln", Func::Ln, 1),
        ("log1p", Func::Log1p, 1),
        ("sqrt", Func::Sqrt, 1),
        ("tanh", Func::Tanh, 1),
        ("atan2", Func::Atan2, 2),
        ("hypot", Func::Hypot, 2),
        ("abs", Func::Abs, 1),
        ("min", Func::Min, 2),
        ("max", Func::Max, 2),
        ("wrap", Func::Wrap, 1),
    ];

    /// The function's name in the grammar (internal ones get a descriptive name).
    pub fn name(self) -> &'static str {
        match self {
            Func::Sign => "sign",
            Func::LessEq => "less_eq",
            f => {
                Func::GRAMMAR
                    .iter()
                    .find(|(_, g, _)| *g == f)
                    .expect("every grammar function is listed")
                    .0
            }
        }
    }

    /// The number of arguments.
    pub fn arity(self) -> usize {
        match self {
            Func::Atan2 | Func::Hypot | Func::Min | Func::Max | Func::LessEq => 2,
            _ => 1,
        }
    }

    /// The function at one point (`b` is ignored by one-argument functions).
    #[inline(always)]
    pub fn apply(self, a: f64, b: f64) -> f64 {
        match self {
            Func::Sin => a.sin(),
            Func::Cos => a.cos(),
            Func::Tan => a.tan(),
            Func::Exp => a.exp(),
            Func::Ln => a.ln(),
            Func::Log1p => a.ln_1p(),
            Func::Sqrt => a.sqrt(),
            Func::Tanh => a.tanh(),
            Func::Atan2 => a.atan2(b),
            Func::Hypot => a.hypot(b),
            Func::Abs => a.abs(),
            Func::Min => a.min(b),
            Func::Max => a.max(b),
            Func::Wrap => wrap_angle(a),
            Func::Sign => {
                if a > 0.0 {
                    1.0
                } else if a < 0.0 {
                    -1.0
                } else {
                    a * 0.0
                }
            }
            Func::LessEq => {
                if a <= b {
                    1.0
                } else if a > b {
                    0.0
                } else {
                    f64::NAN
                }
            }
        }
    }
}

/// `a` wrapped into `(−π, π]`.
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::PI;
    let mut r = a % (2.0 * PI);
    if r > PI {
        r -= 2.0 * PI;
    } else if r <= -PI {
        r += 2.0 * PI;
    }
    r
}

/// A binary arithmetic operator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BinOp {
    /// `a + b`.
    Add,
    /// `a − b`.
    Sub,
    /// `a · b`.
    Mul,
    /// `a / b`.
    Div,
    /// `a ^ b` (`powf`; an integer literal exponent is evaluated by multiplication).
    Pow,
}

impl BinOp {
    /// The operator at one point.
    #[inline(always)]
    pub fn apply(self, a: f64, b: f64) -> f64 {
        match self {
            BinOp::Add => a + b,
            BinOp::Sub => a - b,
            BinOp::Mul => a * b,
            BinOp::Div => a / b,
            BinOp::Pow => pow(a, b),
        }
    }

    fn symbol(self) -> &'static str {
        match self {
            BinOp::Add => "+",
            BinOp::Sub => "-",
            BinOp::Mul => "*",
            BinOp::Div => "/",
            BinOp::Pow => "^",
        }
    }
}

/// `a ^ b`, by repeated multiplication for a small integer `b` (so `x^2` is `x · x`
/// exactly), `powf` otherwise.
#[inline(always)]
pub fn pow(a: f64, b: f64) -> f64 {
    match small_integer(b) {
        Some(2) => a * a,
        Some(3) => a * a * a,
        Some(1) => a,
        Some(n) => a.powi(n),
        None => a.powf(b),
    }
}

/// `b` as an integer exponent when it is one of modest size.
pub(crate) fn small_integer(b: f64) -> Option<i32> {
    (b.fract() == 0.0 && b.abs() <= 64.0).then_some(b as i32)
}

/// An expression. Build it with the constructors ([`Expr::add`], …), which simplify.
#[derive(Debug, Clone, PartialEq)]
pub enum Expr {
    /// A number.
    Num(f64),
    /// An input.
    Var(Var),
    /// `−a`.
    Neg(Rc<Expr>),
    /// `a op b`.
    Bin(BinOp, Rc<Expr>, Rc<Expr>),
    /// `f(a)` or `f(a, b)`.
    Call(Func, Rc<Expr>, Option<Rc<Expr>>),
}

impl Expr {
    /// The number `v`.
    pub fn num(v: f64) -> Expr {
        Expr::Num(v)
    }

    /// The value when the expression is a number.
    pub fn as_num(&self) -> Option<f64> {
        match self {
            Expr::Num(v) => Some(*v),
            _ => None,
        }
    }

    fn is(&self, v: f64) -> bool {
        self.as_num() == Some(v)
    }

    /// `−a`.
    #[allow(clippy::should_implement_trait)]
    pub fn neg(a: Expr) -> Expr {
        match a {
            Expr::Num(v) => Expr::Num(-v),
            Expr::Neg(inner) => Rc::unwrap_or_clone(inner),
            a => Expr::Neg(Rc::new(a)),
        }
    }

    /// `a op b`, simplified.
    pub fn bin(op: BinOp, a: Expr, b: Expr) -> Expr {
        if let (Some(x), Some(y)) = (a.as_num(), b.as_num()) {
            return Expr::Num(op.apply(x, y));
        }
        match op {
            BinOp::Add if a.is(0.0) => b,
            BinOp::Add | BinOp::Sub if b.is(0.0) => a,
            BinOp::Sub if a.is(0.0) => Expr::neg(b),
            BinOp::Mul if a.is(0.0) || b.is(0.0) => Expr::Num(0.0),
            BinOp::Mul if a.is(1.0) => b,
            BinOp::Mul | BinOp::Div if b.is(1.0) => a,
            BinOp::Mul if a.is(-1.0) => Expr::neg(b),
            BinOp::Mul | BinOp::Div if b.is(-1.0) => Expr::neg(a),
            BinOp::Div if a.is(0.0) => Expr::Num(0.0),
            // a · (1/b) = a/b, one rounding instead of two (the derivative of ln).
            BinOp::Mul if matches!(&b, Expr::Bin(BinOp::Div, one, _) if one.is(1.0)) => {
                let Expr::Bin(_, _, d) = b else {
                    unreachable!("matched")
                };
                Expr::div(a, Rc::unwrap_or_clone(d))
            }
            BinOp::Mul if matches!(&a, Expr::Bin(BinOp::Div, one, _) if one.is(1.0)) => {
                let Expr::Bin(_, _, d) = a else {
                    unreachable!("matched")
                };
                Expr::div(b, Rc::unwrap_or_clone(d))
            }
            BinOp::Pow if b.is(1.0) => a,
            BinOp::Pow if b.is(0.0) => Expr::Num(1.0),
            _ => Expr::Bin(op, Rc::new(a), Rc::new(b)),
        }
    }

    /// `a + b`.
    #[allow(clippy::should_implement_trait)]
    pub fn add(a: Expr, b: Expr) -> Expr {
        Expr::bin(BinOp::Add, a, b)
    }

    /// `a − b`.
    #[allow(clippy::should_implement_trait)]
    pub fn sub(a: Expr, b: Expr) -> Expr {
        Expr::bin(BinOp::Sub, a, b)
    }

    /// `a · b`.
    #[allow(clippy::should_implement_trait)]
    pub fn mul(a: Expr, b: Expr) -> Expr {
        Expr::bin(BinOp::Mul, a, b)
    }

    /// `a / b`.
    #[allow(clippy::should_implement_trait)]
    pub fn div(a: Expr, b: Expr) -> Expr {
        Expr::bin(BinOp::Div, a, b)
    }

    /// `a ^ b`.
    pub fn pow(a: Expr, b: Expr) -> Expr {
        Expr::bin(BinOp::Pow, a, b)
    }

    /// `f(a)` or `f(a, b)`, folded when every argument is a number.
    pub fn call(f: Func, a: Expr, b: Option<Expr>) -> Expr {
        debug_assert_eq!(f.arity(), 1 + b.is_some() as usize);
        if let Some(x) = a.as_num() {
            match &b {
                None => return Expr::Num(f.apply(x, 0.0)),
                Some(b) => {
                    if let Some(y) = b.as_num() {
                        return Expr::Num(f.apply(x, y));
                    }
                }
            }
        }
        Expr::Call(f, Rc::new(a), b.map(Rc::new))
    }

    /// Whether the expression reads any path input.
    pub fn depends_on_path(&self) -> bool {
        self.any_var(&|v| matches!(v, Var::Path(_)))
    }

    /// Whether the expression reads any input at all (else it is constant).
    pub fn depends_on_any(&self) -> bool {
        self.any_var(&|_| true)
    }

    /// Whether the expression reads an input for which `pred` holds.
    pub fn any_var(&self, pred: &dyn Fn(Var) -> bool) -> bool {
        match self {
            Expr::Num(_) => false,
            Expr::Var(v) => pred(*v),
            Expr::Neg(a) => a.any_var(pred),
            Expr::Bin(_, a, b) => a.any_var(pred) || b.any_var(pred),
            Expr::Call(_, a, b) => a.any_var(pred) || b.as_ref().is_some_and(|b| b.any_var(pred)),
        }
    }

    /// The value at the given inputs (scalar, for folding and tests).
    pub fn eval(&self, path: &[f64], step: &[f64]) -> f64 {
        match self {
            Expr::Num(v) => *v,
            Expr::Var(Var::Path(i)) => path[*i],
            Expr::Var(Var::Step(i)) => step[*i],
            Expr::Neg(a) => -a.eval(path, step),
            Expr::Bin(op, a, b) => op.apply(a.eval(path, step), b.eval(path, step)),
            Expr::Call(f, a, b) => f.apply(
                a.eval(path, step),
                b.as_ref().map_or(0.0, |b| b.eval(path, step)),
            ),
        }
    }

    /// The exact derivative with respect to the path input `i`, simplified.
    pub fn derivative(&self, i: usize) -> Expr {
        use Expr as E;
        let d = |e: &Expr| e.derivative(i);
        let own = |e: &Rc<Expr>| Rc::unwrap_or_clone(e.clone());
        match self {
            E::Num(_) | E::Var(Var::Step(_)) => E::Num(0.0),
            E::Var(Var::Path(j)) => E::Num(if *j == i { 1.0 } else { 0.0 }),
            E::Neg(a) => E::neg(d(a)),
            E::Bin(op, a, b) => {
                let (da, db) = (d(a), d(b));
                let (a, b) = (own(a), own(b));
                match op {
                    BinOp::Add => E::add(da, db),
                    BinOp::Sub => E::sub(da, db),
                    BinOp::Mul => E::add(E::mul(da, b), E::mul(a, db)),
                    // (a/b)' = a'/b − a b'/b²
                    BinOp::Div => E::sub(
                        E::div(da, b.clone()),
                        E::div(E::mul(a, db), E::mul(b.clone(), b)),
                    ),
                    BinOp::Pow => match b.as_num() {
                        // (a^c)' = c a^(c−1) a'
                        Some(c) => E::mul(E::mul(E::num(c), E::pow(a, E::num(c - 1.0))), da),
                        // (a^b)' = a^b (b' ln a + b a'/a)
                        None => E::mul(
                            E::pow(a.clone(), b.clone()),
                            E::add(
                                E::mul(db, E::call(Func::Ln, a.clone(), None)),
                                E::div(E::mul(b, da), a),
                            ),
                        ),
                    },
                }
            }
            E::Call(f, a, b) => {
                let da = d(a);
                let a = own(a);
                let one = |f: Func, a: Expr| E::call(f, a, None);
                match f {
                    Func::Sin => E::mul(one(Func::Cos, a), da),
                    Func::Cos => E::neg(E::mul(one(Func::Sin, a), da)),
                    // tan' = 1 / cos²
                    Func::Tan => {
                        let c = one(Func::Cos, a);
                        E::div(da, E::mul(c.clone(), c))
                    }
                    Func::Exp => E::mul(one(Func::Exp, a), da),
                    Func::Ln => E::div(da, a),
                    Func::Log1p => E::div(da, E::add(E::num(1.0), a)),
                    Func::Sqrt => E::div(da, E::mul(E::num(2.0), one(Func::Sqrt, a))),
                    // tanh' = 1 − tanh²
                    Func::Tanh => {
                        let t = one(Func::Tanh, a);
                        E::mul(E::sub(E::num(1.0), E::mul(t.clone(), t)), da)
                    }
                    Func::Abs => E::mul(one(Func::Sign, a), da),
                    Func::Wrap => da,
                    Func::Sign | Func::LessEq => E::Num(0.0),
                    Func::Atan2 => {
                        // atan2(y, x)' = (x y' − y x') / (x² + y²)
                        let x = own(b.as_ref().expect("atan2 has two arguments"));
                        let dx = x.derivative(i);
                        let y = a;
                        let dy = da;
                        E::div(
                            E::sub(E::mul(x.clone(), dy), E::mul(y.clone(), dx)),
                            E::add(E::mul(x.clone(), x), E::mul(y.clone(), y)),
                        )
                    }
                    Func::Hypot => {
                        // hypot(a, b)' = (a a' + b b') / hypot(a, b)
                        let b = own(b.as_ref().expect("hypot has two arguments"));
                        let db = b.derivative(i);
                        let h = E::call(Func::Hypot, a.clone(), Some(b.clone()));
                        E::div(E::add(E::mul(a, da), E::mul(b, db)), h)
                    }
                    Func::Min | Func::Max => {
                        let other = own(b.as_ref().expect("min and max have two arguments"));
                        let db = other.derivative(i);
                        // min picks a where a ≤ b; max picks a where b ≤ a.
                        let pick_a = if *f == Func::Min {
                            E::call(Func::LessEq, a, Some(other))
                        } else {
                            E::call(Func::LessEq, other, Some(a))
                        };
                        E::add(
                            E::mul(pick_a.clone(), da),
                            E::mul(E::sub(E::num(1.0), pick_a), db),
                        )
                    }
                }
            }
        }
    }
}

impl fmt::Display for Expr {
    /// A fully parenthesised form that parses back to the same tree.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Expr::Num(v) => write!(f, "{v:?}"),
            Expr::Var(Var::Path(i)) => write!(f, "$p{i}"),
            Expr::Var(Var::Step(i)) => write!(f, "$s{i}"),
            Expr::Neg(a) => write!(f, "(-{a})"),
            Expr::Bin(op, a, b) => write!(f, "({a} {} {b})", op.symbol()),
            Expr::Call(func, a, None) => write!(f, "{}({a})", func.name()),
            Expr::Call(func, a, Some(b)) => write!(f, "{}({a}, {b})", func.name()),
        }
    }
}
