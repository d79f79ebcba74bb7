//! Time series and their geometry: the builders' input [`Trace`]; the finite runs of a
//! series ([`segments`]), its thinning ([`thin_envelope`], [`thin_stride`]) and its
//! clipping to the y-range ([`clip_y`]); and [`prepare`], which applies them to every
//! series of a panel, windowed to the time axis, in plotting coordinates.

use crate::axes::transform;
use crate::figure::{Dash, Panel, Rgb};

/// A time series.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trace {
    /// Times.
    pub t: Vec<f64>,
    /// Values, `None` where missing (a failed path, an undefined statistic).
    pub y: Vec<Option<f64>>,
}

/// The finite runs of `(x, y)`: a `None` or a non-finite value ends a run.
pub fn segments(x: &[f64], y: &[Option<f64>]) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    for (&xi, yi) in x.iter().zip(y) {
        match yi {
            Some(v) if v.is_finite() && xi.is_finite() => cur.push((xi, *v)),
            _ => {
                if !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                }
            }
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// Min/max decimation: splits `[x_first, x_last]` of the whole line into
/// `max_points / 2` buckets and keeps, per bucket and run, the first and last point
/// and the lowest and highest, in their order. Lines with at most `max_points` points
/// are returned as they are.
pub fn thin_envelope(segs: &[Vec<(f64, f64)>], max_points: usize) -> Vec<Vec<(f64, f64)>> {
    let total: usize = segs.iter().map(Vec::len).sum();
    let max_points = max_points.max(16);
    if total <= max_points {
        return segs.to_vec();
    }
    let lo = segs.first().map_or(0.0, |s| s[0].0);
    let hi = segs.last().map_or(1.0, |s| s[s.len() - 1].0);
    let buckets = (max_points / 4).max(1) as f64;
    let width = ((hi - lo) / buckets).max(f64::MIN_POSITIVE);
    let bucket = |x: f64| ((x - lo) / width).floor() as i64;
    segs.iter()
        .map(|seg| {
            let mut out = Vec::new();
            let mut start = 0;
            while start < seg.len() {
                let b = bucket(seg[start].0);
                let mut end = start + 1;
                while end < seg.len() && bucket(seg[end].0) == b {
                    end += 1;
                }
                let run = &seg[start..end];
                let (mut imin, mut imax) = (0, 0);
                for (i, p) in run.iter().enumerate() {
                    if p.1 < run[imin].1 {
                        imin = i;
                    }
                    if p.1 > run[imax].1 {
                        imax = i;
                    }
                }
                let mut keep = vec![0, imin, imax, run.len() - 1];
                keep.sort_unstable();
                keep.dedup();
                out.extend(keep.into_iter().map(|i| run[i]));
                start = end;
            }
            out
        })
        .collect()
}

/// Stride thinning: every `s`-th index (and the last) with `s = ⌈n / max_points⌉`.
pub fn thin_stride(n: usize, max_points: usize) -> Vec<usize> {
    let max_points = max_points.max(16);
    if n <= max_points {
        return (0..n).collect();
    }
    let s = n.div_ceil(max_points);
    let mut idx: Vec<usize> = (0..n).step_by(s).collect();
    if idx.last() != Some(&(n - 1)) {
        idx.push(n - 1);
    }
    idx
}

/// Clips a polyline to `lo ≤ y ≤ hi`, interpolating the crossings; the parts outside
/// are dropped, so the result may have several runs.
pub fn clip_y(seg: &[(f64, f64)], lo: f64, hi: f64) -> Vec<Vec<(f64, f64)>> {
    let inside = |p: (f64, f64)| p.1 >= lo && p.1 <= hi;
    let mut out = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    if seg.len() == 1 {
        if inside(seg[0]) {
            out.push(vec![seg[0]]);
        }
        return out;
    }
    for w in seg.windows(2) {
        let (p, q) = (w[0], w[1]);
        let dy = q.1 - p.1;
        let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
        if dy == 0.0 {
            if !inside(p) {
                t0 = 1.0;
                t1 = 0.0;
            }
        } else {
            let ta = (lo - p.1) / dy;
            let tb = (hi - p.1) / dy;
            let (a, b) = if ta < tb { (ta, tb) } else { (tb, ta) };
            t0 = t0.max(a);
            t1 = t1.min(b);
        }
        if t0 > t1 {
            if !cur.is_empty() {
                out.push(std::mem::take(&mut cur));
            }
            continue;
        }
        let at = |t: f64| {
            (
                p.0 + t * (q.0 - p.0),
                (p.1 + t * dy).clamp(lo.min(hi), hi.max(lo)),
            )
        };
        if t0 > 0.0 || cur.is_empty() {
            if !cur.is_empty() {
                out.push(std::mem::take(&mut cur));
            }
            cur.push(at(t0));
        }
        cur.push(at(t1));
        if t1 < 1.0 {
            out.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// A band in plotting coordinates: runs of `(x, lo, hi)`.
pub(crate) struct PreparedBand {
    pub(crate) label: Option<String>,
    pub(crate) segs: Vec<Vec<(f64, f64, f64)>>,
    pub(crate) color: Rgb,
    pub(crate) alpha: f64,
}

/// A line in plotting coordinates: its runs.
pub(crate) struct PreparedLine {
    pub(crate) label: Option<String>,
    pub(crate) segs: Vec<Vec<(f64, f64)>>,
    pub(crate) color: Rgb,
    pub(crate) alpha: f64,
    pub(crate) width: f64,
    pub(crate) dash: Dash,
}

/// A legend entry, the points inside the window, the colour.
pub(crate) type PreparedMarkers = (Option<String>, Vec<(f64, f64)>, Rgb);

/// What one panel draws, in plotting coordinates (log10 applied), windowed, thinned
/// and clipped to `y0..=y1`.
pub(crate) struct Prepared {
    pub(crate) bands: Vec<PreparedBand>,
    pub(crate) lines: Vec<PreparedLine>,
    pub(crate) markers: Vec<PreparedMarkers>,
}

fn off_label(label: &Option<String>, off: bool) -> Option<String> {
    label.as_ref().map(|l| {
        if off {
            format!("{l} (partly off scale)")
        } else {
            l.clone()
        }
    })
}

/// The series of `panel` inside the time window `x0..=x1`, thinned to about
/// `max_points` points each and clipped to `y0..=y1` (bands clamped), in plotting
/// coordinates; a label gets "(partly off scale)" when its series leaves the range.
pub(crate) fn prepare(
    panel: &Panel,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
    max_points: usize,
) -> Prepared {
    let scale = panel.y_scale;
    let inside = |x: f64| x >= x0 && x <= x1;
    let mut bands = Vec::new();
    for b in &panel.bands {
        let keep: Vec<usize> = (0..b.x.len()).filter(|&k| inside(b.x[k])).collect();
        let mut segs = Vec::new();
        let mut cur = Vec::new();
        let mut off = false;
        for &j in &thin_stride(keep.len(), max_points) {
            let k = keep[j];
            let l = b.lo[k].map(|v| transform(scale, v));
            let h = b.hi[k].map(|v| transform(scale, v));
            match (l, h) {
                (Some(l), Some(h)) if l.is_finite() && h.is_finite() => {
                    off |= l < y0 || h > y1;
                    cur.push((b.x[k], l.clamp(y0, y1), h.clamp(y0, y1)));
                }
                _ => {
                    if !cur.is_empty() {
                        segs.push(std::mem::take(&mut cur));
                    }
                }
            }
        }
        if !cur.is_empty() {
            segs.push(cur);
        }
        bands.push(PreparedBand {
            label: off_label(&b.label, off),
            segs,
            color: b.color,
            alpha: b.alpha,
        });
    }
    let mut lines = Vec::new();
    for l in &panel.lines {
        let (x, y): (Vec<f64>, Vec<Option<f64>>) =
            l.x.iter()
                .zip(&l.y)
                .filter(|(x, _)| inside(**x))
                .map(|(x, y)| (*x, y.map(|v| transform(scale, v))))
                .unzip();
        let raw = segments(&x, &y);
        let off = raw.iter().flatten().any(|p| p.1 < y0 || p.1 > y1);
        let thinned = if l.envelope {
            thin_envelope(&raw, max_points)
        } else {
            raw.iter()
                .map(|s| {
                    thin_stride(s.len(), max_points)
                        .iter()
                        .map(|&k| s[k])
                        .collect()
                })
                .collect()
        };
        lines.push(PreparedLine {
            label: off_label(&l.label, off),
            segs: thinned.iter().flat_map(|s| clip_y(s, y0, y1)).collect(),
            color: l.color,
            alpha: l.alpha,
            width: l.width,
            dash: l.dash,
        });
    }
    let markers = panel
        .markers
        .iter()
        .map(|m| {
            let pts = m
                .points
                .iter()
                .filter(|p| inside(p.0))
                .map(|p| (p.0, transform(scale, p.1)))
                .filter(|p| p.1 >= y0 && p.1 <= y1)
                .collect();
            (m.label.clone(), pts, m.color)
        })
        .collect();
    Prepared {
        bands,
        lines,
        markers,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_break_at_missing_values() {
        let x = [0.0, 1.0, 2.0, 3.0, 4.0];
        let y = [Some(1.0), None, Some(2.0), Some(f64::NAN), Some(3.0)];
        let s = segments(&x, &y);
        assert_eq!(
            s,
            vec![vec![(0.0, 1.0)], vec![(2.0, 2.0)], vec![(4.0, 3.0)]]
        );
    }

    #[test]
    fn envelope_thinning_keeps_extremes_and_ends() {
        let seg: Vec<(f64, f64)> = (0..10_000)
            .map(|i| {
                (
                    f64::from(i),
                    if i == 5_003 {
                        100.0
                    } else {
                        (f64::from(i) * 0.37).sin()
                    },
                )
            })
            .collect();
        let out = thin_envelope(std::slice::from_ref(&seg), 400);
        let n: usize = out.iter().map(Vec::len).sum();
        assert!(n <= 400 + 8, "{n}");
        let flat: Vec<(f64, f64)> = out.concat();
        assert_eq!(flat[0], seg[0]);
        assert_eq!(*flat.last().unwrap(), *seg.last().unwrap());
        assert!(flat.contains(&(5003.0, 100.0)));
        assert!(flat.windows(2).all(|w| w[0].0 < w[1].0));
    }

    #[test]
    fn stride_thinning_keeps_the_last_index() {
        assert_eq!(thin_stride(5, 100), vec![0, 1, 2, 3, 4]);
        let idx = thin_stride(1001, 100);
        assert!(idx.len() <= 101);
        assert_eq!(*idx.last().unwrap(), 1000);
    }

    #[test]
    fn clipping_interpolates_crossings() {
        let seg = [(0.0, 0.0), (1.0, 2.0), (2.0, 0.0)];
        let out = clip_y(&seg, -1.0, 1.0);
        assert_eq!(
            out,
            vec![vec![(0.0, 0.0), (0.5, 1.0)], vec![(1.5, 1.0), (2.0, 0.0)]]
        );
        assert!(clip_y(&[(0.0, 5.0), (1.0, 6.0)], -1.0, 1.0).is_empty());
        assert_eq!(
            clip_y(&[(0.0, -5.0), (1.0, 5.0)], -1.0, 1.0),
            vec![vec![(0.4, -1.0), (0.6, 1.0)]]
        );
    }
}
