//! Seeded, per-index random streams: key derivation and hand-written xoshiro256++.
//!
//! Every stream is a xoshiro256++ generator whose 256-bit starting state is a
//! pure function of `(seed, domain, index)`; see [`stream_state`].

use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// Domain tag of the per-path Brownian noise streams (index = global path id).
pub const DOMAIN_PATHS: u64 = 0;
/// Domain tag of resampling uniforms (index = step, or any other per-event key).
pub const DOMAIN_RESAMPLE: u64 = 1;
/// Domain tag of draws used to sample initial states (index = global path id).
pub const DOMAIN_INITIAL: u64 = 2;
/// Domain tag for auxiliary streams (diagnostics, bootstrap, tests, ...).
pub const DOMAIN_AUX: u64 = 3;
/// Domain tag of the free paths of backward expectations (`cito expect`; index =
/// start point · 2⁴⁰ + path).
pub const DOMAIN_EXPECT: u64 = 4;
/// Domain tag of the guided proposal's defensive-mixture uniforms (index = global path
/// id, i.e. the particle's slot).
pub const DOMAIN_MIXTURE: u64 = 5;
/// Domain tag of the tempered weighted sampler's move draws (index = global path id,
/// i.e. the particle's slot).
pub const DOMAIN_MOVES: u64 = 6;
/// Domain tag of the resampling uniforms between tempering increments (index =
/// `(step << 32) | increment`).
pub const DOMAIN_TEMPER: u64 = 7;

