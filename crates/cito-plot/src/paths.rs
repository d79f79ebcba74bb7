//! The figure of sample paths ([`paths_figure`]): one panel per coordinate, one colour
//! per path, the difference-equation mean dashed on top.

use crate::figure::{Dash, Figure, INK, Line, PALETTE, Panel};
use crate::series::Trace;

/// One coordinate of a paths figure: the kept paths and, optionally, the
/// difference-equation mean.
#[derive(Debug, Clone, PartialEq)]
pub struct PathsCoordinate {
    /// The y-axis label (the coordinate's name).
    pub label: String,
    /// One trace per path, in path order.
    pub paths: Vec<Trace>,
    /// The difference-equation mean, drawn dashed over the paths.
    pub reference: Option<Trace>,
}

/// The input of [`paths_figure`].
#[derive(Debug, Clone, PartialEq)]
pub struct PathsPlot {
    /// Title.
    pub title: String,
    /// Subtitle.
    pub subtitle: Option<String>,
    /// Time-axis label.
    pub x_label: String,
    /// The time window (default: the extent of the data).
    pub x_range: Option<(f64, f64)>,
    /// Legend entry of the paths ("20 closed-loop sample paths").
    pub paths_label: String,
    /// Legend entry of the reference mean.
    pub reference_label: String,
    /// One panel per coordinate.
    pub coordinates: Vec<PathsCoordinate>,
}

/// Sample paths, one panel per coordinate, one palette colour per path (the same
/// colour for a path in every panel), the reference mean dashed black on top.
pub fn paths_figure(p: &PathsPlot) -> Figure {
    let panels = p
        .coordinates
        .iter()
        .map(|c| {
            let mut panel = Panel::new(c.label.clone());
            panel.legend = false;
            for (i, tr) in c.paths.iter().enumerate() {
                let mut line = Line::new(tr.t.clone(), tr.y.clone(), PALETTE[i % PALETTE.len()])
                    .width(1.0)
                    .alpha(0.85)
                    .envelope();
                if i == 0 {
                    line = line.label(p.paths_label.clone());
                }
                panel.lines.push(line);
            }
            if let Some(r) = &c.reference {
                panel.lines.push(
                    Line::new(r.t.clone(), r.y.clone(), INK)
                        .width(2.0)
                        .dash(Dash::Dashed)
                        .label(p.reference_label.clone())
                        .clipped(),
                );
            }
            panel
        })
        .collect();
    Figure {
        title: p.title.clone(),
        subtitle: p.subtitle.clone(),
        x_label: p.x_label.clone(),
        x_range: p.x_range,
        key: true,
        panels,
    }
}
