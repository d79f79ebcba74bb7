//! The text of an expression parsed into an [`Expr`], in a [`Scope`] that says what
//! each name means; errors give the 1-based column.
//!
//! ```text
//! condition := expr ('>' | '>=' | '<' | '<=') expr
//! expr      := term (('+' | '-') term)*
//! term      := unary (('*' | '/') unary)*
//! unary     := '-' unary | power                 -x^2 is -(x^2)
//! power     := primary ('^' unary)?              right-associative: a^b^c = a^(b^c)
//! primary   := number | name | name '(' expr (',' expr)* ')' | '(' expr ')'
//! ```

use crate::ast::{BinOp, Expr, Func};
use thiserror::Error;

/// What the names of an expression mean: inputs, parameters (numbers) and the
/// constant `pi`.
#[derive(Debug, Clone, Default)]
pub struct Scope {
    entries: Vec<(String, Expr)>,
}

impl Scope {
    /// An empty scope (only `pi` and the functions are known).
    pub fn new() -> Self {
        Scope::default()
    }

    /// Adds `name` meaning `value` (a later entry of the same name wins).
    pub fn define(&mut self, name: impl Into<String>, value: Expr) {
        self.entries.push((name.into(), value));
    }

    fn lookup(&self, name: &str) -> Option<Expr> {
        if let Some((_, e)) = self.entries.iter().rev().find(|(n, _)| n == name) {
            return Some(e.clone());
        }
        (name == "pi").then(|| Expr::num(std::f64::consts::PI))
    }

    /// The names the scope defines, in order of definition, then `pi`.
    pub fn names(&self) -> Vec<&str> {
        let mut out: Vec<&str> = Vec::new();
        for (n, _) in &self.entries {
            if !out.contains(&n.as_str()) {
                out.push(n);
            }
        }
        out.push("pi");
        out
    }
}

/// A syntax or name error at a column of the expression's text.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("column {column}: {message}")]
pub struct ParseError {
    /// 1-based column (in characters) where the problem is.
    pub column: usize,
    /// What is wrong.
    pub message: String,
}

/// A domain condition `g > 0` (strict) or `g ≥ 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct Condition {
    /// `g`: the left side minus the right side, or the other way round for `<`.
    pub g: Expr,
    /// Whether `g = 0` is outside (`>` and `<`).
    pub strict: bool,
}

impl Condition {
    /// Whether the value `g` satisfies the condition (NaN never does).
    #[inline(always)]
    pub fn holds(&self, g: f64) -> bool {
        if self.strict { g > 0.0 } else { g >= 0.0 }
    }
}

/// Parses `src` as an expression in `scope`.
pub fn parse(src: &str, scope: &Scope) -> Result<Expr, ParseError> {
    let mut p = Parser::new(src, scope)?;
    let e = p.expr()?;
    p.finish()?;
    Ok(e)
}

/// Parses `src` as a condition `a > b`, `a >= b`, `a < b` or `a <= b` in `scope`.
pub fn parse_condition(src: &str, scope: &Scope) -> Result<Condition, ParseError> {
    let mut p = Parser::new(src, scope)?;
    let lhs = p.expr()?;
    let (tok, column) = p.next();
    let (greater, strict) = match tok {
        Tok::Cmp(c) => c,
        _ => {
            return Err(ParseError {
                column,
                message: "expected a comparison `>`, `>=`, `<` or `<=`".into(),
            });
        }
    };
    let rhs = p.expr()?;
    p.finish()?;
    let g = if greater {
        Expr::sub(lhs, rhs)
    } else {
        Expr::sub(rhs, lhs)
    };
    Ok(Condition { g, strict })
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Num(f64),
    Name(String),
    Op(char),
    /// `(greater, strict)`.
    Cmp((bool, bool)),
    Open,
    Close,
    Comma,
    End,
}

struct Parser<'a> {
    toks: Vec<(Tok, usize)>,
    pos: usize,
    scope: &'a Scope,
}

