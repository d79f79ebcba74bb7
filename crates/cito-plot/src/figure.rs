//! The figure model: a [`Figure`] of stacked [`Panel`]s sharing the time axis, each
//! holding [`Band`]s, [`Line`]s, horizontal [`HLine`]s and [`Markers`], and the colours
//! they are drawn in. Nothing here draws; see [`render()`](crate::render()).

/// An opaque colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rgb(pub u8, pub u8, pub u8);

/// A ten-colour qualitative palette (Tableau 10), for paths and statistics.
pub const PALETTE: [Rgb; 10] = [
    Rgb(31, 119, 180),
    Rgb(255, 127, 14),
    Rgb(44, 160, 44),
    Rgb(214, 39, 40),
    Rgb(148, 103, 189),
    Rgb(140, 86, 75),
    Rgb(227, 119, 194),
    Rgb(127, 127, 127),
    Rgb(188, 189, 34),
    Rgb(23, 190, 207),
];

/// Monte Carlo colour (blue).
pub const MC_COLOR: Rgb = Rgb(31, 119, 180);
/// Difference-equation (reference) colour (vermilion).
pub const REF_COLOR: Rgb = Rgb(200, 40, 20);
/// Black.
pub const INK: Rgb = Rgb(0, 0, 0);

/// How a line is stroked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dash {
    /// Solid.
    Solid,
    /// Long dashes.
    Dashed,
    /// Short dots.
    Dotted,
}

/// A polyline `y(x)`; `None` values break it.
#[derive(Debug, Clone, PartialEq)]
pub struct Line {
    /// Legend entry (none: not in the legend).
    pub label: Option<String>,
    /// Abscissae (time), ascending.
    pub x: Vec<f64>,
    /// Ordinates, `None` where missing.
    pub y: Vec<Option<f64>>,
    /// Colour.
    pub color: Rgb,
    /// Opacity in `(0, 1]`.
    pub alpha: f64,
    /// Stroke width in pixels at 1000 px wide (scaled with the canvas).
    pub width: f64,
    /// Stroke pattern.
    pub dash: Dash,
    /// Whether the line's values set the y-range (otherwise it is clipped to it).
    pub sets_range: bool,
    /// Whether to thin by min/max decimation (`true`) or by stride (`false`).
    pub envelope: bool,
}

impl Line {
    /// A solid line of width 1.5 that sets the range.
    pub fn new(x: Vec<f64>, y: Vec<Option<f64>>, color: Rgb) -> Self {
        Line {
            label: None,
            x,
            y,
            color,
            alpha: 1.0,
            width: 1.5,
            dash: Dash::Solid,
            sets_range: true,
            envelope: false,
        }
    }

    /// With a legend entry.
    pub fn label(mut self, label: impl Into<String>) -> Self {
        self.label = Some(label.into());
        self
    }

    /// With a stroke width.
    pub fn width(mut self, width: f64) -> Self {
        self.width = width;
        self
    }

    /// With a stroke pattern.
    pub fn dash(mut self, dash: Dash) -> Self {
        self.dash = dash;
        self
    }

    /// With an opacity.
    pub fn alpha(mut self, alpha: f64) -> Self {
        self.alpha = alpha;
        self
    }

    /// Clipped to the range the other series set.
    pub fn clipped(mut self) -> Self {
        self.sets_range = false;
        self
    }

    /// Thinned by min/max decimation (for noisy sample paths).
    pub fn envelope(mut self) -> Self {
        self.envelope = true;
        self
    }
}

/// A filled band between `lo(x)` and `hi(x)`; a `None` in either breaks it.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    /// Legend entry.
    pub label: Option<String>,
    /// Abscissae, ascending.
    pub x: Vec<f64>,
    /// Lower edge.
    pub lo: Vec<Option<f64>>,
    /// Upper edge.
    pub hi: Vec<Option<f64>>,
    /// Fill colour.
    pub color: Rgb,
    /// Fill opacity.
    pub alpha: f64,
    /// Whether the band sets the y-range.
    pub sets_range: bool,
}

/// A horizontal line across the panel (a significance level, say).
#[derive(Debug, Clone, PartialEq)]
pub struct HLine {
    /// Legend entry.
    pub label: Option<String>,
    /// Its ordinate (in data units, also on a log panel).
    pub y: f64,
    /// Colour.
    pub color: Rgb,
    /// Stroke pattern.
    pub dash: Dash,
}

/// Filled circles at points.
#[derive(Debug, Clone, PartialEq)]
pub struct Markers {
    /// Legend entry.
    pub label: Option<String>,
    /// The points.
    pub points: Vec<(f64, f64)>,
    /// Colour.
    pub color: Rgb,
}

/// The y axis of a panel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum YScale {
    /// Linear.
    Linear,
    /// Base-10 logarithmic (values ≤ 0 are drawn at [`LOG_FLOOR`]).
    Log10,
}

/// The smallest value a log panel shows.
pub const LOG_FLOOR: f64 = 1e-16;

/// One panel of a figure: a time axis shared with the others and its own y axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    /// The y-axis label.
    pub y_label: String,
    /// Bands, drawn first.
    pub bands: Vec<Band>,
    /// Lines, drawn over the bands in order.
    pub lines: Vec<Line>,
    /// Horizontal lines.
    pub hlines: Vec<HLine>,
    /// Markers, drawn last.
    pub markers: Vec<Markers>,
    /// The y scale.
    pub y_scale: YScale,
    /// Whether the panel draws a legend of its labelled series.
    pub legend: bool,
    /// A ceiling of the y-range (a p-value's 1): room for the legend is then made at
    /// the bottom instead of the top.
    pub y_top: Option<f64>,
    /// A caption written in the top-left corner of the plotting area.
    pub caption: Option<String>,
}

impl Panel {
    /// An empty linear panel.
    pub fn new(y_label: impl Into<String>) -> Self {
        Panel {
            y_label: y_label.into(),
            bands: Vec::new(),
            lines: Vec::new(),
            hlines: Vec::new(),
            markers: Vec::new(),
            y_scale: YScale::Linear,
            legend: true,
            y_top: None,
            caption: None,
        }
    }
}

/// A figure: a title, an optional subtitle, panels stacked vertically over a shared
/// time axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// The title.
    pub title: String,
    /// A second, smaller title line.
    pub subtitle: Option<String>,
    /// The time axis label (bottom panel).
    pub x_label: String,
    /// The time window drawn (default: the extent of the data); data outside it is
    /// left out, also from the y-ranges.
    pub x_range: Option<(f64, f64)>,
    /// Draw the labelled series of the panels without a legend of their own as one
    /// key under the title (entries merged by label across panels), instead of a
    /// legend inside each panel.
    pub key: bool,
    /// The panels, top to bottom.
    pub panels: Vec<Panel>,
}
