//! The built-in models of a scenario: the [`BuiltinDrift`] and [`BuiltinPotential`]
//! enums, their construction from the file's `[drift]` and `[potential]` tables, and
//! the [`ModelVisitor`] through which [`Scenario::visit`] hands them on as one
//! `M: Model` (the built-ins behind trait objects), so the hot loops never match on
//! an enum and the engine is compiled once for all of them.

use super::LoadOptions;
use super::Scenario;
use super::expressions::Parameters;
use super::fields::{BuildResult, Builder};
use super::observations::ObservationFile;
use super::toml_types::{RawDrift, RawMeasurement, RawObservations, RawPotential};
use crate::dense::spd_inverse_from_cholesky;
use crate::drift::{Affine, LimitCycle};
use crate::expression::{ExprDrift, ExprPotential};
use crate::lorenz96::{Integrator, Lorenz96};
use crate::potential::{
    DoubleWell, LinearMeasurement, LogBarrier, Measurement, Observation, QuadraticTarget,
    RangeBearing, Ranges,
};
use crate::traits::{Drift, DynDrift, DynPotential, ItoModel, Model, Potential};
use std::path::Path;

/// A built-in drift.
#[derive(Debug, Clone, PartialEq)]
pub enum BuiltinDrift {
    /// The paper's limit cycle (eq:07-27).
    LimitCycle(LimitCycle),
    /// `A x + b`.
    Affine(Affine),
    /// One expression per coordinate (`kind = "expression"`).
    Expression(Box<ExprDrift>),
    /// Lorenz-96, Euler or RK4 (`kind = "lorenz96"`).
    Lorenz96(Lorenz96),
}

/// A built-in potential.
#[derive(Debug, Clone, PartialEq)]
pub enum BuiltinPotential {
    /// `½ (x − d)ᵀ Σ_ν⁻¹ (x − d)`.
    QuadraticTarget(QuadraticTarget),
    /// `−aᵀ ln x`.
    LogBarrier(LogBarrier),
    /// `½ lᵀ Σ_ν⁻¹ l`, `lₘ = xₘ² − dₘ²`.
    DoubleWell(DoubleWell),
    /// EKF with `h = C x`.
    ObservationLinear(Observation<LinearMeasurement>),
    /// EKF with range and bearing.
    ObservationRangeBearing(Observation<RangeBearing>),
    /// EKF with ranges to beacons.
    ObservationRanges(Observation<Ranges>),
    /// A residual of expressions with a quadratic or general `V` (`kind = "expression"`).
    Expression(Box<ExprPotential>),
}

/// Something to run on a scenario's model: the way to turn a [`Scenario`] with its
/// built-in enums into an `M: Model` whose hot loops never match on an enum (see
/// [`Scenario::visit`]).
pub trait ModelVisitor {
    /// The result.
    type Output;
    /// Called once with the scenario's model.
    fn visit<M: Model>(self, model: &M) -> Self::Output;
}

