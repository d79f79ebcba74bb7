//! Terminal functions `C_N(x)` of the dual backward formula (the paper's §2.3,
//! eq:d_01 … d_03): what `cito expect --terminal SPEC` takes the expectation of.
//!
//! | spec | `C_N(x)` | Gaussian-exponential form? |
//! |---|---|---|
//! | `const` or `const:c` | `1` or `c` | yes |
//! | `x1` | `x₁` (a coordinate, by its state name) | yes (linear prefactor) |
//! | `x1*x2`, `x1*x1*x2`, … | a product of coordinates (a moment) | yes for one or two factors |
//! | `box:a1..b1,a2..b2,…` | `1{aᵢ ≤ xᵢ ≤ bᵢ for all i}`, one interval per coordinate in state order (`inf`, `-inf` allowed) | no |
//! | `call:x1:K` | `max(x₁ − K, 0)` | no |
//! | `put:x1:K` | `max(K − x₁, 0)` | no |
//! | `exp:a1,a2,…` | `exp(aᵀx)`, one coefficient per coordinate | yes |
//! | `expr:EXPRESSION` | any expression of the state names and the scenario's parameters (the grammar of scenario expressions, e.g. `expr:x1^2 + sin(x2)`) | no |
//!
//! A Gaussian-exponential terminal is `(xᵀΠx + ψᵀx + φ) · exp(−½ xᵀHx + hᵀx + c)`
//! ([`GaussianForm`]): the backward recursion of `cito-moments` keeps that form in
//! closed form when the model is linear-Gaussian.
//!
//! ```
//! use cito_model::terminal::Terminal;
//! let names = vec!["x1".to_string(), "x2".to_string()];
//! let c = Terminal::parse("call:x2:0.5", &names).unwrap();
//! assert_eq!(c.eval(&[0.0, 0.75]), 0.25);
//! assert!(Terminal::parse("call:x3:0.5", &names).is_err());
//! ```

/// Why a terminal spec was refused. Every message quotes the spec.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("--terminal `{spec}`: {message}")]
pub struct TerminalError {
    /// The spec as given.
    pub spec: String,
    /// What is wrong with it.
    pub message: String,
}

/// A terminal function `C_N(x)`.
#[derive(Debug, Clone, PartialEq)]
pub enum Terminal {
    /// `c`.
    Constant(f64),
    /// `Π x_{iⱼ}` over the listed coordinate indices (repeats allowed).
    Product(Vec<usize>),
    /// `1{lo ≤ x ≤ hi}` coordinate-wise (bounds included).
    Box {
        /// Lower bounds, one per coordinate.
        lo: Vec<f64>,
        /// Upper bounds, one per coordinate.
        hi: Vec<f64>,
    },
    /// `max(x_i − K, 0)`.
    Call {
        /// Coordinate index `i`.
        coord: usize,
        /// Strike `K`.
        strike: f64,
    },
    /// `max(K − x_i, 0)`.
    Put {
        /// Coordinate index `i`.
        coord: usize,
        /// Strike `K`.
        strike: f64,
    },
    /// `exp(aᵀx)`.
    Exp(Vec<f64>),
    /// An expression of the state names (and the scenario's parameters):
    /// `expr:x1^2 + sin(x2)`.
    Expression(Box<TerminalExpression>),
}

/// The compiled expression of [`Terminal::Expression`].
#[derive(Debug, Clone, PartialEq)]
pub struct TerminalExpression {
    /// The expression as written.
    pub source: String,
    program: cito_expr::Program,
}

/// `(xᵀΠx + ψᵀx + φ) · exp(−½ xᵀHx + hᵀx + c)`, matrices `m × m` row-major and
/// symmetric.
#[derive(Debug, Clone, PartialEq)]
pub struct GaussianForm {
    /// `Π` of the polynomial prefactor.
    pub poly_quad: Vec<f64>,
    /// `ψ` of the polynomial prefactor.
    pub poly_lin: Vec<f64>,
    /// `φ` of the polynomial prefactor.
    pub poly_const: f64,
    /// `H` of the exponent.
    pub hess: Vec<f64>,
    /// `h` of the exponent.
    pub lin: Vec<f64>,
    /// `c` of the exponent.
    pub log_scale: f64,
}

