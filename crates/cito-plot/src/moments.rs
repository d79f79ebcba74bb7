//! The figure of Monte Carlo moments ([`moments_figure`]): per coordinate the ensemble's
//! mean ± 2σ band, or its 5–95 % and 25–75 % quantile bands and median when the
//! [`Quantiles`] are given, with the difference equations' mean and ± 2σ over it; ESS/N
//! and log Z panels for weighted runs.

use crate::figure::{Band, Dash, Figure, HLine, Line, MC_COLOR, Panel, REF_COLOR, Rgb};
use crate::series::Trace;

/// A mean and a standard deviation over time.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MeanSd {
    /// Times.
    pub t: Vec<f64>,
    /// Means.
    pub mean: Vec<Option<f64>>,
    /// Standard deviations.
    pub sd: Vec<Option<f64>>,
}

impl MeanSd {
    fn edge(&self, k: f64) -> Vec<Option<f64>> {
        self.mean
            .iter()
            .zip(&self.sd)
            .map(|(m, s)| match (m, s) {
                (Some(m), Some(s)) => Some(m + k * s),
                _ => None,
            })
            .collect()
    }
}

/// The 5, 25, 50, 75 and 95 % quantiles of an ensemble over time (the `q05_<a>` …
/// `q95_<a>` columns of the ensemble statistics); `None` where a quantile is undefined.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Quantiles {
    /// Times.
    pub t: Vec<f64>,
    /// The 5 % quantiles.
    pub q05: Vec<Option<f64>>,
    /// The 25 % quantiles.
    pub q25: Vec<Option<f64>>,
    /// The medians.
    pub q50: Vec<Option<f64>>,
    /// The 75 % quantiles.
    pub q75: Vec<Option<f64>>,
    /// The 95 % quantiles.
    pub q95: Vec<Option<f64>>,
}

/// One coordinate of a moments figure.
#[derive(Debug, Clone, PartialEq)]
pub struct MomentsCoordinate {
    /// The y-axis label.
    pub label: String,
    /// The Monte Carlo ensemble.
    pub mc: MeanSd,
    /// The difference equations.
    pub reference: Option<MeanSd>,
    /// The Monte Carlo ensemble's quantiles: when given, its 5–95 % and 25–75 % bands
    /// and its median are drawn instead of its mean ± 2σ band.
    pub quantiles: Option<Quantiles>,
}

/// The input of [`moments_figure`].
#[derive(Debug, Clone, PartialEq)]
pub struct MomentsPlot {
    /// Title.
    pub title: String,
    /// Subtitle.
    pub subtitle: Option<String>,
    /// Time-axis label.
    pub x_label: String,
    /// The time window (default: the extent of the data).
    pub x_range: Option<(f64, f64)>,
    /// Legend stem of the Monte Carlo series ("Monte Carlo (N = 2000)").
    pub mc_label: String,
    /// Legend stem of the reference ("difference equations").
    pub reference_label: String,
    /// One panel per coordinate.
    pub coordinates: Vec<MomentsCoordinate>,
    /// Weighted runs: the effective sample size and `N`.
    pub ess: Option<(Trace, f64)>,
    /// Weighted runs: the Monte Carlo `log Ẑ` and the reference `log Z`.
    pub log_z: Option<(Trace, Option<Trace>)>,
}

/// The fill opacities of the 5–95 % and the 25–75 % band. The inner band is drawn over
/// the outer one, so it shows at about `1 - (1 - 0.15)(1 - 0.30) ≈ 0.4`, against the
/// ± 2σ band's 0.22.
const QUANTILE_ALPHA: (f64, f64) = (0.15, 0.30);

