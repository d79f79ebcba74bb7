//! `cito plot moments`: the ensemble mean with a ±2σ band per coordinate, the
//! difference-equation mean and band over it, and ESS and log Z panels for a
//! weighted run.
//!
//! The figure is put together in steps, one function each: [`ensemble_bands`] (the
//! Monte Carlo mean ± 2σ of each coordinate), [`reference_bands`] (the `cito moments`
//! file joined on `step`), [`weight_panels`] (ESS and log Z). Quantile bands of the
//! ensemble (`q05_<a>` … `q95_<a>`, `cito_io::schema::ensemble::quantile_columns`)
//! belong in a step of their own next to `ensemble_bands`, read only when the file
//! has them ([`quantile_bands`]).

use super::args::View;
use super::input::{Input, sampler_phrase};
use anyhow::{Result, bail};
use cito_io::schema::{TableKind, ensemble, meta, moments};
use cito_plot::{Figure, MeanSd, MomentsCoordinate, MomentsPlot, Trace};

/// Standard deviations of variances (a slightly negative rounding error counts as 0).
fn sds(v: &[Option<f64>]) -> Vec<Option<f64>> {
    v.iter().map(|c| c.map(|c| c.max(0.0).sqrt())).collect()
}

/// What the figure shows of the ensemble.
struct Ensemble<'i, 'a> {
    input: &'i Input<'a>,
    sampler: Option<&'a str>,
    /// A closed-loop ensemble.
    closed: bool,
    /// The control inputs instead of the states.
    control: bool,
    /// The time of each row.
    t: Vec<f64>,
}

/// The figure of `cito plot moments`.
pub(crate) fn moments_figure(
    input: &Input<'_>,
    reference: Option<&Input<'_>>,
    control: bool,
    view: &View,
) -> Result<Figure> {
    let what = "ensemble statistics, written by `cito run --out`";
    input.expect(TableKind::Ensemble, what)?;
    let sampler = input.sampler();
    let closed = sampler == Some("closed-loop");
    if control && !closed {
        bail!(
            "{}: a {} ensemble records no control inputs; --control needs a closed-loop ensemble",
            input.path().display(),
            sampler_phrase(sampler)
        );
    }
    let names = coordinate_names(input, control)?;
    let e = Ensemble {
        input,
        sampler,
        closed,
        control,
        t: input.times()?,
    };
    let weighted = sampler == Some("weighted");
    let t = &e.t;

    // With quantile bands the ±2σ band is not drawn, so a file without variances
    // (`cito run --stats mean --quantiles`) plots too.
    let with_quantiles = !control && has_quantiles(input, &names);
    let mut coordinates = ensemble_bands(&e, &names, with_quantiles)?;
    if with_quantiles {
        quantile_bands(&e, &names, &mut coordinates)?;
    }
    let mut log_z_ref = None;
    let mut ref_label = "difference equations".to_string();
    if let Some(r) = reference {
        let (label, log_z) = reference_bands(&e, r, &mut coordinates)?;
        ref_label = label;
        if weighted {
            log_z_ref = Some(log_z);
        }
    }
    if control {
        for c in coordinates.iter_mut() {
            c.label = moments::control(&c.label);
        }
    }
    let n_paths: Option<f64> = input.meta(meta::PATHS).and_then(|v| v.parse().ok());
    let (ess, log_z) = if weighted {
        let w = weight_panels(&e, n_paths, log_z_ref)?;
        (Some(w.ess), Some(w.log_z))
    } else {
        (None, None)
    };

    let scenario = input.scenario_name();
    let sampler_name = sampler_phrase(sampler);
    let what = if control { "control inputs" } else { "states" };
    let bands = if with_quantiles {
        "quantile bands"
    } else {
        "mean ± 2σ"
    };
    let default_title = format!("{scenario} — {sampler_name} ensemble: {what}, {bands}");
    let mut sub = Vec::new();
    if let Some(n) = input.meta(meta::PATHS) {
        sub.push(format!("N = {n} paths"));
    }
    if let Some(s) = input.meta(meta::SEED) {
        sub.push(format!("seed {s}"));
    }
    if let Ok(failed) = input.u64s(ensemble::N_FAILED, "")
        && let Some(&f) = failed.last()
        && f > 0
    {
        sub.push(format!("{f} paths failed and were dropped"));
    }
    if reference.is_some() {
        sub.push(format!("dashed: {ref_label}"));
    }
    let mc_label = match n_paths {
        Some(n) => format!("Monte Carlo (N = {n})"),
        None => "Monte Carlo".into(),
    };
    Ok(cito_plot::moments_figure(&MomentsPlot {
        title: view.title.clone().unwrap_or(default_title),
        subtitle: (!sub.is_empty()).then(|| sub.join(", ")),
        x_label: input.x_label(),
        x_range: view.window(t, true)?,
        mc_label,
        reference_label: ref_label,
        coordinates,
        ess,
        log_z,
    }))
}

