//! Suite files: a list of validation cases run as one family.
//!
//! ```toml
//! name = "exact"                         # optional; default: the file stem
//! description = "free text"              # optional
//! alpha = 0.01                           # optional family-wise error rate
//!
//! [defaults]                             # optional, for every case
//! paths = 100000
//! seed = 1
//! replicates = 20
//! every = 1
//! steps = 1000
//!
//! [[case]]
//! name = "linear-free/free"              # optional; default: "<scenario name>/<sampler>"
//! scenario = "../scenarios/linear-free.toml"   # relative to the suite file
//! sampler = "free"                       # free | weighted | closed-loop
//! # paths, seed, replicates, every, steps: override the defaults
//! # perturb = "q=1.05"                   # run a scaled model against this reference
//! # expect_exact = true                  # test even where the reference is approximate
//! # closed_loop_drawn = true             # closed-loop paths drawn from N(x̂₀, P₀)
//! # proposal = "guided"                  # weighted: bootstrap (default) | guided
//! # tempering = 0.9                      # weighted, bootstrap: adaptive tempering's ESS fraction
//! ```
//!
//! Unknown keys are an error. Flags on the command line override the file.

use crate::ValidateError;
use crate::perturb::Perturbation;
use cito_engine::SamplerInfo;
use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSuite {
    name: Option<String>,
    description: Option<String>,
    alpha: Option<f64>,
    #[serde(default)]
    defaults: RawDefaults,
    #[serde(default)]
    case: Vec<RawCase>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawDefaults {
    paths: Option<u64>,
    seed: Option<u64>,
    replicates: Option<usize>,
    every: Option<usize>,
    steps: Option<usize>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCase {
    name: Option<String>,
    scenario: String,
    sampler: String,
    paths: Option<u64>,
    seed: Option<u64>,
    replicates: Option<usize>,
    every: Option<usize>,
    steps: Option<usize>,
    perturb: Option<String>,
    expect_exact: Option<bool>,
    closed_loop_drawn: Option<bool>,
    proposal: Option<String>,
    tempering: Option<f64>,
}

/// One case of a suite, before its scenario is loaded.
#[derive(Debug, Clone, PartialEq)]
pub struct SuiteCase {
    /// Label (`None`: `<scenario name>/<sampler>`).
    pub name: Option<String>,
    /// The scenario file, resolved against the suite's directory.
    pub scenario: PathBuf,
    /// The sampler.
    pub sampler: &'static SamplerInfo,
    /// Paths per ensemble.
    pub paths: Option<u64>,
    /// Seed.
    pub seed: Option<u64>,
    /// Weighted replicates.
    pub replicates: Option<usize>,
    /// Check every E-th step.
    pub every: Option<usize>,
    /// Overrides the scenario's `time.steps`.
    pub steps: Option<usize>,
    /// The perturbation of the Monte Carlo model.
    pub perturb: Option<Perturbation>,
    /// Test even where the reference is approximate.
    pub expect_exact: bool,
    /// Closed-loop paths drawn from `N(x̂₀, P₀)`.
    pub closed_loop_drawn: bool,
    /// Weighted: the proposal (`None`: the command line's, by default bootstrap).
    pub proposal: Option<cito_engine::Proposal>,
    /// Weighted, bootstrap: adaptive tempering's ESS fraction (`None`: the command
    /// line's `--tempering`, by default none).
    pub tempering: Option<f64>,
}

/// A parsed suite.
#[derive(Debug, Clone, PartialEq)]
pub struct Suite {
    /// Name.
    pub name: String,
    /// Description.
    pub description: String,
    /// The file.
    pub path: PathBuf,
    /// Its full text (recorded in the report's metadata).
    pub text: String,
    /// Family-wise error rate, if the file sets one.
    pub alpha: Option<f64>,
    /// The cases, with the defaults applied.
    pub cases: Vec<SuiteCase>,
}

impl Suite {
    /// Reads and checks a suite file.
    pub fn load(path: &Path) -> Result<Suite, ValidateError> {
        let text = std::fs::read_to_string(path).map_err(|e| ValidateError::Suite {
            file: path.to_path_buf(),
            message: format!("cannot read the suite: {e}"),
        })?;
        Suite::from_toml(&text, path)
    }

    /// Parses `text`, reported as coming from `path`.
    pub fn from_toml(text: &str, path: &Path) -> Result<Suite, ValidateError> {
        let err = |message: String| ValidateError::Suite {
            file: path.to_path_buf(),
            message,
        };
        let raw: RawSuite = toml::from_str(text).map_err(|e| err(e.to_string()))?;
        if raw.case.is_empty() {
            return Err(err("the suite has no [[case]]".into()));
        }
        if let Some(a) = raw.alpha
            && !(a > 0.0 && a < 1.0)
        {
            return Err(err(format!("field `alpha`: must be in (0, 1), found {a}")));
        }
        let dir = path.parent().unwrap_or(Path::new("."));
        let d = &raw.defaults;
        let mut cases = Vec::with_capacity(raw.case.len());
        for (i, c) in raw.case.into_iter().enumerate() {
            let field = |f: &str| format!("case[{i}].{f}");
            let sampler: &'static SamplerInfo = cito_engine::registry::find(&c.sampler)
                .map_err(|e: String| err(format!("field `{}`: {e}", field("sampler"))))?;
            let perturb = match &c.perturb {
                None => None,
                Some(p) => Some(
                    p.parse::<Perturbation>()
                        .map_err(|e| err(format!("field `{}`: {e}", field("perturb"))))?,
                ),
            };
            let proposal = match &c.proposal {
                None => None,
                Some(p) => Some(
                    p.parse::<cito_engine::Proposal>()
                        .map_err(|e| err(format!("field `{}`: {e}", field("proposal"))))?,
                ),
            };
            cases.push(SuiteCase {
                name: c.name,
                scenario: dir.join(&c.scenario),
                sampler,
                paths: c.paths.or(d.paths),
                seed: c.seed.or(d.seed),
                replicates: c.replicates.or(d.replicates),
                every: c.every.or(d.every),
                steps: c.steps.or(d.steps),
                perturb,
                expect_exact: c.expect_exact.unwrap_or(false),
                closed_loop_drawn: c.closed_loop_drawn.unwrap_or(false),
                proposal,
                tempering: c.tempering,
            });
        }
        let name = raw.name.unwrap_or_else(|| {
            path.file_stem()
                .map_or("suite".into(), |s| s.to_string_lossy().into_owned())
        });
        Ok(Suite {
            name,
            description: raw.description.unwrap_or_default(),
            path: path.to_path_buf(),
            text: text.to_string(),
            alpha: raw.alpha,
            cases,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_defaults_and_overrides() {
        let text = r#"
            alpha = 0.05
            [defaults]
            paths = 100
            seed = 7
            [[case]]
            scenario = "a.toml"
            sampler = "free"
            [[case]]
            name = "b"
            scenario = "b.toml"
            sampler = "weighted"
            paths = 5
            perturb = "q=1.1"
        "#;
        let s = Suite::from_toml(text, Path::new("/x/suite.toml")).unwrap();
        assert_eq!(s.name, "suite");
        assert_eq!(s.alpha, Some(0.05));
        assert_eq!(s.cases[0].paths, Some(100));
        assert_eq!(s.cases[0].scenario, Path::new("/x/a.toml"));
        assert_eq!(s.cases[1].paths, Some(5));
        assert_eq!(s.cases[1].seed, Some(7));
        assert!(s.cases[1].perturb.is_some());
        let bad = Suite::from_toml("[[case]]\nscenario='a'\nsampler='x'\n", Path::new("s.toml"));
        assert!(bad.unwrap_err().to_string().contains("case[0].sampler"));
        let unknown = Suite::from_toml(
            "[[case]]\nscenario='a'\nsampler='free'\nfoo=1\n",
            Path::new("s.toml"),
        );
        assert!(unknown.unwrap_err().to_string().contains("foo"));
        assert!(Suite::from_toml("", Path::new("s.toml")).is_err());
    }
}