/// The SplitMix64 increment (the 64-bit golden ratio).
const GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64's output function (Stafford's "mix13"); a bijection of `u64`.
#[inline]
const fn mix13(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// SplitMix64 (Steele, Lea & Flood; Vigna's `splitmix64.c`) as a function: the output
/// of the generator whose state before the step is `x`, i.e. `mix13(x + γ)` with
/// `γ = 0x9E37_79B9_7F4A_7C15`. A bijection of `u64`.
///
/// This is the workspace's one SplitMix64: [`stream_state`] is built on it (its key is
/// `mix13(splitmix64(seed) ^ …)` and its four words are `splitmix64` of four
/// consecutive SplitMix64 states), and other crates use it to derive seeds (e.g.
/// `cito-validate`'s replicate seeds). `splitmix64(0) = 0xE220_A839_7B1D_CDAF`, the
/// first output of `splitmix64.c` seeded with 0.
#[inline]
pub const fn splitmix64(x: u64) -> u64 {
    mix13(x.wrapping_add(GAMMA))
}

/// MurmurHash3's 64-bit finaliser; a second, unrelated bijection of `u64`.
#[inline]
const fn fmix64(mut z: u64) -> u64 {
    z ^= z >> 33;
    z = z.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    z ^= z >> 33;
    z = z.wrapping_mul(0xC4CE_B9FE_1A85_EC53);
    z ^ (z >> 33)
}

/// Xoshiro256++ starting state of stream `index` in domain `domain` of run `seed`.
///
/// Derivation: a 64-bit key `k = mix13(mix13(seed + γ) ^ fmix64(domain + 2γ))`
/// identifies `(seed, domain)`; the SplitMix64 generator started at
/// `k ^ fmix64(index)` then yields the four state words (`s[i] = mix13(x + (i+1)γ)`).
///
/// Properties:
/// * for fixed `(seed, domain)` the map `index -> state` is injective (the first
///   word is a bijection of `index`), so two paths of one run never share a state;
/// * distinct `(seed, domain)` pairs give unrelated keys, and the starting points are
///   spread pseudo-randomly over the 2^256 - 1 period, so streams do not overlap in
///   practice (any two of `L`-long streams overlap with probability about
///   `2 L / 2^256`);
/// * the all-zero state (invalid for xoshiro) is unreachable: the four words are
///   `mix13` of four distinct inputs, and `mix13` is a bijection with a single preimage of 0.
pub fn stream_state(seed: u64, domain: u64, index: u64) -> [u64; 4] {
    let key = mix13(splitmix64(seed) ^ fmix64(domain.wrapping_add(GAMMA << 1)));
    let mut x = key ^ fmix64(index);
    let mut s = [0u64; 4];
    for w in &mut s {
        *w = splitmix64(x);
        x = x.wrapping_add(GAMMA);
    }
    s
}

/// A [`rand_xoshiro::Xoshiro256PlusPlus`] started at [`stream_state`]`(seed, domain, index)`.
///
/// Meant for non-hot-loop consumers (resampling uniforms keyed by step, initial-state
/// sampling, ...). Its `next_u64` sequence is exactly the one [`PathNormals::next_u64`]
/// and [`BlockNormals::fill_raw`] produce for the same key.
///
/// [`PathNormals::next_u64`]: crate::PathNormals::next_u64
/// [`BlockNormals::fill_raw`]: crate::BlockNormals::fill_raw
pub fn scalar_stream(seed: u64, domain: u64, index: u64) -> Xoshiro256PlusPlus {
    let s = stream_state(seed, domain, index);
    let mut bytes = [0u8; 32];
    for (chunk, w) in bytes.chunks_exact_mut(8).zip(s) {
        chunk.copy_from_slice(&w.to_le_bytes());
    }
    // The state is never all-zero (see `stream_state`), so `from_seed` takes it verbatim.
    Xoshiro256PlusPlus::from_seed(bytes)
}

/// One scalar xoshiro256++ step on a raw state (identical to `rand_xoshiro`).
#[inline(always)]
pub(crate) fn xoshiro_next(s: &mut [u64; 4]) -> u64 {
    let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
    let t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = s[3].rotate_left(45);
    result
}

/// One xoshiro256++ step for every generator of a structure-of-arrays slice set.
#[inline(always)]
pub(crate) fn xoshiro_words(
    s0: &mut [u64],
    s1: &mut [u64],
    s2: &mut [u64],
    s3: &mut [u64],
    out: &mut [u64],
) {
    let n = out.len();
    let (s0, s1, s2, s3) = (&mut s0[..n], &mut s1[..n], &mut s2[..n], &mut s3[..n]);
    for i in 0..n {
        let mut s = [s0[i], s1[i], s2[i], s3[i]];
        out[i] = xoshiro_next(&mut s);
        s0[i] = s[0];
        s1[i] = s[1];
        s2[i] = s[2];
        s3[i] = s[3];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn scalar_step_matches_rand_xoshiro() {
        for idx in 0..50u64 {
            let mut s = stream_state(7, DOMAIN_PATHS, idx);
            let mut r = scalar_stream(7, DOMAIN_PATHS, idx);
            for _ in 0..1000 {
                assert_eq!(xoshiro_next(&mut s), r.next_u64());
            }
        }
    }

    #[test]
    fn slice_steps_match_rand_xoshiro() {
        const N: usize = 19;
        let mut st = [[0u64; N]; 4];
        let mut refs = Vec::new();
        for i in 0..N {
            let s = stream_state(99, DOMAIN_RESAMPLE, 1000 + i as u64);
            for w in 0..4 {
                st[w][i] = s[w];
            }
            refs.push(scalar_stream(99, DOMAIN_RESAMPLE, 1000 + i as u64));
        }
        let [mut s0, mut s1, mut s2, mut s3] = st;
        let mut a = [0u64; N];
        for _ in 0..500 {
            xoshiro_words(&mut s0, &mut s1, &mut s2, &mut s3, &mut a);
            for i in 0..N {
                assert_eq!(a[i], refs[i].next_u64());
            }
        }
    }

    #[test]
    fn mixers_are_bijective_on_samples() {
        // Spot check: distinct inputs map to distinct outputs, 0 -> 0 only for mix13(0).
        let mut seen = std::collections::HashSet::new();
        for i in 0..100_000u64 {
            assert!(seen.insert(mix13(i)));
        }
        assert_eq!(mix13(0), 0);
        assert_eq!(fmix64(0), 0);
    }

    #[test]
    fn splitmix64_is_the_reference_generator() {
        // Vigna's splitmix64.c seeded with 0 (and rand_core's `seed_from_u64` state
        // expansion): first outputs 0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4.
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(splitmix64(0x9E37_79B9_7F4A_7C15), 0x6E78_9E6A_A1B9_65F4);
        // The former open-coded form of the key and words.
        let (seed, index) = (12_345u64, 678u64);
        let key =
            mix13(mix13(seed.wrapping_add(GAMMA)) ^ fmix64(DOMAIN_AUX.wrapping_add(GAMMA << 1)));
        let mut x = key ^ fmix64(index);
        let mut s = [0u64; 4];
        for w in &mut s {
            x = x.wrapping_add(GAMMA);
            *w = mix13(x);
        }
        assert_eq!(stream_state(seed, DOMAIN_AUX, index), s);
    }
}
