//! `cito plot paths`: sample paths of each state coordinate (or control input)
//! against t, from a paths file, with the difference-equation mean over them.

use super::args::View;
use super::input::{Input, sampler_phrase};
use anyhow::{Result, bail};
use cito_io::schema::{TableKind, meta, moments, paths};
use cito_plot::{Figure, PathsCoordinate, PathsPlot, Trace};
use std::collections::BTreeMap;

/// The figure of `cito plot paths`.
pub(crate) fn paths_figure(
    input: &Input<'_>,
    reference: Option<&Input<'_>>,
    control: bool,
    max_paths: usize,
    view: &View,
) -> Result<Figure> {
    let what = "a paths file, written by `cito run --paths-out`";
    input.expect(TableKind::Paths, what)?;
    if max_paths == 0 {
        bail!("--max-paths must be at least 1");
    }
    let sampler = input.sampler();
    if control && sampler.is_some_and(|s| s != "closed-loop") {
        bail!(
            "{}: a {} run records no control inputs; --control needs closed-loop paths",
            input.path().display(),
            sampler.unwrap_or_default()
        );
    }
    let prefix = if control {
        paths::CONTROL_PREFIX
    } else {
        paths::STATE_PREFIX
    };
    let column = |n: &str| {
        if control {
            paths::control(n)
        } else {
            paths::state(n)
        }
    };
    let names = input.names(control, prefix);
    if names.is_empty() {
        bail!(
            "{}: no column `{prefix}<name>` ({}); the file has: {}",
            input.path().display(),
            if control {
                "control inputs"
            } else {
                "state coordinates"
            },
            input.column_list()
        );
    }
    let path_ids = input.u64s(paths::PATH, "the path index of each row")?;
    let t = input.times()?;
    let mut cols = Vec::new();
    for n in &names {
        let c = column(n);
        let v = input.f64s(
            &c,
            if control {
                "a control input"
            } else {
                "a state coordinate"
            },
        )?;
        if control && v.iter().all(Option::is_none) {
            bail!(
                "{}: column `{c}` is empty (all null): these paths carry no control inputs; only closed-loop runs record them",
                input.path().display()
            );
        }
        cols.push(v);
    }
    // Rows of each path, by path index, then by time.
    let mut by_path: BTreeMap<u64, Vec<usize>> = BTreeMap::new();
    for (row, &p) in path_ids.iter().enumerate() {
        by_path.entry(p).or_default().push(row);
    }
    let total = by_path.len();
    let shown: Vec<Vec<usize>> = by_path
        .into_values()
        .take(max_paths)
        .map(|mut rows| {
            rows.sort_by(|&a, &b| t[a].total_cmp(&t[b]));
            rows
        })
        .collect();

    let ref_cols = match reference {
        Some(r) => {
            r.expect(TableKind::Moments, "a `cito moments` file")?;
            input.warn_mismatch(r);
            let closed = sampler == Some("closed-loop");
            let rcolumn = |n: &str| match (closed, control) {
                (true, false) => moments::cl_mean(n),
                (true, true) => moments::cl_u_mean(n),
                (false, false) => moments::mean(n),
                (false, true) => moments::control(n),
            };
            let rt = r.times()?;
            let mut v = Vec::new();
            for n in &names {
                v.push(r.f64s(&rcolumn(n), "the difference-equation mean of a coordinate")?);
            }
            Some((rt, v, closed))
        }
        None => None,
    };

    let coordinates = names
        .iter()
        .enumerate()
        .map(|(c, n)| PathsCoordinate {
            label: if control {
                paths::control(n)
            } else {
                n.clone()
            },
            paths: shown
                .iter()
                .map(|rows| Trace {
                    t: rows.iter().map(|&r| t[r]).collect(),
                    y: rows.iter().map(|&r| cols[c][r]).collect(),
                })
                .collect(),
            reference: ref_cols.as_ref().map(|(rt, v, _)| Trace {
                t: rt.clone(),
                y: v[c].clone(),
            }),
        })
        .collect();
    // A path whose last row has no state failed (left the domain, say) and was dropped.
    let state_cols: Vec<Vec<Option<f64>>> = if control {
        input
            .names(false, paths::STATE_PREFIX)
            .iter()
            .filter_map(|n| input.f64s(&paths::state(n), "").ok())
            .collect()
    } else {
        cols.clone()
    };
    let failed = shown
        .iter()
        .filter(|rows| {
            rows.last()
                .is_some_and(|&r| state_cols.iter().any(|c| c[r].is_none()))
        })
        .count();
    let scenario = input.scenario_name();
    let sampler_name = sampler_phrase(sampler);
    let default_title = if control {
        format!("{scenario} — control inputs of the {sampler_name} sample paths")
    } else {
        format!("{scenario} — {sampler_name} sample paths")
    };
    let n_total = input.meta(meta::PATHS);
    let mut sub = vec![match n_total {
        Some(n) if total == shown.len() => format!("the first {} of N = {n} paths", shown.len()),
        Some(n) => format!("{} of the {total} kept of N = {n} paths", shown.len()),
        None => format!("{} of {total} paths", shown.len()),
    }];
    if let Some(s) = input.meta(meta::SEED) {
        sub.push(format!("seed {s}"));
    }
    if let Some(e) = input.meta(paths::EVERY).filter(|e| *e != "1") {
        sub.push(format!("every {e}th step drawn"));
    }
    if failed > 0 {
        sub.push(format!(
            "{failed} of these fail (are dropped) before the last step"
        ));
    }
    let reference_label = match &ref_cols {
        Some((_, _, true)) if control => "closed-loop moment equations: mean control",
        Some((_, _, true)) => "closed-loop moment equations: mean",
        _ if control => "difference equations: control",
        _ => "difference equations: mean",
    };
    Ok(cito_plot::paths_figure(&PathsPlot {
        title: view.title.clone().unwrap_or(default_title),
        subtitle: Some(sub.join(", ")),
        x_label: input.x_label(),
        x_range: view.window(&t, true)?,
        paths_label: format!("{} sample paths (one colour per path)", shown.len()),
        reference_label: reference_label.to_string(),
        coordinates,
    }))
}
