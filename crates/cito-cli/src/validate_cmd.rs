//! `cito validate`: calibrated tests of Monte Carlo ensembles against the difference
//! equations (one case, or a suite run as one family), the closure error where the
//! equations are approximate, and `--calibrate` (the rejection rate over many seeds).

use anyhow::{Context, Result, bail};
use cito_engine::SamplerInfo;
use cito_io::Table;
use cito_io::schema::meta::number;
use cito_model::Scenario;
use cito_validate::{
    Calibration, CaseResult, CaseSpec, DEFAULT_ALPHA, DEFAULT_REPLICATES, Perturbation,
    StatSummary, Statistic, Suite, ValidationRun, Verdict, finish, run_case_with, summarize,
};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use crate::progress::Bar;

/// Arguments of `cito validate`.
#[derive(Debug, clap::Args)]
pub(crate) struct ValidateArgs {
    /// Scenario file (TOML) of a single case (or use --suite).
    #[arg(required_unless_present = "suite", conflicts_with = "suite")]
    scenario: Option<PathBuf>,
    /// A suite file (data/validation/*.toml): a list of cases tested as one family.
    #[arg(long)]
    suite: Option<PathBuf>,
    /// free | weighted | closed-loop (single case).
    #[arg(long, value_parser = cito_engine::registry::parse)]
    sampler: Option<&'static SamplerInfo>,
    /// Paths per ensemble (per replicate for the weighted sampler); overrides a suite.
    #[arg(long, allow_hyphen_values = true, value_parser = crate::positive_count)]
    paths: Option<u64>,
    /// Seed; overrides a suite. With --calibrate, the first of --seeds seeds.
    #[arg(long)]
    seed: Option<u64>,
    /// Weighted: independent replicate ensembles [default: 20].
    #[arg(long)]
    replicates: Option<usize>,
    /// Family-wise error rate of the whole run [default: 0.01].
    #[arg(long)]
    alpha: Option<f64>,
    /// Check every E-th step (and the last) [default: 1].
    #[arg(long)]
    every: Option<usize>,
    /// Run a deliberately wrong model against the unperturbed reference, e.g.
    /// q=1.05, drift=1.05, target=1.05, sigma_nu=1.05, p0=1.05, x0=1.05 (comma-separated).
    #[arg(long)]
    perturb: Option<Perturbation>,
    /// Test (pass/fail) also the cases whose reference is only approximate.
    #[arg(long)]
    expect_exact: bool,
    /// Write the report: the per-step statistics, or with --calibrate the per-seed
    /// verdicts (Parquet). `--report` is the older name of the same flag.
    #[arg(long = "out", visible_alias = "report")]
    report: Option<PathBuf>,
    /// Run the validation over --seeds seeds and report the rejection rate with its
    /// 99 % Clopper–Pearson interval (exit 1 if it does not contain α).
    #[arg(long)]
    calibrate: bool,
    /// Number of seeds of --calibrate.
    #[arg(long, default_value_t = 200)]
    seeds: u64,
    #[command(flatten)]
    engine: crate::engine_flags::EngineFlags,
    #[command(flatten)]
    options: crate::engine_flags::SamplerFlags,
}

/// A case ready to run.
struct Prepared {
    scenario: Scenario,
    spec: CaseSpec,
}

/// What the cases came from.
struct Plan {
    cases: Vec<Prepared>,
    alpha: f64,
    suite: Option<Suite>,
}

/// `<scenario>/<sampler>`, with `/guided` for a weighted case with that proposal and
/// `/tempered` for a tempered one.
fn default_case_name(
    scenario: &str,
    sampler: &cito_engine::SamplerInfo,
    proposal: cito_engine::Proposal,
    tempered: bool,
) -> String {
    if sampler.interacting && proposal != cito_engine::Proposal::Bootstrap {
        format!("{scenario}/{}/{}", sampler.name, proposal.name())
    } else if sampler.interacting && tempered {
        format!("{scenario}/{}/tempered", sampler.name)
    } else {
        format!("{scenario}/{}", sampler.name)
    }
}

