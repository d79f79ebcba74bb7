//! Drawing: the bundled font, the layout of a figure (title, key, stacked panels) and
//! of each panel (mesh, bands, lines, markers, caption, legend), and [`render`], which
//! draws into memory with plotters' bitmap or SVG backend and writes the file
//! atomically with cito-io's writer.

use crate::axes::{superscript, tick_label, transform, x_window, y_range};
use crate::canvas::{Canvas, Format, MAX_SIZE, MIN_SIZE};
use crate::error::PlotError;
use crate::figure::{Dash, Figure, Panel, Rgb, YScale};
use crate::legend::{CORNERS, Corner, KeyItem, corner_counts, draw_key, key_rows};
use crate::series::prepare;
use cito_io::IoError;
use image::codecs::png::PngEncoder;
use image::{ColorType, ImageEncoder};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::io::Write;
use std::path::Path;
use std::sync::Once;

static FONT: Once = Once::new();

/// Registers the bundled DejaVu Sans as plotters' "sans-serif" (idempotent).
pub fn register_fonts() {
    FONT.call_once(|| {
        // The bytes are DejaVu's own TrueType files; registering cannot fail on them.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
        let _ = plotters::style::register_font("sans-serif", FontStyle::Bold, dejavu::sans::bold());
    });
}

/// A stroke of `width` pixels.
pub(crate) fn style(color: Rgb, alpha: f64, width: u32) -> ShapeStyle {
    ShapeStyle {
        color: RGBColor(color.0, color.1, color.2).mix(alpha.clamp(0.0, 1.0)),
        filled: false,
        stroke_width: width.max(1),
    }
}

/// A fill.
pub(crate) fn fill(color: Rgb, alpha: f64) -> ShapeStyle {
    ShapeStyle {
        color: RGBColor(color.0, color.1, color.2).mix(alpha.clamp(0.0, 1.0)),
        filled: true,
        stroke_width: 0,
    }
}

/// Layout constants derived from the canvas.
pub(crate) struct Metrics {
    /// The scale of the canvas against 1000 × 650.
    pub(crate) s: f64,
    tick: u32,
    desc: u32,
    /// The legend font size.
    pub(crate) legend: u32,
    title: u32,
    subtitle: u32,
}

impl Metrics {
    fn new(width: u32, height: u32) -> Self {
        let s = (f64::from(width) / 1000.0)
            .min(f64::from(height) / 650.0)
            .clamp(0.4, 6.0);
        let px = |v: f64| (v * s).round().max(8.0) as u32;
        Metrics {
            s,
            tick: px(15.0),
            desc: px(17.0),
            legend: px(14.0),
            title: px(21.0),
            subtitle: px(15.0),
        }
    }
    /// `v` pixels at 1000 px wide, scaled, at least 1.
    pub(crate) fn px(&self, v: f64) -> u32 {
        (v * self.s).round().max(1.0) as u32
    }
}

/// Attaches a legend stroke (solid, dashed or dotted) of `len` pixels to a series.
macro_rules! legend_stroke {
    ($anno:expr, $dash:expr, $len:expr, $st:expr) => {{
        let (len, st) = ($len, $st);
        match $dash {
            Dash::Solid => {
                $anno.legend(move |(x, y)| PathElement::new(vec![(x, y), (x + len, y)], st));
            }
            Dash::Dashed => {
                $anno.legend(move |(x, y)| {
                    EmptyElement::at((x, y))
                        + PathElement::new(vec![(0, 0), (len * 2 / 5, 0)], st)
                        + PathElement::new(vec![(len * 3 / 5, 0), (len, 0)], st)
                });
            }
            Dash::Dotted => {
                let d = (len / 4).max(3);
                $anno.legend(move |(x, y)| {
                    let dot = |k: i32| PathElement::new(vec![(k * d, 0), (k * d + d / 2, 0)], st);
                    EmptyElement::at((x, y)) + dot(0) + dot(1) + dot(2) + dot(3)
                });
            }
        }
    }};
}

