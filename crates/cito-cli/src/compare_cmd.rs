//! `cito compare`: independent runs checked against each other, with no reference
//! equations (the tests are `cito_validate::agreement`'s).

use anyhow::{Context, Result, bail};
use cito_io::ReadTable;
use cito_io::schema::{TableKind, ensemble, meta};
use cito_validate::agreement::{
    Comparison, RunEntries, dispersion_test, median, pair_test, welch_test,
};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Arguments of `cito compare`.
#[derive(Debug, clap::Args)]
pub(crate) struct CompareArgs {
    /// Statistics files (`cito run --out`) of independent runs of one setting, each
    /// with its own seed: two are tested by their own standard errors, three or more
    /// by their spread against those errors.
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// A second set of runs (another sampler, proposal, tempering, N …) that should
    /// estimate the same quantities: Welch's t between the two sets, with each
    /// set's spread as its standard error. At least two runs in each set.
    #[arg(long, num_args = 1.., value_name = "RUN")]
    against: Vec<PathBuf>,
    /// Family-wise level of the tests (Holm over every entry and step).
    #[arg(long, default_value_t = 0.01)]
    alpha: f64,
    /// First step compared (step 0 holds the initial draws).
    #[arg(long, default_value_t = 1)]
    from_step: u64,
    /// Last step compared (default: the runs' last).
    #[arg(long)]
    to_step: Option<u64>,
}

/// One file as compared: its entries over the compared steps and what it says of
/// itself.
struct RunFile {
    path: PathBuf,
    seed: u64,
    /// Scenario, sampler, N, options, parameters (see [`setting_of`]).
    setting: String,
    /// The scenario's full text (`cito.scenario`).
    scenario_text: String,
    states: Vec<String>,
    names: Vec<String>,
    steps: Vec<u64>,
    entries: RunEntries,
}

/// The entries of a file: `mean_<a>` (with its own squared error `var/ESS` when the
/// file has the variance) and `var_<a>` (from `cov_<a>_<a>`, no own error) of every
/// state, then `log_z` (no own error).
fn read_run(path: &Path, from_step: u64, to_step: Option<u64>) -> Result<RunFile> {
    let table = ReadTable::open(path)?;
    let shown = path.display();
    match table.kind() {
        Some(k) if k == TableKind::Ensemble.name() => {}
        Some(k) => bail!(
            "{shown}: a `{k}` table, not a run's statistics (`cito run --out`); cito compare \
             reads ensemble statistics"
        ),
        None => bail!(
            "{shown}: no {} metadata: not a file cito run wrote",
            meta::KIND
        ),
    }
    let seed: u64 = table
        .meta(meta::SEED)
        .and_then(|s| s.parse().ok())
        .with_context(|| format!("{shown}: {} is missing or not a number", meta::SEED))?;
    let step_col = table.u64_column(ensemble::STEP)?;
    let keep: Vec<usize> = (0..step_col.len())
        .filter(|&i| step_col[i] >= from_step && to_step.is_none_or(|t| step_col[i] <= t))
        .collect();
    if keep.is_empty() {
        bail!(
            "{shown}: no step in --from-step {from_step} .. --to-step {} (its steps are {}..={})",
            to_step.map_or("(last)".to_string(), |t| t.to_string()),
            step_col.first().copied().unwrap_or(0),
            step_col.last().copied().unwrap_or(0)
        );
    }
    let steps: Vec<u64> = keep.iter().map(|&i| step_col[i]).collect();
    let pick = |col: Vec<Option<f64>>| -> Vec<f64> {
        keep.iter().map(|&i| col[i].unwrap_or(f64::NAN)).collect()
    };
    let states: Vec<String> = table
        .column_names()
        .into_iter()
        .filter_map(|c| c.strip_prefix(ensemble::MEAN_PREFIX))
        .map(str::to_string)
        .collect();
    if states.is_empty() {
        bail!("{shown}: no {}<state> column", ensemble::MEAN_PREFIX);
    }
    let ess = pick(table.opt_f64_column(ensemble::ESS)?);
    let mut names = Vec::new();
    let mut values = Vec::new();
    let mut own_var = Vec::new();
    for a in &states {
        let mean = pick(table.opt_f64_column(&format!("{}{a}", ensemble::MEAN_PREFIX))?);
        let cov_name = format!("{}{a}_{a}", ensemble::COV_PREFIX);
        let var = table
            .has_column(&cov_name)
            .then(|| table.opt_f64_column(&cov_name).map(pick))
            .transpose()?;
        // Without the variance the mean has no own standard error.
        let mean_own = var
            .as_ref()
            .map(|v| v.iter().zip(&ess).map(|(v, n)| v / n).collect());
        names.push(format!("mean_{a}"));
        values.push(mean);
        own_var.push(mean_own);
        if let Some(v) = var {
            // No own error for a variance: it needs the fourth moment, which the file
            // does not keep (the Gaussian 2 var²/ESS is already 1.4–1.8× too small a
            // variance for the Van der Pol model's free paths, by 15 runs).
            names.push(format!("var_{a}"));
            values.push(v);
            own_var.push(None);
        }
    }
    if table.has_column(ensemble::LOG_Z) {
        names.push("log_z".to_string());
        values.push(pick(table.opt_f64_column(ensemble::LOG_Z)?));
        own_var.push(None);
    }
    Ok(RunFile {
        path: path.to_path_buf(),
        seed,
        setting: setting_of(&table),
        scenario_text: table.meta(meta::SCENARIO).unwrap_or("").to_string(),
        states,
        names,
        steps,
        entries: RunEntries { values, own_var },
    })
}

