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
    lineages: bool,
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
    let (shown, total, lineage_note) = if lineages {
        if !input.has_column(paths::ANCESTOR) {
            bail!(
                "{}: --lineages needs the `{}` column of a weighted run's paths file (written \
                 by `cito run --sampler weighted --paths-out`); the file has: {}",
                input.path().display(),
                paths::ANCESTOR,
                input.column_list()
            );
        }
        let steps = input.u64s(paths::STEP, "the step of each row")?;
        let ancestors = input.u64s(paths::ANCESTOR, "the ancestor of each row")?;
        let l = lineage_rows(&path_ids, &steps, &ancestors, max_paths);
        let note = format!(
            "{} reach the first recorded step, from {} distinct particle{}",
            l.reach_first,
            l.roots,
            if l.roots == 1 { "" } else { "s" }
        );
        (l.rows, l.at_last, Some(note))
    } else {
        let (rows, total) = path_rows(&path_ids, &t, max_paths);
        (rows, total, None)
    };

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
    let default_title = if lineages {
        format!("{scenario} — lineages of the {sampler_name} particles")
    } else if control {
        format!("{scenario} — control inputs of the {sampler_name} sample paths")
    } else {
        format!("{scenario} — {sampler_name} sample paths")
    };
    let n_total = input.meta(meta::PATHS);
    let what = if lineages { "lineages" } else { "paths" };
    let mut sub = vec![match n_total {
        Some(n) if total == shown.len() => format!("the first {} of N = {n} {what}", shown.len()),
        Some(n) => format!("{} of the {total} kept of N = {n} {what}", shown.len()),
        None => format!("{} of {total} {what}", shown.len()),
    }];
    sub.extend(lineage_note);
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
        paths_label: if lineages {
            format!(
                "{} lineages, back from the last step (one colour per lineage)",
                shown.len()
            )
        } else {
            format!("{} sample paths (one colour per path)", shown.len())
        },
        reference_label: reference_label.to_string(),
        coordinates,
    }))
}

/// The rows of the first `max` paths (by path index), each in time order; and the
/// number of paths in the file.
fn path_rows(path_ids: &[u64], t: &[f64], max: usize) -> (Vec<Vec<usize>>, usize) {
    let mut by_path: BTreeMap<u64, Vec<usize>> = BTreeMap::new();
    for (row, &p) in path_ids.iter().enumerate() {
        by_path.entry(p).or_default().push(row);
    }
    let total = by_path.len();
    let rows = by_path
        .into_values()
        .take(max)
        .map(|mut rows| {
            rows.sort_by(|&a, &b| t[a].total_cmp(&t[b]));
            rows
        })
        .collect();
    (rows, total)
}

/// Lineages traced back from the last recorded step.
#[derive(Debug, PartialEq)]
struct Lineages {
    /// The rows of each lineage, first step first.
    rows: Vec<Vec<usize>>,
    /// Particles recorded at the last step.
    at_last: usize,
    /// Lineages that reach the first recorded step.
    reach_first: usize,
    /// Distinct particles those lineages start from.
    roots: usize,
}

/// The lineages of the first `max` particles (by path index) at the last recorded
/// step: from each row, the row of its `ancestor` at the step recorded before, while
/// that particle was recorded (a lineage ends at an ancestor outside the kept paths).
fn lineage_rows(path_ids: &[u64], steps: &[u64], ancestors: &[u64], max: usize) -> Lineages {
    let mut recorded: Vec<u64> = steps.to_vec();
    recorded.sort_unstable();
    recorded.dedup();
    let row_of: std::collections::HashMap<(u64, u64), usize> = (0..path_ids.len())
        .map(|r| ((steps[r], path_ids[r]), r))
        .collect();
    let (Some(&first), Some(&last)) = (recorded.first(), recorded.last()) else {
        return Lineages {
            rows: Vec::new(),
            at_last: 0,
            reach_first: 0,
            roots: 0,
        };
    };
    let mut at_last: Vec<usize> = (0..path_ids.len()).filter(|&r| steps[r] == last).collect();
    at_last.sort_by_key(|&r| path_ids[r]);
    let mut roots = std::collections::BTreeSet::new();
    let mut reach_first = 0;
    let rows = at_last
        .iter()
        .take(max)
        .map(|&r| {
            let mut rows = vec![r];
            let mut i = recorded.len() - 1;
            while i > 0 {
                let here = *rows.last().expect("a lineage has a row");
                match row_of.get(&(recorded[i - 1], ancestors[here])) {
                    Some(&up) => rows.push(up),
                    None => break,
                }
                i -= 1;
            }
            let top = *rows.last().expect("a lineage has a row");
            if steps[top] == first {
                reach_first += 1;
                roots.insert(path_ids[top]);
            }
            rows.reverse();
            rows
        })
        .collect();
    Lineages {
        rows,
        at_last: at_last.len(),
        reach_first,
        roots: roots.len(),
    }
}

#[cfg(test)]
mod tests {
    use super::{Lineages, lineage_rows};

    /// Three particles over steps 0, 1, 2: at step 1 slots 0 and 1 descend from 0 and
    /// slot 2 from 2; at step 2 every slot descends from slot 1, except slot 2 from an
    /// unrecorded slot 7. Failure modes: following the slot instead of the ancestor,
    /// or looking the ancestor up at the wrong step.
    #[test]
    fn lineages_follow_the_ancestors_back() {
        // Rows sorted by path then step, as cito writes them.
        let path = [0, 0, 0, 1, 1, 1, 2, 2, 2];
        let step = [0, 1, 2, 0, 1, 2, 0, 1, 2];
        let anc = [0, 0, 1, 1, 0, 1, 2, 2, 7];
        let l = lineage_rows(&path, &step, &anc, 10);
        assert_eq!(
            l,
            Lineages {
                // Slot 0 at 2 ← slot 1 at 1 ← slot 0 at 0.
                rows: vec![vec![0, 4, 2], vec![0, 4, 5], vec![8]],
                at_last: 3,
                reach_first: 2,
                roots: 1,
            }
        );
        assert_eq!(lineage_rows(&path, &step, &anc, 1).rows.len(), 1);
    }
}
