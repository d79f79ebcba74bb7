//! The reference moments of each sampler (MODEL.md §5) and whether they are exact.

use crate::ValidateError;
use cito_engine::{Reference, SamplerInfo};
use cito_model::{Drift, ItoModel, Model, ModelVisitor, NoPotential, Potential, Scenario};
use cito_moments::{MomentError, UpdateForm, trajectory};
use faer::Mat;

/// The reference of one step.
#[derive(Debug, Clone, PartialEq)]
pub struct RefStep {
    /// `k`.
    pub step: usize,
    /// `t_k`.
    pub t: f64,
    /// The mean the sampler's ensemble should have.
    pub mean: Vec<f64>,
    /// Its covariance, `m × m` row-major.
    pub cov: Vec<f64>,
    /// Closed-loop: the mean of the control input into `k`.
    pub u_mean: Option<Vec<f64>>,
    /// Closed-loop: its covariance, `p × p` row-major.
    pub u_cov: Option<Vec<f64>>,
    /// Weighted: `log Z_k`.
    pub log_z_step: Option<f64>,
}

fn row_major(a: &Mat<f64>) -> Vec<f64> {
    let (r, c) = (a.nrows(), a.ncols());
    let mut v = Vec::with_capacity(r * c);
    for i in 0..r {
        for j in 0..c {
            v.push(a[(i, j)]);
        }
    }
    v
}

struct RefVisitor {
    sampler: &'static SamplerInfo,
    closed_loop_drawn: bool,
}

impl ModelVisitor for RefVisitor {
    type Output = Result<Vec<RefStep>, MomentError>;
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        match self.sampler.reference {
            Reference::Prediction => {
                // The prediction-only equations: the same drift without the potential
                // (the update is then the identity).
                let free = ItoModel::<M::Drift, NoPotential> {
                    spec: model.spec(),
                    drift: model.drift(),
                    potential: None,
                };
                let rows = trajectory(&free, UpdateForm::CounterTerm, false)?;
                Ok(rows
                    .into_iter()
                    .map(|r| RefStep {
                        step: r.step,
                        t: r.t,
                        mean: r.state.mean,
                        cov: row_major(&r.state.cov),
                        u_mean: None,
                        u_cov: None,
                        log_z_step: None,
                    })
                    .collect())
            }
            Reference::Weighted => {
                let rows = trajectory(model, UpdateForm::CounterTerm, false)?;
                Ok(rows
                    .into_iter()
                    .map(|r| RefStep {
                        step: r.step,
                        t: r.t,
                        mean: r.state.mean,
                        cov: row_major(&r.state.cov),
                        u_mean: None,
                        u_cov: None,
                        log_z_step: r.log_z_step,
                    })
                    .collect())
            }
            Reference::ClosedLoop => {
                if model.potential().is_none() {
                    return Err(MomentError::NoPotential);
                }
                let rows = trajectory(model, UpdateForm::CounterTerm, self.closed_loop_drawn)?;
                Ok(rows
                    .into_iter()
                    .map(|r| {
                        let cl = r.closed_loop.expect("closed-loop moments with a potential");
                        let (u_mean, u_cov) = match r.closed_loop_control {
                            Some((m, c)) => (Some(m), Some(row_major(&c))),
                            None => (None, None),
                        };
                        RefStep {
                            step: r.step,
                            t: r.t,
                            mean: cl.mean,
                            cov: row_major(&cl.cov),
                            u_mean,
                            u_cov,
                            log_z_step: None,
                        }
                    })
                    .collect())
            }
        }
    }
}

/// The reference moments of `sampler` on `scenario`, `k = 0..K`: free → the
/// prediction-only equations; weighted → prediction + update and `log Z_k`;
/// closed-loop → the closed-loop equations (`C₀ = 0`, or `P₀` when
/// `closed_loop_drawn`) with the control's mean and covariance.
pub fn reference(
    scenario: &Scenario,
    sampler: &'static SamplerInfo,
    closed_loop_drawn: bool,
) -> Result<Vec<RefStep>, ValidateError> {
    scenario
        .visit(RefVisitor {
            sampler,
            closed_loop_drawn,
        })
        .map_err(|source| ValidateError::Moments {
            scenario: scenario.name.clone(),
            error: source,
        })
}

/// The reference moments of `sampler` on any model (see [`reference()`]).
pub fn reference_of<M: Model>(
    model: &M,
    sampler: &'static SamplerInfo,
    closed_loop_drawn: bool,
) -> Result<Vec<RefStep>, cito_moments::MomentError> {
    RefVisitor {
        sampler,
        closed_loop_drawn,
    }
    .visit(model)
}

/// Why a sampler's reference is only approximate on a scenario (MODEL.md §5), or
/// `None` when it is exact: [`inexact_reason_of`] on the scenario's model.
pub fn inexact_reason(scenario: &Scenario, sampler: &'static SamplerInfo) -> Option<String> {
    struct Exactness {
        sampler: &'static SamplerInfo,
        potential_kind: &'static str,
    }
    impl ModelVisitor for Exactness {
        type Output = Option<String>;
        fn visit<M: Model>(self, model: &M) -> Option<String> {
            inexact_reason_of(model, self.sampler, self.potential_kind)
        }
    }
    scenario.visit(Exactness {
        sampler,
        potential_kind: scenario.potential_kind(),
    })
}

