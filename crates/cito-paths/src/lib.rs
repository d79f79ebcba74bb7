//! Per-path seeded random streams and a fast, bit-reproducible standard-normal
//! generator for structure-of-arrays path blocks.
//!
//! # Stream contract
//!
//! The noise of path `i` of a run depends only on `(seed, i)`: never on the block
//! size, on where a block starts, on how paths are packed into SIMD lanes, or on the
//! number of threads. Concretely, path `i` owns the xoshiro256++ stream started at
//! [`stream_state`]`(seed, DOMAIN_PATHS, i)`, and each call of
//! [`BlockNormals::fill`] / [`PathNormals::fill`] with dimension `m` consumes exactly
//! `ceil(m / 2)` Box–Muller pairs (`2 ceil(m / 2)` words) of that stream. So a block
//! `[0, 37)`, two blocks `[0, 13)` + `[13, 37)`, and 37 scalar [`PathNormals`] all
//! produce the same bits for every path. Other consumers get their own domain
//! ([`DOMAIN_RESAMPLE`], [`DOMAIN_INITIAL`], [`DOMAIN_AUX`], [`DOMAIN_EXPECT`]) and index (e.g. the
//! step), through [`scalar_stream`].
//!
//! ```
//! use cito_paths::{BlockNormals, PathNormals};
//!
//! let (seed, m, n) = (42, 3, 100);
//! // One step of 3-dimensional noise for paths 1000..1100, coordinate-major.
//! let mut block = BlockNormals::new(seed, 1000, n);
//! let mut dw = vec![0.0; m * n];
//! block.fill(m, &mut dw);
//! // Path 1017 on its own gets exactly the same numbers.
//! let mut one = PathNormals::new(seed, 1017);
//! let mut z = [0.0; 3];
//! one.fill(m, &mut z);
//! for c in 0..m {
//!     assert_eq!(dw[c * n + 17].to_bits(), z[c].to_bits());
//! }
//! ```
//!
//! Stream states come from SplitMix64 ([`splitmix64`], the workspace's one copy)
//! started at a mix of `(seed, domain, index)`:
//! injective in `index` for a given `(seed, domain)`, never the all-zero state, and
//! spread pseudo-randomly over the 2^256 − 1 period, so streams do not overlap in
//! practice.
//!
//! # Method
//!
//! Box–Muller ([`box_muller`]): from two words `a`, `b`,
//! `u1 = ((a >> 11) + 1) 2^-53` in (0, 1], `u2 = (b >> 11) 2^-53` in [0, 1),
//! `r = sqrt(-2 ln u1)`, `(z0, z1) = (r cos 2πu2, r sin 2πu2)`. Both uniforms are
//! built exactly from bit patterns (x86-64-v3 has no vector `u64 -> f64` convert).
//!
//! * `ln` ([`math::ln`]): `u1 = 2^k m`, `m` in [√½, √2), by bit arithmetic (exact),
//!   then fdlibm's `e_log.c` scheme, `ln m = f - f²/2 + s (f²/2 + R(s²))` with
//!   `s = f / (2 + f)` and its degree-14 minimax `R`, evaluated in Estrin form.
//! * `sincos(2πu2)` ([`math::sincos_2pi`]): exact reduction on `u2` itself: the
//!   nearest 1/1024 turn `i` and the remainder `u2 - i/1024` are integer fields of
//!   `b >> 11`; only `x = 2π (u2 - i/1024)`, |x| ≤ π/1024, is rounded (once). Short
//!   Taylor polynomials give `sin x` and `cos x − 1`, and angle addition with a
//!   1024-entry table of correctly rounded `(sin, cos)(2πi/1024)` — computed in
//!   double-double by `const` evaluation, hence identical on every platform — gives
//!   the result. (A table-free variant with quadrant reduction and fdlibm's
//!   `k_sin`/`k_cos` kernels, [`math::sincos_2pi_poly`], is ~15% slower in the block
//!   generator.)
//!
//! Measured accuracy (tests `tests/accuracy.rs`, > 4.8·10^6 inputs each including
//! u1 = 2^-53, u1 = 1 and every reduction boundary, against double-double
//! references): `ln` ≤ 0.90 ulp, `sin(2πu)` ≤ 2.09 ulp, `cos(2πu)` ≤ 1.94 ulp
//! (`sincos_2pi_poly`: 1.81 / 1.82 ulp).
//!
//! [`BlockNormals`] keeps the xoshiro256++ states in SoA form, [`LANES`] paths per
//! group, and runs chunks of 256 paths through three branch-free passes: (1) two
//! xoshiro steps plus the exact reductions of `u1` and `u2`, (2) the `ln`
//! polynomial, (3) `sqrt`, `sincos` and the products, written into the
//! coordinate-major output. Each pass is a counted loop over L1-resident arrays that
//! LLVM auto-vectorises (4 × f64 per AVX2 register with `x86-64-v3`); splitting the
//! long `ln → sqrt` dependency chain into passes keeps more iterations in flight and
//! is ~20% faster than one fused loop. Intermediates cross passes through memory
//! unchanged, so the split changes no bit.
//!
//! # Bit-reproducibility across CPUs
//!
//! Every floating-point operation is an IEEE-754 binary64 `+ − × ÷ √` or an explicit
//! fused multiply-add (`mul_add`), each correctly rounded by every conforming
//! implementation, whether scalar or vector (an FMA instruction where the CPU has one,
//! libm's exact `fma` otherwise); Rust never contracts `a * b + c` into a fused
//! multiply-add unless asked, and this crate asks only by `mul_add`. Argument reduction is exact integer work, the `sincos`
//! table is fixed at compile time, and no libm function is called. Hence results are
//! identical for `target-cpu=x86-64`, `x86-64-v3`, AVX-512 machines and aarch64,
//! in debug and release builds, and the scalar [`PathNormals`] equals the vectorised
//! [`BlockNormals`] bit for bit (tests `tests/reproducibility.rs`, including
//! golden bit patterns).
//!
//! # Speed
//!
//! `cargo bench -p cito-paths --bench normals` (criterion, `Throughput` = normals) on
//! the project machine (a 2-vCPU Intel Xeon of the Sapphire Rapids generation or
//! newer, `target-cpu=x86-64-v3`, rustc 1.95; the vCPUs are shared, so expect ±10%):
//!
//! | generator | ns / normal |
//! | --- | --- |
//! | `BlockNormals::fill`, 4096 paths, m = 2, 4 or 16 | 1.60 – 1.65 (≈ 610 M/s per core) |
//! | `BlockNormals::fill`, 10^5 paths, m = 2 (state + output beyond L2) | 1.78 |
//! | `BlockNormals::fill`, 4096 paths, m = 1 (sin branch discarded) | 3.3 |
//! | `PathNormals::fill` path by path (same arithmetic, scalar) | 5.6 – 6.1 |
//! | scalar Box–Muller with std's `ln` and `sin_cos` (not reproducible) | 16.4 |

#![warn(missing_docs)]

mod block;
pub mod math;
mod normals;
pub mod simd;
mod stream;
mod table;

pub use block::PathBlock;
pub use math::box_muller;
pub use normals::{BlockNormals, PathNormals};
pub use stream::{
    DOMAIN_AUX, DOMAIN_EXPECT, DOMAIN_INITIAL, DOMAIN_MIXTURE, DOMAIN_MOVES, DOMAIN_PATHS,
    DOMAIN_RESAMPLE, DOMAIN_TEMPER, scalar_stream, splitmix64, stream_state,
};

/// SIMD width of [`BlockNormals`]: paths per group of xoshiro256++ states.
pub const LANES: usize = 8;
