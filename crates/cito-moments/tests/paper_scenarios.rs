//! The difference equations on the paper's scenarios (MODEL.md §6).

use cito_model::{LoadOptions, Model, ModelVisitor, Scenario};
use cito_moments::{MomentError, StepMoments, UpdateForm, trajectory};
use std::path::PathBuf;

fn scenario(name: &str, steps: Option<usize>) -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/scenarios")
        .join(name);
    Scenario::load(
        &path,
        &LoadOptions {
            steps,
            observations: None,
            ..Default::default()
        },
    )
    .unwrap()
}

struct Run(UpdateForm);
impl ModelVisitor for Run {
    type Output = Result<Vec<StepMoments>, MomentError>;
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        trajectory(model, self.0, false)
    }
}

#[test]
fn barrier_leaves_the_domain_at_step_404() {
    let s = scenario("paper-log-barrier.toml", Some(5000));
    let err = s.visit(Run(UpdateForm::CounterTerm)).unwrap_err();
    match err {
        MomentError::Domain { step, ref mean, .. } => {
            assert_eq!(step, 404, "{err}");
            assert!(
                (mean[0] - 6.8876).abs() < 1e-3 && (mean[1] + 0.0229).abs() < 1e-3,
                "{mean:?}"
            );
        }
        other => panic!("expected a domain error, got {other}"),
    }
}
