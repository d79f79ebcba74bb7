//! Deliberately wrong models: the Monte Carlo runs a scaled copy of the scenario and
//! is compared with the reference moments of the original — the way to measure the
//! power of the tests.
//!
//! | knob | what is scaled by `f` |
//! |---|---|
//! | `q` | the diffusion `Q` (its Cholesky factor by `√f`), or `Q(t)` at every `t` |
//! | `drift` | the affine `A` (not `b`), the limit cycle's rate `ε`, or the Lorenz-96 forcing `F` |
//! | `target` | the target `d(t)` of a quadratic-target or double-well potential (`d` or `d₀`) |
//! | `sigma_nu` | `Σ_ν` of a quadratic-target or double-well potential (`Σ_ν⁻¹` by `1/f`) |
//! | `p0` | the initial covariance `P₀` |
//! | `x0` | the initial mean `x̂₀` |
//!
//! Written `knob=f`, several separated by commas: `q=1.05,drift=0.98`.

use crate::ValidateError;
use cito_model::drift::{Affine, LimitCycle};
use cito_model::potential::{DoubleWell, QuadraticTarget, Target};
use cito_model::{BuiltinDrift, BuiltinPotential, Scenario};
use std::fmt;
use std::str::FromStr;

/// What a perturbation scales.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Knob {
    /// The diffusion `Q`.
    Q,
    /// The drift's `A`, rate or forcing.
    Drift,
    /// The potential's target.
    Target,
    /// The potential's `Σ_ν`.
    SigmaNu,
    /// `P₀`.
    P0,
    /// `x̂₀`.
    X0,
}

impl Knob {
    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Knob::Q => "q",
            Knob::Drift => "drift",
            Knob::Target => "target",
            Knob::SigmaNu => "sigma_nu",
            Knob::P0 => "p0",
            Knob::X0 => "x0",
        }
    }

    fn parse(s: &str) -> Option<Knob> {
        Some(match s {
            "q" => Knob::Q,
            "drift" => Knob::Drift,
            "target" => Knob::Target,
            "sigma_nu" => Knob::SigmaNu,
            "p0" => Knob::P0,
            "x0" => Knob::X0,
            _ => return None,
        })
    }
}

/// A list of scalings; empty means the model itself.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Perturbation {
    /// `(knob, factor)` pairs, applied in order.
    pub items: Vec<(Knob, f64)>,
}

impl Perturbation {
    /// No perturbation.
    pub fn none() -> Self {
        Perturbation::default()
    }

    /// Whether nothing is scaled.
    pub fn is_none(&self) -> bool {
        self.items.is_empty()
    }

    /// The scaled copy of `scenario`.
    pub fn apply(&self, scenario: &Scenario) -> Result<Scenario, ValidateError> {
        let mut s = scenario.clone();
        for &(knob, f) in &self.items {
            scale(&mut s, knob, f)?;
        }
        Ok(s)
    }
}

impl fmt::Display for Perturbation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.items.is_empty() {
            return f.write_str("none");
        }
        for (i, (k, v)) in self.items.iter().enumerate() {
            if i > 0 {
                f.write_str(",")?;
            }
            write!(f, "{}={}", k.name(), v)?;
        }
        Ok(())
    }
}

impl FromStr for Perturbation {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let mut items = Vec::new();
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (k, v) = part
                .split_once('=')
                .ok_or_else(|| format!("perturbation `{part}`: expected KNOB=FACTOR"))?;
            let knob = Knob::parse(k.trim()).ok_or_else(|| {
                format!(
                    "perturbation `{part}`: unknown knob `{}`; valid knobs are q, drift, target, sigma_nu, p0, x0",
                    k.trim()
                )
            })?;
            let f: f64 = v
                .trim()
                .parse()
                .map_err(|_| format!("perturbation `{part}`: `{}` is not a number", v.trim()))?;
            if !f.is_finite() || f <= 0.0 {
                return Err(format!(
                    "perturbation `{part}`: the factor must be a positive finite number"
                ));
            }
            items.push((knob, f));
        }
        if items.is_empty() {
            return Err("empty perturbation: expected KNOB=FACTOR, e.g. q=1.05".into());
        }
        Ok(Perturbation { items })
    }
}

fn scale_target(t: &Target, f: f64) -> Target {
    match t {
        Target::Constant(d) => Target::Constant(d.iter().map(|v| v * f).collect()),
        Target::Tanh {
            scale,
            rate,
            center,
        } => Target::Tanh {
            scale: scale.iter().map(|v| v * f).collect(),
            rate: *rate,
            center: *center,
        },
    }
}

