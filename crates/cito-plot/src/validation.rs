//! The figure of a validation report ([`validation_figure`]): the test statistics and
//! the adjusted p-values over time on a log scale, the level α and the rejections.

use crate::figure::{Dash, Figure, HLine, Line, Markers, PALETTE, Panel, REF_COLOR, YScale};

/// One statistic of a validation report.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidationSeries {
    /// The case (of a suite) the statistic belongs to.
    pub case: Option<String>,
    /// The statistic's name.
    pub name: String,
    /// Times.
    pub t: Vec<f64>,
    /// The test statistic.
    pub stat: Vec<Option<f64>>,
    /// Raw p-values.
    pub p: Vec<Option<f64>>,
    /// Adjusted p-values.
    pub p_adj: Vec<Option<f64>>,
}

/// The input of [`validation_figure`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidationPlot {
    /// Title.
    pub title: String,
    /// Subtitle.
    pub subtitle: Option<String>,
    /// Time-axis label.
    pub x_label: String,
    /// The time window (default: the extent of the data).
    pub x_range: Option<(f64, f64)>,
    /// The family-wise level α.
    pub alpha: f64,
    /// The statistics.
    pub series: Vec<ValidationSeries>,
}

/// Two panels: the test statistics over time, and the adjusted p-values (solid; raw
/// p-values dotted) on a log scale with the α line dashed and the rejections marked.
/// A report of several cases (a suite) gets one p-value panel per case instead.
pub fn validation_figure(p: &ValidationPlot) -> Figure {
    // One colour per statistic, the same in every case.
    let mut colours: Vec<&str> = Vec::new();
    for s in &p.series {
        if !colours.contains(&s.name.as_str()) {
            colours.push(&s.name);
        }
    }
    let colour = |name: &str| {
        let i = colours.iter().position(|c| *c == name).unwrap_or(0);
        PALETTE[i % PALETTE.len()]
    };
    let mut cases: Vec<Option<&str>> = Vec::new();
    for s in &p.series {
        if !cases.contains(&s.case.as_deref()) {
            cases.push(s.case.as_deref());
        }
    }
    let p_panel = |series: &[&ValidationSeries], caption: Option<&str>| {
        let mut pv = Panel::new("p-value");
        pv.y_scale = YScale::Log10;
        pv.y_top = Some(1.0);
        pv.caption = caption.map(str::to_string);
        let mut rejected = Vec::new();
        for s in series {
            let c = colour(&s.name);
            if s.p.iter().any(Option::is_some) {
                pv.lines.push(
                    Line::new(s.t.clone(), s.p.clone(), c)
                        .width(1.0)
                        .alpha(0.6)
                        .dash(Dash::Dotted),
                );
            }
            if s.p_adj.iter().any(Option::is_some) {
                pv.lines.push(
                    Line::new(s.t.clone(), s.p_adj.clone(), c)
                        .width(1.5)
                        .label(format!("{} (adjusted)", s.name)),
                );
            }
            for (t, v) in s.t.iter().zip(&s.p_adj) {
                if let Some(v) = v
                    && *v <= p.alpha
                {
                    rejected.push((*t, *v));
                }
            }
        }
        pv.hlines.push(HLine {
            label: Some(format!("α = {}", p.alpha)),
            y: p.alpha,
            color: REF_COLOR,
            dash: Dash::Dashed,
        });
        if !rejected.is_empty() {
            pv.markers.push(Markers {
                label: Some(format!("rejected ({})", rejected.len())),
                points: rejected,
                color: REF_COLOR,
            });
        }
        pv
    };
    let panels = if cases.len() <= 1 {
        let mut stats = Panel::new("test statistic");
        for s in &p.series {
            stats.lines.push(
                Line::new(s.t.clone(), s.stat.clone(), colour(&s.name)).label(s.name.clone()),
            );
        }
        let all: Vec<&ValidationSeries> = p.series.iter().collect();
        vec![stats, p_panel(&all, None)]
    } else {
        // A suite: the adjusted p-values of each case in a panel of its own.
        cases
            .iter()
            .map(|case| {
                let series: Vec<&ValidationSeries> = p
                    .series
                    .iter()
                    .filter(|s| s.case.as_deref() == *case)
                    .collect();
                p_panel(&series, *case)
            })
            .collect()
    };
    Figure {
        title: p.title.clone(),
        subtitle: p.subtitle.clone(),
        x_label: p.x_label.clone(),
        x_range: p.x_range,
        key: false,
        panels,
    }
}
