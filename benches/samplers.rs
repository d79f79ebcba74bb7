//! Throughput of the three samplers on the paper's 2-D scenarios, in path-steps per
//! second (`Throughput::Elements(paths × steps)`), on the ambient thread pool (all
//! cores). `cito bench` prints the same figures for 1 and 2 threads at N = 1e5,
//! K = 1000; these benches use a smaller N so that criterion can take many samples.
//!
//! Each case is followed by its expression twin (`data/scenarios/expr/`, the same
//! model written in the scenario file): `free/expr/paper-free` against
//! `free/paper-free` is the cost of evaluating a user's expressions instead of the
//! built-in Rust.

use cito::engine::{RunConfig, Silent};
use cito::model::{LoadOptions, Model, ModelVisitor, Scenario};
use cito_engine::registry::{CLOSED_LOOP, FREE, WEIGHTED};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use std::path::Path;

const PATHS: u64 = 16_384;
const STEPS: usize = 200;

struct Run(RunConfig);
impl ModelVisitor for Run {
    type Output = usize;
    fn visit<M: Model>(self, model: &M) -> usize {
        cito::engine::run(model, &self.0, &Silent)
            .unwrap()
            .steps
            .len()
    }
}

fn scenario(name: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data/scenarios")
        .join(name);
    Scenario::load(
        &path,
        &LoadOptions {
            steps: Some(STEPS),
            observations: None,
            ..Default::default()
        },
    )
    .unwrap()
}

fn samplers(c: &mut Criterion) {
    let mut group = c.benchmark_group("samplers");
    group.throughput(Throughput::Elements(PATHS * STEPS as u64));
    group.sample_size(10);
    for (sampler, file) in [
        (FREE, "paper-free.toml"),
        (FREE, "expr/paper-free.toml"),
        (WEIGHTED, "paper-quadratic-target.toml"),
        (WEIGHTED, "expr/paper-quadratic-target.toml"),
        (CLOSED_LOOP, "paper-quadratic-target.toml"),
        (CLOSED_LOOP, "expr/paper-quadratic-target.toml"),
    ] {
        let s = scenario(file);
        let name = format!("{}/{}", sampler.name, file.trim_end_matches(".toml"));
        group.bench_function(name, |b| {
            b.iter(|| black_box(s.visit(Run(RunConfig::new(sampler, PATHS, 1)))));
        });
    }
    group.finish();
}

criterion_group!(benches, samplers);
criterion_main!(benches);