fn draw_title<DB: DrawingBackend>(
    top: &DrawingArea<DB, Shift>,
    fig: &Figure,
    m: &Metrics,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let cx = (top.dim_in_pixel().0 / 2) as i32;
    let title_style = TextStyle::from(("sans-serif", m.title, FontStyle::Bold).into_font())
        .pos(Pos::new(HPos::Center, VPos::Top));
    top.draw(&Text::new(
        fig.title.clone(),
        (cx, m.px(10.0) as i32),
        title_style,
    ))?;
    if let Some(sub) = &fig.subtitle {
        let sub_style = TextStyle::from(("sans-serif", m.subtitle).into_font())
            .color(&RGBColor(60, 60, 60))
            .pos(Pos::new(HPos::Center, VPos::Top));
        top.draw(&Text::new(
            sub.clone(),
            (cx, (m.px(16.0) + m.title) as i32),
            sub_style,
        ))?;
    }
    Ok(())
}

fn draw_figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    fig: &Figure,
    max_points: usize,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let (width, height) = root.dim_in_pixel();
    let m = Metrics::new(width, height);
    root.fill(&WHITE).map_err(err)?;

    let title_h =
        m.px(22.0) + m.title + fig.subtitle.as_ref().map_or(0, |_| m.subtitle + m.px(6.0));
    let (top, rest) = root.split_vertically(title_h);
    draw_title(&top, fig, &m).map_err(err)?;
    let xw = x_window(fig).ok_or("no data to draw")?;

    // The key: entries of the panels without a legend, merged by label.
    let mut key: Vec<KeyItem> = Vec::new();
    if fig.key {
        for panel in fig.panels.iter().filter(|p| !p.legend) {
            let Some(yr) = y_range(panel, xw) else {
                continue;
            };
            for item in prepare(panel, xw, yr, max_points).key_items(panel) {
                match key.iter_mut().find(|k| k.label == item.label) {
                    Some(k) => k.off |= item.off,
                    None => key.push(item),
                }
            }
        }
    }
    let rows = key_rows(&rest, &key, &m).map_err(err)?;
    let key_h = if rows.is_empty() {
        0
    } else {
        rows.len() as u32 * (m.legend * 8 / 5) + m.px(6.0)
    };
    let (key_area, body) = rest.split_vertically(key_h);
    if !rows.is_empty() {
        draw_key(&key_area, &rows, &m).map_err(err)?;
    }

    let n = fig.panels.len();
    let bottom_area = m.tick + m.desc + m.px(22.0);
    let inner_area = m.px(10.0);
    let body_h = body.dim_in_pixel().1;
    // The bottom panel gets the room of its axis labels on top of an even share.
    let share = body_h.saturating_sub(bottom_area - inner_area) / n as u32;
    let mut areas = Vec::with_capacity(n);
    let mut rest = body;
    for _ in 1..n {
        let (a, b) = rest.split_vertically(share);
        areas.push(a);
        rest = b;
    }
    areas.push(rest);

    for (i, (area, panel)) in areas.iter().zip(&fig.panels).enumerate() {
        let last = i + 1 == n;
        draw_panel(area, panel, fig, &m, xw, last, max_points).map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    fig: &Figure,
    m: &Metrics,
    (x_lo, x_hi): (f64, f64),
    last: bool,
    max_points: usize,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
where
    DB::ErrorType: 'static,
{
    let x_area = if last {
        m.tick + m.desc + m.px(22.0)
    } else {
        m.px(10.0)
    };
    let y_area = m.px(78.0);
    let Some((mut y0, mut y1)) = y_range(panel, (x_lo, x_hi)) else {
        // Nothing inside the window: an empty frame with its label.
        let mut chart = ChartBuilder::on(area)
            .margin_left(m.px(12.0))
            .margin_right(m.px(24.0))
            .margin_top(m.px(8.0))
            .x_label_area_size(x_area)
            .y_label_area_size(y_area)
            .build_cartesian_2d(x_lo..x_hi, 0.0..1.0)?;
        chart
            .configure_mesh()
            .y_desc(format!("{} (no data)", panel.y_label))
            .label_style(("sans-serif", m.tick))
            .axis_desc_style(("sans-serif", m.desc))
            .draw()?;
        return Ok(());
    };
    let (aw, ah) = area.dim_in_pixel();
    let plot_w = f64::from(aw.saturating_sub(y_area + m.px(36.0)).max(50));
    let plot_h = f64::from(ah.saturating_sub(x_area + m.px(8.0)).max(30));
    let mut prep = prepare(panel, (x_lo, x_hi), (y0, y1), max_points);

    // The legend goes to the emptiest corner; when all are occupied and the box is not
    // too tall, the top grows to make room for it.
    let labels = if panel.legend {
        prep.labels(panel)
    } else {
        Vec::new()
    };
    let mut corner = Corner::UpperRight;
    if !labels.is_empty() {
        let longest = labels.iter().map(|l| l.chars().count()).max().unwrap_or(0) as f64;
        let lw = (longest * 0.58 * f64::from(m.legend) + f64::from(m.px(60.0))) / plot_w;
        let lh = (labels.len() as f64 * f64::from(m.legend) * 1.5 + f64::from(m.px(20.0))) / plot_h;
        let mut counts = corner_counts(&prep, (x_lo, x_hi), (y0, y1), (lw.min(1.0), lh.min(1.0)));
        if panel.caption.is_some() {
            // The caption holds the upper-left corner.
            counts[1] = usize::MAX;
        }
        let best = (0..4).min_by_key(|&i| (counts[i], i)).unwrap_or(0);
        corner = CORNERS[best];
        if counts[best] > 0 && lh < 0.5 {
            let grow = (y1 - y0) * lh / (1.0 - lh);
            let log = panel.y_scale == YScale::Log10;
            let capped = panel
                .y_top
                .is_some_and(|top| y1 + grow > transform(panel.y_scale, top) + 1e-12);
            if capped {
                y0 -= grow;
                if log {
                    y0 = y0.floor();
                }
                corner = if counts[3] < counts[2] {
                    Corner::LowerLeft
                } else {
                    Corner::LowerRight
                };
            } else {
                y1 += grow;
                if log {
                    y1 = y1.ceil();
                }
                corner = if counts[1] < counts[0] {
                    Corner::UpperLeft
                } else {
                    Corner::UpperRight
                };
            }
            prep = prepare(panel, (x_lo, x_hi), (y0, y1), max_points);
        }
    }

    let mut chart = ChartBuilder::on(area)
        .margin_left(m.px(12.0))
        .margin_right(m.px(24.0))
        .margin_top(m.px(8.0))
        .margin_bottom(m.px(0.0))
        .x_label_area_size(x_area)
        .y_label_area_size(y_area)
        .build_cartesian_2d(x_lo..x_hi, y0..y1)?;
    let x_span = x_hi - x_lo;
    let y_span = y1 - y0;
    let x_fmt = move |v: &f64| tick_label(*v, x_span);
    let log = panel.y_scale == YScale::Log10;
    let y_fmt = move |v: &f64| {
        if !log {
            return tick_label(*v, y_span);
        }
        if (v - v.round()).abs() > 1e-6 {
            return String::new();
        }
        match v.round() as i64 {
            0 => "1".to_string(),
            e => format!("10{}", superscript(e)),
        }
    };
    let y_labels = if log {
        ((y_span).round() as usize + 1).clamp(2, 12)
    } else {
        7
    };
    let mut mesh = chart.configure_mesh();
    mesh.x_labels(if last { 9 } else { 0 })
        .y_labels(y_labels)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .max_light_lines(0)
        .label_style(("sans-serif", m.tick))
        .axis_desc_style(("sans-serif", m.desc))
        .bold_line_style(RGBColor(225, 225, 225))
        .axis_style(RGBColor(90, 90, 90))
        .y_desc(panel.y_label.clone());
    if last {
        mesh.x_desc(fig.x_label.clone());
    }
    mesh.draw()?;

    let lw = |w: f64| (w * m.s).round().max(1.0) as u32;
    let legend_x = m.px(26.0) as i32;
    let legend_half = (m.legend / 2) as i32;

    for b in &prep.bands {
        let polys = b.segs.iter().filter(|s| s.len() >= 2).map(|s| {
            let mut pts: Vec<(f64, f64)> = s.iter().map(|p| (p.0, p.2)).collect();
            pts.extend(s.iter().rev().map(|p| (p.0, p.1)));
            Polygon::new(pts, fill(b.color, b.alpha))
        });
        let anno = chart.draw_series(polys)?;
        if let Some(l) = &b.label
            && panel.legend
        {
            let (c, a) = (b.color, b.alpha);
            anno.label(l.clone()).legend(move |(x, y)| {
                Rectangle::new(
                    [
                        (x, y - legend_half + 1),
                        (x + legend_x, y + legend_half - 1),
                    ],
                    fill(c, (a * 1.6).min(1.0)),
                )
            });
        }
    }

    for l in &prep.lines {
        let st = style(l.color, l.alpha, lw(l.width));
        let anno = match l.dash {
            Dash::Solid => {
                chart.draw_series(l.segs.iter().map(|s| PathElement::new(s.clone(), st)))?
            }
            Dash::Dashed | Dash::Dotted => {
                let (on, gap) = if l.dash == Dash::Dashed {
                    (lw(7.0) as i32, lw(4.0) as i32)
                } else {
                    (lw(2.0) as i32, lw(3.0) as i32)
                };
                chart.draw_series(
                    l.segs
                        .iter()
                        .flat_map(|s| DashedLineSeries::new(s.clone(), on, gap, st)),
                )?
            }
        };
        if let Some(text) = &l.label
            && panel.legend
        {
            let lst = style(l.color, l.alpha.max(0.8), lw(l.width).max(2));
            anno.label(text.clone());
            legend_stroke!(anno, l.dash, legend_x, lst);
        }
    }

    for h in &panel.hlines {
        let y = transform(panel.y_scale, h.y);
        let st = style(h.color, 1.0, lw(1.5));
        let pts = vec![(x_lo, y), (x_hi, y)];
        let anno = match h.dash {
            Dash::Solid => chart.draw_series(std::iter::once(PathElement::new(pts, st)))?,
            _ => chart.draw_series(DashedLineSeries::new(
                pts,
                lw(7.0) as i32,
                lw(4.0) as i32,
                st,
            ))?,
        };
        if let Some(l) = &h.label
            && panel.legend
        {
            anno.label(l.clone());
            legend_stroke!(anno, h.dash, legend_x, st);
        }
    }

    let r = lw(3.5) as i32;
    for (label, pts, c) in &prep.markers {
        let c = *c;
        let anno = chart.draw_series(pts.iter().map(|p| Circle::new(*p, r, fill(c, 0.9))))?;
        if let Some(l) = label
            && panel.legend
        {
            anno.label(l.clone())
                .legend(move |(x, y)| Circle::new((x + legend_x / 2, y), r, fill(c, 0.9)));
        }
    }

    if let Some(caption) = &panel.caption {
        let pa = chart.plotting_area().strip_coord_spec();
        let font = TextStyle::from(("sans-serif", m.legend, FontStyle::Bold).into_font())
            .pos(Pos::new(HPos::Left, VPos::Top));
        let (tw, th) = pa.estimate_text_size(caption, &font)?;
        let pad = m.px(5.0) as i32;
        pa.draw(&Rectangle::new(
            [(pad, pad), (3 * pad + tw as i32, 3 * pad + th as i32)],
            fill(Rgb(255, 255, 255), 0.9),
        ))?;
        pa.draw(&Text::new(caption.clone(), (2 * pad, 2 * pad), font))?;
    }

    if !labels.is_empty() {
        let pos = match corner {
            Corner::UpperRight => SeriesLabelPosition::UpperRight,
            Corner::UpperLeft => SeriesLabelPosition::UpperLeft,
            Corner::LowerRight => SeriesLabelPosition::LowerRight,
            Corner::LowerLeft => SeriesLabelPosition::LowerLeft,
        };
        chart
            .configure_series_labels()
            .position(pos)
            .margin(m.px(8.0))
            .legend_area_size(m.px(34.0))
            .label_font(("sans-serif", m.legend))
            .border_style(RGBColor(150, 150, 150))
            .background_style(WHITE.mix(0.92))
            .draw()?;
    }
    Ok(())
}

/// Renders `fig` to `out` (written atomically) in the canvas' size and format.
pub fn render(fig: &Figure, canvas: &Canvas, out: &Path) -> Result<(), PlotError> {
    let bytes = encode(fig, canvas, out)?;
    cito_io::write_atomically(out, |mut file| {
        file.write_all(&bytes).map_err(|source| IoError::Io {
            path: out.to_path_buf(),
            source,
        })?;
        Ok(file)
    })
    .map_err(|e| {
        // The atomic writer only fails with I/O errors; the message names the output
        // file, as before, whichever of its directory, temporary or target failed.
        let source = match e {
            IoError::Io { source, .. } => source,
            other => std::io::Error::other(other.to_string()),
        };
        PlotError::Io {
            path: out.to_path_buf(),
            source,
        }
    })
}

/// The bytes of `fig` as a PNG or SVG file of the canvas' size; `out` only names the
/// file in errors.
///
/// PNGs are drawn into an RGB buffer and encoded with `image`'s PNG encoder in its
/// default settings, which is what plotters' bitmap backend does when it saves to a
/// path: the bytes are the same as those of a figure drawn straight to a file.
pub(crate) fn encode(fig: &Figure, canvas: &Canvas, out: &Path) -> Result<Vec<u8>, PlotError> {
    let (w, h) = (canvas.width, canvas.height);
    if !(MIN_SIZE..=MAX_SIZE).contains(&w) || !(MIN_SIZE..=MAX_SIZE).contains(&h) {
        return Err(PlotError::Size {
            width: w,
            height: h,
        });
    }
    if fig.panels.is_empty() {
        return Err(PlotError::Empty("the figure has no panels".into()));
    }
    register_fonts();
    let draw = |message: String| PlotError::Draw {
        path: out.to_path_buf(),
        message,
    };
    match canvas.format {
        Format::Png => {
            let mut rgb = vec![0u8; w as usize * h as usize * 3];
            {
                let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
                draw_figure(&root, fig, canvas.max_points).map_err(draw)?;
            }
            let mut png = Vec::new();
            PngEncoder::new(&mut png)
                .write_image(&rgb, w, h, ColorType::Rgb8)
                .map_err(|e| draw(e.to_string()))?;
            Ok(png)
        }
        Format::Svg => {
            let mut text = String::new();
            {
                let root = SVGBackend::with_string(&mut text, (w, h)).into_drawing_area();
                draw_figure(&root, fig, canvas.max_points).map_err(draw)?;
            }
            Ok(text.into_bytes())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_out_of_range_are_refused() {
        let fig = Figure {
            title: "t".into(),
            subtitle: None,
            x_label: "t".into(),
            x_range: None,
            key: false,
            panels: vec![Panel::new("y")],
        };
        let dir = std::env::temp_dir().join("cito-plot-size-test");
        let err = render(&fig, &Canvas::new(10, 500, Format::Png), &dir.join("a.png"));
        assert!(matches!(err, Err(PlotError::Size { .. })));
    }
}
