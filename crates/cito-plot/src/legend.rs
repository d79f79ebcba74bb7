//! Legends: the entries of a panel ([`KeyItem`]s), the corner of a panel its legend
//! covers least ([`corner_counts`]), and the key under the title that merges the entries
//! of the panels without a legend of their own ([`key_rows`], [`draw_key`]).

use crate::figure::{Dash, Panel, Rgb};
use crate::render::{Metrics, fill, style};
use crate::series::Prepared;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Rows of key entries, each with the pixel width of its text.
pub(crate) type KeyRows = Vec<Vec<(KeyItem, u32)>>;

/// How a key entry is drawn.
#[derive(Clone, Copy, PartialEq, Debug)]
pub(crate) enum Glyph {
    Fill(Rgb, f64),
    Stroke(Rgb, f64, f64, Dash),
    Dot(Rgb),
}

/// A key entry: its label without the off-scale note, the note, and the glyph.
#[derive(Clone, PartialEq, Debug)]
pub(crate) struct KeyItem {
    pub(crate) label: String,
    pub(crate) off: bool,
    pub(crate) glyph: Glyph,
}

impl KeyItem {
    fn text(&self) -> String {
        if self.off {
            format!("{} (partly off scale)", self.label)
        } else {
            self.label.clone()
        }
    }
}

impl Prepared {
    /// The key entries of a panel, in drawing order.
    pub(crate) fn key_items(&self, panel: &Panel) -> Vec<KeyItem> {
        let mut out = Vec::new();
        for (b, pb) in panel.bands.iter().zip(&self.bands) {
            if let Some(l) = &b.label {
                out.push(KeyItem {
                    label: l.clone(),
                    off: pb.label.as_deref() != Some(l.as_str()),
                    glyph: Glyph::Fill(b.color, b.alpha),
                });
            }
        }
        for (l, pl) in panel.lines.iter().zip(&self.lines) {
            if let Some(t) = &l.label {
                out.push(KeyItem {
                    label: t.clone(),
                    off: pl.label.as_deref() != Some(t.as_str()),
                    glyph: Glyph::Stroke(l.color, l.alpha, l.width, l.dash),
                });
            }
        }
        for h in &panel.hlines {
            if let Some(t) = &h.label {
                out.push(KeyItem {
                    label: t.clone(),
                    off: false,
                    glyph: Glyph::Stroke(h.color, 1.0, 1.5, h.dash),
                });
            }
        }
        for m in &panel.markers {
            if let Some(t) = &m.label {
                out.push(KeyItem {
                    label: t.clone(),
                    off: false,
                    glyph: Glyph::Dot(m.color),
                });
            }
        }
        out
    }

    /// The legend labels of a panel, with their off-scale notes.
    pub(crate) fn labels(&self, panel: &Panel) -> Vec<String> {
        let mut out: Vec<String> = self.bands.iter().filter_map(|b| b.label.clone()).collect();
        out.extend(self.lines.iter().filter_map(|l| l.label.clone()));
        out.extend(panel.hlines.iter().filter_map(|h| h.label.clone()));
        out.extend(self.markers.iter().filter_map(|m| m.0.clone()));
        out
    }
}

/// A corner of a panel's plotting area.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(crate) enum Corner {
    UpperRight,
    UpperLeft,
    LowerRight,
    LowerLeft,
}

/// The corners in order of preference.
pub(crate) const CORNERS: [Corner; 4] = [
    Corner::UpperRight,
    Corner::UpperLeft,
    Corner::LowerRight,
    Corner::LowerLeft,
];

