//! Runs across ranks give the bits of the run in one process: the weighted sampler
//! (bootstrap and guided, resampling often or at every step) and the free and
//! closed-loop samplers, on 1 to 5 ranks standing in as threads ([`ThreadRanks`],
//! the collectives the `mpi` build does across processes), including more ranks than
//! blocks. The comparison is of `{:?}` renderings: shortest round-trip decimals, one
//! per `f64` value, so any changed bit fails.
//!
//! Failure modes: statistics merged in another order than the blocks', a particle
//! sent to the wrong slot or rank, the last-particle clamp or a block boundary done
//! differently from the one-process loop. `a_wrong_gather_order_is_seen` checks that
//! the comparison sees a rank-order mistake.

use cito_engine::{
    OneRank, Proposal, RunConfig, RunOutput, Silent, ThreadRanks, registry, run_across,
    run_collecting,
};
use cito_model::Model;
use cito_model::scenario::{LoadOptions, ModelVisitor, Scenario};
use std::path::PathBuf;

fn scenario(name: &str, steps: usize) -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/scenarios")
        .join(name);
    let options = LoadOptions {
        steps: Some(steps),
        ..LoadOptions::default()
    };
    Scenario::load(&path, &options).expect("a bundled scenario loads")
}

struct OneProcess<'a>(&'a RunConfig);
impl ModelVisitor for OneProcess<'_> {
    type Output = RunOutput;
    fn visit<M: Model>(self, model: &M) -> RunOutput {
        run_collecting(model, self.0, &(), &Silent).expect("the one-process run")
    }
}

struct OnRanks<'a>(&'a RunConfig, usize);
impl ModelVisitor for OnRanks<'_> {
    type Output = Vec<RunOutput>;
    fn visit<M: Model>(self, model: &M) -> Vec<RunOutput> {
        ThreadRanks::run(self.1, |ranks| {
            run_across(model, self.0, ranks, &Silent).expect("the run across ranks")
        })
    }
}

/// Every rank of 1..=5 returns the one-process output, bit for bit.
fn same_bits_on_every_rank_count(name: &str, steps: usize, cfg: &RunConfig) {
    let scenario = scenario(name, steps);
    let one = format!("{:?}", scenario.visit(OneProcess(cfg)));
    for size in 1..=5 {
        for (rank, out) in scenario.visit(OnRanks(cfg, size)).iter().enumerate() {
            assert!(
                format!("{out:?}") == one,
                "{name}, {} sampler: rank {rank} of {size} differs from one process",
                cfg.sampler.name
            );
        }
    }
}

fn config(sampler: &str, paths: u64, block: usize) -> RunConfig {
    RunConfig {
        block,
        ..RunConfig::new(registry::find(sampler).unwrap(), paths, 7)
    }
}

#[test]
fn weighted_bootstrap_on_ranks_is_one_process() {
    // 1000 particles in blocks of 64: 16 blocks, the last of 40.
    let cfg = config("weighted", 1000, 64);
    same_bits_on_every_rank_count("paper-log-barrier.toml", 60, &cfg);
    // Resampling at every step, on a target that keeps few particles alive.
    let every = RunConfig {
        resample_threshold: 1.0,
        ..cfg.clone()
    };
    same_bits_on_every_rank_count("paper-quadratic-target.toml", 40, &every);
    // Fewer blocks than ranks: 2 blocks on up to 5 ranks.
    let few = config("weighted", 100, 64);
    same_bits_on_every_rank_count("paper-log-barrier.toml", 20, &few);
}

#[test]
fn weighted_guided_on_ranks_is_one_process() {
    let cfg = RunConfig {
        proposal: Proposal::Guided,
        ..config("weighted", 700, 50)
    };
    same_bits_on_every_rank_count("paper-log-barrier.toml", 40, &cfg);
}

#[test]
fn independent_samplers_on_ranks_merge_to_one_process() {
    // 75 blocks of 8: more than one chunk of the merge order.
    for sampler in ["free", "closed-loop"] {
        let cfg = config(sampler, 600, 8);
        same_bits_on_every_rank_count("paper-quadratic-target.toml", 30, &cfg);
    }
}

#[test]
fn one_rank_is_the_one_process_run() {
    let cfg = config("weighted", 500, 32);
    let scenario = scenario("paper-log-barrier.toml", 30);
    struct Single<'a>(&'a RunConfig);
    impl ModelVisitor for Single<'_> {
        type Output = RunOutput;
        fn visit<M: Model>(self, model: &M) -> RunOutput {
            run_across(model, self.0, &OneRank, &Silent).unwrap()
        }
    }
    assert_eq!(
        format!("{:?}", scenario.visit(Single(&cfg))),
        format!("{:?}", scenario.visit(OneProcess(&cfg)))
    );
}