fn prepare(args: &ValidateArgs) -> Result<Plan> {
    let engine_defaults = |spec: &mut CaseSpec| {
        spec.block = args.engine.block;
        spec.resample_threshold = args.options.resample_threshold;
        spec.resampler = args.options.resampler;
        spec.proposal = args.options.proposal;
        spec.defensive = args.options.defensive;
        spec.tempering = args.options.tempering();
    };
    // A suite case's `tempering` fraction, with the command line's sweeps and lag.
    let case_tempering = |fraction: f64| cito_engine::Tempering {
        fraction,
        moves: args.options.tempering_moves,
        lag: args.options.tempering_lag,
    };
    let mut alpha = args.alpha;
    let (cases, suite) = if let Some(path) = &args.suite {
        if args.sampler.is_some() {
            bail!("--sampler is given per case in a suite; drop it or give a SCENARIO");
        }
        let suite = Suite::load(path)?;
        alpha = alpha.or(suite.alpha);
        let mut cases = Vec::new();
        for (i, c) in suite.cases.iter().enumerate() {
            let scenario = crate::load_scenario(&c.scenario, args.engine.steps.or(c.steps))
                .with_context(|| format!("{}: case[{i}]", path.display()))?;
            let name = c.name.clone().unwrap_or_else(|| {
                default_case_name(
                    &scenario.name,
                    c.sampler,
                    c.proposal.unwrap_or(args.options.proposal),
                    c.tempering.is_some() || args.options.tempering.is_some(),
                )
            });
            let paths = args.paths.or(c.paths).with_context(|| {
                format!(
                    "{}: case `{name}` has no paths: set `paths` in the suite or pass --paths",
                    path.display()
                )
            })?;
            let mut spec = CaseSpec::new(name, c.sampler, paths, args.seed.or(c.seed).unwrap_or(1));
            spec.replicates = args
                .replicates
                .or(c.replicates)
                .unwrap_or(DEFAULT_REPLICATES);
            spec.every = args.every.or(c.every).unwrap_or(1);
            spec.perturb = args
                .perturb
                .clone()
                .or_else(|| c.perturb.clone())
                .unwrap_or_default();
            spec.expect_exact = args.expect_exact || c.expect_exact;
            spec.closed_loop_drawn = args.options.closed_loop_drawn || c.closed_loop_drawn;
            spec.closed_loop_covariance = args.options.covariance;
            engine_defaults(&mut spec);
            spec.proposal = c.proposal.unwrap_or(args.options.proposal);
            // --defensive applies to a suite's guided cases only.
            if spec.proposal != cito_engine::Proposal::Guided {
                spec.defensive = 0.0;
            }
            // Tempering (the case's, else --tempering) applies to bootstrap cases only.
            if let Some(f) = c.tempering {
                spec.tempering = Some(case_tempering(f));
            }
            if spec.proposal != cito_engine::Proposal::Bootstrap {
                spec.tempering = None;
            }
            cases.push(Prepared { scenario, spec });
        }
        (cases, Some(suite))
    } else {
        let path = args
            .scenario
            .as_ref()
            .expect("clap requires SCENARIO or --suite");
        let sampler = args
            .sampler
            .context("--sampler is required with a SCENARIO (free, weighted, closed-loop)")?;
        let paths = args.paths.context("--paths is required with a SCENARIO")?;
        let seed = args.seed.context("--seed is required with a SCENARIO")?;
        let scenario = crate::load_scenario(path, args.engine.steps)?;
        let mut spec = CaseSpec::new(
            default_case_name(
                &scenario.name,
                sampler,
                args.options.proposal,
                args.options.tempering.is_some(),
            ),
            sampler,
            paths,
            seed,
        );
        spec.replicates = args.replicates.unwrap_or(DEFAULT_REPLICATES);
        spec.every = args.every.unwrap_or(1);
        spec.perturb = args.perturb.clone().unwrap_or_default();
        spec.expect_exact = args.expect_exact;
        spec.closed_loop_drawn = args.options.closed_loop_drawn;
        spec.closed_loop_covariance = args.options.covariance;
        engine_defaults(&mut spec);
        (vec![Prepared { scenario, spec }], None)
    };
    let alpha = alpha.unwrap_or(DEFAULT_ALPHA);
    if !(alpha > 0.0 && alpha < 1.0) {
        bail!("--alpha must be in (0, 1), found {alpha}");
    }
    for c in &cases {
        if c.spec.every == 0 {
            bail!("--every must be at least 1");
        }
        if c.spec.sampler.interacting && c.spec.replicates < 2 {
            bail!(
                "--replicates must be at least 2, found {}",
                c.spec.replicates
            );
        }
    }
    Ok(Plan {
        cases,
        alpha,
        suite,
    })
}

