//! The scenario file format as serde sees it: one type per TOML table, every table
//! closed to unknown keys. Nothing here is checked beyond the types; the `validate`
//! module turns a [`RawScenario`] into a [`super::Scenario`].

use super::parse;
use serde::Deserialize;

/// An enum of tables tagged by their `kind` (a kebab-case name per variant), every
/// variant closed to unknown keys. Its `Deserialize` goes through
/// [`parse::tagged`], so that an error inside names its field (serde's derived
/// internally tagged enums buffer the table and lose the path and the position).
macro_rules! tagged {
    (
        $(#[$meta:meta])*
        $name:ident {
            $( $kind:literal => $variant:ident { $( $field:ident : $ty:ty ),* $(,)? } ),* $(,)?
        }
    ) => {
        $(#[$meta])*
        pub(super) enum $name {
            $( $variant { $( $field: $ty ),* } ),*
        }

        impl<'de> Deserialize<'de> for $name {
            fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
                const KINDS: &[&str] = &[$($kind),*];
                parse::tagged(deserializer, KINDS, |kind, table| match kind {
                    $(
                        $kind => {
                            #[derive(Deserialize)]
                            #[serde(deny_unknown_fields)]
                            struct Fields { $( $field: $ty ),* }
                            let f: Fields = parse::variant(table)?;
                            Ok($name::$variant { $( $field: f.$field ),* })
                        }
                    )*
                    other => Err(parse::unknown_kind(other, KINDS)),
                })
            }
        }
    };
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawScenario {
    pub(super) name: Option<String>,
    pub(super) description: Option<String>,
    pub(super) time: RawTime,
    pub(super) state: RawState,
    /// `[parameters]`: named numbers for the expressions of the file.
    pub(super) parameters: Option<std::collections::BTreeMap<String, f64>>,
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

tagged! {
    /// `[drift]`.
    RawDrift {
        "limit-cycle" => LimitCycle {
            rate: Option<f64>,
            forcing: Option<f64>,
            frequency: Option<f64>,
        },
        "affine" => Affine { a: Vec<Vec<f64>>, b: Vec<f64> },
        "expression" => Expression { f: Vec<String> },
        "lorenz96" => Lorenz96 {
            forcing: f64,
            integrator: Option<String>,
        },
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawDiffusion {
    pub(super) q: Vec<Vec<RawEntry>>,
}

/// A matrix entry: a number, or an expression string (of `t` and the parameters for
/// `diffusion.q`, of the parameters for `potential.sigma_nu`).
#[derive(Debug, Clone, PartialEq)]
pub(super) enum RawEntry {
    Number(f64),
    Expression(String),
}

impl<'de> Deserialize<'de> for RawEntry {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Entry;
        impl serde::de::Visitor<'_> for Entry {
            type Value = RawEntry;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a number or an expression string")
            }
            fn visit_f64<E>(self, v: f64) -> Result<RawEntry, E> {
                Ok(RawEntry::Number(v))
            }
            fn visit_i64<E>(self, v: i64) -> Result<RawEntry, E> {
                Ok(RawEntry::Number(v as f64))
            }
            fn visit_u64<E>(self, v: u64) -> Result<RawEntry, E> {
                Ok(RawEntry::Number(v as f64))
            }
            fn visit_str<E>(self, v: &str) -> Result<RawEntry, E> {
                Ok(RawEntry::Expression(v.to_string()))
            }
        }
        deserializer.deserialize_any(Entry)
    }
}

tagged! {
    /// `[potential]`.
    RawPotential {
        "quadratic-target" => QuadraticTarget {
            sigma_nu: Vec<Vec<f64>>,
            target: RawTarget,
        },
        "log-barrier" => LogBarrier { a: Vec<f64> },
        "double-well" => DoubleWell {
            sigma_nu: Vec<Vec<f64>>,
            target: RawTarget,
        },
        "observation" => Observation {
            sigma_nu: Vec<Vec<f64>>,
            measurement: RawMeasurement,
            observations: RawObservations,
        },
        "expression" => Expression {
            l: Vec<String>,
            sigma_nu: Option<Vec<Vec<RawEntry>>>,
            v: Option<String>,
            domain: Option<Vec<String>>,
            observations: Option<RawObservations>,
        },
    }
}

tagged! {
    /// `potential.target`.
    RawTarget {
        "constant" => Constant { value: Vec<f64> },
        "tanh" => Tanh {
            scale: Vec<f64>,
            rate: f64,
            center: f64,
        },
    }
}

tagged! {
    /// `potential.measurement`.
    RawMeasurement {
        "linear" => Linear { c: Vec<Vec<f64>> },
        "range-bearing" => RangeBearing { origin: [f64; 2] },
        "ranges" => Ranges { origins: Vec<[f64; 2]> },
    }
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