impl Scenario {
    /// The kind of potential as written in the file, or `"none"`.
    pub fn potential_kind(&self) -> &'static str {
        match &self.potential {
            None => "none",
            Some(BuiltinPotential::QuadraticTarget(_)) => "quadratic-target",
            Some(BuiltinPotential::LogBarrier(_)) => "log-barrier",
            Some(BuiltinPotential::DoubleWell(_)) => "double-well",
            Some(
                BuiltinPotential::ObservationLinear(_)
                | BuiltinPotential::ObservationRangeBearing(_)
                | BuiltinPotential::ObservationRanges(_),
            ) => "observation",
            Some(BuiltinPotential::Expression(_)) => "expression",
        }
    }

    /// Runs `visitor` on this scenario's model: an [`ItoModel`] of the built-in drift
    /// and potential behind trait objects ([`DynDrift`], [`DynPotential`]), one model
    /// type for every scenario, so a visitor (a whole engine run) is compiled once
    /// and not once per pair of built-ins. The hot loops still never match on an
    /// enum: they call the model's block methods, one indirect call per block or chunk
    /// of paths, and those run the built-in's own code.
    pub fn visit<V: ModelVisitor>(&self, visitor: V) -> V::Output {
        let drift: &dyn Drift = match &self.drift {
            BuiltinDrift::LimitCycle(d) => d,
            BuiltinDrift::Affine(d) => d,
            BuiltinDrift::Expression(d) => &**d,
            BuiltinDrift::Lorenz96(d) => d,
        };
        let potential: Option<&dyn Potential> = self.potential.as_ref().map(|p| match p {
            BuiltinPotential::QuadraticTarget(p) => p as &dyn Potential,
            BuiltinPotential::LogBarrier(p) => p,
            BuiltinPotential::DoubleWell(p) => p,
            BuiltinPotential::ObservationLinear(p) => p,
            BuiltinPotential::ObservationRangeBearing(p) => p,
            BuiltinPotential::ObservationRanges(p) => p,
            BuiltinPotential::Expression(p) => &**p,
        });
        let drift = DynDrift(drift);
        let potential = potential.map(DynPotential);
        visitor.visit(&ItoModel {
            spec: &self.spec,
            drift: &drift,
            potential: potential.as_ref(),
        })
    }

    /// Evaluates the measurement `h(x)` of an observation potential (used to generate
    /// observations); `None` for other potentials.
    pub fn measure(&self, x: &[f64], out: &mut Vec<f64>) -> Option<()> {
        fn go<H: Measurement>(o: &Observation<H>, x: &[f64], out: &mut Vec<f64>) {
            let h = o.measurement();
            out.resize(h.dim(), 0.0);
            h.eval(x, out);
        }
        match self.potential.as_ref()? {
            BuiltinPotential::ObservationLinear(o) => go(o, x, out),
            BuiltinPotential::ObservationRangeBearing(o) => go(o, x, out),
            BuiltinPotential::ObservationRanges(o) => go(o, x, out),
            _ => return None,
        }
        Some(())
    }

    /// The observation noise weight `Σ_ν⁻¹` of an observation potential, `n × n`.
    pub fn observation_weight(&self) -> Option<Vec<f64>> {
        fn go<H: Measurement>(o: &Observation<H>) -> Vec<f64> {
            let n = o.residual_dim();
            let mut w = vec![0.0; n * n];
            o.hessian(crate::At { step: 0, t: 0.0 }, &vec![0.0; n], &mut w);
            w
        }
        Some(match self.potential.as_ref()? {
            BuiltinPotential::ObservationLinear(o) => go(o),
            BuiltinPotential::ObservationRangeBearing(o) => go(o),
            BuiltinPotential::ObservationRanges(o) => go(o),
            _ => return None,
        })
    }
}