/// The names of the state (or control) coordinates, refusing a file without any.
fn coordinate_names(input: &Input<'_>, control: bool) -> Result<Vec<String>> {
    let prefix = if control {
        ensemble::U_MEAN_PREFIX
    } else {
        ensemble::MEAN_PREFIX
    };
    let names = input.names(control, prefix);
    if names.is_empty() {
        bail!(
            "{}: no column `{prefix}<name>` (the ensemble mean); the file has: {}",
            input.path().display(),
            input.column_list()
        );
    }
    Ok(names)
}

/// The Monte Carlo mean ± 2σ of each state (or control) coordinate, labelled by the
/// coordinate's name. With `quantiles` (drawn in place of the band) a missing
/// variance column is no error.
fn ensemble_bands(
    e: &Ensemble<'_, '_>,
    names: &[String],
    quantiles: bool,
) -> Result<Vec<MomentsCoordinate>> {
    let input = e.input;
    let mut out = Vec::new();
    for n in names {
        let (mean, cov) = if e.control {
            (ensemble::u_mean(n), ensemble::u_cov(n, n))
        } else {
            (ensemble::mean(n), ensemble::cov(n, n))
        };
        let mean = input.f64s(&mean, "the ensemble mean")?;
        let sd = if quantiles && !input.has_column(&cov) {
            vec![None; e.t.len()]
        } else {
            sds(&input.f64s(&cov, "the ensemble variance")?)
        };
        out.push(MomentsCoordinate {
            label: n.clone(),
            mc: MeanSd {
                t: e.t.clone(),
                mean,
                sd,
            },
            reference: None,
            quantiles: None,
        });
    }
    Ok(out)
}

/// Whether the file has the quantile columns of every state in `names`.
fn has_quantiles(input: &Input<'_>, names: &[String]) -> bool {
    names.iter().all(|n| {
        ensemble::QUANTILE_LEVELS
            .iter()
            .all(|&l| input.has_column(&ensemble::quantile(l, n)))
    })
}

/// The 5/25/50/75/95 % quantiles of each state from the `q<level>_<a>` columns
/// (`cito run --quantiles`, which the file must have: [`has_quantiles`]), in place of
/// the ±2σ band.
fn quantile_bands(
    e: &Ensemble<'_, '_>,
    names: &[String],
    coordinates: &mut [MomentsCoordinate],
) -> Result<()> {
    let input = e.input;
    let levels = ensemble::QUANTILE_LEVELS;
    for (c, n) in coordinates.iter_mut().zip(names) {
        let q = |l: u32| input.f64s(&ensemble::quantile(l, n), "an ensemble quantile");
        c.quantiles = Some(cito_plot::Quantiles {
            t: e.t.clone(),
            q05: q(levels[0])?,
            q25: q(levels[1])?,
            q50: q(levels[2])?,
            q75: q(levels[3])?,
            q95: q(levels[4])?,
        });
    }
    Ok(())
}