/// Why a sampler's reference is only approximate on `model` (MODEL.md §5), or `None`
/// when it is exact, from the properties the model reports: free needs an affine
/// drift ([`Drift::is_affine`]); weighted also a quadratic `V`
/// ([`Potential::value_is_quadratic`]) of an affine residual
/// ([`Potential::residual_is_affine`]); closed-loop also a constant `Σ_ν`
/// ([`Potential::sigma_nu_is_constant`]). `potential_kind` names the potential in
/// the reason.
pub fn inexact_reason_of<M: Model>(
    model: &M,
    sampler: &'static SamplerInfo,
    potential_kind: &str,
) -> Option<String> {
    let mut reasons = Vec::new();
    if !model.drift().is_affine() {
        reasons.push("the drift is not affine".to_string());
    }
    if sampler.reference != Reference::Prediction
        && let Some(p) = model.potential()
    {
        if !(p.residual_is_affine() && p.value_is_quadratic()) {
            reasons.push(format!(
                "the {potential_kind} potential is not quadratic in an affine residual"
            ));
        } else if sampler.control && !p.sigma_nu_is_constant() {
            reasons.push(format!(
                "the Σ_ν of the {potential_kind} potential depends on the state"
            ));
        }
    }
    (!reasons.is_empty()).then(|| reasons.join("; "))
}

#[cfg(test)]
mod tests {
    use super::*;
    use cito_engine::registry::{CLOSED_LOOP, FREE, WEIGHTED};
    use cito_model::drift::Affine;
    use cito_model::potential::{QuadraticTarget, Target};
    use cito_model::{At, LoadOptions, ModelSpec};
    use std::path::Path;

    /// The exactness of every shipped scenario and sampler, as it was when it came
    /// from matching on the built-in enums (the reasons are stored in reports).
    #[test]
    fn exactness_of_the_shipped_scenarios() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/scenarios");
        let drift = "the drift is not affine";
        let pot =
            |k: &str| format!("{drift}; the {k} potential is not quadratic in an affine residual");
        for (file, free, constrained) in [
            ("linear-free.toml", None, None),
            ("linear-target.toml", None, None),
            ("linear-4d-target.toml", None, None),
            (
                "paper-free.toml",
                Some(drift.to_string()),
                Some(drift.to_string()),
            ),
            (
                "paper-quadratic-target.toml",
                Some(drift.to_string()),
                Some(drift.to_string()),
            ),
            (
                "paper-log-barrier.toml",
                Some(drift.to_string()),
                Some(pot("log-barrier")),
            ),
            (
                "paper-double-well.toml",
                Some(drift.to_string()),
                Some(pot("double-well")),
            ),
            (
                "paper-ekf.toml",
                Some(drift.to_string()),
                Some(pot("observation")),
            ),
        ] {
            let s = Scenario::load(&dir.join(file), &LoadOptions::default()).unwrap();
            assert_eq!(inexact_reason(&s, FREE), free, "{file} free");
            for sampler in [WEIGHTED, CLOSED_LOOP] {
                assert_eq!(
                    inexact_reason(&s, sampler),
                    constrained,
                    "{file} {sampler:?}"
                );
            }
        }
    }

    /// A quadratic target that does not claim a constant `Σ_ν` (a conservative user
    /// model): exact for the weighted sampler, not for the closed loop.
    struct Modest(QuadraticTarget);

    impl Potential for Modest {
        fn residual_dim(&self) -> usize {
            self.0.residual_dim()
        }
        fn residual(&self, at: At, x: &[f64], l: &mut [f64]) {
            self.0.residual(at, x, l)
        }
        fn residual_jacobian(&self, at: At, x: &[f64], out: &mut [f64]) {
            self.0.residual_jacobian(at, x, out)
        }
        fn residual_curvature(&self, at: At, x: &[f64], g: &[f64], out: &mut [f64]) {
            self.0.residual_curvature(at, x, g, out)
        }
        fn value(&self, at: At, l: &[f64]) -> f64 {
            self.0.value(at, l)
        }
        fn gradient(&self, at: At, l: &[f64], out: &mut [f64]) {
            self.0.gradient(at, l, out)
        }
        fn hessian(&self, at: At, l: &[f64], out: &mut [f64]) {
            self.0.hessian(at, l, out)
        }
        fn residual_is_affine(&self) -> bool {
            true
        }
        fn value_is_quadratic(&self) -> bool {
            true
        }
        fn sigma_nu_is_constant(&self) -> bool {
            false
        }
    }

    #[test]
    fn exactness_comes_from_the_model_properties() {
        let spec = ModelSpec::new(
            vec!["x".into()],
            1.0,
            0.0,
            5,
            vec![0.0],
            vec![1.0],
            vec![0.1],
        )
        .unwrap();
        let drift = Affine::new(vec![-0.1], vec![0.0]).unwrap();
        let target = QuadraticTarget::new(Target::Constant(vec![1.0]), vec![10.0]).unwrap();
        let exact = ItoModel {
            spec: &spec,
            drift: &drift,
            potential: Some(&target),
        };
        for sampler in [FREE, WEIGHTED, CLOSED_LOOP] {
            assert_eq!(inexact_reason_of(&exact, sampler, "user"), None);
        }
        let modest = Modest(target.clone());
        let model = ItoModel {
            spec: &spec,
            drift: &drift,
            potential: Some(&modest),
        };
        assert_eq!(inexact_reason_of(&model, WEIGHTED, "user"), None);
        assert_eq!(
            inexact_reason_of(&model, CLOSED_LOOP, "user").as_deref(),
            Some("the Σ_ν of the user potential depends on the state")
        );
    }
}
