//! The expression parts of a scenario: `[parameters]` with their `--set` overrides,
//! `[drift] kind = "expression"`, matrices whose entries are expressions
//! (`diffusion.q` of `t`, `potential.sigma_nu` of the parameters) and
//! `[potential] kind = "expression"`. Every error names the field, the expression's
//! index and the column in it.

use super::fields::{BuildResult, Builder};
use super::toml_types::RawEntry;
use crate::expression::{Domain, ExprDrift, ExprPotential, ExprValue};
use crate::traits::DiffusionSchedule;
use cito_expr::{Condition, Expr, Program, Scope, Var, parse, parse_condition};
use std::collections::BTreeMap;

/// The parameters of a scenario after the overrides, in name order.
pub(super) type Parameters = Vec<(String, f64)>;

/// A matrix as read: all numbers, or entries of which some are expressions (with
/// their text), row-major.
pub(super) enum Entries {
    Numbers(Vec<Vec<f64>>),
    Expressions(Vec<(String, Expr)>),
}

/// Names an expression may not take as a parameter: the time and the functions.
fn reserved(name: &str) -> bool {
    name == "t" || name == "pi" || cito_expr::Func::GRAMMAR.iter().any(|(n, _, _)| *n == name)
}

impl Builder<'_> {
    /// `[parameters]` with `overrides` (`--set name=value`) applied.
    pub(super) fn parameters(
        &self,
        raw: Option<BTreeMap<String, f64>>,
        overrides: &[(String, f64)],
        state_names: &[String],
    ) -> BuildResult<Parameters> {
        let mut params: Parameters = raw.unwrap_or_default().into_iter().collect();
        for (name, v) in &params {
            let field = format!("parameters.{name}");
            if !is_identifier(name) {
                return Err(self.err(
                    &field,
                    "a parameter name must be a letter or `_` followed by letters, digits or `_`",
                ));
            }
            if reserved(name) {
                return Err(self.err(
                    &field,
                    format!("`{name}` is reserved (the time `t`, `pi` and the functions)"),
                ));
            }
            if state_names.iter().any(|s| s == name) {
                return Err(self.err(&field, format!("`{name}` is also a state name")));
            }
            self.finite(&field, *v)?;
        }
        for (name, v) in overrides {
            match params.iter_mut().find(|(n, _)| n == name) {
                Some(slot) => slot.1 = self.finite(&format!("--set {name}"), *v)?,
                None => {
                    let known: Vec<&str> = params.iter().map(|(n, _)| n.as_str()).collect();
                    return Err(self.err(
                        &format!("--set {name}"),
                        if known.is_empty() {
                            "the scenario has no [parameters] table".to_string()
                        } else {
                            format!("unknown parameter; the parameters are {}", known.join(", "))
                        },
                    ));
                }
            }
        }
        Ok(params)
    }

    /// `src`, the expression at `field`, parsed in `scope`.
    fn expression(&self, field: &str, src: &str, scope: &Scope) -> BuildResult<Expr> {
        parse(src, scope).map_err(|e| self.err(field, format!("`{src}`: {e}")))
    }

    fn condition(&self, field: &str, src: &str, scope: &Scope) -> BuildResult<Condition> {
        parse_condition(src, scope).map_err(|e| self.err(field, format!("`{src}`: {e}")))
    }

    /// `[drift] kind = "expression"`: one expression per state coordinate.
    pub(super) fn expression_drift(
        &self,
        f: Vec<String>,
        state_names: &[String],
        params: &Parameters,
    ) -> BuildResult<ExprDrift> {
        let m = state_names.len();
        if f.len() != m {
            return Err(self.err(
                "drift.f",
                format!(
                    "the state has {m} coordinates, but {} expressions are given",
                    f.len()
                ),
            ));
        }
        let scope = state_scope(state_names, &[], params);
        let exprs = f
            .iter()
            .enumerate()
            .map(|(i, src)| self.expression(&format!("drift.f[{i}]"), src, &scope))
            .collect::<BuildResult<Vec<_>>>()?;
        Ok(ExprDrift::new(f, &exprs))
    }

    /// A matrix of numbers and expressions: the numbers, if every entry is one, else
    /// the expressions (in `scope`) row-major, the numbers among them as constants.
    pub(super) fn entries(
        &self,
        field: &str,
        rows_in: &[Vec<RawEntry>],
        scope: &Scope,
    ) -> BuildResult<Entries> {
        let all_numbers = rows_in
            .iter()
            .flatten()
            .all(|e| matches!(e, RawEntry::Number(_)));
        if all_numbers {
            return Ok(Entries::Numbers(
                rows_in
                    .iter()
                    .map(|r| {
                        r.iter()
                            .map(|e| match e {
                                RawEntry::Number(v) => *v,
                                RawEntry::Expression(_) => unreachable!("all numbers"),
                            })
                            .collect()
                    })
                    .collect(),
            ));
        }
        let mut out = Vec::new();
        for (i, row) in rows_in.iter().enumerate() {
            for (j, e) in row.iter().enumerate() {
                out.push(match e {
                    RawEntry::Number(v) => (format!("{v:?}"), Expr::num(*v)),
                    RawEntry::Expression(src) => {
                        let e = self.expression(&format!("{field}[{i}][{j}]"), src, scope)?;
                        (src.clone(), e)
                    }
                });
            }
        }
        Ok(Entries::Expressions(out))
    }

    /// A matrix of numbers and expressions of the parameters only, evaluated.
    pub(super) fn constant_matrix(
        &self,
        field: &str,
        rows_in: &[Vec<RawEntry>],
        params: &Parameters,
    ) -> BuildResult<Vec<Vec<f64>>> {
        let scope = parameter_scope(params);
        match self.entries(field, rows_in, &scope)? {
            Entries::Numbers(numbers) => Ok(numbers),
            Entries::Expressions(exprs) => {
                let mut values = exprs.iter().map(|(_, e)| e.eval(&[], &[]));
                Ok(rows_in
                    .iter()
                    .map(|r| {
                        r.iter()
                            .map(|_| values.next().unwrap_or(f64::NAN))
                            .collect()
                    })
                    .collect())
            }
        }
    }

    /// `diffusion.q` as expressions of `t`: the schedule, with `Q(t_0)`'s entries.
    /// A state-dependent entry is refused.
    pub(super) fn diffusion_schedule(
        &self,
        exprs: Vec<(String, Expr)>,
        rows_in: &[Vec<RawEntry>],
        state_names: &[String],
    ) -> BuildResult<DiffusionSchedule> {
        let m = state_names.len();
        if rows_in.len() != m || rows_in.iter().any(|r| r.len() != m) {
            return Err(self.err(
                "diffusion.q",
                format!("expected a {m} × {m} matrix of numbers or expressions of t"),
            ));
        }
        for (k, (src, e)) in exprs.iter().enumerate() {
            if e.depends_on_path() {
                return Err(self.err(
                    &format!("diffusion.q[{}][{}]", k / m, k % m),
                    format!(
                        "`{src}` depends on the state; a state-dependent diffusion is outside \
                         the model (MODEL.md §1): Q may depend on t and the parameters only"
                    ),
                ));
            }
        }
        let label = format!(
            "Q(t) = [{}]",
            exprs
                .iter()
                .map(|(s, _)| s.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
        // Q reads no path input: the state names resolve to path inputs only so that
        // a state-dependent entry is caught above.
        let exprs: Vec<Expr> = exprs.into_iter().map(|(_, e)| e).collect();
        let program = Program::compile(&exprs, 0, 1);
        Ok(DiffusionSchedule::new(label, move |t, out| {
            program.eval(&[], &[t], out)
        }))
    }

    /// `[potential] kind = "expression"`.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn expression_potential(
        &self,
        l: Vec<String>,
        sigma_nu: Option<Vec<Vec<RawEntry>>>,
        v: Option<String>,
        domain: Option<Vec<String>>,
        observation_names: &[String],
        y: Vec<f64>,
        state_names: &[String],
        mean0: &[f64],
        t0: f64,
        params: &Parameters,
    ) -> BuildResult<ExprPotential> {
        let m = state_names.len();
        let r = l.len();
        if r == 0 {
            return Err(self.err("potential.l", "the residual has no components"));
        }
        if observation_names.len() + 1 > crate::expression::STEP_INPUTS {
            return Err(self.err(
                "potential.observations.columns",
                format!(
                    "at most {} observation columns, found {}",
                    crate::expression::STEP_INPUTS - 1,
                    observation_names.len()
                ),
            ));
        }
        let scope = state_scope(state_names, observation_names, params);
        let residual = l
            .iter()
            .enumerate()
            .map(|(i, src)| self.expression(&format!("potential.l[{i}]"), src, &scope))
            .collect::<BuildResult<Vec<_>>>()?;
        let residual_names: Vec<String> = (1..=r).map(|j| format!("l{j}")).collect();
        let l_scope = state_scope(&residual_names, &[], params);
        let (value, domain) = match (sigma_nu, v) {
            (Some(_), Some(_)) => {
                return Err(self.err(
                    "potential.v",
                    "give either `sigma_nu` (V = ½ lᵀ Σ_ν⁻¹ l) or `v`, not both",
                ));
            }
            (None, None) => {
                return Err(self.err(
                    "potential",
                    "an expression potential needs `sigma_nu` (V = ½ lᵀ Σ_ν⁻¹ l) or `v` (V in l1 … ln)",
                ));
            }
            (Some(sigma), None) => {
                if domain.is_some() {
                    return Err(self.err(
                        "potential.domain",
                        "a domain goes with a general `v`; the quadratic V of `sigma_nu` is defined everywhere",
                    ));
                }
                let rows = self.constant_matrix("potential.sigma_nu", &sigma, params)?;
                let (_, chol) = self.spd("potential.sigma_nu", &rows, r).map_err(|e| {
                    self.err(
                        "potential.sigma_nu",
                        format!("(the residual has {r} components) {}", strip_file(&e)),
                    )
                })?;
                let w = crate::dense::spd_inverse_from_cholesky(&chol, r);
                let value = self.constructed("potential.sigma_nu", ExprValue::quadratic(r, w))?;
                (value, None)
            }
            (None, Some(src)) => {
                let v = self.expression("potential.v", &src, &l_scope)?;
                let domain = match domain {
                    None => None,
                    Some(list) => {
                        let conditions = list
                            .iter()
                            .enumerate()
                            .map(|(i, c)| {
                                self.condition(&format!("potential.domain[{i}]"), c, &l_scope)
                            })
                            .collect::<BuildResult<Vec<_>>>()?;
                        Some(Domain::new(list, &conditions, r))
                    }
                };
                (ExprValue::general(&v, r), domain)
            }
        };
        // Without observations the residual of the initial mean is known: it must lie
        // in the domain, as the built-in log barrier requires of `state.mean`.
        if let Some(d) = &domain
            && observation_names.is_empty()
        {
            let mut l0 = vec![0.0; r];
            Program::compile(&residual, m, 1).eval(mean0, &[t0], &mut l0);
            if let Some(i) = d.violated(t0, &l0) {
                return Err(self.err(
                    &format!("potential.domain[{i}]"),
                    format!(
                        "the initial mean (state.mean) is outside the domain: `{}` fails at l = {:?}",
                        d.sources()[i],
                        l0
                    ),
                ));
            }
        }
        let ny = observation_names.len();
        Ok(ExprPotential::new(l, &residual, m, ny, y, value, domain))
    }
}

