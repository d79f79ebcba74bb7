//! The flags of `cito plot` (shared output flags and one set per figure), the canvas
//! they describe, and the time window of a figure.

use anyhow::{Result, bail};
use cito_plot::{Canvas, Format};
use std::path::PathBuf;

/// The default height of a figure in pixels.
pub(crate) const DEFAULT_HEIGHT: u32 = 650;

/// Where and how to draw.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct OutputArgs {
    /// Output figure (written atomically; missing directories are created).
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// png | svg (default: from the --out extension, else png).
    #[arg(long)]
    pub(crate) format: Option<Format>,
    /// Width in pixels.
    #[arg(long, default_value_t = 1000)]
    pub(crate) width: u32,
    /// Height in pixels [default: 650; for a suite's validation report, taller with
    /// its number of cases].
    #[arg(long)]
    pub(crate) height: Option<u32>,
    /// Title (default: names the scenario and the sampler).
    #[arg(long)]
    pub(crate) title: Option<String>,
    /// Points per line after thinning (min/max decimation for paths).
    #[arg(long, default_value_t = cito_plot::DEFAULT_MAX_POINTS)]
    pub(crate) max_points: usize,
    /// Draw from this time on (default: the first row).
    #[arg(long)]
    pub(crate) t_min: Option<f64>,
    /// Draw up to this time (default: the last row).
    #[arg(long)]
    pub(crate) t_max: Option<f64>,
}

impl OutputArgs {
    pub(crate) fn view(&self) -> View {
        View {
            title: self.title.clone(),
            t_min: self.t_min,
            t_max: self.t_max,
        }
    }
}

/// What a figure shows besides its data: the title and the time window.
#[derive(Debug, Clone, Default)]
pub(crate) struct View {
    /// Replaces the default title.
    pub(crate) title: Option<String>,
    /// Start of the time window.
    pub(crate) t_min: Option<f64>,
    /// End of the time window.
    pub(crate) t_max: Option<f64>,
}

impl View {
    /// The window over data spanning `t`, or `None` to draw it all.
    pub(super) fn window(&self, t: &[f64], whole: bool) -> Result<Option<(f64, f64)>> {
        let lo = t.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = t.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if self.t_min.is_none() && self.t_max.is_none() {
            return Ok((whole && hi > lo).then_some((lo, hi)));
        }
        if let (Some(a), Some(b)) = (self.t_min, self.t_max)
            && a >= b
        {
            bail!("--t-min {a} must be less than --t-max {b}");
        }
        let a = self.t_min.unwrap_or(lo);
        let b = self.t_max.unwrap_or(hi);
        if b < lo || a > hi || a >= b {
            bail!("the window t = {a}..{b} holds no row: the data spans t = {lo}..{hi}");
        }
        Ok(Some((a, b)))
    }
}

/// Arguments of `cito plot paths`.
#[derive(Debug, clap::Args)]
pub(crate) struct PathsArgs {
    /// A paths file (`cito run --paths-out`).
    pub(super) file: PathBuf,
    /// Draw the control inputs instead of the states (closed-loop runs).
    #[arg(long)]
    pub(super) control: bool,
    /// Draw at most this many paths (the lowest path indices).
    #[arg(long, default_value_t = 20)]
    pub(super) max_paths: usize,
    /// Weighted runs: draw the lineages of the particles at the last step, traced back
    /// through the `ancestor` column, instead of the slots' rows (a slot's rows are
    /// not one path once the particles are resampled).
    #[arg(long)]
    pub(super) lineages: bool,
    /// Draw the difference-equation mean over the paths (a `cito moments` file).
    #[arg(long)]
    pub(super) reference: Option<PathBuf>,
    #[command(flatten)]
    pub(super) output: OutputArgs,
}

/// Arguments of `cito plot moments`.
#[derive(Debug, clap::Args)]
pub(crate) struct MomentsArgs {
    /// An ensemble statistics file (`cito run --out`).
    pub(super) file: PathBuf,
    /// The difference equations to draw over it (a `cito moments` file).
    #[arg(long)]
    pub(super) reference: Option<PathBuf>,
    /// Bands of the control inputs instead of the states (closed-loop runs).
    #[arg(long)]
    pub(super) control: bool,
    #[command(flatten)]
    pub(super) output: OutputArgs,
}

/// Arguments of `cito plot validation`.
#[derive(Debug, clap::Args)]
pub(crate) struct ValidationArgs {
    /// A validation report (wide table: step, t, stat_<S>, p_<S>, p_adj_<S>).
    pub(super) file: PathBuf,
    /// The family-wise level α (default: the file's `cito.alpha`).
    #[arg(long)]
    pub(super) alpha: Option<f64>,
    /// Of a suite's report, draw only case I (0-based; its statistics and p-values).
    #[arg(long)]
    pub(super) case: Option<u64>,
    #[command(flatten)]
    pub(super) output: OutputArgs,
}

/// The canvas of the output flags, refusing a bad size or a contradictory format
/// before any file is read.
pub(crate) fn canvas(o: &OutputArgs) -> Result<Canvas> {
    crate::check_output_path(&o.out, "--out")?;
    let by_name = Format::from_path(&o.out);
    let format = match (o.format, by_name) {
        (Some(f), Some(g)) if f != g => bail!(
            "--format {} but --out {} ends in .{}; give the file a .{} name",
            f.extension(),
            o.out.display(),
            g.extension(),
            f.extension()
        ),
        (Some(f), _) => f,
        (None, Some(g)) => g,
        (None, None) => Format::Png,
    };
    for (flag, v) in [("--t-min", o.t_min), ("--t-max", o.t_max)] {
        if let Some(v) = v
            && !v.is_finite()
        {
            bail!("{flag} {v}: must be a finite time");
        }
    }
    let height = o.height.unwrap_or(DEFAULT_HEIGHT);
    for (flag, v) in [("--width", o.width), ("--height", height)] {
        if !(cito_plot::MIN_SIZE..=cito_plot::MAX_SIZE).contains(&v) {
            bail!(
                "{flag} {v}: must be in {}..={} pixels",
                cito_plot::MIN_SIZE,
                cito_plot::MAX_SIZE
            );
        }
    }
    if o.max_points < 16 {
        bail!("--max-points {}: must be at least 16", o.max_points);
    }
    Ok(Canvas {
        width: o.width,
        height,
        format,
        max_points: o.max_points,
    })
}
