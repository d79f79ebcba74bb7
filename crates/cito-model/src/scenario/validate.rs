//! A whole scenario file validated: the time grid, the state, the diffusion and the
//! control into a [`ModelSpec`], with the built-in drift and potential (built in the
//! `builtin` module), into a [`Scenario`]. Fields are checked in file order, so the
//! first error reported is the first one in the file.

use super::expressions::Entries;
use super::fields::{BuildResult, Builder, refused_pivot};
use super::toml_types::{RawControl, RawScenario};
use super::{LoadOptions, MAX_STEPS, Scenario};
use crate::dense::{PIVOT_REL_TOL, cholesky_lower_checked, identity, spd_inverse_from_cholesky};
use crate::traits::ModelSpec;

/// The control matrices `B` (`m × p`), `R` (`p × p`) and the control names.
struct Control {
    b: Vec<f64>,
    r: Vec<f64>,
    names: Vec<String>,
}

impl Builder<'_> {
    pub(super) fn build(
        &self,
        raw: RawScenario,
        text: &str,
        options: &LoadOptions<'_>,
    ) -> BuildResult<Scenario> {
        // Time grid.
        let dt = self.finite("time.dt", raw.time.dt)?;
        if dt <= 0.0 {
            return Err(self.err("time.dt", format!("must be positive, found {dt}")));
        }
        let t0 = self.finite("time.t0", raw.time.t0)?;
        let steps = options.steps.unwrap_or(raw.time.steps);
        if steps == 0 {
            let field = if options.steps.is_some() {
                "--steps"
            } else {
                "time.steps"
            };
            return Err(self.err(field, "must be at least 1"));
        }
        if steps > MAX_STEPS {
            let field = if options.steps.is_some() {
                "--steps"
            } else {
                "time.steps"
            };
            return Err(self.err(
                field,
                format!(
                    "must be at most {MAX_STEPS} (every command keeps one row per step in \
                     memory), found {steps}"
                ),
            ));
        }

        // State.
        self.names("state.names", &raw.state.names)?;
        let m = raw.state.names.len();
        let mean0 = self.vector("state.mean", &raw.state.mean, m)?;
        let (cov0, _) = self.spd("state.cov", &raw.state.cov, m)?;
        let parameters = self.parameters(raw.parameters, &options.parameters, &raw.state.names)?;
        let q_scope = super::expressions::state_scope(&raw.state.names, &[], &parameters);
        let (q, q_chol, diffusion_schedule) =
            match self.entries("diffusion.q", &raw.diffusion.q, &q_scope)? {
                Entries::Numbers(numbers) => {
                    let (q, l) = self.spd("diffusion.q", &numbers, m)?;
                    (q, l, None)
                }
                Entries::Expressions(exprs) => {
                    let schedule =
                        self.diffusion_schedule(exprs, &raw.diffusion.q, &raw.state.names)?;
                    let mut q = vec![0.0; m * m];
                    schedule.eval(t0, &mut q);
                    let rows: Vec<Vec<f64>> = q.chunks(m).map(<[f64]>::to_vec).collect();
                    let (q, l) = self.spd("diffusion.q", &rows, m).map_err(|e| {
                        self.err(
                            "diffusion.q",
                            format!("at t0 = {t0}: {}", super::expressions::strip_file(&e)),
                        )
                    })?;
                    (q, l, Some(schedule))
                }
            };

        let drift = self.drift(raw.drift, &raw.state.names, dt, &parameters)?;
        let (potential, observation_file) = self.potential(
            raw.potential,
            &raw.state.names,
            &mean0,
            t0,
            steps,
            &parameters,
            options,
        )?;
        let control = self.control(raw.control, &raw.state.names)?;

        let name = raw.name.unwrap_or_else(|| {
            self.file.file_stem().map_or_else(
                || "scenario".to_string(),
                |s| s.to_string_lossy().into_owned(),
            )
        });
        let scenario = Scenario {
            name,
            description: raw.description.unwrap_or_default(),
            path: self.file.to_path_buf(),
            text: text.to_string(),
            spec: ModelSpec {
                state_names: raw.state.names,
                control_names: control.names,
                dt,
                t0,
                steps,
                mean0,
                cov0,
                q,
                q_chol,
                diffusion_schedule,
                b: control.b,
                r: control.r,
            },
            drift,
            potential,
            observation_file,
            parameters,
        };
        if let Err(e) = scenario.spec.check_diffusion_schedule() {
            return Err(self.err("diffusion.q", e.to_string()));
        }
        Ok(scenario)
    }

    /// The `[control]` table (MODEL.md §3): `B` of full row rank `m`, `R` positive
    /// definite, one name per column of `B`.
    fn control(&self, control: Option<RawControl>, state_names: &[String]) -> BuildResult<Control> {
        let m = state_names.len();
        let control = control.unwrap_or(RawControl {
            b: None,
            r: None,
            names: None,
        });
        let b = match &control.b {
            Some(b) => {
                let p = b.first().map_or(0, Vec::len);
                self.matrix("control.b", b, m, p)?
            }
            None => identity(m),
        };
        let p = b.len() / m;
        if p == 0 {
            return Err(self.err("control.b", "must have at least one column"));
        }
        let (r, r_chol) = match &control.r {
            Some(r) => self.spd("control.r", r, p)?,
            None => (identity(p), identity(p)),
        };
        // B R⁻¹ Bᵀ must be invertible (B of full row rank m, so p ≥ m).
        let r_inv = spd_inverse_from_cholesky(&r_chol, p);
        let mut brb = vec![0.0; m * m];
        for i in 0..m {
            for j in 0..m {
                let mut s = 0.0;
                for k in 0..p {
                    for l in 0..p {
                        s += b[i * p + k] * r_inv[k * p + l] * b[j * p + l];
                    }
                }
                brb[i * m + j] = s;
            }
        }
        if let Err(e) = cholesky_lower_checked(&brb, m, PIVOT_REL_TOL) {
            return Err(self.err(
                "control.b",
                format!(
                    "B R⁻¹ Bᵀ must be invertible: B ({m} × {p}) needs full row rank {m}, but \
                     B R⁻¹ Bᵀ is not positive definite: {}",
                    refused_pivot(&e)
                ),
            ));
        }
        let control_names = match control.names {
            Some(names) => {
                self.names("control.names", &names)?;
                if names.len() != p {
                    return Err(self.err(
                        "control.names",
                        format!("B has {p} columns, but {} names are given", names.len()),
                    ));
                }
                names
            }
            None if p == m => state_names.to_vec(),
            None => (1..=p).map(|i| i.to_string()).collect(),
        };
        Ok(Control {
            b,
            r,
            names: control_names,
        })
    }
}
