//! Figures pinned to the bytes the crate wrote before its split into modules and before
//! the quantile bands: a moments figure without quantiles (with the ESS and log Z
//! panels of a weighted run) and a paths figure, each as SVG and PNG.
//!
//! The digests were taken from the single-file `lib.rs` of commit c0709b3. A change of
//! plotters, image or the DejaVu font changes the PNG bytes too; then check the new
//! figures by eye and re-pin.

use cito_plot::{
    Canvas, Format, MeanSd, MomentsCoordinate, MomentsPlot, PathsCoordinate, PathsPlot, Trace,
    moments_figure, paths_figure, render,
};

/// FNV-1a, 64 bits.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// A fixed pseudo-random sequence in `[-0.5, 0.5)` (a 64-bit LCG, top bits).
fn noise(seed: u64, n: usize) -> Vec<f64> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        })
        .collect()
}

fn times(n: usize) -> Vec<f64> {
    (0..n).map(|k| k as f64 * 0.01).collect()
}

fn moments_plot() -> MomentsPlot {
    let n = 600;
    let t = times(n);
    let coordinate = |name: &str, phase: f64| {
        let e = noise(7 + phase as u64, n);
        let mc = MeanSd {
            t: t.clone(),
            mean: t
                .iter()
                .zip(&e)
                .map(|(t, e)| Some((t + phase).sin() + 0.05 * e))
                .collect(),
            sd: t.iter().map(|t| Some(0.2 + 0.1 * t)).collect(),
        };
        let reference = MeanSd {
            t: t.clone(),
            mean: t.iter().map(|t| Some((t + phase).sin())).collect(),
            // The reference ±2σ grows off scale: "partly off scale" in the key.
            sd: t.iter().map(|t| Some(0.2 * (0.8 * t).exp())).collect(),
        };
        MomentsCoordinate {
            label: name.into(),
            mc,
            reference: Some(reference),
            quantiles: None,
        }
    };
    let ess: Vec<Option<f64>> = (0..n)
        .map(|k| {
            if k == 300 {
                None
            } else {
                Some(900.0 - k as f64)
            }
        })
        .collect();
    let log_z: Vec<Option<f64>> = t.iter().map(|t| Some(-0.3 * t)).collect();
    MomentsPlot {
        title: "moments — weighted ensemble: states, mean ± 2σ".into(),
        subtitle: Some("N = 1000 paths, seed 3".into()),
        x_label: "time t".into(),
        x_range: None,
        mc_label: "Monte Carlo (N = 1000)".into(),
        reference_label: "difference equations".into(),
        coordinates: vec![coordinate("x", 0.0), coordinate("y", 1.0)],
        ess: Some((
            Trace {
                t: t.clone(),
                y: ess,
            },
            1000.0,
        )),
        log_z: Some((
            Trace {
                t: t.clone(),
                y: log_z.clone(),
            },
            Some(Trace {
                t: t.clone(),
                y: log_z.iter().map(|v| v.map(|v| v * 1.1)).collect(),
            }),
        )),
    }
}

fn paths_plot() -> PathsPlot {
    // More steps than the default thinning keeps, so the envelope thinning is pinned too.
    let n = 3000;
    let t = times(n);
    let path = |i: u64| {
        let e = noise(100 + i, n);
        let mut x = 0.0;
        let y = e
            .iter()
            .enumerate()
            .map(|(k, e)| {
                x += 0.1 * e;
                // Path 2 fails half-way.
                (i != 2 || k < n / 2).then_some(x)
            })
            .collect();
        Trace { t: t.clone(), y }
    };
    let coordinate = |name: &str, off: u64| PathsCoordinate {
        label: name.into(),
        paths: (0..5).map(|i| path(i + off)).collect(),
        reference: Some(Trace {
            t: t.clone(),
            y: t.iter().map(|t| Some(0.1 * t)).collect(),
        }),
    };
    PathsPlot {
        title: "paths — closed-loop ensemble".into(),
        subtitle: None,
        x_label: "time t".into(),
        x_range: Some((1.0, 25.0)),
        paths_label: "5 closed-loop sample paths".into(),
        reference_label: "difference-equation mean".into(),
        coordinates: vec![coordinate("x", 0), coordinate("u", 10)],
    }
}

/// Renders `fig` in both formats and returns the digests (SVG, PNG).
fn digests(fig: &cito_plot::Figure) -> (u64, u64) {
    let dir = tempfile::tempdir().unwrap();
    let mut out = [0; 2];
    for (i, format) in [Format::Svg, Format::Png].into_iter().enumerate() {
        let path = dir.path().join(format!("fig.{}", format.extension()));
        render(fig, &Canvas::new(700, 500, format), &path).unwrap();
        out[i] = fnv1a(&std::fs::read(&path).unwrap());
    }
    (out[0], out[1])
}

#[test]
fn a_moments_figure_without_quantiles_is_unchanged() {
    let d = digests(&moments_figure(&moments_plot()));
    assert_eq!(d, (0x9659_d31f_e672_4d68, 0x8978_3e88_0cd7_ec27), "{d:#x?}");
}

#[test]
fn a_paths_figure_is_unchanged() {
    let d = digests(&paths_figure(&paths_plot()));
    assert_eq!(d, (0x2d18_b418_c694_23b5, 0x3e45_5279_201f_995c), "{d:#x?}");
}
