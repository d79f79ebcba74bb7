//! Throughput of the standard-normal generators, in normals per second.
//!
//! `cargo bench -p cito-paths --bench normals`

use std::hint::black_box;

use cito_paths::{BlockNormals, PathNormals, math};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

const SEED: u64 = 0x5EED;

/// One step for `n` paths: the vectorised block generator.
fn bench_block(c: &mut Criterion) {
    let mut g = c.benchmark_group("block_fill");
    for &(n, m) in &[
        (4096usize, 2usize),
        (4096, 4),
        (4096, 1),
        (1024, 16),
        (100_000, 2),
    ] {
        let mut gen_ = BlockNormals::new(SEED, 0, n);
        let mut out = vec![0.0; n * m];
        g.throughput(Throughput::Elements((n * m) as u64));
        g.bench_function(format!("n{n}_m{m}"), |b| {
            b.iter(|| {
                gen_.fill(m, &mut out);
                black_box(&out);
            })
        });
    }
    g.finish();
}

/// The same draws path by path through the scalar twin (same arithmetic, no SIMD).
fn bench_scalar(c: &mut Criterion) {
    let mut g = c.benchmark_group("scalar_fill");
    for &(n, m) in &[(4096usize, 2usize), (4096, 4)] {
        let mut gens: Vec<PathNormals> = (0..n as u64).map(|p| PathNormals::new(SEED, p)).collect();
        let mut out = vec![0.0; n * m];
        let mut tmp = vec![0.0; m];
        g.throughput(Throughput::Elements((n * m) as u64));
        g.bench_function(format!("n{n}_m{m}"), |b| {
            b.iter(|| {
                for (i, p) in gens.iter_mut().enumerate() {
                    p.fill(m, &mut tmp);
                    for (c, &z) in tmp.iter().enumerate() {
                        out[c * n + i] = z;
                    }
                }
                black_box(&out);
            })
        });
    }
    g.finish();
}

/// Reference point: scalar Box–Muller with std's (libm) `ln`, `sin_cos`, not reproducible.
fn bench_std_libm(c: &mut Criterion) {
    let mut g = c.benchmark_group("scalar_std_libm");
    let n = 4096usize;
    let mut gens: Vec<_> = (0..n as u64)
        .map(|p| cito_paths::scalar_stream(SEED, 0, p))
        .collect();
    let mut out = vec![0.0; 2 * n];
    g.throughput(Throughput::Elements((2 * n) as u64));
    g.bench_function("n4096_m2", |b| {
        b.iter(|| {
            use rand::Rng;
            for (i, r) in gens.iter_mut().enumerate() {
                let u1 = math::unit_open0(r.next_u64());
                let u2 = math::unit_closed0(r.next_u64());
                let rad = (-2.0 * u1.ln()).sqrt();
                let (s, co) = (std::f64::consts::TAU * u2).sin_cos();
                out[i] = rad * co;
                out[n + i] = rad * s;
            }
            black_box(&out);
        })
    });
    g.finish();
}

/// Reference point: `rand_distr`'s ziggurat `StandardNormal` on one xoshiro256++
/// stream (fast, but its draws depend on how many words each rejection consumed, so
/// it cannot give per-path streams independent of the packing).
fn bench_rand_distr(c: &mut Criterion) {
    use rand_distr::{Distribution, StandardNormal};
    let mut g = c.benchmark_group("rand_distr_ziggurat");
    for &(n, m) in &[(4096usize, 2usize), (4096, 4)] {
        let mut rng = cito_paths::scalar_stream(SEED, 0, 0);
        let mut out = vec![0.0; n * m];
        g.throughput(Throughput::Elements((n * m) as u64));
        g.bench_function(format!("n{n}_m{m}"), |b| {
            b.iter(|| {
                for z in out.iter_mut() {
                    *z = StandardNormal.sample(&mut rng);
                }
                black_box(&out);
            })
        });
    }
    g.finish();
}

criterion_group!(
    benches,
    bench_block,
    bench_scalar,
    bench_std_libm,
    bench_rand_distr
);
criterion_main!(benches);