/// A run's setting in a few words: scenario, sampler, N and the sampler's options.
fn setting_of(t: &ReadTable) -> String {
    let get = |k: &str| t.meta(k).unwrap_or("?");
    let mut s = format!(
        "{} {} N = {}",
        get(meta::SCENARIO_NAME),
        get(meta::SAMPLER),
        get(meta::PATHS)
    );
    for (key, label) in [
        (meta::PROPOSAL, "proposal"),
        (meta::PROPOSAL_DEFENSIVE, "defensive"),
        (meta::TEMPERING, "tempering"),
        (meta::TEMPERING_MOVES, "moves"),
        (meta::TEMPERING_LAG, "lag"),
        (meta::CLOSED_LOOP_COVARIANCE, "covariance"),
        (meta::PARAMETERS, "set"),
    ] {
        if let Some(v) = t.meta(key) {
            s.push_str(&format!(", {label} {v}"));
        }
    }
    s
}

/// Refuses a set (of the dispersion test, or either side of `--against`) whose runs
/// differ in more than the seed: their spread would not be one estimator's.
fn check_one_setting(set: &[RunFile], which: &str) -> Result<()> {
    let first = &set[0];
    if let Some(f) = set
        .iter()
        .find(|f| f.setting != first.setting || f.scenario_text != first.scenario_text)
    {
        bail!(
            "{} ({}) and {} ({}){}: {which} are runs of one setting with different seeds; \
             compare two settings with --against",
            first.path.display(),
            first.setting,
            f.path.display(),
            f.setting,
            if f.setting == first.setting {
                " have different scenario texts"
            } else {
                ""
            }
        );
    }
    Ok(())
}

