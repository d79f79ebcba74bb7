//! `cito observe`: an observation series for an observation (EKF) scenario.
//!
//! A hidden true path is simulated from the scenario's own process,
//! `x₀ ~ N(x̂₀, P₀)`, `x_{k+1} = x_k + f(t_k, x_k) Δt + L ε_k √Δt`, and observed as
//! `y_k = h(x_k) + η_k`, `η_k ~ N(0, Σ_ν/Δt)` (the noise that the weight
//! `exp(−½ lᵀ Σ_ν⁻¹ l Δt)` describes), angle components wrapped into `(−π, π]`.
//! The true path uses the stream of path 0 of `--seed`, the observation noise the
//! stream of path 1, so the series is a pure function of the scenario and the seed.
//! The CSV has `step, t, true_<state>…, <observation columns>…` for `k = 1..=K`.

use anyhow::{Context, Result, bail};
use cito_io::ColumnData as D;
use cito_io::Table;
use cito_io::schema::{self, observations::Col};
use cito_model::dense::{add_scaled_lower_product, cholesky_lower, spd_inverse_from_cholesky};
use cito_model::potential::wrap_angle;
use cito_model::{BuiltinPotential, Drift, Scenario};
use cito_paths::PathNormals;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `cito observe`.
#[derive(Debug, clap::Args)]
pub(crate) struct ObserveArgs {
    /// Scenario file with an `observation` potential.
    scenario: PathBuf,
    /// Seed of the hidden path and the observation noise.
    #[arg(long)]
    seed: u64,
    /// Output CSV file (written atomically).
    #[arg(long)]
    out: PathBuf,
    /// Number of steps K (overrides the scenario's `time.steps`).
    #[arg(long)]
    steps: Option<usize>,
}

pub(crate) fn run(args: &ObserveArgs) -> Result<ExitCode> {
    crate::check_output_path(&args.out, "--out")?;
    // The observations do not exist yet: load without them.
    let scenario = Scenario::load(
        &args.scenario,
        &cito_model::LoadOptions {
            steps: args.steps,
            observations: None,
            parameters: crate::parameter_overrides(),
        },
    )?;
    let table = generate(&scenario, args.seed)?;
    cito_io::write_csv_atomic(&args.out, &table)
        .with_context(|| format!("writing {}", args.out.display()))?;
    Ok(ExitCode::SUCCESS)
}

/// The hidden path and its observations as a table.
pub(crate) fn generate(scenario: &Scenario, seed: u64) -> Result<Table> {
    let Some(file) = &scenario.observation_file else {
        bail!(
            "{}: `cito observe` needs a potential of kind `observation`, found `{}`",
            scenario.path.display(),
            scenario.potential_kind()
        );
    };
    if let Some(BuiltinPotential::Expression(_)) = &scenario.potential {
        bail!(
            "{}: `cito observe` simulates the measurement h(x) of a potential of kind \
             `observation`; an expression potential states only its residual l = y - h(x), \
             so generate its observation table with a built-in twin",
            scenario.path.display()
        );
    }
    let spec = &scenario.spec;
    let (m, dt, steps) = (spec.dim(), spec.dt, spec.steps);
    let w = scenario
        .observation_weight()
        .expect("observation potential");
    let n = file.columns.len();
    let w_chol = cholesky_lower(&w, n).expect("validated by the loader");
    let noise_cov: Vec<f64> = spd_inverse_from_cholesky(&w_chol, n)
        .iter()
        .map(|v| v / dt)
        .collect();
    let noise_chol = cholesky_lower(&noise_cov, n).expect("inverse of an SPD matrix");
    let cov0_chol = cholesky_lower(&spec.cov0, m).expect("validated by the loader");
    let angle = |j: usize| match &scenario.potential {
        Some(BuiltinPotential::ObservationRangeBearing(_)) => j == 1,
        _ => false,
    };

    let mut truth_noise = PathNormals::new(seed, 0);
    let mut obs_noise = PathNormals::new(seed, 1);
    let mut eps = vec![0.0; m];
    let mut eta = vec![0.0; n];
    let mut x = spec.mean0.clone();
    truth_noise.fill(m, &mut eps);
    add_scaled_lower_product(&cov0_chol, &eps, 1.0, &mut x);
    let mut f = vec![0.0; m];
    let mut y = Vec::with_capacity(n);
    let mut cols_x = vec![Vec::with_capacity(steps); m];
    let mut cols_y = vec![Vec::with_capacity(steps); n];
    for k in 0..steps {
        let t = spec.time(k);
        match &scenario.drift {
            cito_model::BuiltinDrift::LimitCycle(d) => d.eval(t, &x, &mut f),
            cito_model::BuiltinDrift::Affine(d) => d.eval(t, &x, &mut f),
            cito_model::BuiltinDrift::Expression(d) => d.eval(t, &x, &mut f),
            cito_model::BuiltinDrift::Lorenz96(d) => d.eval(t, &x, &mut f),
        }
        truth_noise.fill(m, &mut eps);
        for c in 0..m {
            x[c] += f[c] * dt;
        }
        // L(t_k): the constant factor unless the model has a diffusion schedule.
        add_scaled_lower_product(&spec.diffusion_chol_at(k), &eps, dt.sqrt(), &mut x);
        if let Some(c) = x.iter().position(|v| !v.is_finite()) {
            bail!(
                "the hidden path turned non-finite at step {} (coordinate {})",
                k + 1,
                spec.state_names[c]
            );
        }
        scenario.measure(&x, &mut y);
        obs_noise.fill(n, &mut eta);
        add_scaled_lower_product(&noise_chol, &eta, 1.0, &mut y);
        for j in 0..n {
            cols_y[j].push(if angle(j) { wrap_angle(y[j]) } else { y[j] });
        }
        for c in 0..m {
            cols_x[c].push(x[c]);
        }
    }
    let columns =
        schema::observations::columns(&file.step_column, &spec.state_names, &file.columns);
    let table = schema::build(&columns, |col| match *col {
        Col::Step => D::u64s(1..=steps as u64),
        Col::T => D::f64s((1..=steps).map(|k| spec.time(k))),
        Col::True(c) => D::f64s(std::mem::take(&mut cols_x[c])),
        Col::Observation(j) => D::f64s(std::mem::take(&mut cols_y[j])),
    })
    .expect("the observation table follows its schema");
    Ok(table)
}