/// The message of a scenario error without its `file: field:` prefix.
pub(super) fn strip_file(e: &super::ScenarioError) -> String {
    match e {
        super::ScenarioError::Invalid { message, .. } => message.clone(),
        other => other.to_string(),
    }
}

fn is_identifier(name: &str) -> bool {
    let mut chars = name.chars();
    chars
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// The parameters as numbers.
fn parameter_scope(params: &Parameters) -> Scope {
    let mut scope = Scope::new();
    for (n, v) in params {
        scope.define(n.clone(), Expr::num(*v));
    }
    scope
}

/// `names` as path inputs `0..`, `t` as step input 0, `step_names` as the step inputs
/// after it, and the parameters as numbers.
pub(super) fn state_scope(names: &[String], step_names: &[String], params: &Parameters) -> Scope {
    let mut scope = Scope::new();
    for (i, n) in names.iter().enumerate() {
        scope.define(n.clone(), Expr::Var(Var::Path(i)));
    }
    scope.define("t", Expr::Var(Var::Step(0)));
    for (j, n) in step_names.iter().enumerate() {
        scope.define(n.clone(), Expr::Var(Var::Step(1 + j)));
    }
    for (n, v) in params {
        scope.define(n.clone(), Expr::num(*v));
    }
    scope
}
