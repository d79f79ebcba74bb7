//! # cito-expr
//!
//! The arithmetic of a user model written in a scenario file: expressions parsed
//! ([`parse`]) in a [`Scope`] of names, differentiated exactly and symbolically
//! ([`Expr::derivative`]), and compiled with their derivatives into one
//! [`Program`] that is evaluated over structure-of-arrays blocks of paths.
//!
//! ```
//! use cito_expr::{Expr, Program, Scope, Var, parse};
//!
//! let mut scope = Scope::new();
//! scope.define("x", Expr::Var(Var::Path(0)));
//! scope.define("t", Expr::Var(Var::Step(0)));
//! scope.define("mu", Expr::num(2.0));
//! let f = parse("mu * sin(t) * x^2", &scope)?;
//! let df = f.derivative(0); // 2 mu sin(t) x
//! let program = Program::compile(&[f, df], 1, 1);
//! // Three paths at x = 1, 2, 3 and t = π/2: f then f', each for the three paths.
//! let mut out = [0.0; 6];
//! program.eval_block(&[std::f64::consts::FRAC_PI_2], &[1.0, 2.0, 3.0], 3, &mut out);
//! assert_eq!(out, [2.0, 8.0, 18.0, 4.0, 8.0, 12.0]);
//! assert!(parse("mu * sin(", &scope).is_err());
//! # Ok::<(), cito_expr::ParseError>(())
//! ```
//!
//! Nothing here knows about states, residuals or time: the caller maps its names to
//! path inputs (evaluated per path), step inputs (once per step) and numbers. See
//! the README's "Your own model" for the grammar as a user sees it.
#![warn(missing_docs)]

mod ast;
mod parse;
mod program;

pub use ast::{BinOp, Expr, Func, Var, wrap_angle};
pub use parse::{Condition, ParseError, Scope, parse, parse_condition};
pub use program::{CHUNK, Program};