/// The path-steps of one run of every case (the length of the progress bar).
fn path_steps(plan: &Plan) -> u64 {
    plan.cases
        .iter()
        .map(|c| {
            let steps = c.scenario.spec.steps as u64;
            c.spec
                .paths
                .saturating_mul(steps)
                .saturating_mul(c.spec.ensembles() as u64)
        })
        .fold(0u64, u64::saturating_add)
}

fn run_all(plan: &Plan, seed_offset: u64, bar: &Bar) -> Result<ValidationRun> {
    let mut results = Vec::with_capacity(plan.cases.len());
    for c in &plan.cases {
        let mut spec = c.spec.clone();
        spec.seed = spec.seed.wrapping_add(seed_offset);
        let r = run_case_with(&c.scenario, &spec, bar)
            .with_context(|| format!("{}: case `{}`", c.scenario.path.display(), spec.name))?;
        results.push(r);
    }
    Ok(finish(results, plan.alpha))
}

pub(crate) fn run(args: &ValidateArgs) -> Result<ExitCode> {
    if let Some(p) = &args.report {
        crate::check_output_path(p, "--out/--report")?;
    }
    if args.calibrate && args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    let plan = prepare(args)?;
    let start = Instant::now();
    let runs = if args.calibrate { args.seeds } else { 1 };
    let bar = Bar::new(path_steps(&plan).saturating_mul(runs), "cito validate");
    let code = cito_engine::with_threads(args.engine.threads, || {
        if args.calibrate {
            calibrate(args, &plan, &bar)
        } else {
            validate_once(args, &plan, &bar)
        }
    })??;
    if !crate::progress::quiet() {
        eprintln!("cito validate: {:.1} s wall", start.elapsed().as_secs_f64());
    }
    Ok(code)
}