impl GaussianForm {
    /// `φ` (times `exp(0)`): a constant in dimension `m`.
    pub fn constant(m: usize, phi: f64) -> Self {
        GaussianForm {
            poly_quad: vec![0.0; m * m],
            poly_lin: vec![0.0; m],
            poly_const: phi,
            hess: vec![0.0; m * m],
            lin: vec![0.0; m],
            log_scale: 0.0,
        }
    }

    /// The value at `x`.
    pub fn eval(&self, x: &[f64]) -> f64 {
        let m = x.len();
        let mut poly = self.poly_const;
        let mut expo = self.log_scale;
        for i in 0..m {
            poly += self.poly_lin[i] * x[i];
            expo += self.lin[i] * x[i];
            for j in 0..m {
                poly += x[i] * self.poly_quad[i * m + j] * x[j];
                expo -= 0.5 * x[i] * self.hess[i * m + j] * x[j];
            }
        }
        poly * expo.exp()
    }
}

fn err(spec: &str, message: impl Into<String>) -> TerminalError {
    TerminalError {
        spec: spec.to_string(),
        message: message.into(),
    }
}

fn number(spec: &str, what: &str, s: &str) -> Result<f64, TerminalError> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| err(spec, format!("{what} `{s}` is not a number")))?;
    if v.is_nan() {
        return Err(err(spec, format!("{what} is NaN")));
    }
    Ok(v)
}

fn finite(spec: &str, what: &str, s: &str) -> Result<f64, TerminalError> {
    let v = number(spec, what, s)?;
    if !v.is_finite() {
        return Err(err(spec, format!("{what} `{s}` must be finite")));
    }
    Ok(v)
}

fn coordinate(spec: &str, names: &[String], s: &str) -> Result<usize, TerminalError> {
    names.iter().position(|n| n == s.trim()).ok_or_else(|| {
        err(
            spec,
            format!(
                "`{}` is not a state name (the state names are {})",
                s.trim(),
                names.join(", ")
            ),
        )
    })
}

fn per_coordinate<'a>(
    spec: &str,
    names: &[String],
    body: &'a str,
    what: &str,
) -> Result<Vec<&'a str>, TerminalError> {
    let parts: Vec<&str> = body.split(',').collect();
    if parts.len() != names.len() {
        return Err(err(
            spec,
            format!(
                "expected {} {what}, one per state coordinate ({}), found {}",
                names.len(),
                names.join(", "),
                parts.len()
            ),
        ));
    }
    Ok(parts)
}

impl Terminal {
    /// Parses a spec (see the module table) against the state names.
    pub fn parse(spec: &str, names: &[String]) -> Result<Terminal, TerminalError> {
        Terminal::parse_in(spec, names, &[])
    }