fn scale(s: &mut Scenario, knob: Knob, f: f64) -> Result<(), ValidateError> {
    let bad = |what: &str| {
        ValidateError::Perturb(format!(
            "{}: `{}` cannot be scaled: {what}",
            s.path.display(),
            knob.name()
        ))
    };
    match knob {
        Knob::Q => {
            let m = s.spec.dim();
            s.spec.q.iter_mut().for_each(|v| *v *= f);
            s.spec.q_chol = cito_model::dense::cholesky_lower(&s.spec.q, m)
                .ok_or_else(|| bad("the scaled Q is not positive definite"))?;
            // A schedule Q(t) is scaled too: f · Q(t) at every t.
            if let Some(inner) = s.spec.diffusion_schedule.take() {
                let label = format!("{} × {f}", inner.label());
                s.spec.diffusion_schedule = Some(cito_model::DiffusionSchedule::new(
                    label,
                    move |t, out: &mut [f64]| {
                        inner.eval(t, out);
                        out.iter_mut().for_each(|v| *v *= f);
                    },
                ));
            }
        }
        Knob::Drift => {
            s.drift = match &s.drift {
                BuiltinDrift::Affine(a) => BuiltinDrift::Affine(
                    Affine::new(a.a().iter().map(|v| v * f).collect(), a.b().to_vec())
                        .map_err(|e| bad(&e.to_string()))?,
                ),
                BuiltinDrift::LimitCycle(l) => BuiltinDrift::LimitCycle(LimitCycle {
                    rate: l.rate * f,
                    ..l.clone()
                }),
                BuiltinDrift::Lorenz96(l) => BuiltinDrift::Lorenz96(
                    cito_model::Lorenz96::new(
                        cito_model::Drift::dim(l),
                        l.forcing() * f,
                        l.integrator(),
                        l.dt(),
                    )
                    .map_err(|e| bad(&e.to_string()))?,
                ),
                BuiltinDrift::Expression(_) => {
                    return Err(bad(
                        "the drift is an expression; to test a wrong drift, change one of its \
                         [parameters] with --set instead",
                    ));
                }
            }
        }
        Knob::Target | Knob::SigmaNu => {
            let target = knob == Knob::Target;
            let wf = if target { 1.0 } else { 1.0 / f };
            let tf = if target { f } else { 1.0 };
            s.potential = Some(match &s.potential {
                Some(BuiltinPotential::QuadraticTarget(p)) => BuiltinPotential::QuadraticTarget(
                    QuadraticTarget::new(
                        scale_target(p.target(), tf),
                        p.weight().iter().map(|v| v * wf).collect(),
                    )
                    .map_err(|e| bad(&e.to_string()))?,
                ),
                Some(BuiltinPotential::DoubleWell(p)) => BuiltinPotential::DoubleWell(
                    DoubleWell::new(
                        scale_target(p.target(), tf),
                        p.weight().iter().map(|v| v * wf).collect(),
                    )
                    .map_err(|e| bad(&e.to_string()))?,
                ),
                _ => {
                    return Err(bad(&format!(
                        "it needs a quadratic-target or double-well potential, the scenario has `{}`",
                        s.potential_kind()
                    )));
                }
            });
        }
        Knob::P0 => s.spec.cov0.iter_mut().for_each(|v| *v *= f),
        Knob::X0 => s.spec.mean0.iter_mut().for_each(|v| *v *= f),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_and_display() {
        let p: Perturbation = "q=1.05, drift=0.9".parse().unwrap();
        assert_eq!(p.items, vec![(Knob::Q, 1.05), (Knob::Drift, 0.9)]);
        assert_eq!(p.to_string(), "q=1.05,drift=0.9");
        assert!("q".parse::<Perturbation>().is_err());
        assert!("z=1".parse::<Perturbation>().is_err());
        assert!("q=-1".parse::<Perturbation>().is_err());
        assert!("q=abc".parse::<Perturbation>().is_err());
        assert!("".parse::<Perturbation>().is_err());
    }

    /// `q=f` scales a diffusion schedule too: the label says so and `Q(t)` is `f` times
    /// the original at every `t`; the constant `q` and its factor are scaled as before.
    #[test]
    fn q_scales_a_diffusion_schedule() {
        let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../data/scenarios/linear-target.toml");
        let mut s = Scenario::load(&path, &cito_model::LoadOptions::default()).unwrap();
        let q_const = s.spec.q.clone();
        let schedule = move |t: f64, out: &mut [f64]| {
            for (o, q) in out.iter_mut().zip(&q_const) {
                *o = q * (1.0 + 0.5 * t.sin());
            }
        };
        s.spec.diffusion_schedule = Some(cito_model::DiffusionSchedule::new(
            "Q (1 + 0.5 sin t)",
            schedule.clone(),
        ));
        let p: Perturbation = "q=2".parse().unwrap();
        let w = p.apply(&s).unwrap();
        let ws = w.spec.diffusion_schedule.as_ref().unwrap();
        assert_eq!(ws.label(), "Q (1 + 0.5 sin t) × 2");
        let m = s.spec.dim();
        for k in [0, 3, 17] {
            let t = s.spec.time(k);
            let mut want = vec![0.0; m * m];
            schedule(t, &mut want);
            want.iter_mut().for_each(|v| *v *= 2.0);
            assert_eq!(w.spec.diffusion_at(k).as_ref(), &want[..], "step {k}");
        }
        let q2: Vec<f64> = s.spec.q.iter().map(|v| v * 2.0).collect();
        assert_eq!(w.spec.q, q2);
        // The original is untouched.
        assert_eq!(s.spec.diffusion_at(3).as_ref(), {
            let mut q = vec![0.0; m * m];
            schedule(s.spec.time(3), &mut q);
            q
        });
    }
}
