//! The scenario file format as serde sees it: one type per TOML table, every table
//! closed to unknown keys. Nothing here is checked beyond the types; the `validate`
//! module turns a [`RawScenario`] into a [`super::Scenario`].

use serde::Deserialize;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawScenario {
    pub(super) name: Option<String>,
    pub(super) description: Option<String>,
    pub(super) time: RawTime,
    pub(super) state: RawState,
    pub(super) drift: RawDrift,
    pub(super) diffusion: RawDiffusion,
    pub(super) potential: Option<RawPotential>,
    pub(super) control: Option<RawControl>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawTime {
    pub(super) dt: f64,
    #[serde(default)]
    pub(super) t0: f64,
    pub(super) steps: usize,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawState {
    pub(super) names: Vec<String>,
    pub(super) mean: Vec<f64>,
    pub(super) cov: Vec<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub(super) enum RawDrift {
    LimitCycle {
        rate: Option<f64>,
        forcing: Option<f64>,
        frequency: Option<f64>,
    },
    Affine {
        a: Vec<Vec<f64>>,
        b: Vec<f64>,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawDiffusion {
    pub(super) q: Vec<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub(super) enum RawPotential {
    QuadraticTarget {
        sigma_nu: Vec<Vec<f64>>,
        target: RawTarget,
    },
    LogBarrier {
        a: Vec<f64>,
    },
    DoubleWell {
        sigma_nu: Vec<Vec<f64>>,
        target: RawTarget,
    },
    Observation {
        sigma_nu: Vec<Vec<f64>>,
        measurement: RawMeasurement,
        observations: RawObservations,
    },
}

#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub(super) enum RawTarget {
    Constant {
        value: Vec<f64>,
    },
    Tanh {
        scale: Vec<f64>,
        rate: f64,
        center: f64,
    },
}

#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub(super) enum RawMeasurement {
    Linear { c: Vec<Vec<f64>> },
    RangeBearing { origin: [f64; 2] },
    Ranges { origins: Vec<[f64; 2]> },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawObservations {
    pub(super) file: String,
    pub(super) columns: Vec<String>,
    #[serde(default = "default_step_column")]
    pub(super) step_column: String,
}

fn default_step_column() -> String {
    "step".to_string()
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawControl {
    pub(super) b: Option<Vec<Vec<f64>>>,
    pub(super) r: Option<Vec<Vec<f64>>>,
    pub(super) names: Option<Vec<String>>,
}
