//! `cito plot validation`: the test statistics and adjusted p-values of a validation
//! report over time, with the α line; the report in its long form (`cito validate
//! --report`) or its wide form (see the module docs of `plot_cmd`).

use super::args::View;
use super::input::Input;
use anyhow::{Context, Result, bail};
use cito_io::schema::{TableKind, meta, validation};
use cito_plot::{Figure, ValidationPlot, ValidationSeries};
use std::collections::{BTreeMap, BTreeSet, HashMap};

pub(crate) fn validation_figure(
    input: &Input<'_>,
    alpha: Option<f64>,
    case: Option<u64>,
    view: &View,
) -> Result<Figure> {
    let what = "a validation report, written by `cito validate`";
    input.expect(TableKind::Validation, what)?;
    let alpha = match alpha {
        Some(a) => a,
        None => {
            let key = validation::ALPHA;
            let v = input.meta(key).with_context(|| {
                format!(
                    "{}: no `{key}` in the metadata; pass --alpha",
                    input.path().display()
                )
            })?;
            v.parse().with_context(|| {
                format!(
                    "{}: `{key}` = `{v}` is not a number",
                    input.path().display()
                )
            })?
        }
    };
    if alpha.is_nan() || alpha <= 0.0 || alpha >= 1.0 {
        bail!("α = {alpha}: must be in (0, 1)");
    }
    input.u64s(validation::STEP, "the step of each row")?;
    let t = input.times()?;
    let series = if input.has_column(validation::STATISTIC) {
        long_report(input, &t, case)?
    } else if case.is_some() {
        bail!(
            "{}: --case needs a report of cases (a `case` column)",
            input.path().display()
        );
    } else {
        wide_report(input, &t)?
    };
    let tests: usize = series
        .iter()
        .map(|s| s.p_adj.iter().flatten().count())
        .sum();
    let rejected: usize = series
        .iter()
        .map(|s| s.p_adj.iter().flatten().filter(|p| **p <= alpha).count())
        .sum();
    // The case the figure is about, when it is about one.
    let one = case.or_else(|| input.meta(&meta::case(1, "name")).is_none().then_some(0));
    let case_meta = |key: &str| one.and_then(|c| input.meta(&meta::case(c as usize, key)));
    let scenario = match (
        case.and_then(|_| case_meta("name")),
        input.meta(meta::SCENARIO_NAME),
        input.meta(validation::SUITE_NAME),
    ) {
        (Some(c), _, Some(s)) => format!("suite {s}, case {c}"),
        (_, Some(s), _) => s.to_string(),
        (_, None, Some(s)) => format!("suite {s}"),
        _ => input.scenario_name(),
    };
    let sampler = input.sampler().or_else(|| case_meta("sampler"));
    let default_title = match sampler {
        Some(s) => format!("{scenario} — {s} ensemble: validation"),
        None => format!("{scenario} — validation"),
    };
    Ok(cito_plot::validation_figure(&ValidationPlot {
        title: view.title.clone().unwrap_or(default_title),
        subtitle: Some(format!(
            "family-wise α = {alpha}: {rejected} of {tests} adjusted p-values ≤ α; dotted: raw p-values"
        )),
        x_label: input.x_label(),
        x_range: view.window(&t, true)?,
        alpha,
        series,
    }))
}

/// The wide report: for each statistic `S` the columns `stat_<S>`, `p_<S>`, `p_adj_<S>`.
fn wide_report(input: &Input<'_>, t: &[f64]) -> Result<Vec<ValidationSeries>> {
    let names: Vec<String> = input
        .column_names()
        .iter()
        .filter_map(|c| c.strip_prefix(validation::STAT_PREFIX))
        .map(str::to_string)
        .collect();
    if names.is_empty() {
        bail!(
            "{}: no column `stat_<S>` (a test statistic); a report has step, t and either stat_<S>, p_<S>, p_adj_<S> per statistic S, or statistic, value, p_raw, p_adjusted per row; the file has: {}",
            input.path().display(),
            input.column_list()
        );
    }
    let mut series = Vec::new();
    for n in &names {
        series.push(ValidationSeries {
            case: None,
            name: n.clone(),
            t: t.to_vec(),
            stat: input.f64s(&validation::stat(n), "a test statistic")?,
            p: input.f64s(&validation::p(n), "the raw p-value of a statistic")?,
            p_adj: input.f64s(&validation::p_adj(n), "the adjusted p-value of a statistic")?,
        });
    }
    Ok(series)
}

/// The long report of `cito validate --out`: one row per case, statistic and step,
/// with the columns `case`, `statistic` (a code; `cito.statistics` = `code=name,…`
/// names them), `value`, `p_raw` and `p_adjusted`; case names in `cito.case.<i>.name`.
fn long_report(input: &Input<'_>, t: &[f64], only: Option<u64>) -> Result<Vec<ValidationSeries>> {
    let stat = input.u64s(
        validation::STATISTIC,
        "the code of the statistic of each row",
    )?;
    let case: Option<Vec<u64>> = if input.has_column(validation::CASE) {
        Some(input.u64s(validation::CASE, "the case of each row")?)
    } else {
        None
    };
    let value = input.f64s(validation::VALUE, "the test statistic of each row")?;
    let p_raw = input.f64s(validation::P_RAW, "the raw p-value of each row")?;
    let p_adj = input.f64s(validation::P_ADJUSTED, "the adjusted p-value of each row")?;
    let codes: HashMap<u64, String> = input
        .meta(validation::STATISTICS)
        .unwrap_or_default()
        .split(',')
        .filter_map(|kv| {
            let (k, v) = kv.split_once('=')?;
            Some((k.trim().parse().ok()?, v.trim().to_string()))
        })
        .collect();
    let mut groups: BTreeMap<(u64, u64), Vec<usize>> = BTreeMap::new();
    for r in 0..stat.len() {
        let c = case.as_ref().map_or(0, |c| c[r]);
        if only.is_none_or(|o| o == c) {
            groups.entry((c, stat[r])).or_default().push(r);
        }
    }
    if let Some(o) = only
        && groups.is_empty()
    {
        bail!("{}: has no case {o}", input.path().display());
    }
    let cases: BTreeSet<u64> = groups.keys().map(|k| k.0).collect();
    Ok(groups
        .into_iter()
        .map(|((c, s), mut rows)| {
            rows.sort_by(|&a, &b| t[a].total_cmp(&t[b]));
            let stat_name = codes
                .get(&s)
                .cloned()
                .unwrap_or_else(|| format!("statistic {s}"));
            let case_name = (cases.len() > 1).then(|| {
                input
                    .meta(&meta::case(c as usize, "name"))
                    .map_or_else(|| format!("case {c}"), str::to_string)
            });
            ValidationSeries {
                case: case_name,
                name: stat_name,
                t: rows.iter().map(|&r| t[r]).collect(),
                stat: rows.iter().map(|&r| value[r]).collect(),
                p: rows.iter().map(|&r| p_raw[r]).collect(),
                p_adj: rows.iter().map(|&r| p_adj[r]).collect(),
            }
        })
        .collect())
}