/// Refuses files that cannot be compared entry by entry, or that are not
/// independent (a shared seed shares the noise streams).
fn check_comparable(files: &[&RunFile]) -> Result<()> {
    let first = files[0];
    for f in &files[1..] {
        let (a, b) = (first.path.display(), f.path.display());
        if f.states != first.states {
            bail!(
                "{a} has the states {:?}, {b} has {:?}: runs of one model are compared",
                first.states,
                f.states
            );
        }
        if f.names != first.names {
            bail!(
                "{a} has the statistics {:?}, {b} has {:?} (run both with the same --stats)",
                first.names,
                f.names
            );
        }
        if f.steps != first.steps {
            bail!(
                "{a} has steps {}..={}, {b} has {}..={}: compare runs of the same length \
                 (or choose --from-step and --to-step)",
                first.steps[0],
                first.steps[first.steps.len() - 1],
                f.steps[0],
                f.steps[f.steps.len() - 1]
            );
        }
    }
    for (i, f) in files.iter().enumerate() {
        if let Some(g) = files[..i].iter().find(|g| g.seed == f.seed) {
            bail!(
                "{} and {} both have seed {}: the runs compared must be independent, and \
                 runs with one seed share their noise streams; run them with different seeds",
                g.path.display(),
                f.path.display(),
                f.seed
            );
        }
    }
    Ok(())
}

