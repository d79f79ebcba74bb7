//! `cito plan`: the number of paths a validation needs, for a target half-width of
//! the confidence intervals of the means or to detect a given relative error with a
//! given power (see `cito_validate::plan`).

use anyhow::{Result, bail};
use cito_engine::SamplerInfo;
use cito_validate::plan::{
    Kappa, count_means, detect, half_width_independent, half_width_weighted, pilot_kappa_with,
};
use cito_validate::{CaseSpec, DEFAULT_ALPHA, DEFAULT_REPLICATES, Perturbation, reference};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `cito plan`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("target").required(true).args(["half_width", "detect"])))]
pub(crate) struct PlanArgs {
    /// Scenario file (TOML).
    scenario: PathBuf,
    /// free | weighted | closed-loop.
    #[arg(long, value_parser = cito_engine::registry::parse)]
    sampler: &'static SamplerInfo,
    /// Target half-width of the simultaneous (1 − α) confidence interval of every
    /// checked mean coordinate, in units of its standard deviation σ.
    #[arg(long)]
    half_width: Option<f64>,
    /// The wrong model to detect, as for `cito validate --perturb` (e.g. q=1.02).
    #[arg(long)]
    detect: Option<Perturbation>,
    /// Power for --detect.
    #[arg(long, default_value_t = 0.99)]
    power: f64,
    /// Family-wise error rate.
    #[arg(long, default_value_t = DEFAULT_ALPHA)]
    alpha: f64,
    /// Check every E-th step (and the last), as for `cito validate`.
    #[arg(long, default_value_t = 1)]
    every: usize,
    /// Number of steps K (overrides the scenario's `time.steps`).
    #[arg(long)]
    steps: Option<usize>,
    /// Weighted: replicate ensembles R.
    #[arg(long, default_value_t = DEFAULT_REPLICATES)]
    replicates: usize,
    /// Weighted: paths per replicate of the pilot run that measures the variance
    /// inflation κ of the weighted mean.
    #[arg(long, default_value_t = 2000)]
    pilot_paths: u64,
    /// Weighted: seed of the pilot run.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Closed-loop: paths drawn from N(x̂₀, P₀).
    #[arg(long)]
    closed_loop_drawn: bool,
    /// Worker threads for the pilot run.
    #[arg(long)]
    threads: Option<usize>,
}

fn fmt_n(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

pub(crate) fn run(args: &PlanArgs) -> Result<ExitCode> {
    if !(args.alpha > 0.0 && args.alpha < 1.0) {
        bail!("--alpha must be in (0, 1), found {}", args.alpha);
    }
    if !(args.power > 0.0 && args.power < 1.0) {
        bail!("--power must be in (0, 1), found {}", args.power);
    }
    if args.every == 0 {
        bail!("--every must be at least 1");
    }
    if let Some(h) = args.half_width
        && !(h > 0.0 && h.is_finite())
    {
        bail!("--half-width must be positive, found {h}");
    }
    let weighted = args.sampler.interacting;
    if weighted && args.replicates < 2 {
        bail!("--replicates must be at least 2, found {}", args.replicates);
    }
    let scenario = crate::load_scenario(&args.scenario, args.steps)?;
    let steps = scenario.spec.steps;
    let kappa: Option<Kappa> = if weighted {
        let mut spec = CaseSpec::new("pilot", args.sampler, args.pilot_paths, args.seed);
        spec.replicates = args.replicates;
        spec.every = args.every;
        let total = args
            .pilot_paths
            .saturating_mul(steps as u64)
            .saturating_mul(args.replicates as u64);
        let bar = crate::progress::Bar::new(total, "cito plan (pilot)");
        let kappa =
            cito_engine::with_threads(args.threads, || pilot_kappa_with(&scenario, &spec, &bar))??;
        bar.finish();
        Some(kappa)
    } else {
        None
    };
    println!(
        "cito plan: {} / {} sampler, K = {}, every {} step(s), α = {}",
        scenario.name, args.sampler.name, steps, args.every, args.alpha
    );
    if let Some(k) = &kappa {
        println!(
            "pilot: R = {} × {} paths (seed {}): variance inflation of the weighted mean κ = {:.3} \
             from the replicate spread, N/ESS_min = {:.3}; using κ = {:.3}",
            args.replicates,
            args.pilot_paths,
            args.seed,
            k.replicate,
            k.ess,
            k.used()
        );
    }
    let kappa_used = kappa.map_or(1.0, |k| k.used());
    if let Some(h) = args.half_width {
        let refs = reference(&scenario, args.sampler, args.closed_loop_drawn)?;
        let n_means = count_means(&refs, steps, args.every);
        let (n, q, what) = if weighted {
            let (n, t) = half_width_weighted(n_means, h, args.alpha, args.replicates, kappa_used);
            (n, t, format!("t({})", args.replicates - 1))
        } else {
            let (n, z) = half_width_independent(n_means, h, args.alpha);
            (n, z, "z".to_string())
        };
        println!(
            "half-width {h} σ on all {n_means} checked mean coordinates, simultaneously at {} % \
             confidence (Bonferroni): {what} quantile {q:.4}",
            100.0 * (1.0 - args.alpha)
        );
        if weighted {
            println!(
                "paths needed: N = {} per replicate ({} in all over R = {})",
                fmt_n(n),
                fmt_n(n.saturating_mul(args.replicates as u64)),
                args.replicates
            );
        } else {
            println!("paths needed: N = {}", fmt_n(n));
        }
    }
    if let Some(p) = &args.detect {
        let plan = detect(
            &scenario,
            args.sampler,
            args.closed_loop_drawn,
            p,
            args.power,
            args.alpha,
            args.every,
            args.replicates,
            kappa_used,
        )?;
        println!(
            "detect {p} with power {} at family-wise α = {} over {} tests (Bonferroni level {:.3e}):",
            args.power,
            args.alpha,
            plan.n_tests,
            args.alpha / plan.n_tests.max(1) as f64
        );
        println!(
            "{:<16} {:>10} {:>16} {:>12} {:>16}",
            "statistic", "best step", "noncentr./path", "critical", "paths needed"
        );
        for r in &plan.rows {
            println!(
                "{:<16} {:>10} {:>16.4e} {:>12.4} {:>16}",
                r.statistic.name(),
                r.step,
                r.per_path,
                r.critical,
                r.paths.map_or("never".into(), fmt_n)
            );
        }
        let per = if weighted { " per replicate" } else { "" };
        if let Some(n) = plan.paths_independent {
            println!(
                "if the tests of different steps were independent: N = {}{per} (a lower bound: \
                 neighbouring steps are positively correlated)",
                fmt_n(n)
            );
        }
        match plan.paths() {
            Some(n) if weighted => println!(
                "paths needed (sufficient: the best single test reaches the power): N = {} per replicate ({} in all over R = {})",
                fmt_n(n),
                fmt_n(n.saturating_mul(args.replicates as u64)),
                args.replicates
            ),
            Some(n) => println!(
                "paths needed (sufficient: the best single test reaches the power): N = {}",
                fmt_n(n)
            ),
            None => println!(
                "paths needed: none suffices — no statistic sees this perturbation (noncentrality 0)"
            ),
        }
    }
    Ok(ExitCode::SUCCESS)
}