/// Ranks whose gather hands the contributions back in reverse rank order: the
/// blocks' statistics arrive out of order, and the comparison must see it.
struct ReversedGather<'a, R: cito_engine::Ranks>(&'a R);
impl<R: cito_engine::Ranks> cito_engine::Ranks for ReversedGather<'_, R> {
    fn rank(&self) -> usize {
        self.0.rank()
    }
    fn size(&self) -> usize {
        self.0.size()
    }
    fn all_gather(&self, local: &[f64]) -> Vec<Vec<f64>> {
        let mut all = self.0.all_gather(local);
        all.reverse();
        all
    }
    fn all_to_all(&self, send: Vec<Vec<f64>>) -> Vec<Vec<f64>> {
        self.0.all_to_all(send)
    }
}

#[test]
fn a_wrong_gather_order_is_seen() {
    // Two ranks of 8 blocks each: the swapped records still decode.
    let cfg = config("weighted", 1024, 64);
    let scenario = scenario("paper-log-barrier.toml", 10);
    let right = format!("{:?}", scenario.visit(OneProcess(&cfg)));
    struct Wrong<'a>(&'a RunConfig);
    impl ModelVisitor for Wrong<'_> {
        type Output = Vec<String>;
        fn visit<M: Model>(self, model: &M) -> Vec<String> {
            ThreadRanks::run(2, |ranks| {
                let out = run_across(model, self.0, &ReversedGather(ranks), &Silent);
                format!("{:?}", out.expect("the reversed run still runs"))
            })
        }
    }
    for out in scenario.visit(Wrong(&cfg)) {
        assert_ne!(out, right, "a reversed gather went unnoticed");
    }
}

/// `S`, failing at step 3 in the block that starts at path `fail_at`.
struct FailsOnce<S> {
    inner: S,
    fail_at: u64,
}

impl<M: Model, S: cito_samplers::Sampler<M>> cito_samplers::Sampler<M> for FailsOnce<S> {
    /// The block's first path, and the block.
    type Block = (u64, S::Block);
    fn info(&self) -> &'static cito_samplers::SamplerInfo {
        self.inner.info()
    }
    fn init(&self, model: &M, range: cito_samplers::BlockRange) -> Self::Block {
        (range.first_path, self.inner.init(model, range))
    }
    fn step(
        &self,
        model: &M,
        block: &mut Self::Block,
        k: usize,
        strict: bool,
    ) -> Result<(), cito_samplers::SampleError> {
        if k == 3 && block.0 == self.fail_at {
            return Err(cito_samplers::SampleError::NothingToGuide);
        }
        self.inner.step(model, &mut block.1, k, strict)
    }
    fn report<'a>(&self, block: &'a Self::Block, k: usize) -> cito_samplers::BlockReport<'a> {
        self.inner.report(&block.1, k)
    }
    fn particles_mut<'a>(
        &self,
        block: &'a mut Self::Block,
    ) -> Option<&'a mut dyn cito_samplers::Particles> {
        self.inner.particles_mut(&mut block.1)
    }
}

/// A failure on one rank stops every rank at the same collective (no rank waits
/// forever): the failing rank returns its own error, the others name it.
#[test]
fn a_failure_on_one_rank_stops_every_rank() {
    struct Failing(u64);
    impl ModelVisitor for Failing {
        type Output = Vec<String>;
        fn visit<M: Model>(self, model: &M) -> Vec<String> {
            let cfg = config("weighted", 900, 100);
            // 9 blocks on 3 ranks: rank 1 owns paths 300..600.
            let mut out = ThreadRanks::run(3, |ranks| {
                let weighted = FailsOnce {
                    inner: cito_samplers::weighted::Weighted,
                    fail_at: self.0,
                };
                let e = cito_engine::run_sampler_across(model, &weighted, &cfg, ranks, &Silent);
                format!("{:?}", e.map(|_| ()))
            });
            let free = FailsOnce {
                inner: cito_samplers::free::Free,
                fail_at: self.0,
            };
            let cfg = config("free", 900, 100);
            out.extend(ThreadRanks::run(3, |ranks| {
                let e = cito_engine::run_sampler_across(model, &free, &cfg, ranks, &Silent);
                format!("{:?}", e.map(|_| ()))
            }));
            out
        }
    }
    let out = scenario("paper-log-barrier.toml", 10).visit(Failing(400));
    let own = "Err(Sample(NothingToGuide))";
    let named = "Err(Rank { rank: 1 })";
    assert_eq!(out, [named, own, named, named, own, named]);
}