impl Builder<'_> {
    /// `potential.observations`, the file resolved against the scenario's directory.
    fn observation_file(&self, raw: RawObservations) -> ObservationFile {
        ObservationFile {
            path: self.file.parent().unwrap_or(Path::new(".")).join(&raw.file),
            step_column: raw.step_column,
            columns: raw.columns,
        }
    }

    /// The `n` observation columns of `file` by step, when `options` has a reader
    /// (else none: enough to generate them).
    fn observations_if_read(
        &self,
        file: &ObservationFile,
        n: usize,
        steps: usize,
        options: &LoadOptions<'_>,
    ) -> BuildResult<Vec<f64>> {
        match options.observations {
            Some(reader) => self.observations(reader, file, n, steps),
            None => Ok(Vec::new()),
        }
    }

    /// The `[drift]` table, for a state of dimension `m` and the step `dt` of
    /// `time.dt` (which the RK4 Lorenz-96 drift integrates over).
    pub(super) fn drift(
        &self,
        raw: RawDrift,
        state_names: &[String],
        dt: f64,
        params: &Parameters,
    ) -> BuildResult<BuiltinDrift> {
        let m = state_names.len();
        Ok(match raw {
            RawDrift::Expression { f } => {
                BuiltinDrift::Expression(Box::new(self.expression_drift(f, state_names, params)?))
            }
            RawDrift::LimitCycle {
                rate,
                forcing,
                frequency,
            } => {
                if m != 2 {
                    return Err(self.err(
                        "drift.kind",
                        format!(
                            "`limit-cycle` is two-dimensional, but the state has {m} coordinates"
                        ),
                    ));
                }
                let p = LimitCycle::paper();
                BuiltinDrift::LimitCycle(LimitCycle {
                    rate: self.finite("drift.rate", rate.unwrap_or(p.rate))?,
                    forcing: self.finite("drift.forcing", forcing.unwrap_or(p.forcing))?,
                    frequency: self.finite("drift.frequency", frequency.unwrap_or(p.frequency))?,
                })
            }
            RawDrift::Affine { a, b } => {
                let a = self.matrix("drift.a", &a, m, m)?;
                let b = self.vector("drift.b", &b, m)?;
                BuiltinDrift::Affine(self.constructed("drift", Affine::new(a, b))?)
            }
            RawDrift::Lorenz96 {
                forcing,
                integrator,
            } => {
                if m < 4 {
                    return Err(self.err(
                        "drift.kind",
                        format!(
                            "`lorenz96` needs a state of at least 4 coordinates (its indices \
                             i − 2, i − 1, i, i + 1 are taken mod m), but the state has {m}"
                        ),
                    ));
                }
                let forcing = self.finite("drift.forcing", forcing)?;
                let integrator = match integrator.as_deref() {
                    None => Integrator::Euler,
                    Some(name) => Integrator::from_name(name).ok_or_else(|| {
                        self.err(
                            "drift.integrator",
                            format!(
                                "unknown integrator `{name}`, expected one of {}",
                                Integrator::NAMES
                                    .iter()
                                    .map(|n| format!("\"{n}\""))
                                    .collect::<Vec<_>>()
                                    .join(", ")
                            ),
                        )
                    })?,
                };
                BuiltinDrift::Lorenz96(
                    self.constructed("drift", Lorenz96::new(m, forcing, integrator, dt))?,
                )
            }
        })
    }

    /// The `[potential]` table, if any, with the observation file it names (read
    /// through `options.observations` when a reader is given).
    pub(super) fn potential(
        &self,
        raw: Option<RawPotential>,
        state_names: &[String],
        mean0: &[f64],
        t0: f64,
        steps: usize,
        params: &Parameters,
        options: &LoadOptions<'_>,
    ) -> BuildResult<(Option<BuiltinPotential>, Option<ObservationFile>)> {
        let m = state_names.len();
        let mut observation_file = None;
        let potential = match raw {
            None => None,
            Some(RawPotential::Expression {
                l,
                sigma_nu,
                v,
                domain,
                observations,
            }) => {
                let (names, y) = match observations {
                    None => (Vec::new(), Vec::new()),
                    Some(observations) => {
                        let file = self.observation_file(observations);
                        let ny = file.columns.len();
                        let y = self.observations_if_read(&file, ny, steps, options)?;
                        let names = file.columns.clone();
                        self.names("potential.observations.columns", &names)?;
                        if let Some(n) = names.iter().find(|n| {
                            state_names.contains(n) || params.iter().any(|(p, _)| p == *n)
                        }) {
                            return Err(self.err(
                                "potential.observations.columns",
                                format!("`{n}` is also a state or parameter name"),
                            ));
                        }
                        observation_file = Some(file);
                        (names, y)
                    }
                };
                Some(BuiltinPotential::Expression(Box::new(
                    self.expression_potential(
                        l,
                        sigma_nu,
                        v,
                        domain,
                        &names,
                        y,
                        state_names,
                        mean0,
                        t0,
                        params,
                    )?,
                )))
            }
            Some(RawPotential::QuadraticTarget { sigma_nu, target }) => {
                let (_, l) = self.spd("potential.sigma_nu", &sigma_nu, m)?;
                let target = self.target("potential.target", &target, m)?;
                let w = spd_inverse_from_cholesky(&l, m);
                Some(BuiltinPotential::QuadraticTarget(
                    self.constructed("potential", QuadraticTarget::new(target, w))?,
                ))
            }
            Some(RawPotential::DoubleWell { sigma_nu, target }) => {
                let (_, l) = self.spd("potential.sigma_nu", &sigma_nu, m)?;
                let target = self.target("potential.target", &target, m)?;
                let w = spd_inverse_from_cholesky(&l, m);
                Some(BuiltinPotential::DoubleWell(
                    self.constructed("potential", DoubleWell::new(target, w))?,
                ))
            }
            Some(RawPotential::LogBarrier { a }) => {
                let a = self.vector("potential.a", &a, m)?;
                if let Some(i) = a.iter().position(|v| *v <= 0.0) {
                    return Err(self.err(
                        &format!("potential.a[{i}]"),
                        format!("must be positive, found {}", a[i]),
                    ));
                }
                if let Some(i) = mean0.iter().position(|v| *v <= 0.0) {
                    return Err(self.err(
                        &format!("state.mean[{i}]"),
                        format!(
                            "the log barrier is defined only for l = x > 0, but the initial mean of `{}` is {}",
                            state_names[i], mean0[i]
                        ),
                    ));
                }
                Some(BuiltinPotential::LogBarrier(
                    self.constructed("potential", LogBarrier::new(a))?,
                ))
            }
            Some(RawPotential::Observation {
                sigma_nu,
                measurement,
                observations,
            }) => {
                let n = match &measurement {
                    RawMeasurement::Linear { c } => c.len(),
                    RawMeasurement::RangeBearing { .. } => 2,
                    RawMeasurement::Ranges { origins } => origins.len(),
                };
                if n == 0 {
                    return Err(self.err("potential.measurement", "observes nothing (n = 0)"));
                }
                if !matches!(measurement, RawMeasurement::Linear { .. }) && m < 2 {
                    return Err(self.err(
                        "potential.measurement.kind",
                        format!(
                            "range measurements need at least two state coordinates, found {m}"
                        ),
                    ));
                }
                let (_, l) = self.spd("potential.sigma_nu", &sigma_nu, n)?;
                let w = spd_inverse_from_cholesky(&l, n);
                if observations.columns.len() != n {
                    return Err(self.err(
                        "potential.observations.columns",
                        format!(
                            "the measurement has {n} components, but {} columns are named",
                            observations.columns.len()
                        ),
                    ));
                }
                let file = self.observation_file(observations);
                let y = self.observations_if_read(&file, n, steps, options)?;
                observation_file = Some(file);
                Some(match measurement {
                    RawMeasurement::Linear { c } => {
                        let c = self.matrix("potential.measurement.c", &c, n, m)?;
                        let h = self.constructed(
                            "potential.measurement",
                            LinearMeasurement::new(n, m, c),
                        )?;
                        BuiltinPotential::ObservationLinear(
                            self.constructed("potential", Observation::new(h, w, y))?,
                        )
                    }
                    RawMeasurement::RangeBearing { origin } => {
                        for (i, v) in origin.iter().enumerate() {
                            self.finite(&format!("potential.measurement.origin[{i}]"), *v)?;
                        }
                        let h = self
                            .constructed("potential.measurement", RangeBearing::new(m, origin))?;
                        BuiltinPotential::ObservationRangeBearing(
                            self.constructed("potential", Observation::new(h, w, y))?,
                        )
                    }
                    RawMeasurement::Ranges { origins } => {
                        for (j, o) in origins.iter().enumerate() {
                            for (i, v) in o.iter().enumerate() {
                                self.finite(
                                    &format!("potential.measurement.origins[{j}][{i}]"),
                                    *v,
                                )?;
                            }
                        }
                        let h =
                            self.constructed("potential.measurement", Ranges::new(m, origins))?;
                        BuiltinPotential::ObservationRanges(
                            self.constructed("potential", Observation::new(h, w, y))?,
                        )
                    }
                })
            }
        };
        Ok((potential, observation_file))
    }
}
