//! # cito-model
//!
//! What a constrained Ito process *is*, with nothing about how it is simulated:
//!
//! * [`traits`] — the [`Drift`], [`Potential`] and [`Model`] traits (MODEL.md §1–2),
//!   which the moment equations and the samplers are generic over;
//! * [`drift`], [`lorenz96`] and [`potential`] — the built-in drifts (the paper's
//!   limit cycle eq:07-27, affine, Lorenz-96) and potentials (quadratic target, log
//!   barrier, double well, EKF observation);
//! * [`scenario`] — the TOML scenario format, validated into a [`Scenario`] whose
//!   [`Scenario::visit`] hands its model (the built-ins behind [`DynDrift`] and
//!   [`DynPotential`]) to a [`ModelVisitor`];
//! * [`terminal`] — the terminal functions `C_N(x)` of the dual backward formula
//!   (`cito expect --terminal`);
//! * [`dense`] — the few row-major matrix helpers validation needs;
//! * [`error`] — [`ModelError`], returned by the validating constructors
//!   ([`ModelSpec::new`], [`drift::Affine::new`], the potentials' `new`).
//!
//! ```
//! use cito_model::{Drift, drift::LimitCycle};
//! let f = LimitCycle::paper();
//! let mut out = [0.0; 2];
//! f.eval(0.0, &[0.5, 0.5], &mut out);
//! assert_eq!(out[0], 0.005 * 0.5);
//! ```
#![warn(missing_docs)]

pub mod dense;
pub mod drift;
pub mod error;
pub mod expression;
pub mod lorenz96;
pub mod potential;
pub mod scenario;
pub mod terminal;
pub mod traits;

pub use error::ModelError;
pub use lorenz96::{Integrator, Lorenz96};
pub use scenario::{
    BuiltinDrift, BuiltinPotential, LoadOptions, MAX_STEPS, ModelVisitor, Scenario, ScenarioError,
    TableReader,
};
pub use traits::DiffusionSchedule;
pub use traits::{
    At, Drift, DynDrift, DynPotential, ItoModel, Model, ModelSpec, NoPotential, Potential,
};
