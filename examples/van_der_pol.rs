//! A user model from start to finish: a noisy Van der Pol oscillator held to a
//! circular orbit by a quadratic potential, both written here (nothing built in).
//!
//! ```text
//! x₁' = x₂,   x₂' = μ (1 − x₁²) x₂ − x₁,          dx = f(x) dt + L dW,  L Lᵀ = Q
//! V(t, l) = ½ Σ_j w_j l_j²,   l = x − d(t),   d(t) = r (cos t, −sin t)
//! ```
//!
//! `d(t)` is the noise-free orbit of the linear oscillator (μ = 0) through `(r, 0)`.
//! The program
//!
//! 1. computes the Gaussian difference equations (`cito::moments::trajectory`);
//! 2. runs the free, weighted and closed-loop samplers through the engine;
//! 3. runs the closed-loop sampler again with a quantile collector;
//! 4. validates the closed-loop run against its difference equations: for μ = 0.2
//!    they are approximate (the drift is not affine), so it reports the closure
//!    errors; for the linear twin (μ = 0) they are exact, so its tests count and it
//!    prints a verdict;
//! 5. writes the closed-loop statistics with their quantiles to Parquet, in the
//!    columns of `cito run`'s ensemble table (`cito::io::schema::ensemble`).
//!
//! `cargo run --release --example van_der_pol [OUT.parquet]` (default
//! `target/van_der_pol.parquet`). It exits with an error if the linear twin's
//! validation rejects.

use cito::io::ColumnData as D;
use cito::io::schema::{self, ensemble};
use cito::prelude::*;
use cito::validate::{DEFAULT_ALPHA, Verdict, summarize};
use std::error::Error;
use std::path::PathBuf;

/// The Van der Pol drift. Affine exactly when `μ = 0` (a harmonic oscillator), and it
/// says so: validation then knows its difference equations are exact.
struct VanDerPol {
    mu: f64,
}

impl Drift for VanDerPol {
    fn dim(&self) -> usize {
        2
    }
    fn eval(&self, _t: f64, x: &[f64], out: &mut [f64]) {
        out[0] = x[1];
        out[1] = self.mu * (1.0 - x[0] * x[0]) * x[1] - x[0];
    }
    fn jacobian(&self, _t: f64, x: &[f64], out: &mut [f64]) {
        // Row-major 2 × 2: ∂f_a/∂x_b at out[2a + b].
        out[0] = 0.0;
        out[1] = 1.0;
        out[2] = -2.0 * self.mu * x[0] * x[1] - 1.0;
        out[3] = self.mu * (1.0 - x[0] * x[0]);
    }
    fn is_affine(&self) -> bool {
        // J_f depends on x only through μ.
        self.mu == 0.0
    }
}

/// `V = ½ Σ w_j l_j²` of the distance `l = x − d(t)` to a point moving on a circle.
struct Orbit {
    radius: f64,
    weight: [f64; 2],
}

impl Orbit {
    /// `d(t) = r (cos t, −sin t)`.
    fn target(&self, t: f64) -> [f64; 2] {
        [self.radius * t.cos(), -self.radius * t.sin()]
    }
}

impl Potential for Orbit {
    fn residual_dim(&self) -> usize {
        2
    }
    fn residual(&self, at: At, x: &[f64], l: &mut [f64]) {
        let d = self.target(at.t);
        l[0] = x[0] - d[0];
        l[1] = x[1] - d[1];
    }
    fn residual_jacobian(&self, _: At, _: &[f64], out: &mut [f64]) {
        // ∂l/∂x = I (2 × 2, row-major).
        out.copy_from_slice(&[1.0, 0.0, 0.0, 1.0]);
    }
    fn residual_curvature(&self, _: At, _: &[f64], _: &[f64], out: &mut [f64]) {
        // l is affine in x: ∇²_x l_j = 0.
        out.fill(0.0);
    }
    fn value(&self, _: At, l: &[f64]) -> f64 {
        0.5 * (self.weight[0] * l[0] * l[0] + self.weight[1] * l[1] * l[1])
    }
    fn gradient(&self, _: At, l: &[f64], out: &mut [f64]) {
        out[0] = self.weight[0] * l[0];
        out[1] = self.weight[1] * l[1];
    }
    fn hessian(&self, _: At, _: &[f64], out: &mut [f64]) {
        // W = diag(w), the same at every l; Σ_ν = W⁻¹.
        out.copy_from_slice(&[self.weight[0], 0.0, 0.0, self.weight[1]]);
    }
    // Both claims hold at every t and x; `sigma_nu_is_constant` follows from the second.
    fn residual_is_affine(&self) -> bool {
        true
    }
    fn value_is_quadratic(&self) -> bool {
        true
    }
}