fn lex(src: &str) -> Result<Vec<(Tok, usize)>, ParseError> {
    let chars: Vec<char> = src.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let column = i + 1;
        if c.is_whitespace() {
            i += 1;
            continue;
        }
        if c.is_ascii_digit() || (c == '.' && chars.get(i + 1).is_some_and(|d| d.is_ascii_digit()))
        {
            let start = i;
            while i < chars.len() && (chars[i].is_ascii_digit() || chars[i] == '.') {
                i += 1;
            }
            if i < chars.len() && (chars[i] == 'e' || chars[i] == 'E') {
                let mut j = i + 1;
                if j < chars.len() && (chars[j] == '+' || chars[j] == '-') {
                    j += 1;
                }
                if j < chars.len() && chars[j].is_ascii_digit() {
                    i = j;
                    while i < chars.len() && chars[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            let text: String = chars[start..i].iter().collect();
            let v: f64 = text.parse().map_err(|_| ParseError {
                column,
                message: format!("`{text}` is not a number"),
            })?;
            out.push((Tok::Num(v), column));
            continue;
        }
        if c.is_ascii_alphabetic() || c == '_' {
            let start = i;
            while i < chars.len() && (chars[i].is_ascii_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
            out.push((Tok::Name(chars[start..i].iter().collect()), column));
            continue;
        }
        let tok = match c {
            '+' | '-' | '*' | '/' | '^' => Tok::Op(c),
            '(' => Tok::Open,
            ')' => Tok::Close,
            ',' => Tok::Comma,
            '>' | '<' => {
                let strict = chars.get(i + 1) != Some(&'=');
                if !strict {
                    i += 1;
                }
                Tok::Cmp((c == '>', strict))
            }
            _ => {
                return Err(ParseError {
                    column,
                    message: format!("unexpected character `{c}`"),
                });
            }
        };
        out.push((tok, column));
        i += 1;
    }
    out.push((Tok::End, chars.len() + 1));
    Ok(out)
}

impl<'a> Parser<'a> {
    fn new(src: &str, scope: &'a Scope) -> Result<Self, ParseError> {
        Ok(Parser {
            toks: lex(src)?,
            pos: 0,
            scope,
        })
    }

    fn peek(&self) -> &Tok {
        &self.toks[self.pos].0
    }

    fn next(&mut self) -> (Tok, usize) {
        let t = self.toks[self.pos].clone();
        if self.pos + 1 < self.toks.len() {
            self.pos += 1;
        }
        t
    }

    fn column(&self) -> usize {
        self.toks[self.pos].1
    }

    fn finish(&mut self) -> Result<(), ParseError> {
        match self.peek() {
            Tok::End => Ok(()),
            Tok::Close => Err(self.error("unmatched `)`")),
            _ => Err(self.error("expected an operator or the end of the expression")),
        }
    }

    fn error(&self, message: impl Into<String>) -> ParseError {
        ParseError {
            column: self.column(),
            message: message.into(),
        }
    }

    fn expr(&mut self) -> Result<Expr, ParseError> {
        let mut acc = self.term()?;
        while let Tok::Op(c @ ('+' | '-')) = *self.peek() {
            self.next();
            let rhs = self.term()?;
            let op = if c == '+' { BinOp::Add } else { BinOp::Sub };
            acc = Expr::bin(op, acc, rhs);
        }
        Ok(acc)
    }

    fn term(&mut self) -> Result<Expr, ParseError> {
        let mut acc = self.unary()?;
        while let Tok::Op(c @ ('*' | '/')) = *self.peek() {
            self.next();
            let rhs = self.unary()?;
            let op = if c == '*' { BinOp::Mul } else { BinOp::Div };
            acc = Expr::bin(op, acc, rhs);
        }
        Ok(acc)
    }

    fn unary(&mut self) -> Result<Expr, ParseError> {
        if *self.peek() == Tok::Op('-') {
            self.next();
            return Ok(Expr::neg(self.unary()?));
        }
        if *self.peek() == Tok::Op('+') {
            self.next();
            return self.unary();
        }
        self.power()
    }

    fn power(&mut self) -> Result<Expr, ParseError> {
        let base = self.primary()?;
        if *self.peek() == Tok::Op('^') {
            self.next();
            let exponent = self.unary()?;
            return Ok(Expr::pow(base, exponent));
        }
        Ok(base)
    }

    fn primary(&mut self) -> Result<Expr, ParseError> {
        let (tok, column) = self.next();
        match tok {
            Tok::Num(v) => Ok(Expr::num(v)),
            Tok::Open => {
                let e = self.expr()?;
                match self.next() {
                    (Tok::Close, _) => Ok(e),
                    (_, column) => Err(ParseError {
                        column,
                        message: "expected `)`".into(),
                    }),
                }
            }
            Tok::Name(name) => {
                if *self.peek() == Tok::Open {
                    return self.call(&name, column);
                }
                self.scope.lookup(&name).ok_or_else(|| ParseError {
                    column,
                    message: unknown_name(&name, self.scope),
                })
            }
            Tok::End => Err(ParseError {
                column,
                message: "the expression ends where a value is expected".into(),
            }),
            other => Err(ParseError {
                column,
                message: format!(
                    "expected a number, a name or `(`, found {}",
                    describe(&other)
                ),
            }),
        }
    }

    fn call(&mut self, name: &str, column: usize) -> Result<Expr, ParseError> {
        let Some(&(_, func, arity)) = Func::GRAMMAR.iter().find(|(n, _, _)| *n == name) else {
            let message = if self.scope.lookup(name).is_some() {
                format!("`{name}` is not a function")
            } else {
                format!(
                    "unknown function `{name}`; the functions are {}",
                    function_list()
                )
            };
            return Err(ParseError { column, message });
        };
        self.next(); // `(`
        let mut args = vec![self.expr()?];
        while *self.peek() == Tok::Comma {
            self.next();
            args.push(self.expr()?);
        }
        match self.next() {
            (Tok::Close, _) => {}
            (_, column) => {
                return Err(ParseError {
                    column,
                    message: format!("expected `,` or `)` in the arguments of `{name}`"),
                });
            }
        }
        if args.len() != arity {
            return Err(ParseError {
                column,
                message: format!(
                    "`{name}` takes {arity} argument{}, found {}",
                    if arity == 1 { "" } else { "s" },
                    args.len()
                ),
            });
        }
        let mut args = args.into_iter();
        let a = args.next().expect("one argument at least");
        Ok(Expr::call(func, a, args.next()))
    }
}

fn describe(t: &Tok) -> String {
    match t {
        Tok::Num(v) => format!("the number {v}"),
        Tok::Name(n) => format!("`{n}`"),
        Tok::Op(c) => format!("`{c}`"),
        Tok::Cmp(_) => "a comparison".into(),
        Tok::Open => "`(`".into(),
        Tok::Close => "`)`".into(),
        Tok::Comma => "`,`".into(),
        Tok::End => "the end".into(),
    }
}

fn function_list() -> String {
    Func::GRAMMAR
        .iter()
        .map(|(n, _, _)| *n)
        .collect::<Vec<_>>()
        .join(", ")
}

fn unknown_name(name: &str, scope: &Scope) -> String {
    if Func::GRAMMAR.iter().any(|(n, _, _)| *n == name) {
        return format!("`{name}` is a function: call it as `{name}(…)`");
    }
    format!(
        "unknown name `{name}`; the names here are {}",
        scope.names().join(", ")
    )
}
