//! Throughput of the three samplers on the paper's 2-D scenarios, in path-steps per
//! second (`Throughput::Elements(paths × steps)`), on the ambient thread pool (all
//! cores). `cito bench` prints the same figures for 1 and 2 threads at N = 1e5,
//! K = 1000; these benches use a smaller N so that criterion can take many samples.
//!
//! Each case is followed by its expression twin (`data/scenarios/expr/`, the same
//! model written in the scenario file): `free/expr/paper-free` against
//! `free/paper-free` is the cost of evaluating a user's expressions instead of the
//! built-in Rust.
//!
//! The `dimensions` group runs every sampler at m = 2, 4, 8 and 40 (see [`dimensions`]).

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

/// A bundled scenario with its observations, `steps` steps.
fn scenario_with_observations(name: &str, steps: usize) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data/scenarios")
        .join(name);
    let reader = |p: &Path, names: &[&str]| {
        cito::io::read_numeric_columns(p, names).map_err(|e| e.to_string())
    };
    Scenario::load(
        &path,
        &LoadOptions {
            steps: Some(steps),
            observations: Some(&reader),
            ..Default::default()
        },
    )
    .unwrap()
}

/// The samplers at m = 2, 4, 8 and 40 (`linear-target`, `linear-4d-target`,
/// `linear-8d-target`, `lorenz96-40-ekf`), the closed-loop sampler at m = 40 with both
/// covariances, and one faer Riccati update (prediction + update of `cito-moments`) at
/// m = 40 for scale: the target puts the per-path closed-loop path-step within
/// 1.5× of it.
fn dimensions(c: &mut Criterion) {
    use cito::engine::Covariance;
    let mut group = c.benchmark_group("dimensions");
    group.sample_size(10);
    let cases: [(&str, u64, usize); 4] = [
        ("linear-target.toml", 16_384, 100),
        ("linear-4d-target.toml", 16_384, 50),
        ("linear-8d-target.toml", 8_192, 25),
        ("lorenz96-40-ekf.toml", 1_024, 10),
    ];
    for (file, paths, steps) in cases {
        let s = scenario_with_observations(file, steps);
        let m = s.spec.dim();
        for sampler in [FREE, WEIGHTED, CLOSED_LOOP] {
            let shared: &[Covariance] = if sampler.name == CLOSED_LOOP.name && m == 40 {
                &[Covariance::PerPath, Covariance::Shared]
            } else {
                &[Covariance::PerPath]
            };
            for &cov in shared {
                let paths = if cov == Covariance::Shared {
                    16 * paths
                } else {
                    paths
                };
                group.throughput(Throughput::Elements(paths * steps as u64));
                let label = match cov {
                    Covariance::Shared => format!("{}/m{m}/shared", sampler.name),
                    Covariance::PerPath => format!("{}/m{m}", sampler.name),
                };
                let cfg = RunConfig {
                    closed_loop_covariance: cov,
                    ..RunConfig::new(sampler, paths, 1)
                };
                group.bench_function(label, |b| {
                    b.iter(|| black_box(s.visit(Run(cfg.clone()))));
                });
            }
        }
    }
    let s = scenario_with_observations("lorenz96-40-ekf.toml", 10);
    struct Riccati;
    impl ModelVisitor for Riccati {
        type Output = f64;
        fn visit<M: Model>(self, model: &M) -> f64 {
            let prior = cito_moments::Gaussian::initial(model.spec());
            let pred = cito_moments::predict(model, 0, &prior).unwrap();
            let up =
                cito_moments::update(model, 1, &pred.state, cito_moments::UpdateForm::CounterTerm)
                    .unwrap();
            up.state.mean[0]
        }
    }
    group.throughput(Throughput::Elements(1));
    group.bench_function("riccati-faer/m40", |b| {
        b.iter(|| black_box(s.visit(Riccati)));
    });
    group.finish();
}

criterion_group!(benches, samplers, dimensions);
criterion_main!(benches);