/// Paths per ensemble, seed, and the model's time grid.
const PATHS: u64 = 20_000;
const SEED: u64 = 2024;
const DT: f64 = 0.02;
const STEPS: usize = 400;

fn main() -> Result<(), Box<dyn Error>> {
    let out_path = std::env::args_os().nth(1).map_or_else(
        || PathBuf::from("target/van_der_pol.parquet"),
        PathBuf::from,
    );

    // x₀ ~ N((2, 0), 0.01 I), Q = 0.05 I, t = 0 … 8.
    let spec = ModelSpec::new(
        vec!["x1".into(), "x2".into()],
        DT,
        0.0,
        STEPS,
        vec![2.0, 0.0],
        vec![0.01, 0.0, 0.0, 0.01],
        vec![0.05, 0.0, 0.0, 0.05],
    )?;
    let drift = VanDerPol { mu: 0.2 };
    let orbit = Orbit {
        radius: 2.0,
        weight: [25.0, 25.0],
    };
    // `ItoModel` composes the parts by reference; a struct implementing `Model` works too.
    let model = ItoModel {
        spec: &spec,
        drift: &drift,
        potential: Some(&orbit),
    };
    let free_model: ItoModel<'_, VanDerPol, NoPotential> = ItoModel {
        spec: &spec,
        drift: &drift,
        potential: None,
    };
    println!(
        "Van der Pol, mu = {}: {PATHS} paths, {STEPS} steps of dt = {DT}, seed {SEED}",
        drift.mu
    );

    // 1. The difference equations. With a potential, `trajectory` gives the weighted
    //    moments (`state`) and the closed-loop ones; without, the prediction only.
    let eq = trajectory(&model, UpdateForm::CounterTerm, false)?;
    let eq_free = trajectory(&free_model, UpdateForm::CounterTerm, false)?;
    let last = &eq[STEPS];
    let cl_ref = last
        .closed_loop
        .as_ref()
        .expect("the model has a potential");
    println!("difference equations at t = {:.2}:", last.t);
    println!("  free        mean {}", fmt2(&eq_free[STEPS].state.mean));
    println!(
        "  weighted    mean {}  log Z = {:.4}",
        fmt2(&last.state.mean),
        last.log_z.unwrap_or(f64::NAN)
    );
    println!("  closed-loop mean {}", fmt2(&cl_ref.mean));
    println!("  target d(t)      {}", fmt2(&orbit.target(last.t)));

    // 2. The three registered samplers, through the one engine entry point.
    println!("Monte Carlo at the last step:");
    for sampler in [registry::FREE, registry::WEIGHTED, registry::CLOSED_LOOP] {
        let cfg = RunConfig::new(sampler, PATHS, SEED);
        let out = run(&model, &cfg, &Silent)?;
        let s = out.steps.last().expect("K + 1 steps");
        let mean = s.mean.as_deref().unwrap_or(&[f64::NAN, f64::NAN]);
        let log_z = s
            .log_z
            .map_or(String::new(), |z| format!("  log Z = {z:.4}"));
        println!(
            "  {:<11} mean {}  live {}  failed {}  ESS {:.0}{log_z}",
            sampler.name,
            fmt2(mean),
            s.n_paths,
            s.n_failed,
            s.ess
        );
    }

    // 3. The closed-loop run again, with marginal quantiles next to the moments. The
    //    collector's bins come from a pilot of the run's first block.
    let cfg = RunConfig::new(registry::CLOSED_LOOP, PATHS, SEED);
    let quantiles = quantile_collector(&model, &cfg, 100)?;
    let cl = run_collecting(&model, &cfg, &quantiles, &Silent)?;
    let q_last = Quantiles::read(&cl.collected[STEPS]);
    for (c, name) in spec.state_names.iter().enumerate() {
        let q = q_last[c].map(|v| v.map_or("-".to_string(), |v| format!("{v:.3}")));
        println!(
            "  closed-loop quantiles of {name} at the last step (5/25/50/75/95 %): {}",
            q.join(" ")
        );
    }

    // 4. Validation of the closed-loop run against its difference equations.
    let case = CaseSpec {
        every: 10,
        ..CaseSpec::new(
            "van-der-pol/closed-loop",
            registry::CLOSED_LOOP,
            PATHS,
            SEED,
        )
    };
    let nonlinear = run_case_of(&model, "van-der-pol", &case, &Silent)?;
    println!(
        "validation, mu = {}: {} (closure errors only)",
        drift.mu,
        nonlinear.inexact.as_deref().unwrap_or("exact")
    );
    for s in summarize(&nonlinear, DEFAULT_ALPHA) {
        if let Some(avg) = s.average {
            println!(
                "  {:<12} average {:.4} (se {:.4}), worst {:.4} at step {}",
                s.statistic.name(),
                avg,
                s.average_se.unwrap_or(f64::NAN),
                s.worst_value,
                s.worst_step
            );
        }
    }
    // The linear twin: the same model with μ = 0, where every test counts.
    let linear_drift = VanDerPol { mu: 0.0 };
    let linear = ItoModel {
        spec: &spec,
        drift: &linear_drift,
        potential: Some(&orbit),
    };
    let twin = run_case_of(&linear, "van-der-pol-linear", &case, &Silent)?;
    let tested = twin.tested;
    let family = finish(vec![twin], DEFAULT_ALPHA);
    let verdict = if !tested {
        Verdict::Report
    } else if family.rejected() {
        Verdict::Fail
    } else {
        Verdict::Pass
    };
    let p_raw = family.cases[0]
        .records
        .iter()
        .filter_map(|r| r.p_raw)
        .fold(f64::NAN, f64::min);
    println!(
        "validation, mu = 0 (linear twin): {} ({} tests, alpha = {}, smallest raw p = {:.4}, Holm-adjusted {:.3})",
        verdict.word(),
        family.n_tests,
        family.alpha,
        p_raw,
        family.p_run.unwrap_or(f64::NAN)
    );

    // 5. The closed-loop statistics in the columns of the ensemble table, with the
    //    quantile columns, written atomically to Parquet.
    let (m, p) = (spec.dim(), spec.control_dim());
    let steps = &cl.steps;
    let opt = |f: &dyn Fn(&StepSummary) -> Option<f64>| D::opt_f64s(steps.iter().map(f));
    let columns = ensemble::columns(&spec.state_names, &spec.control_names, true);
    let table = schema::build(&columns, |col| match *col {
        ensemble::Col::Step => D::u64s(steps.iter().map(|s| s.step as u64)),
        ensemble::Col::T => D::f64s(steps.iter().map(|s| s.t)),
        ensemble::Col::Mean(c) => opt(&|s| s.mean.as_ref().map(|v| v[c])),
        ensemble::Col::Cov(i, j) => opt(&|s| s.cov.as_ref().map(|v| v[i * m + j])),
        ensemble::Col::NPaths => D::u64s(steps.iter().map(|s| s.n_paths)),
        ensemble::Col::NFailed => D::u64s(steps.iter().map(|s| s.n_failed)),
        ensemble::Col::Ess => D::f64s(steps.iter().map(|s| s.ess)),
        ensemble::Col::Resampled => D::opt_bools(steps.iter().map(|s| s.resampled)),
        ensemble::Col::LogZStep => opt(&|s| s.log_z_step),
        ensemble::Col::LogZ => opt(&|s| s.log_z),
        ensemble::Col::UMean(c) => opt(&|s| s.u_mean.as_ref().map(|v| v[c])),
        ensemble::Col::UCov(i, j) => opt(&|s| s.u_cov.as_ref().map(|v| v[i * p + j])),
        ensemble::Col::Quantile(l, c) => {
            D::opt_f64s(cl.collected.iter().map(|h| Quantiles::read(h)[c][l]))
        }
        // Only a tempered weighted run has these (`ensemble::tempering_columns`).
        ensemble::Col::TemperIncrements => D::u64s(
            steps
                .iter()
                .map(|s| s.tempering.map_or(0, |t| t.increments)),
        ),
        ensemble::Col::TemperAcceptance => opt(&|s| s.tempering.and_then(|t| t.acceptance)),
        ensemble::Col::TemperDistinct => {
            opt(&|s| s.tempering.and_then(|t| t.distinct.map(|d| d as f64)))
        }
    })?;
    let meta: Vec<(String, String)> = [
        (schema::meta::VERSION, env!("CARGO_PKG_VERSION").to_string()),
        (schema::meta::KIND, "ensemble".into()),
        (
            schema::meta::SCENARIO_NAME,
            "van-der-pol (user model)".into(),
        ),
        (schema::meta::SAMPLER, cfg.sampler.name.into()),
        (schema::meta::SEED, cfg.seed.to_string()),
        (schema::meta::PATHS, cfg.paths.to_string()),
        (schema::meta::BLOCK, cfg.block.to_string()),
        (schema::meta::STEPS, STEPS.to_string()),
        (schema::meta::STRICT, cfg.strict.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    cito::io::write_parquet_atomic(&out_path, &table, &meta)?;
    println!(
        "wrote {} ({} rows, {} columns)",
        out_path.display(),
        table.num_rows(),
        table.num_columns()
    );

    if verdict == Verdict::Fail {
        return Err("the linear twin's closed-loop validation rejected".into());
    }
    Ok(())
}

/// `(a, b)` with three decimals.
fn fmt2(v: &[f64]) -> String {
    format!("({:.3}, {:.3})", v[0], v[1])
}
