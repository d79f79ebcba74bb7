//! # cito-plot
//!
//! Figures of cito's results — sample paths, Monte Carlo moment bands over the
//! difference equations, validation reports — as PNG or SVG, with no I/O of tables:
//! the command line reads the Parquet files and hands this crate plain vectors.
//!
//! Two layers:
//!
//! * a small, generic description of a figure ([`Figure`] of stacked [`Panel`]s sharing
//!   the time axis, each with [`Band`]s, [`Line`]s, horizontal [`HLine`]s and
//!   [`Markers`]) and [`render`], which draws it with plotters;
//! * three builders for cito's figures: [`paths_figure`], [`moments_figure`] and
//!   [`validation_figure`].
//!
//! Rendering needs no system font or library: the DejaVu Sans font is compiled in and
//! registered with plotters' `ab_glyph` text renderer on first use. Lines longer than
//! `max_points` are thinned by min/max decimation (each bucket of the time axis keeps
//! its lowest and highest value, so the envelope of a noisy path survives); bands are
//! thinned by stride. Everything that does not set the y-range (a reference band that
//! wanders far off, say) is clipped to the plotting area and its legend entry says
//! "partly off scale". The legend goes to the corner of each panel with the least
//! data; when every corner is occupied the y-range grows upwards to make room.
//!
//! Output files are written atomically with cito-io's writer: the figure is drawn into
//! memory, written to a temporary file in the same directory, and renamed over the
//! target when complete.
//!
//! ## Modules
//!
//! * `figure` — the figure model ([`Figure`], [`Panel`], the series, the colours);
//! * `canvas`, `error` — output settings ([`Canvas`], [`Format`]) and [`PlotError`];
//! * `series` — [`Trace`], and the finite runs, thinning and clipping of a series;
//! * `axes` — the time window, the y-ranges, tick labels;
//! * `legend` — panel legends, the shared key, the choice of a legend's corner;
//! * `render` — layout and drawing, the PNG and SVG backends, [`render`];
//! * `paths`, `moments`, `validation` — the builders of cito's three figures.
#![warn(missing_docs)]

mod axes;
mod canvas;
mod error;
mod figure;
mod legend;
mod moments;
mod paths;
mod render;
mod series;
mod validation;

pub use canvas::{Canvas, DEFAULT_MAX_POINTS, Format, MAX_SIZE, MIN_SIZE};
pub use error::PlotError;
pub use figure::{
    Band, Dash, Figure, HLine, INK, LOG_FLOOR, Line, MC_COLOR, Markers, PALETTE, Panel, REF_COLOR,
    Rgb, YScale,
};
pub use moments::{MeanSd, MomentsCoordinate, MomentsPlot, Quantiles, moments_figure};
pub use paths::{PathsCoordinate, PathsPlot, paths_figure};
pub use render::{register_fonts, render};
pub use series::{Trace, clip_y, segments, thin_envelope, thin_stride};
pub use validation::{ValidationPlot, ValidationSeries, validation_figure};