/// Mean ± 2σ bands: the Monte Carlo band filled, its mean solid; the reference mean and
/// band dashed over it (clipped to the Monte Carlo range, so a diverging linearisation
/// does not flatten the picture). ESS/N and log Z panels for weighted runs.
///
/// A coordinate with [`Quantiles`] gets, instead of the Monte Carlo ± 2σ band, its
/// 5–95 % band (light) and 25–75 % band (darker, over it), both setting the y-range, and
/// its median dashed in the Monte Carlo colour beside the solid mean.
pub fn moments_figure(p: &MomentsPlot) -> Figure {
    let mut panels: Vec<Panel> = p
        .coordinates
        .iter()
        .map(|c| {
            let mut panel = Panel::new(c.label.clone());
            panel.legend = false;
            match &c.quantiles {
                None => panel.bands.push(Band {
                    label: Some(format!("{} ±2σ", p.mc_label)),
                    x: c.mc.t.clone(),
                    lo: c.mc.edge(-2.0),
                    hi: c.mc.edge(2.0),
                    color: MC_COLOR,
                    alpha: 0.22,
                    sets_range: true,
                }),
                Some(q) => {
                    let band = |what: &str, lo: &[Option<f64>], hi: &[Option<f64>], alpha| Band {
                        label: Some(format!("{} {what}", p.mc_label)),
                        x: q.t.clone(),
                        lo: lo.to_vec(),
                        hi: hi.to_vec(),
                        color: MC_COLOR,
                        alpha,
                        sets_range: true,
                    };
                    // The inner band over the outer one.
                    panel.bands.extend([
                        band("5–95 %", &q.q05, &q.q95, QUANTILE_ALPHA.0),
                        band("25–75 %", &q.q25, &q.q75, QUANTILE_ALPHA.1),
                    ]);
                }
            }
            panel.lines.push(
                Line::new(c.mc.t.clone(), c.mc.mean.clone(), MC_COLOR)
                    .width(2.0)
                    .label(format!("{} mean", p.mc_label)),
            );
            if let Some(q) = &c.quantiles {
                panel.lines.push(
                    Line::new(q.t.clone(), q.q50.clone(), MC_COLOR)
                        .width(1.5)
                        .dash(Dash::Dashed)
                        .label(format!("{} median", p.mc_label)),
                );
            }
            if let Some(r) = &c.reference {
                panel.lines.push(
                    Line::new(r.t.clone(), r.mean.clone(), REF_COLOR)
                        .width(2.0)
                        .dash(Dash::Dashed)
                        .label(format!("{} mean", p.reference_label)),
                );
                panel.lines.push(
                    Line::new(r.t.clone(), r.edge(-2.0), REF_COLOR)
                        .width(1.5)
                        .dash(Dash::Dotted)
                        .label(format!("{} ±2σ", p.reference_label))
                        .clipped(),
                );
                panel.lines.push(
                    Line::new(r.t.clone(), r.edge(2.0), REF_COLOR)
                        .width(1.5)
                        .dash(Dash::Dotted)
                        .clipped(),
                );
            }
            panel
        })
        .collect();
    if let Some((ess, n)) = &p.ess {
        let mut panel = Panel::new("ESS / N");
        let y = ess.y.iter().map(|v| v.map(|v| v / n.max(1.0))).collect();
        panel
            .lines
            .push(Line::new(ess.t.clone(), y, MC_COLOR).label("effective sample size / N"));
        panel.hlines.push(HLine {
            label: None,
            y: 0.0,
            color: Rgb(150, 150, 150),
            dash: Dash::Solid,
        });
        panel.hlines.push(HLine {
            label: None,
            y: 1.0,
            color: Rgb(150, 150, 150),
            dash: Dash::Solid,
        });
        panels.push(panel);
    }
    if let Some((mc, reference)) = &p.log_z {
        let mut panel = Panel::new("log Z");
        panel.lines.push(
            Line::new(mc.t.clone(), mc.y.clone(), MC_COLOR)
                .width(2.0)
                .label(format!("{} log Ẑ{}", p.mc_label, final_value(mc))),
        );
        if let Some(r) = reference {
            panel.lines.push(
                Line::new(r.t.clone(), r.y.clone(), REF_COLOR)
                    .width(2.0)
                    .dash(Dash::Dashed)
                    .label(format!("{} log Z{}", p.reference_label, final_value(r))),
            );
        }
        panels.push(panel);
    }
    Figure {
        title: p.title.clone(),
        subtitle: p.subtitle.clone(),
        x_label: p.x_label.clone(),
        x_range: p.x_range,
        key: true,
        panels,
    }
}