/// Adds to each coordinate the difference-equation mean ± 2σ of the `cito moments`
/// file `r`, joined on `step`; returns the reference's label and its log Z.
fn reference_bands(
    e: &Ensemble<'_, '_>,
    r: &Input<'_>,
    coordinates: &mut [MomentsCoordinate],
) -> Result<(String, Trace)> {
    let input = e.input;
    r.expect(TableKind::Moments, "a `cito moments` file")?;
    input.warn_mismatch(r);
    let columns = |n: &str| match (e.closed, e.control) {
        (true, false) => (moments::cl_mean(n), moments::cl_cov(n, n)),
        (true, true) => (moments::cl_u_mean(n), moments::cl_u_cov(n, n)),
        _ => (moments::mean(n), moments::cov(n, n)),
    };
    let mut label = "difference equations".to_string();
    if e.closed {
        label = "closed-loop moment equations".into();
    }
    if e.sampler == Some("free") {
        // The free sampler's reference is the prediction alone: only the moments of
        // a scenario without potential are that.
        let controls = r.names(true, moments::CONTROL_PREFIX);
        let has_potential = controls.iter().any(|u| {
            r.f64s(&moments::control(u), "")
                .is_ok_and(|v| v.iter().any(Option::is_some))
        });
        if has_potential {
            bail!(
                "{}: its scenario has a potential, so its moments are not those of the free process; a free ensemble has no reference there",
                r.path().display()
            );
        }
        label = "difference equations (prediction)".into();
    }
    let by_step = r.steps("the step of each row, to join on")?;
    let steps = input.u64s(ensemble::STEP, "the step of each row, to join on")?;
    let rows: Vec<Option<usize>> = steps.iter().map(|s| by_step.get(s).copied()).collect();
    if rows.iter().all(Option::is_none) {
        bail!(
            "{}: shares no step with {}",
            r.path().display(),
            input.path().display()
        );
    }
    let pick = |v: &[Option<f64>]| -> Vec<Option<f64>> {
        rows.iter().map(|r| r.and_then(|r| v[r])).collect()
    };
    for c in coordinates.iter_mut() {
        let (mean, cov) = columns(&c.label);
        let mean = r.f64s(&mean, "the difference-equation mean")?;
        let cov = r.f64s(&cov, "the difference-equation variance")?;
        c.reference = Some(MeanSd {
            t: e.t.clone(),
            mean: pick(&mean),
            sd: sds(&pick(&cov)),
        });
    }
    let log_z = if e.sampler == Some("weighted") {
        pick(&r.f64s(moments::LOG_Z, "the difference-equation log Z")?)
    } else {
        Vec::new()
    };
    Ok((
        label,
        Trace {
            t: e.t.clone(),
            y: log_z,
        },
    ))
}

/// The two extra panels of a weighted run.
struct WeightPanels {
    /// The ESS, with the number of paths it is out of.
    ess: (Trace, f64),
    /// log Ẑ, with the difference-equation log Z, if any.
    log_z: (Trace, Option<Trace>),
}

/// The ESS and log Ẑ panels of a weighted run.
fn weight_panels(
    e: &Ensemble<'_, '_>,
    n_paths: Option<f64>,
    log_z_ref: Option<Trace>,
) -> Result<WeightPanels> {
    let input = e.input;
    let ess = input.f64s(ensemble::ESS, "the effective sample size")?;
    let n = n_paths.unwrap_or_else(|| ess.iter().flatten().fold(1.0_f64, |a, &b| a.max(b)));
    let lz = input.f64s(ensemble::LOG_Z, "the Monte Carlo log Ẑ")?;
    Ok(WeightPanels {
        ess: (
            Trace {
                t: e.t.clone(),
                y: ess,
            },
            n,
        ),
        log_z: (
            Trace {
                t: e.t.clone(),
                y: lz,
            },
            log_z_ref,
        ),
    })
}
