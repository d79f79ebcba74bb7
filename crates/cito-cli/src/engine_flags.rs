//! The engine flags shared by `run`, `validate` and `expect` (one meaning per name).

use cito_stats::Resampler;

/// How the engine runs: threads, steps, block. None of them changes a result except
/// `--steps` (the horizon) and `--block` (the merge order, hence the rounding).
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct EngineFlags {
    /// Worker threads (default: one per core). Never changes the output.
    #[arg(long)]
    pub(crate) threads: Option<usize>,
    /// Number of steps K (overrides the scenario's `time.steps`).
    #[arg(long)]
    pub(crate) steps: Option<usize>,
    /// Paths per block: the unit of parallel work and of the statistics' merge order
    /// (recorded in the output; a different block size gives different rounding).
    #[arg(long, default_value_t = 4096)]
    pub(crate) block: usize,
}

/// The samplers' options (each sampler reads only its own).
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct SamplerFlags {
    /// Weighted: resample when ESS < R·N (0 never, 1 every step).
    #[arg(long, default_value_t = 0.5)]
    pub(crate) resample_threshold: f64,
    /// Weighted: systematic | stratified | multinomial | residual.
    #[arg(long, default_value = "systematic")]
    pub(crate) resampler: Resampler,
    /// Weighted: bootstrap (propose from the free process) | guided (propose from the
    /// update of the difference equations at each particle; the same target, exact
    /// weights).
    #[arg(long, default_value = "bootstrap")]
    pub(crate) proposal: cito_engine::Proposal,
    /// Weighted, guided proposal: the defensive mixture's weight β of the bootstrap
    /// move, 0 ≤ β < 1 (bounds p/q by 1/β; 0 is the pure guided proposal).
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "BETA",
        allow_negative_numbers = true
    )]
    pub(crate) defensive: f64,
    /// Weighted, bootstrap proposal: adaptive tempering with resample-move. Each
    /// step's factor exp(−V Δt) is applied in increments that keep the ESS at α·N,
    /// with resampling and Metropolis–Hastings moves of each particle's last
    /// --tempering-lag transitions between them; 0 < α < 1.
    #[arg(long, value_name = "ALPHA", allow_negative_numbers = true)]
    pub(crate) tempering: Option<f64>,
    /// Weighted, with --tempering: Metropolis–Hastings sweeps after each resampling
    /// between increments.
    #[arg(long, default_value_t = 5, value_name = "M", requires = "tempering")]
    pub(crate) tempering_moves: usize,
    /// Weighted, with --tempering: the transitions each move reaches back over (the
    /// head of the window is moved and the path re-simulated from it).
    #[arg(long, default_value_t = 16, value_name = "L", requires = "tempering")]
    pub(crate) tempering_lag: usize,
    /// Closed-loop: draw x₀ ~ N(x̂₀, P₀) instead of starting every path at x̂₀.
    #[arg(long)]
    pub(crate) closed_loop_drawn: bool,
    /// Closed-loop: per-path (each path carries its own covariance) | shared (every
    /// path uses the difference equations' covariance and gain at their mean).
    #[arg(long, default_value = "per-path")]
    pub(crate) covariance: cito_engine::Covariance,
}

impl SamplerFlags {
    /// `--tempering`, `--tempering-moves` and `--tempering-lag` as the engine takes them.
    pub(crate) fn tempering(&self) -> Option<cito_engine::Tempering> {
        self.tempering.map(|fraction| cito_engine::Tempering {
            fraction,
            moves: self.tempering_moves,
            lag: self.tempering_lag,
        })
    }
}