pub(crate) fn run(args: &CompareArgs) -> Result<ExitCode> {
    if !(args.alpha > 0.0 && args.alpha < 1.0) {
        bail!("--alpha {}: must be in (0, 1)", args.alpha);
    }
    if let Some(to) = args.to_step.filter(|&t| t < args.from_step) {
        bail!(
            "--to-step {to} is before --from-step {}: give the first step, then the last",
            args.from_step
        );
    }
    let read = |paths: &[PathBuf]| -> Result<Vec<RunFile>> {
        paths
            .iter()
            .map(|p| read_run(p, args.from_step, args.to_step))
            .collect()
    };
    let runs = read(&args.runs)?;
    let against = read(&args.against)?;
    let all: Vec<&RunFile> = runs.iter().chain(&against).collect();
    check_comparable(&all)?;
    let entries =
        |set: &[RunFile]| -> Vec<RunEntries> { set.iter().map(|r| r.entries.clone()).collect() };
    let (title, statistic, comparison) = if !against.is_empty() {
        if runs.len() < 2 || against.len() < 2 {
            bail!(
                "--against compares two sets of runs by their spread: give at least two runs \
                 in each (got {} and {})",
                runs.len(),
                against.len()
            );
        }
        check_one_setting(&runs, "the runs before --against")?;
        check_one_setting(&against, "the runs after --against")?;
        (
            "Welch's t of the two sets' means, each set's spread its standard error",
            "|t|",
            welch_test(&entries(&runs), &entries(&against)),
        )
    } else if runs.len() == 2 {
        (
            "two-sample z of the means, each run's own standard error √(var/ESS)",
            "|z|",
            pair_test(&runs[0].entries, &runs[1].entries),
        )
    } else if runs.len() >= 3 {
        check_one_setting(&runs, "the runs of a spread test")?;
        (
            "the means' spread against the runs' own standard errors: X = (R−1) s² / mean se² ~ χ²(R−1)",
            "X",
            dispersion_test(&entries(&runs)),
        )
    } else {
        bail!(
            "give two runs or more (different seeds), or a second set with --against; one run \
             has nothing to be compared with"
        );
    };
    if comparison.tests.is_empty() {
        bail!(
            "nothing to test in {} and the other files, steps {}..={}: {}",
            runs[0].path.display(),
            runs[0].steps[0],
            runs[0].steps[runs[0].steps.len() - 1],
            if against.is_empty() && !runs[0].entries.own_var.iter().any(Option::is_some) {
                "a mean's own standard error needs its variance, and these files have no \
                 cov_<a>_<a> column (written with --stats mean); compare two sets of runs \
                 with --against, or run with --stats diag"
            } else {
                "every value is missing, or equal in every run"
            }
        );
    }
    print_report(args, &runs, &against, title, statistic, &comparison);
    let rejected = comparison.rejected(args.alpha);
    Ok(if rejected > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

fn print_report(
    args: &CompareArgs,
    runs: &[RunFile],
    against: &[RunFile],
    title: &str,
    statistic: &str,
    c: &Comparison,
) {
    let seeds = |set: &[RunFile]| -> String {
        set.iter()
            .map(|r| r.seed.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let steps = &runs[0].steps;
    let describe = |set: &[RunFile]| {
        let mut settings: Vec<&str> = Vec::new();
        for r in set {
            if !settings.contains(&r.setting.as_str()) {
                settings.push(&r.setting);
            }
        }
        settings.join(" | ")
    };
    println!(
        "cito compare: {} run{} of {} (seeds {})",
        runs.len(),
        if runs.len() == 1 { "" } else { "s" },
        describe(runs),
        seeds(runs)
    );
    if !against.is_empty() {
        println!(
            "     against: {} runs of {} (seeds {})",
            against.len(),
            describe(against),
            seeds(against)
        );
    }
    println!(
        "steps {}..={}; test: {title}; α = {} family-wise (Holm over {} tests{})",
        steps[0],
        steps[steps.len() - 1],
        args.alpha,
        c.tests.len(),
        if c.skipped > 0 {
            format!(", {} entry-steps without a test left out", c.skipped)
        } else {
            String::new()
        }
    );
    let with_ratio = c.tests.iter().any(|t| t.ratio.is_some());
    let ratio_label = if against.is_empty() {
        "inflation med / max"
    } else {
        "spread ratio med"
    };
    println!(
        "{:<14} {:>6} {:>12} {:>8} {:>11} {:>9}{}",
        "statistic",
        "tests",
        format!("worst {statistic}"),
        "at step",
        "p (Holm)",
        "rejected",
        if with_ratio {
            format!("  {ratio_label}")
        } else {
            String::new()
        }
    );
    for (e, name) in runs[0].names.iter().enumerate() {
        let tests: Vec<_> = c.of_entry(e).collect();
        if tests.is_empty() {
            continue;
        }
        let (worst, p) = tests
            .iter()
            .copied()
            .min_by(|a, b| {
                a.1.total_cmp(&b.1)
                    .then(b.0.statistic.total_cmp(&a.0.statistic))
            })
            .expect("non-empty");
        let rejected = tests.iter().filter(|(_, p)| *p <= args.alpha).count();
        let ratios: Vec<f64> = tests.iter().filter_map(|(t, _)| t.ratio).collect();
        let ratio = match (median(ratios.clone()), against.is_empty()) {
            (Some(m), true) => format!(
                "  {} / {}",
                short(m),
                short(ratios.iter().copied().fold(f64::NEG_INFINITY, f64::max))
            ),
            (Some(m), false) => format!("  {}", short(m)),
            (None, _) => String::new(),
        };
        println!(
            "{:<14} {:>6} {:>12} {:>8} {:>11} {:>9}{}",
            name,
            tests.len(),
            short(worst.statistic),
            steps[worst.step],
            format!("{p:.3e}"),
            rejected,
            ratio
        );
    }
    if let Some(e) = runs[0].names.iter().position(|n| n == "log_z")
        && !against.is_empty()
        && c.of_entry(e).any(|(_, p)| p <= args.alpha)
    {
        println!(
            "note: log_z is compared as it is; E[log Ẑ] ≈ log Z − Var(log Ẑ)/2, so two sets \
             with different spreads of log Ẑ differ in its mean by about half the difference \
             of their variances even where both estimate the same Z"
        );
    }
    let rejected = c.rejected(args.alpha);
    if rejected == 0 {
        println!("verdict: agree (no test rejected at α = {})", args.alpha);
    } else {
        println!(
            "verdict: DISAGREE ({rejected} of {} tests rejected at α = {}){}",
            c.tests.len(),
            args.alpha,
            if against.is_empty() && runs.len() >= 3 {
                ": the runs scatter more than their own standard errors allow"
            } else {
                ""
            }
        );
    }
}

/// A statistic in at most a few characters.
fn short(v: f64) -> String {
    if v.is_infinite() {
        "inf".to_string()
    } else if v.abs() >= 1e4 {
        format!("{v:.2e}")
    } else if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
    }
}
