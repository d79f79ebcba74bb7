//! # cito
//!
//! A Monte Carlo ensemble engine for constrained Ito processes in discrete time.
//! The `cito` binary is the usual entry point (see the README); this library is the
//! same engine for Rust users: it re-exports the workspace crates under short names
//! and gathers the items most programs need in [`prelude`].
//!
//! | module | crate | what it holds |
//! | --- | --- | --- |
//! | [`model`] | `cito-model` | the [`Drift`](model::Drift), [`Potential`](model::Potential) and [`Model`](model::Model) traits, [`ModelSpec`](model::ModelSpec), built-in drifts and potentials, scenario files |
//! | [`moments`] | `cito-moments` | the Gaussian difference equations ([`trajectory`](moments::trajectory)) |
//! | [`samplers`] | `cito-samplers` | the [`Sampler`](samplers::Sampler) trait and the free, weighted and closed-loop samplers |
//! | [`engine`] | `cito-engine` | [`run`](engine::run), [`run_sampler`](engine::run_sampler), [`run_collecting`](engine::run_collecting), [`Collector`](engine::Collector)s, the [`registry`](engine::registry) |
//! | [`stats`] | `cito-stats` | weighted moments, marginal histograms, resampling |
//! | [`validate`] | `cito-validate` | calibrated tests of an ensemble against its difference equations |
//! | [`io`] | `cito-io` | tables, Parquet and CSV, the [`schema`](io::schema) of every table cito writes |
//! | [`paths`] | `cito-paths` | per-path seeded random streams and fast normals |
//!
//! A model of your own is a type implementing the traits of [`model`]; the engine,
//! the moment equations and validation are generic over it. Here a scalar
//! Ornstein–Uhlenbeck drift `f(x) = −θ x` is written by hand and its free ensemble
//! mean is compared with the noise-free Euler recursion `m_{k+1} = (1 − θΔt) m_k`,
//! which is exact for an affine drift:
//!
//! ```
//! use cito::prelude::*;
//!
//! /// `f(t, x) = −θ x`.
//! struct Ou {
//!     theta: f64,
//! }
//!
//! impl Drift for Ou {
//!     fn dim(&self) -> usize {
//!         1
//!     }
//!     fn eval(&self, _t: f64, x: &[f64], out: &mut [f64]) {
//!         out[0] = -self.theta * x[0];
//!     }
//!     fn jacobian(&self, _t: f64, _x: &[f64], out: &mut [f64]) {
//!         out[0] = -self.theta;
//!     }
//!     fn is_affine(&self) -> bool {
//!         true
//!     }
//! }
//!
//! // Δt = 0.05, K = 40 steps, x₀ ~ N(2, 0.1), Q = 0.5.
//! let spec = ModelSpec::new(vec!["x".into()], 0.05, 0.0, 40, vec![2.0], vec![0.1], vec![0.5])?;
//! let drift = Ou { theta: 1.0 };
//! let model: ItoModel<'_, Ou, NoPotential> =
//!     ItoModel { spec: &spec, drift: &drift, potential: None };
//!
//! // 4000 free paths, seed 7, through the engine (the registered free sampler).
//! let out = run(&model, &RunConfig::new(registry::FREE, 4000, 7), &Silent)?;
//! assert_eq!(out.steps.len(), 41);
//!
//! // The sample mean at t = 2 against the exact mean 2 (1 − θΔt)^40 ≈ 0.257, with
//! // sd of the sample mean ≈ sqrt(Var/N) ≈ 0.008: 5 sd is 0.04.
//! let exact = 2.0 * (1.0f64 - 0.05).powi(40);
//! let last = out.steps.last().unwrap().mean.as_ref().unwrap()[0];
//! assert!((last - exact).abs() < 0.04, "{last} vs {exact}");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! `examples/van_der_pol.rs` shows the whole API on a nonlinear user model: its own
//! drift and potential, the difference equations, the three samplers, a quantile
//! collector, validation and a Parquet table (`cargo run --release --example
//! van_der_pol`).
#![warn(missing_docs)]

pub use cito_engine as engine;
pub use cito_io as io;
pub use cito_model as model;
pub use cito_moments as moments;
pub use cito_paths as paths;
pub use cito_samplers as samplers;
pub use cito_stats as stats;
pub use cito_validate as validate;

pub mod prelude {
    //! The items most programs use: `use cito::prelude::*;`.
    //!
    //! * Models: [`Model`], [`Drift`], [`Potential`], [`At`], [`ModelSpec`],
    //!   [`ItoModel`], [`NoPotential`], [`Scenario`], [`LoadOptions`], [`ModelVisitor`].
    //! * Samplers: [`Sampler`], [`SamplerInfo`], [`Reference`], [`BlockRange`],
    //!   [`BlockReport`], [`Weights`], [`SampleError`].
    //! * Engine: [`run`], [`run_sampler`], [`run_collecting`], [`with_threads`],
    //!   [`quantile_collector`], [`registry`], [`RunConfig`], [`RunOutput`],
    //!   [`StepSummary`], [`PathRecord`], [`Collector`], [`Quantiles`], [`Silent`],
    //!   [`Progress`], [`EngineError`].
    //! * Moments: [`trajectory`], [`UpdateForm`], [`StepMoments`].
    //! * Validation: [`CaseSpec`], [`run_case_of`], [`finish`].
    //! * Random streams: [`BlockNormals`], [`PathNormals`].

    pub use cito_engine::{
        Collector, EngineError, PathRecord, Progress, Quantiles, RunConfig, RunOutput, Silent,
        StepSummary, quantile_collector, registry, run, run_collecting, run_sampler, with_threads,
    };
    pub use cito_model::{
        At, Drift, ItoModel, LoadOptions, Model, ModelSpec, ModelVisitor, NoPotential, Potential,
        Scenario,
    };
    pub use cito_moments::{StepMoments, UpdateForm, trajectory};
    pub use cito_paths::{BlockNormals, PathNormals};
    pub use cito_samplers::{
        BlockRange, BlockReport, Reference, SampleError, Sampler, SamplerInfo, Weights,
    };
    pub use cito_validate::{CaseSpec, finish, run_case_of};
}