    /// [`parse`](Self::parse) with the scenario's parameters, which an `expr:` spec may
    /// use by name.
    pub fn parse_in(
        spec: &str,
        names: &[String],
        parameters: &[(String, f64)],
    ) -> Result<Terminal, TerminalError> {
        let s = spec.trim();
        if let Some(body) = s.strip_prefix("expr:") {
            let mut scope = cito_expr::Scope::new();
            for (i, n) in names.iter().enumerate() {
                scope.define(n.clone(), cito_expr::Expr::Var(cito_expr::Var::Path(i)));
            }
            for (n, v) in parameters {
                scope.define(n.clone(), cito_expr::Expr::num(*v));
            }
            let e = cito_expr::parse(body, &scope)
                .map_err(|e| err(spec, format!("{e} (of the expression after `expr:`)")))?;
            return Ok(Terminal::Expression(Box::new(TerminalExpression {
                source: body.to_string(),
                program: cito_expr::Program::compile(&[e], names.len(), 0),
            })));
        }
        if s.is_empty() {
            return Err(err(
                spec,
                "empty; expected one of const, const:c, a state name, x1*x2, box:a..b,…, call:x:K, put:x:K, exp:a1,…",
            ));
        }
        let (kind, body) = match s.split_once(':') {
            Some((k, b)) => (k.trim(), Some(b)),
            None => (s, None),
        };
        match (kind, body) {
            ("const", None) => Ok(Terminal::Constant(1.0)),
            ("const", Some(b)) => Ok(Terminal::Constant(finite(spec, "the constant", b)?)),
            ("box", Some(b)) => {
                let parts = per_coordinate(spec, names, b, "intervals lo..hi")?;
                let (mut lo, mut hi) = (Vec::new(), Vec::new());
                for (p, name) in parts.iter().zip(names) {
                    let (a, z) = p.split_once("..").ok_or_else(|| {
                        err(
                            spec,
                            format!("the interval `{p}` of {name} is not of the form lo..hi"),
                        )
                    })?;
                    let (a, z) = (
                        number(spec, "a lower bound", a)?,
                        number(spec, "an upper bound", z)?,
                    );
                    if a > z {
                        return Err(err(
                            spec,
                            format!("the interval of {name} is empty ({a} > {z})"),
                        ));
                    }
                    lo.push(a);
                    hi.push(z);
                }
                Ok(Terminal::Box { lo, hi })
            }
            ("call" | "put", Some(b)) => {
                let (c, k) = b.split_once(':').ok_or_else(|| {
                    err(
                        spec,
                        format!("expected {kind}:NAME:STRIKE, e.g. {kind}:{}:0.5", names[0]),
                    )
                })?;
                let coord = coordinate(spec, names, c)?;
                let strike = finite(spec, "the strike", k)?;
                Ok(if kind == "call" {
                    Terminal::Call { coord, strike }
                } else {
                    Terminal::Put { coord, strike }
                })
            }
            ("exp", Some(b)) => {
                let parts = per_coordinate(spec, names, b, "coefficients")?;
                let a = parts
                    .iter()
                    .map(|p| finite(spec, "a coefficient", p))
                    .collect::<Result<Vec<f64>, _>>()?;
                Ok(Terminal::Exp(a))
            }
            ("box" | "call" | "put" | "exp", None) => Err(err(
                spec,
                format!(
                    "`{kind}` needs parameters after a colon, e.g. box:0..1,…, call:NAME:K, put:NAME:K, exp:a1,…"
                ),
            )),
            (_, None) => {
                let idx = s
                    .split('*')
                    .map(|f| coordinate(spec, names, f))
                    .collect::<Result<Vec<usize>, _>>()?;
                Ok(Terminal::Product(idx))
            }
            (k, Some(_)) => Err(err(
                spec,
                format!(
                    "unknown kind `{k}`; valid kinds are const, box, call, put, exp, or a product of state names such as x1*x2"
                ),
            )),
        }
    }

    /// `C_N(x)`.
    pub fn eval(&self, x: &[f64]) -> f64 {
        match self {
            Terminal::Constant(c) => *c,
            Terminal::Product(idx) => idx.iter().map(|&i| x[i]).product(),
            Terminal::Box { lo, hi } => {
                let inside = x
                    .iter()
                    .zip(lo.iter().zip(hi))
                    .all(|(x, (a, b))| (*a..=*b).contains(x));
                if inside { 1.0 } else { 0.0 }
            }
            Terminal::Call { coord, strike } => (x[*coord] - strike).max(0.0),
            Terminal::Put { coord, strike } => (strike - x[*coord]).max(0.0),
            Terminal::Exp(a) => a.iter().zip(x).map(|(a, x)| a * x).sum::<f64>().exp(),
            Terminal::Expression(e) => {
                let mut out = [0.0];
                e.program.eval(x, &[], &mut out);
                out[0]
            }
        }
    }

