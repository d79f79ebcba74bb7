//! The samplers cito knows by name: the one place that maps a name to an
//! implementation of [`Sampler`](cito_samplers::Sampler). A new sampler is its file in
//! `cito-samplers` plus one entry in [`SAMPLERS`] and one arm in `run`.

use crate::{Collector, Covariance, EngineError, Progress, RunConfig, RunOutput, run_sampler};
use cito_model::Model;
use cito_samplers::closed_loop::ClosedLoop;
use cito_samplers::free::Free;
use cito_samplers::weighted::guided::Guided;
use cito_samplers::weighted::tempered::AdaptiveTempering;
use cito_samplers::weighted::{Proposal, Weighted};
use cito_samplers::{SamplerInfo, closed_loop, free, weighted};

/// Every registered sampler, in the order `--help` lists them.
pub static SAMPLERS: [&SamplerInfo; 3] = [&free::INFO, &weighted::INFO, &closed_loop::INFO];

/// The registered sampler of that name.
pub fn find(name: &str) -> Result<&'static SamplerInfo, String> {
    SAMPLERS
        .iter()
        .copied()
        .find(|s| s.name == name)
        .ok_or_else(|| {
            let names: Vec<&str> = SAMPLERS.iter().map(|s| s.name).collect();
            format!(
                "unknown sampler `{name}`; valid names are {}",
                names.join(", ")
            )
        })
}

/// The registered samplers' names, comma-separated.
pub fn names() -> String {
    SAMPLERS
        .iter()
        .map(|s| s.name)
        .collect::<Vec<_>>()
        .join(", ")
}

/// Work to do with a sampler, whatever its type: what [`dispatch`] hands the
/// registered sampler of a name to.
pub(crate) trait SamplerJob<M: Model> {
    /// The job's result.
    type Output;
    /// Does the job with `sampler`.
    fn with<S: cito_samplers::Sampler<M>>(self, sampler: &S) -> Self::Output;
}

/// Builds the registered sampler `cfg.sampler` (with the options of `cfg`) and hands
/// it to `job`.
pub(crate) fn dispatch<M: Model, J: SamplerJob<M>>(
    model: &M,
    cfg: &RunConfig,
    job: J,
) -> Result<J::Output, EngineError> {
    Ok(match cfg.sampler.name {
        "free" => job.with(&Free),
        "weighted" => match cfg.proposal {
            Proposal::Bootstrap if cfg.defensive != 0.0 => {
                return Err(EngineError::Config(format!(
                    "--defensive {}: the defensive mixture is an option of the guided \
                     proposal (--proposal guided)",
                    cfg.defensive
                )));
            }
            Proposal::Bootstrap => match &cfg.tempering {
                None => job.with(&Weighted),
                Some(t) => job.with(&AdaptiveTempering::new(model, t.fraction, t.lag)?),
            },
            Proposal::Guided if cfg.tempering.is_some() => {
                return Err(EngineError::Config(
                    "--tempering with --proposal guided: adaptive tempering is an option of \
                     the bootstrap proposal"
                        .into(),
                ));
            }
            Proposal::Guided => job.with(&Guided::new(model)?.with_defensive(cfg.defensive)?),
        },
        "closed-loop" => job.with(&ClosedLoop::with_covariance(
            model,
            cfg.closed_loop_drawn,
            cfg.closed_loop_covariance,
        )?),
        other => {
            return Err(EngineError::Config(format!(
                "sampler `{other}` is not registered; run it with cito_engine::run_sampler"
            )));
        }
    })
}

/// A whole run.
struct RunJob<'a, M, C> {
    model: &'a M,
    cfg: &'a RunConfig,
    collector: &'a C,
    progress: &'a dyn Progress,
}

impl<M: Model, C: Collector> SamplerJob<M> for RunJob<'_, M, C> {
    type Output = Result<RunOutput<C::Acc>, EngineError>;
    fn with<S: cito_samplers::Sampler<M>>(self, sampler: &S) -> Self::Output {
        run_sampler(self.model, sampler, self.cfg, self.collector, self.progress)
    }
}

/// Runs the registered sampler `cfg.sampler` (with the options of `cfg`).
pub(crate) fn run<M: Model, C: Collector>(
    model: &M,
    cfg: &RunConfig,
    collector: &C,
    progress: &dyn Progress,
) -> Result<RunOutput<C::Acc>, EngineError> {
    let job = RunJob {
        model,
        cfg,
        collector,
        progress,
    };
    dispatch(model, cfg, job)?
}

/// The metadata of the sampler's options in `cfg` (only those it reads).
pub fn options_metadata(cfg: &RunConfig) -> Vec<(String, String)> {
    let info = cfg.sampler;
    if info.interacting {
        let mut meta = vec![
            ("cito.resampler".into(), cfg.resampler.to_string()),
            (
                "cito.resample_threshold".into(),
                cfg.resample_threshold.to_string(),
            ),
        ];
        // Written only when not the default, so bootstrap files keep their bytes.
        if cfg.proposal != Proposal::Bootstrap {
            meta.push(("cito.proposal".into(), cfg.proposal.name().into()));
        }
        // Likewise only with a mixture, so pure guided files keep their bytes.
        if cfg.proposal == Proposal::Guided && cfg.defensive > 0.0 {
            meta.push(("cito.proposal_defensive".into(), cfg.defensive.to_string()));
        }
        // Likewise only with tempering, so untempered files keep their bytes.
        if let Some(t) = &cfg.tempering {
            meta.push(("cito.tempering".into(), t.fraction.to_string()));
            meta.push(("cito.tempering_moves".into(), t.moves.to_string()));
            meta.push(("cito.tempering_lag".into(), t.lag.to_string()));
        }
        meta
    } else if info.name == closed_loop::INFO.name {
        let start = if cfg.closed_loop_drawn {
            "drawn"
        } else {
            "mean"
        };
        let mut meta = vec![("cito.closed_loop_start".into(), start.into())];
        // Written only when not the default, so per-path files keep their bytes.
        if cfg.closed_loop_covariance != Covariance::PerPath {
            meta.push((
                "cito.closed_loop_covariance".into(),
                cfg.closed_loop_covariance.name().into(),
            ));
        }
        meta
    } else {
        Vec::new()
    }
}

/// The free sampler's registration.
pub static FREE: &SamplerInfo = &free::INFO;
/// The weighted sampler's registration.
pub static WEIGHTED: &SamplerInfo = &weighted::INFO;
/// The closed-loop sampler's registration.
pub static CLOSED_LOOP: &SamplerInfo = &closed_loop::INFO;

/// `find` for clap's `value_parser`.
pub fn parse(name: &str) -> Result<&'static SamplerInfo, String> {
    find(name)
}
