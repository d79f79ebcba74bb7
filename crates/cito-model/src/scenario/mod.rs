//! Scenario files: a TOML description of a model, validated into a [`Scenario`].
//!
//! ```toml
//! name = "paper-quadratic-target"          # optional; default: the file stem
//! description = "Figs. 2–3 of the paper"   # optional
//!
//! [time]
//! dt = 1.0
//! t0 = 0.0          # optional, default 0
//! steps = 5000
//!
//! [state]
//! names = ["x1", "x2"]
//! mean = [0.5, 0.5]
//! cov = [[1.0, 0.0], [0.0, 1.0]]
//!
//! [drift]
//! kind = "limit-cycle"     # or "affine" with a = [[…]], b = […]
//!
//! [diffusion]
//! q = [[0.001, 0.0], [0.0, 0.001]]
//!
//! [potential]              # optional
//! kind = "quadratic-target"
//! sigma_nu = [[0.001, 0.0], [0.0, 0.0001]]
//! target = { kind = "constant", value = [0.2, -0.1] }
//!
//! [control]                # optional: B (m × p), R (p × p), names; default B = R = I
//! ```
//!
//! Unknown keys are an error, every matrix is checked for shape, finiteness, symmetry
//! and positive definiteness where the model needs it, and every error names the file
//! and the field. See the README for the full reference.
//!
//! The module is split by what each part holds:
//!
//! * `toml_types` — the file format as serde sees it;
//! * `parse` — the text parsed into it, type errors naming the dotted field;
//! * `fields` — the checks of single fields (finite, shape, symmetric positive
//!   definite, names, targets);
//! * `validate` — the whole file validated into a [`ModelSpec`] with its built-in
//!   drift, potential and control;
//! * `builtin` — [`BuiltinDrift`], [`BuiltinPotential`], their construction from
//!   the file, and the [`ModelVisitor`] that hands them on as one `M: Model`;
//! * `observations` — the [`TableReader`] of observation tables and the layout of
//!   the observations by step;
//! * `error` — [`ScenarioError`].
//!
//! The submodules are private; everything public is re-exported here.

mod builtin;
mod error;
mod expressions;
mod fields;
mod observations;
mod parse;
mod toml_types;
mod validate;

pub use builtin::{BuiltinDrift, BuiltinPotential, ModelVisitor};
pub use error::ScenarioError;
pub use observations::{ObservationFile, TableReader};

use crate::traits::{Model, ModelSpec};
use fields::Builder;
use std::path::{Path, PathBuf};

/// The largest step count `K` a scenario (`time.steps`) or an override
/// (`--steps`, [`LoadOptions::steps`]) may ask for: `10⁸`.
///
/// Every command keeps `K + 1` per-step rows in memory (moments, summaries), so a
/// count far beyond any run that could finish would otherwise overflow the
/// allocation size or abort on a failed allocation; it is refused at load time
/// instead, with the field named. The same bound caps the step index of an
/// observation file. `10⁸` steps of the paper's 2-D model take over an hour for
/// `cito moments` alone.
pub const MAX_STEPS: usize = 100_000_000;

/// How to load a scenario.
#[derive(Default)]
pub struct LoadOptions<'a> {
    /// Overrides `time.steps` (validated the same way, `1..=MAX_STEPS`, its errors
    /// naming `--steps`).
    pub steps: Option<usize>,
    /// Reads the observation file of an observation potential. Without a reader the
    /// potential is built with no observations (enough to generate them).
    pub observations: Option<&'a dyn TableReader>,
    /// Overrides of `[parameters]` (`--set name=value`); an unknown name is an error.
    pub parameters: Vec<(String, f64)>,
}

impl std::fmt::Debug for LoadOptions<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoadOptions")
            .field("steps", &self.steps)
            .field("observations", &self.observations.is_some())
            .field("parameters", &self.parameters)
            .finish()
    }
}

/// A validated scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// Scenario name.
    pub name: String,
    /// Free-text description.
    pub description: String,
    /// The file it was read from.
    pub path: PathBuf,
    /// The full text of the file (stored in output metadata).
    pub text: String,
    /// Names, time grid, initial moments, diffusion, control.
    pub spec: ModelSpec,
    /// The drift.
    pub drift: BuiltinDrift,
    /// The potential, if any.
    pub potential: Option<BuiltinPotential>,
    /// The observation file of an observation potential.
    pub observation_file: Option<ObservationFile>,
    /// The values of `[parameters]` after the `--set` overrides, in name order.
    pub parameters: Vec<(String, f64)>,
}

impl Scenario {
    /// Loads and validates `path`.
    pub fn load(path: &Path, options: &LoadOptions<'_>) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            file: path.to_path_buf(),
            source,
        })?;
        Scenario::from_toml(&text, path, options)
    }

    /// Validates the TOML `text`, reported as coming from `path` (observation files
    /// are resolved against its directory).
    pub fn from_toml(
        text: &str,
        path: &Path,
        options: &LoadOptions<'_>,
    ) -> Result<Scenario, ScenarioError> {
        let raw = parse::parse(text, path)?;
        Builder { file: path }.build(raw, text, options)
    }

    /// Whether the model has a potential.
    pub fn has_potential(&self) -> bool {
        self.potential.is_some()
    }

    /// Whether the model is linear-Gaussian ([`Model::is_linear_gaussian`]: an affine
    /// drift, and no potential or a quadratic `V` of an affine residual with constant
    /// `Σ_ν`; among the built-ins, the quadratic target and the linear observation).
    /// Then the Gaussian difference equations, `log Z` and the backward recursion of
    /// `cito-moments` are exact.
    pub fn is_linear_gaussian(&self) -> bool {
        struct LinearGaussian;
        impl ModelVisitor for LinearGaussian {
            type Output = bool;
            fn visit<M: Model>(self, model: &M) -> bool {
                model.is_linear_gaussian()
            }
        }
        self.visit(LinearGaussian)
    }
}