    /// `(log |C_N(x)|, sign C_N(x))`, `(−∞, 0)` where `C_N(x) = 0`; `exp(aᵀx)` on the log
    /// scale directly, so it cannot overflow.
    pub fn log_abs(&self, x: &[f64]) -> (f64, f64) {
        if let Terminal::Exp(a) = self {
            return (a.iter().zip(x).map(|(a, x)| a * x).sum(), 1.0);
        }
        let c = self.eval(x);
        if c == 0.0 {
            (f64::NEG_INFINITY, 0.0)
        } else {
            (c.abs().ln(), c.signum())
        }
    }

    /// `log |C_N(x_i)|` and the signs for `n` points in structure-of-arrays layout
    /// (`xs[c * n + i]`, `m` coordinates).
    pub fn log_abs_block(
        &self,
        m: usize,
        xs: &[f64],
        n: usize,
        log_abs: &mut [f64],
        sign: &mut [f64],
    ) {
        let mut x = vec![0.0; m];
        for i in 0..n {
            for c in 0..m {
                x[c] = xs[c * n + i];
            }
            (log_abs[i], sign[i]) = self.log_abs(&x);
        }
    }

    /// The Gaussian-exponential form in dimension `m`, when there is one: constants,
    /// one coordinate, a product of two coordinates, `exp(aᵀx)`.
    pub fn gaussian_form(&self, m: usize) -> Option<GaussianForm> {
        let mut f = GaussianForm::constant(m, 1.0);
        match self {
            Terminal::Constant(c) => f.poly_const = *c,
            Terminal::Product(idx) => match idx[..] {
                [i] => {
                    f.poly_const = 0.0;
                    f.poly_lin[i] = 1.0;
                }
                [i, j] => {
                    f.poly_const = 0.0;
                    f.poly_quad[i * m + j] += 0.5;
                    f.poly_quad[j * m + i] += 0.5;
                }
                _ => return None,
            },
            Terminal::Exp(a) => f.lin.copy_from_slice(a),
            Terminal::Box { .. }
            | Terminal::Call { .. }
            | Terminal::Put { .. }
            | Terminal::Expression(_) => return None,
        }
        Some(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names() -> Vec<String> {
        vec!["x1".into(), "x2".into()]
    }

    #[test]
    fn every_kind_evaluates() {
        let x = [0.5, -2.0];
        let cases = [
            ("const", 1.0),
            ("const:-3", -3.0),
            ("x2", -2.0),
            ("x1*x2*x2", 2.0),
            ("box:0..1,-inf..-1", 1.0),
            ("box:0..0.4,-inf..inf", 0.0),
            ("call:x1:0.25", 0.25),
            ("put:x1:0.25", 0.0),
            ("put:x2:1", 3.0),
            ("exp:2,0.5", 0.0f64.exp()),
        ];
        for (spec, want) in cases {
            let t = Terminal::parse(spec, &names()).unwrap();
            assert_eq!(t.eval(&x), want, "{spec}");
            let (l, s) = t.log_abs(&x);
            let back = if s == 0.0 { 0.0 } else { s * l.exp() };
            assert!((back - want).abs() < 1e-15, "{spec}: log_abs");
        }
    }

    #[test]
    fn gaussian_forms_agree_with_the_functions() {
        for spec in ["const:2", "x1", "x2*x1", "x2*x2", "exp:0.3,-1"] {
            let t = Terminal::parse(spec, &names()).unwrap();
            let f = t.gaussian_form(2).unwrap();
            for x in [[0.5, -2.0], [1.5, 0.25]] {
                assert!((f.eval(&x) - t.eval(&x)).abs() < 1e-14, "{spec}");
            }
        }
        for spec in ["x1*x1*x2", "box:0..1,0..1", "call:x1:0", "put:x2:0"] {
            let t = Terminal::parse(spec, &names()).unwrap();
            assert!(t.gaussian_form(2).is_none(), "{spec}");
        }
    }
}
