//! The axes: the time window of a figure ([`x_window`]), the y-range of a panel
//! ([`y_range`]), the log transform of a log panel ([`transform`]) and short tick
//! labels ([`tick_label`]).

use crate::figure::{Figure, LOG_FLOOR, Panel, YScale};

/// `v` in plotting coordinates: `log10` on a log panel (floored at [`LOG_FLOOR`]).
pub(crate) fn transform(scale: YScale, v: f64) -> f64 {
    match scale {
        YScale::Linear => v,
        YScale::Log10 => v.max(LOG_FLOOR).log10(),
    }
}

/// The time window of a figure: its `x_range`, else the extent of its data.
pub(crate) fn x_window(fig: &Figure) -> Option<(f64, f64)> {
    if let Some((a, b)) = fig.x_range
        && a.is_finite()
        && b.is_finite()
        && b > a
    {
        return Some((a, b));
    }
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let mut see = |x: f64| {
        if x.is_finite() {
            lo = lo.min(x);
            hi = hi.max(x);
        }
    };
    for p in &fig.panels {
        for l in &p.lines {
            l.x.iter()
                .zip(&l.y)
                .filter(|(_, y)| y.is_some())
                .for_each(|(x, _)| see(*x));
        }
        for b in &p.bands {
            b.x.iter()
                .zip(b.lo.iter().zip(&b.hi))
                .filter(|(_, (l, h))| l.is_some() && h.is_some())
                .for_each(|(x, _)| see(*x));
        }
        for m in &p.markers {
            m.points.iter().for_each(|q| see(q.0));
        }
    }
    if !lo.is_finite() {
        return None;
    }
    Some((lo, if hi > lo { hi } else { lo + 1.0 }))
}

/// The y-range of what sets it inside the time window, with 5 % margins.
pub(crate) fn y_range(panel: &Panel, (x0, x1): (f64, f64)) -> Option<(f64, f64)> {
    let inside = |x: f64| x >= x0 && x <= x1;
    let scale = panel.y_scale;
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let mut see = |v: f64| {
        let v = transform(scale, v);
        if v.is_finite() {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    };
    for b in panel.bands.iter().filter(|b| b.sets_range) {
        for (x, (l, h)) in b.x.iter().zip(b.lo.iter().zip(&b.hi)) {
            if let (Some(l), Some(h)) = (l, h)
                && inside(*x)
            {
                see(*l);
                see(*h);
            }
        }
    }
    for l in panel.lines.iter().filter(|l| l.sets_range) {
        for (x, y) in l.x.iter().zip(&l.y) {
            if let Some(y) = y
                && inside(*x)
            {
                see(*y);
            }
        }
    }
    for h in &panel.hlines {
        see(h.y);
    }
    for m in &panel.markers {
        for p in m.points.iter().filter(|p| inside(p.0)) {
            see(p.1);
        }
    }
    if !lo.is_finite() {
        return None;
    }
    if scale == YScale::Log10 {
        return Some((
            lo.floor().min(hi.ceil() - 1.0),
            hi.ceil().max(lo.floor() + 1.0),
        ));
    }
    let span = hi - lo;
    let min_span = 1e-12_f64.max(hi.abs().max(lo.abs()) * 1e-6);
    if span < min_span {
        let pad = (hi.abs() * 0.1).max(1e-3);
        return Some((lo - pad, hi + pad));
    }
    Some((lo - 0.05 * span, hi + 0.05 * span))
}

/// `n` in superscript digits.
pub(crate) fn superscript(n: i64) -> String {
    let digits = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];
    let mut s = String::new();
    if n < 0 {
        s.push('⁻');
    }
    for c in n.unsigned_abs().to_string().chars() {
        s.push(digits[c.to_digit(10).unwrap_or(0) as usize]);
    }
    s
}

fn strip_zeros(s: String) -> String {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// A tick label for `v` on an axis spanning `span`: a plain decimal with just the
/// digits the span needs for moderate magnitudes, `a·10ⁿ` otherwise; "0" for values
/// that are zero up to rounding.
pub(crate) fn tick_label(v: f64, span: f64) -> String {
    let span = if span > 0.0 && span.is_finite() {
        span
    } else {
        v.abs().max(1.0)
    };
    if !v.is_finite() || v.abs() < span * 1e-9 {
        return "0".into();
    }
    let resolution = (span / 200.0).log10().floor();
    let mag = v.abs();
    if (1e-3..1e5).contains(&mag) || span >= 1e-3 && mag < 1e5 && mag >= span * 1e-3 {
        let decimals = (-resolution).clamp(0.0, 10.0) as usize;
        return strip_zeros(format!("{v:.decimals$}"));
    }
    let e = mag.log10().floor();
    let digits = (e - resolution).clamp(0.0, 6.0) as usize;
    let m = v / 10f64.powf(e);
    format!(
        "{}·10{}",
        strip_zeros(format!("{m:.digits$}")),
        superscript(e as i64)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick_label(0.25, 0.05), "0.25");
        assert_eq!(tick_label(2000.0, 500.0), "2000");
        assert_eq!(tick_label(0.0, 0.1), "0");
        assert_eq!(tick_label(2e-5, 1e-5), "2·10⁻⁵");
        assert_eq!(tick_label(-1.5e6, 5e5), "-1.5·10⁶");
    }
}