fn validate_once(args: &ValidateArgs, plan: &Plan, bar: &Bar) -> Result<ExitCode> {
    let run = run_all(plan, 0, bar)?;
    bar.finish();
    print!("{}", render(&run));
    if let Some(path) = &args.report {
        let meta = run_metadata(plan, &run);
        crate::write_table(path, &report_table(&run), &meta)?;
    }
    Ok(if run.rejected() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

fn calibrate(args: &ValidateArgs, plan: &Plan, bar: &Bar) -> Result<ExitCode> {
    let seeds = args.seeds;
    let perturbed = plan.cases.iter().any(|c| !c.spec.perturb.is_none());
    if plan.cases.iter().all(|c| {
        cito_validate::inexact_reason(&c.scenario, c.spec.sampler).is_some() && !c.spec.expect_exact
    }) {
        bail!("--calibrate needs an exact case (or --expect-exact): no case has a test");
    }
    let mut rejections = 0u64;
    let mut p_runs = Vec::with_capacity(seeds as usize);
    let mut n_tests = Vec::with_capacity(seeds as usize);
    // Per statistic: (raw p ≤ α count, tests).
    let mut raw: BTreeMap<Statistic, (u64, u64)> = BTreeMap::new();
    let mut per_case = vec![0u64; plan.cases.len()];
    for i in 0..seeds {
        let run = run_all(plan, i, bar)?;
        if run.rejected() {
            rejections += 1;
        }
        for (n, c) in per_case.iter_mut().zip(&run.cases) {
            if c.rejected(run.alpha) {
                *n += 1;
            }
        }
        p_runs.push(run.p_run);
        n_tests.push(run.n_tests as u64);
        for c in run.cases.iter().filter(|c| c.tested) {
            for r in &c.records {
                if let Some(p) = r.p_raw {
                    let e = raw.entry(r.statistic).or_default();
                    e.1 += 1;
                    if p <= plan.alpha {
                        e.0 += 1;
                    }
                }
            }
        }
    }
    bar.finish();
    let cal = Calibration::new(rejections, seeds, 0.99);
    let mut out = String::new();
    let first = plan.cases[0].spec.seed;
    writeln!(
        out,
        "cito validate --calibrate: {} seeds ({}..={}), α = {}",
        seeds,
        first,
        first.wrapping_add(seeds - 1),
        plan.alpha
    )?;
    for (c, n) in plan.cases.iter().zip(&per_case) {
        writeln!(
            out,
            "  case {} — rejected in {n} of {seeds} runs",
            case_line(&c.spec, c.scenario.spec.steps)
        )?;
    }
    writeln!(
        out,
        "{}: {} of {} runs rejected, rate {:.4}, 99 % Clopper–Pearson interval [{:.4}, {:.4}]",
        if perturbed {
            "power (perturbed model)"
        } else {
            "size"
        },
        cal.rejections,
        cal.runs,
        cal.rate(),
        cal.lower,
        cal.upper
    )?;
    writeln!(
        out,
        "raw per-test rejection rate at α (no multiplicity correction):"
    )?;
    for (stat, (k, n)) in &raw {
        writeln!(
            out,
            "  {:<16} {:>9} tests  {:.4}",
            stat.name(),
            n,
            *k as f64 / *n as f64
        )?;
    }
    let ok = perturbed || cal.contains(plan.alpha);
    if perturbed {
        writeln!(
            out,
            "verdict: measured (no size claim under a perturbation)"
        )?;
    } else {
        writeln!(
            out,
            "verdict: {}",
            if ok {
                "calibrated (the interval contains α)"
            } else {
                "NOT calibrated (the interval does not contain α)"
            }
        )?;
    }
    print!("{out}");
    if let Some(path) = &args.report {
        use cito_io::ColumnData as D;
        use cito_io::schema::calibration::{self, Col};
        let t = cito_io::schema::build(&calibration::columns(), |col| match *col {
            Col::Seed => D::u64s((0..seeds).map(|i| first.wrapping_add(i))),
            Col::PRun => D::opt_f64s(p_runs.iter().copied()),
            Col::Reject => D::bools(p_runs.iter().map(|p| p.is_some_and(|p| p <= plan.alpha))),
            Col::NTests => D::u64s(n_tests.iter().copied()),
        })
        .expect("the calibration report follows its schema");
        let mut meta = common_metadata(plan, "calibration");
        meta.extend([
            (calibration::SEEDS.into(), seeds.to_string()),
            (calibration::REJECTIONS.into(), rejections.to_string()),
            (calibration::RATE.into(), number(cal.rate())),
            (calibration::CI99_LOWER.into(), number(cal.lower)),
            (calibration::CI99_UPPER.into(), number(cal.upper)),
        ]);
        crate::write_table(path, &t, &meta)?;
    }
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn case_line(spec: &CaseSpec, steps: usize) -> String {
    let mut s = format!(
        "{}: {} sampler, N = {}",
        spec.name, spec.sampler.name, spec.paths
    );
    if spec.sampler.interacting {
        let _ = write!(s, " × R = {}", spec.replicates);
    }
    let _ = write!(
        s,
        ", K = {}, every {}, seed {}",
        steps, spec.every, spec.seed
    );
    if !spec.perturb.is_none() {
        let _ = write!(s, ", perturbed {}", spec.perturb);
    }
    s
}

fn fmt_p(p: f64) -> String {
    if p == 0.0 {
        "0".into()
    } else if p < 1e-3 {
        format!("{p:.2e}")
    } else {
        format!("{p:.4}")
    }
}

/// Four significant digits, or scientific notation outside [1e-3, 1e5).
fn fmt_num(v: f64) -> String {
    let a = v.abs();
    if !v.is_finite() {
        format!("{v}")
    } else if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.3e}")
    } else {
        let digits = (3 - a.log10().floor() as i32).max(0) as usize;
        format!("{v:.digits$}")
    }
}

fn fmt_value(s: &StatSummary) -> String {
    let v = fmt_num(s.worst_value);
    match (s.statistic, s.df) {
        (Statistic::MeanHotelling | Statistic::CovHotelling, Some((d1, Some(d2)))) => {
            format!("F({d1}, {d2}) = {v}")
        }
        (Statistic::MeanHotelling | Statistic::CovHotelling, Some((d1, None))) => {
            format!("max|t({d1})| = {v}")
        }
        (Statistic::LogZT, Some((d, _))) => format!("t({d}) = {v}"),
        (_, Some((d, _))) => format!("χ²({d}) = {v}"),
        _ => v,
    }
}

fn fmt_pm(v: f64, se: Option<f64>) -> String {
    match se {
        Some(se) => format!("{} ± {}", fmt_num(v), fmt_num(se)),
        None => fmt_num(v),
    }
}

/// The printed tables.
fn render(run: &ValidationRun) -> String {
    let mut out = String::new();
    let tested: Vec<&CaseResult> = run.cases.iter().filter(|c| c.tested).collect();
    let _ = writeln!(
        out,
        "cito validate: {} case(s), {} tests, family-wise α = {} (Holm over the whole run)",
        run.cases.len(),
        run.n_tests,
        run.alpha
    );
    for c in &run.cases {
        let mut line = format!("  {}", case_line(&c.spec, c.steps));
        match (&c.inexact, c.tested) {
            (None, _) => line.push_str(" — exact"),
            (Some(r), true) => {
                let _ = write!(line, " — not exact ({r}), tested by --expect-exact");
            }
            (Some(r), false) => {
                let _ = write!(line, " — not exact ({r}): closure error only");
            }
        }
        let _ = writeln!(out, "{line}");
    }
    let w = run
        .cases
        .iter()
        .map(|c| c.spec.name.chars().count())
        .max()
        .unwrap_or(4)
        .max(4);
    if !tested.is_empty() {
        let _ = writeln!(out);
        let _ = writeln!(
            out,
            "{:<w$} {:<15} {:>10}  {:<26} {:>10}  verdict",
            "case", "statistic", "worst step", "value", "adjusted p"
        );
        for c in &tested {
            for s in summarize(c, run.alpha)
                .iter()
                .filter(|s| s.statistic.is_test())
            {
                let _ = writeln!(
                    out,
                    "{:<w$} {:<15} {:>10}  {:<26} {:>10}  {}",
                    c.spec.name,
                    s.statistic.name(),
                    s.worst_step,
                    fmt_value(s),
                    s.p_adjusted.map_or("-".into(), fmt_p),
                    s.verdict.word()
                );
            }
        }
    }
    let untested: Vec<&CaseResult> = run.cases.iter().filter(|c| !c.tested).collect();
    if !untested.is_empty() {
        let _ = writeln!(out);
        let _ = writeln!(
            out,
            "closure error (reference approximate; Monte Carlo standard errors after ±)"
        );
        let _ = writeln!(
            out,
            "{:<w$} {:<15} {:>10}  {:<24} time average",
            "case", "statistic", "max step", "max"
        );
        for c in &untested {
            for s in summarize(c, run.alpha)
                .iter()
                .filter(|s| !s.statistic.is_test())
            {
                let _ = writeln!(
                    out,
                    "{:<w$} {:<15} {:>10}  {:<24} {}",
                    c.spec.name,
                    s.statistic.name(),
                    s.worst_step,
                    fmt_pm(s.worst_value, s.worst_se),
                    fmt_pm(s.average.unwrap_or(f64::NAN), s.average_se)
                );
            }
        }
    }
    let _ = writeln!(out);
    match run.p_run {
        None => {
            let _ = writeln!(
                out,
                "run: no test (no exact case; closure errors reported only)"
            );
        }
        Some(p) => {
            let failed: Vec<&str> = tested
                .iter()
                .filter(|c| c.rejected(run.alpha))
                .map(|c| c.spec.name.as_str())
                .collect();
            if failed.is_empty() {
                let _ = writeln!(
                    out,
                    "run: PASS — adjusted p of the run {} over {} tests (α = {})",
                    fmt_p(p),
                    run.n_tests,
                    run.alpha
                );
            } else {
                let _ = writeln!(
                    out,
                    "run: FAIL — {} rejected; adjusted p of the run {} over {} tests (α = {})",
                    failed.join(", "),
                    fmt_p(p),
                    run.n_tests,
                    run.alpha
                );
            }
        }
    }
    out
}

/// The report: one row per case, step and statistic.
fn report_table(run: &ValidationRun) -> Table {
    let rows: Vec<(usize, &cito_validate::StatRecord)> = run
        .cases
        .iter()
        .enumerate()
        .flat_map(|(i, c)| c.records.iter().map(move |r| (i, r)))
        .collect();
    use cito_io::ColumnData as D;
    use cito_io::schema::validation::{self, Col};
    let opt = |f: &dyn Fn(&cito_validate::StatRecord) -> Option<f64>| {
        D::opt_f64s(rows.iter().map(|(_, r)| f(r)))
    };
    cito_io::schema::build(&validation::columns(), |col| match *col {
        Col::Case => D::u64s(rows.iter().map(|(i, _)| *i as u64)),
        Col::Statistic => D::u64s(rows.iter().map(|(_, r)| r.statistic.code())),
        Col::StatisticName => D::strs(rows.iter().map(|(_, r)| r.statistic.name())),
        Col::Step => D::u64s(rows.iter().map(|(_, r)| r.step as u64)),
        Col::T => D::f64s(rows.iter().map(|(_, r)| r.t)),
        Col::Value => opt(&|r| Some(r.value).filter(|v| v.is_finite())),
        Col::Df1 => opt(&|r| r.df1),
        Col::Df2 => opt(&|r| r.df2),
        Col::PRaw => opt(&|r| r.p_raw),
        Col::PAdjusted => opt(&|r| r.p_adjusted),
        Col::Reject => D::opt_bools(
            rows.iter()
                .map(|(_, r)| r.p_adjusted.map(|p| p <= run.alpha)),
        ),
        Col::Se => opt(&|r| r.se.filter(|v| v.is_finite())),
        Col::NPaths => D::u64s(rows.iter().map(|(_, r)| r.n_paths)),
        Col::Ess => D::f64s(rows.iter().map(|(_, r)| r.ess)),
    })
    .expect("the validation report follows its schema")
}

fn statistic_codes() -> String {
    Statistic::ALL
        .iter()
        .map(|s| format!("{}={}", s.code(), s.name()))
        .collect::<Vec<_>>()
        .join(",")
}

fn common_metadata(plan: &Plan, kind: &str) -> Vec<(String, String)> {
    use cito_io::schema::validation;
    let mut meta = match &plan.suite {
        None => crate::base_metadata(kind, &plan.cases[0].scenario),
        Some(s) => {
            let mut m = crate::metadata_head(kind);
            m.extend([
                (validation::SUITE_NAME.into(), s.name.clone()),
                (validation::SUITE.into(), s.text.clone()),
            ]);
            m
        }
    };
    meta.push((validation::ALPHA.into(), number(plan.alpha)));
    for (i, c) in plan.cases.iter().enumerate() {
        let spec = &c.spec;
        let key = |k: &str| cito_io::schema::meta::case(i, k);
        meta.extend([
            (key("name"), spec.name.clone()),
            (key("scenario_name"), c.scenario.name.clone()),
            (key("scenario"), c.scenario.text.clone()),
            (key("sampler"), spec.sampler.name.into()),
            (key("paths"), spec.paths.to_string()),
            (key("seed"), spec.seed.to_string()),
            (key("steps"), c.scenario.spec.steps.to_string()),
            (key("every"), spec.every.to_string()),
            (key("perturb"), spec.perturb.to_string()),
            (key("block"), spec.block.to_string()),
        ]);
        if spec.sampler.interacting {
            meta.push((key("replicates"), spec.replicates.to_string()));
        }
        for (k, v) in cito_engine::registry::options_metadata(&spec.run_config(0)) {
            meta.push((key(k.trim_start_matches("cito.")), v));
        }
    }
    meta
}

fn run_metadata(plan: &Plan, run: &ValidationRun) -> Vec<(String, String)> {
    use cito_io::schema::validation;
    let mut meta = common_metadata(plan, "validation");
    meta.push((validation::STATISTICS.into(), statistic_codes()));
    meta.push((validation::N_TESTS.into(), run.n_tests.to_string()));
    if let Some(p) = run.p_run {
        meta.push((validation::P_RUN.into(), number(p)));
    }
    meta.push((
        validation::VERDICT.into(),
        match run.p_run {
            None => "report",
            Some(_) if run.rejected() => "fail",
            Some(_) => "pass",
        }
        .into(),
    ));
    for (i, c) in run.cases.iter().enumerate() {
        let v = if !c.tested {
            Verdict::Report
        } else if c.rejected(run.alpha) {
            Verdict::Fail
        } else {
            Verdict::Pass
        };
        let key = |k: &str| cito_io::schema::meta::case(i, k);
        meta.push((key("tested"), c.tested.to_string()));
        meta.push((key("verdict"), v.word().to_lowercase()));
        if let Some(r) = &c.inexact {
            meta.push((key("inexact"), r.clone()));
        }
    }
    meta
}
