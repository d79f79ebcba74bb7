//! The stream contract: the draws of path `i` depend only on `(seed, i)`.

use cito_paths::{
    BlockNormals, DOMAIN_AUX, DOMAIN_EXPECT, DOMAIN_INITIAL, DOMAIN_MIXTURE, DOMAIN_PATHS,
    DOMAIN_RESAMPLE, PathNormals, box_muller, scalar_stream, stream_state,
};
use rand::Rng;
use std::collections::HashSet;

/// Dimensions exercised by the call sequences below (odd ones drop a sin branch).
const MS: [usize; 9] = [1, 2, 3, 4, 7, 1, 7, 16, 5];

/// Per-path draws of `n` paths starting at `first`, one `Vec<f64>` per call, taken
/// from a single block.
fn block_draws(seed: u64, first: u64, n: usize) -> Vec<Vec<f64>> {
    let mut g = BlockNormals::new(seed, first, n);
    assert_eq!(g.n_paths(), n);
    assert_eq!(g.first_path(), first);
    MS.iter()
        .map(|&m| {
            let mut out = vec![f64::NAN; m * n];
            g.fill(m, &mut out);
            out
        })
        .collect()
}

fn bits(x: &[f64]) -> Vec<u64> {
    x.iter().map(|v| v.to_bits()).collect()
}

#[test]
fn block_equals_scalar_twin_bit_for_bit() {
    for &(seed, n) in &[
        (1u64, 37usize),
        (0xDEAD_BEEF, 8),
        (7, 1),
        (7, 600),
        (3, 263),
    ] {
        let draws = block_draws(seed, 0, n);
        for i in 0..n {
            let mut p = PathNormals::new(seed, i as u64);
            for (call, &m) in MS.iter().enumerate() {
                let mut want = vec![0.0; m];
                p.fill(m, &mut want);
                let got: Vec<f64> = (0..m).map(|c| draws[call][c * n + i]).collect();
                assert_eq!(
                    bits(&got),
                    bits(&want),
                    "seed {seed} n {n} path {i} call {call} m {m}"
                );
            }
        }
    }
}

#[test]
fn block_offset_and_splitting_do_not_matter() {
    let seed = 2024;
    let whole = block_draws(seed, 0, 37);
    let tail = block_draws(seed, 13, 24); // paths 13..37
    let head = block_draws(seed, 0, 13); // paths 0..13
    for (call, &m) in MS.iter().enumerate() {
        for c in 0..m {
            for i in 0..37 {
                let w = whole[call][c * 37 + i].to_bits();
                let other = if i < 13 {
                    head[call][c * 13 + i]
                } else {
                    tail[call][c * 24 + (i - 13)]
                };
                assert_eq!(w, other.to_bits(), "call {call} coord {c} path {i}");
            }
        }
    }
    // A block far out in path space agrees with scalar streams there.
    let first = u64::MAX - 20;
    let far = block_draws(seed, first, 11);
    for i in 0..11 {
        let mut p = PathNormals::new(seed, first + i as u64);
        let mut z = vec![0.0; MS[0]];
        p.fill(MS[0], &mut z);
        assert_eq!(far[0][i].to_bits(), z[0].to_bits());
    }
}

#[test]
fn raw_words_are_rand_xoshiro_streams() {
    let (seed, first, n, k) = (99u64, 5u64, 21usize, 40usize);
    let mut g = BlockNormals::new(seed, first, n);
    let mut out = vec![0u64; k * n];
    g.fill_raw(k, &mut out);
    let mut normals = vec![0.0; 2 * n];
    g.fill(2, &mut normals);
    for i in 0..n {
        let mut r = scalar_stream(seed, DOMAIN_PATHS, first + i as u64);
        let mut p = PathNormals::new(seed, first + i as u64);
        for c in 0..k {
            let w = r.next_u64();
            assert_eq!(out[c * n + i], w);
            assert_eq!(p.next_u64(), w);
        }
        // The next pair of normals is box_muller of the next two words.
        let (z0, z1) = box_muller(r.next_u64(), r.next_u64());
        assert_eq!(normals[i].to_bits(), z0.to_bits());
        assert_eq!(normals[n + i].to_bits(), z1.to_bits());
    }
}

/// Golden values: these exact bits must come out on every platform and CPU
/// (x86-64 baseline, x86-64-v3, AVX-512, aarch64), in debug and release builds.
#[test]
fn golden_bits() {
    let s = stream_state(42, DOMAIN_PATHS, 0);
    let mut p = PathNormals::new(42, 0);
    let mut z = [0.0; 3];
    p.fill(3, &mut z);
    let got = (s, z.map(f64::to_bits));
    println!("golden: {got:#x?}");
    assert_eq!(got, GOLDEN);
}

const GOLDEN: ([u64; 4], [u64; 3]) = (
    [
        0x0004_3c86_66b6_1834,
        0x767f_229d_b581_f7e1,
        0xae37_34d6_5e40_6efc,
        0x29d9_9dc0_8a14_0696,
    ],
    // -0.374935814984..., 1.952294584096..., -2.238168370168...
    [
        0xbfd7_fef2_c9dd_57e7,
        0x3fff_3c99_3eed_9bf1,
        0xc001_e7c4_d186_8743,
    ],
);

#[test]
fn streams_are_distinct() {
    let mut seen = HashSet::new();
    for seed in [0u64, 1, 2, u64::MAX] {
        for domain in [
            DOMAIN_PATHS,
            DOMAIN_RESAMPLE,
            DOMAIN_INITIAL,
            DOMAIN_AUX,
            DOMAIN_EXPECT,
            DOMAIN_MIXTURE,
        ] {
            for idx in 0..20_000u64 {
                let s = stream_state(seed, domain, idx);
                assert_ne!(s, [0; 4]);
                assert!(seen.insert(s), "state collision at {seed} {domain} {idx}");
            }
        }
    }
    // Neighbouring paths / seeds give different first normals.
    let first = |seed, path| {
        let mut z = [0.0; 2];
        PathNormals::new(seed, path).fill(2, &mut z);
        z
    };
    assert_ne!(first(1, 0), first(1, 1));
    assert_ne!(first(1, 0), first(2, 0));
    assert_ne!(
        scalar_stream(1, DOMAIN_RESAMPLE, 0).next_u64(),
        scalar_stream(1, DOMAIN_PATHS, 0).next_u64()
    );
}

#[test]
fn degenerate_sizes() {
    let mut g = BlockNormals::new(1, 0, 0);
    g.fill(3, &mut []);
    let mut g = BlockNormals::new(1, 0, 5);
    g.fill(0, &mut []);
    // m = 0 consumes nothing.
    let mut z = [0.0; 5];
    g.fill(1, &mut z);
    let mut p = PathNormals::new(1, 4);
    let mut w = [0.0];
    p.fill(1, &mut w);
    assert_eq!(z[4], w[0]);
}

#[test]
#[should_panic(expected = "m * n_paths")]
fn wrong_output_length_panics() {
    let mut g = BlockNormals::new(1, 0, 5);
    let mut out = vec![0.0; 9];
    g.fill(2, &mut out);
}