/// ", final: v" for the last value of a trace, if any.
fn final_value(tr: &Trace) -> String {
    tr.y.iter()
        .rev()
        .flatten()
        .next()
        .map_or_else(String::new, |v| format!(", final {v:.2}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::axes::{x_window, y_range};
    use crate::canvas::{Canvas, Format};
    use crate::render::encode;
    use std::path::Path;

    const N: usize = 200;

    fn t() -> Vec<f64> {
        (0..N).map(|k| k as f64 * 0.05).collect()
    }

    /// Quantiles around `sin t`, wider than the ± 2σ band (σ = 0.1), skewed upwards;
    /// `hole` makes the 95 % quantile undefined at one step.
    fn quantiles(hole: bool) -> Quantiles {
        let t = t();
        let at = |d: f64| t.iter().map(|t| Some(t.sin() + d)).collect::<Vec<_>>();
        let mut q95 = at(1.5);
        if hole {
            q95[N / 2] = None;
        }
        Quantiles {
            t: t.clone(),
            q05: at(-1.0),
            q25: at(-0.3),
            q50: at(0.05),
            q75: at(0.3),
            q95,
        }
    }

    /// Three coordinates: `x` with quantiles, `y` without, `z` with a hole in its 95 %
    /// quantile (none of them when `with_quantiles` is false).
    fn plot(with_quantiles: bool) -> MomentsPlot {
        let t = t();
        let coordinate = |label: &str, q: Option<Quantiles>| MomentsCoordinate {
            label: label.into(),
            mc: MeanSd {
                t: t.clone(),
                mean: t.iter().map(|t| Some(t.sin())).collect(),
                sd: vec![Some(0.1); N],
            },
            reference: None,
            quantiles: q.filter(|_| with_quantiles),
        };
        MomentsPlot {
            title: "moments".into(),
            subtitle: None,
            x_label: "t".into(),
            x_range: None,
            mc_label: "Monte Carlo".into(),
            reference_label: "difference equations".into(),
            coordinates: vec![
                coordinate("x", Some(quantiles(false))),
                coordinate("y", None),
                coordinate("z", Some(quantiles(true))),
            ],
            ess: None,
            log_z: None,
        }
    }

    fn svg(p: &MomentsPlot) -> String {
        let bytes = encode(
            &moments_figure(p),
            &Canvas::new(800, 900, Format::Svg),
            Path::new("test.svg"),
        )
        .unwrap();
        String::from_utf8(bytes).unwrap()
    }

    /// How often `label` is the whole text of an SVG `<text>` element (plotters writes
    /// the text on a line of its own).
    fn entries(svg: &str, label: &str) -> usize {
        svg.lines().filter(|l| *l == label).count()
    }

    #[test]
    fn quantiles_replace_the_two_sigma_band() {
        let fig = moments_figure(&plot(true));
        let labels = |i: usize| -> Vec<&str> {
            let p = &fig.panels[i];
            p.bands
                .iter()
                .filter_map(|b| b.label.as_deref())
                .chain(p.lines.iter().filter_map(|l| l.label.as_deref()))
                .collect()
        };
        let with = [
            "Monte Carlo 5–95 %",
            "Monte Carlo 25–75 %",
            "Monte Carlo mean",
            "Monte Carlo median",
        ];
        assert_eq!(labels(0), with);
        assert_eq!(labels(1), ["Monte Carlo ±2σ", "Monte Carlo mean"]);
        assert_eq!(labels(2), with);
        let b = &fig.panels[0].bands;
        assert!(b[0].alpha < b[1].alpha, "the inner band is the darker one");
        assert!(b.iter().all(|b| b.color == MC_COLOR && b.sets_range));
    }

    #[test]
    fn the_svg_has_the_quantile_bands_and_their_key() {
        let without = svg(&plot(false));
        let with = svg(&plot(true));
        // One ±2σ polygon per coordinate without quantiles; with them `x` has two
        // bands, `y` keeps its ±2σ band and `z`'s outer band is broken in two by the
        // undefined 95 % quantile.
        assert_eq!(without.matches("<polygon").count(), 3);
        assert_eq!(with.matches("<polygon").count(), 2 + 1 + 3);
        // The key under the title merges the entries of the three panels.
        for label in ["5–95 %", "25–75 %", "median"] {
            let label = format!("Monte Carlo {label}");
            assert_eq!(entries(&with, &label), 1, "{label}");
            assert_eq!(entries(&without, &label), 0, "{label}");
        }
        assert_eq!(entries(&with, "Monte Carlo ±2σ"), 1);
        assert_eq!(entries(&with, "Monte Carlo mean"), 1);
        assert_eq!(entries(&without, "Monte Carlo ±2σ"), 1);
        assert!(!with.contains("off scale"));
    }

    #[test]
    fn the_y_range_covers_the_five_and_ninety_five_percent_quantiles() {
        let fig = moments_figure(&plot(true));
        let xw = x_window(&fig).unwrap();
        let q = quantiles(false);
        let lo = q.q05.iter().flatten().fold(f64::INFINITY, |a, &b| a.min(b));
        let hi = q
            .q95
            .iter()
            .flatten()
            .fold(f64::NEG_INFINITY, |a, &b| a.max(b));
        for i in [0, 2] {
            let (y0, y1) = y_range(&fig.panels[i], xw).unwrap();
            assert!(y0 <= lo && y1 >= hi, "panel {i}: {y0}..{y1} vs {lo}..{hi}");
        }
        // The ±2σ band alone would not reach them.
        let (y0, y1) = y_range(&fig.panels[1], xw).unwrap();
        assert!(y0 > lo && y1 < hi, "{y0}..{y1}");
    }
}