/// How much of `prep` a legend box of `(w, h)` (fractions of the plotting area) would
/// cover in each corner.
pub(crate) fn corner_counts(
    prep: &Prepared,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
    (w, h): (f64, f64),
) -> [usize; 4] {
    let nx = |x: f64| (x - x0) / (x1 - x0);
    let ny = |y: f64| (y - y0) / (y1 - y0);
    let mut counts = [0usize; 4];
    for (ci, &c) in CORNERS.iter().enumerate() {
        let (ax, bx) = match c {
            Corner::UpperRight | Corner::LowerRight => (1.0 - w, 1.0),
            _ => (0.0, w),
        };
        let (ay, by) = match c {
            Corner::UpperRight | Corner::UpperLeft => (1.0 - h, 1.0),
            _ => (0.0, h),
        };
        let hit = |x: f64, y: f64| {
            let (px, py) = (nx(x), ny(y));
            px >= ax && px <= bx && py >= ay && py <= by
        };
        let mut n = 0;
        for l in &prep.lines {
            for seg in &l.segs {
                if seg.len() == 1 && hit(seg[0].0, seg[0].1) {
                    n += 1;
                }
                for p in seg.windows(2) {
                    // Samples along the segment, so steep strokes count too.
                    for k in 0..4 {
                        let t = f64::from(k) / 4.0;
                        if hit(
                            p[0].0 + t * (p[1].0 - p[0].0),
                            p[0].1 + t * (p[1].1 - p[0].1),
                        ) {
                            n += 1;
                        }
                    }
                }
            }
        }
        for b in &prep.bands {
            for &(x, l, u) in b.segs.iter().flatten() {
                let px = nx(x);
                if px >= ax && px <= bx && ny(u) >= ay && ny(l) <= by {
                    n += 1;
                }
            }
        }
        for &(x, y) in prep.markers.iter().flat_map(|m| &m.1) {
            if hit(x, y) {
                n += 1;
            }
        }
        counts[ci] = n;
    }
    counts
}

/// Lays the key entries out in centred rows that fit the width: each entry with the
/// pixel width of its text.
pub(crate) fn key_rows<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    key: &[KeyItem],
    m: &Metrics,
) -> Result<KeyRows, DrawingAreaErrorKind<DB::ErrorType>> {
    let width = area.dim_in_pixel().0.saturating_sub(m.px(40.0));
    let font = TextStyle::from(("sans-serif", m.legend).into_font());
    let mut rows: KeyRows = Vec::new();
    let mut used = 0;
    for item in key {
        let (tw, _) = area.estimate_text_size(&item.text(), &font)?;
        let w = key_entry_width(tw, m);
        if rows.is_empty() || used + w > width {
            rows.push(Vec::new());
            used = 0;
        }
        used += w;
        rows.last_mut().expect("a row").push((item.clone(), tw));
    }
    Ok(rows)
}

fn key_entry_width(text_width: u32, m: &Metrics) -> u32 {
    m.px(26.0) + m.px(6.0) + text_width + m.px(22.0)
}

/// Draws the key rows, centred, into `area`.
pub(crate) fn draw_key<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    rows: &KeyRows,
    m: &Metrics,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let width = area.dim_in_pixel().0;
    let row_h = m.legend * 8 / 5;
    let font = TextStyle::from(("sans-serif", m.legend).into_font())
        .color(&RGBColor(30, 30, 30))
        .pos(Pos::new(HPos::Left, VPos::Center));
    let lw = |w: f64| (w * m.s).round().max(1.0) as u32;
    let sw = m.px(26.0) as i32;
    for (r, row) in rows.iter().enumerate() {
        let total: u32 = row.iter().map(|(_, tw)| key_entry_width(*tw, m)).sum();
        let mut x = (width.saturating_sub(total) / 2) as i32;
        let y = (r as u32 * row_h + row_h / 2) as i32;
        for (item, tw) in row {
            match item.glyph {
                Glyph::Fill(c, a) => {
                    let h = (m.legend / 2) as i32;
                    area.draw(&Rectangle::new(
                        [(x, y - h + 1), (x + sw, y + h - 1)],
                        fill(c, (a * 1.6).min(1.0)),
                    ))?;
                }
                Glyph::Stroke(c, a, w, dash) => {
                    let st = style(c, a.max(0.8), lw(w).max(2));
                    let pieces: Vec<(i32, i32)> = match dash {
                        Dash::Solid => vec![(0, sw)],
                        Dash::Dashed => vec![(0, sw * 2 / 5), (sw * 3 / 5, sw)],
                        Dash::Dotted => {
                            let d = (sw / 4).max(3);
                            (0..4).map(|k| (k * d, k * d + d / 2)).collect()
                        }
                    };
                    for (a0, a1) in pieces {
                        area.draw(&PathElement::new(vec![(x + a0, y), (x + a1, y)], st))?;
                    }
                }
                Glyph::Dot(c) => {
                    area.draw(&Circle::new((x + sw / 2, y), lw(3.5) as i32, fill(c, 0.9)))?;
                }
            }
            area.draw(&Text::new(
                item.text(),
                (x + sw + m.px(6.0) as i32, y),
                font.clone(),
            ))?;
            x += key_entry_width(*tw, m) as i32;
        }
    }
    Ok(())
}
