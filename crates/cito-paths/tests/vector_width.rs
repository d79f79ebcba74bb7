//! The block normal generator gives the same bits at either vector width
//! (`cito_paths::simd`): the AVX-512 copy of its loops against the x86-64-v3 copy, for
//! block sizes that leave every kind of remainder (lanes, chunks) and odd and even
//! dimensions. Deterministic (no α); the twin is the same comparison against another
//! seed, which must differ.

use cito_paths::BlockNormals;
use cito_paths::simd::force_wide;

fn draws(seed: u64, first: u64, n: usize, m: usize, steps: usize) -> Vec<u64> {
    let mut block = BlockNormals::new(seed, first, n);
    let mut out = vec![0.0; m * n];
    let mut bits = Vec::with_capacity(steps * m * n);
    for _ in 0..steps {
        block.fill(m, &mut out);
        bits.extend(out.iter().map(|z| z.to_bits()));
    }
    bits
}

#[test]
fn normals_do_not_depend_on_the_vector_width() {
    for &(n, m) in &[(1, 1), (7, 2), (128, 2), (257, 3), (1000, 2), (4096, 5)] {
        assert!(force_wide(false));
        let narrow = draws(11, 977, n, m, 3);
        let other_seed = draws(12, 977, n, m, 3);
        assert_ne!(
            narrow, other_seed,
            "n = {n}, m = {m}: seeds 11 and 12 agree"
        );
        if !force_wide(true) {
            eprintln!("no AVX-512 on this CPU: only the narrow copy runs");
            return;
        }
        let wide = draws(11, 977, n, m, 3);
        let first_diff = narrow.iter().zip(&wide).position(|(a, b)| a != b);
        assert_eq!(first_diff, None, "n = {n}, m = {m}: first differing draw");
    }
}
