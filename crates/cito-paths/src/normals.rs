//! Standard-normal generators: the 8-lane block generator and its scalar twin.

use crate::LANES;
use crate::math::{box_muller, ln_finish, ln_reduce, sincos_finish, sincos_reduce, unit_open0};
use crate::stream::{DOMAIN_PATHS, stream_state, xoshiro_next, xoshiro_words};

/// Paths per inner chunk of [`BlockNormals::fill`] (the size of the sink for an odd
/// dimension's last sin branch).
const CHUNK: usize = 256;

/// One Box–Muller pair for every path of a chunk in one pass: two xoshiro256++ steps
/// per generator, `u1`, `u2`, `r = sqrt(-2 ln u1)`, `sincos(2π u2)` and the products
/// `zc = r cos`, `zs = r sin`, each lane's values in registers from the state words to
/// the normals (the halves of `ln` and `sincos` composed, which gives the bits of
/// [`box_muller`]).
///
/// `s0..s3` are the chunk's state slices, `zc.len()` real paths.
#[inline(always)]
fn pass_pair(
    s0: &mut [u64],
    s1: &mut [u64],
    s2: &mut [u64],
    s3: &mut [u64],
    zc: &mut [f64],
    zs: &mut [f64],
) {
    let n = zc.len();
    let (s0, s1, s2, s3) = (&mut s0[..n], &mut s1[..n], &mut s2[..n], &mut s3[..n]);
    let zs = &mut zs[..n];
    for j in 0..n {
        let mut st = [s0[j], s1[j], s2[j], s3[j]];
        let a = xoshiro_next(&mut st);
        let b = xoshiro_next(&mut st);
        (s0[j], s1[j], s2[j], s3[j]) = (st[0], st[1], st[2], st[3]);
        let (k, f, s) = ln_reduce(unit_open0(a));
        let (x, idx) = sincos_reduce(b);
        let r = (-2.0 * ln_finish(k, f, s)).sqrt();
        let (sn, cs) = sincos_finish(x, idx);
        zc[j] = r * cs;
        zs[j] = r * sn;
    }
}

/// Standard normals for the contiguous range of paths `[first_path, first_path + n_paths)`.
///
/// Path `first_path + i` is served by xoshiro256++ lane `i % LANES` of group
/// `i / LANES`, started at [`stream_state`]`(seed, DOMAIN_PATHS, first_path + i)`. The
/// padding lanes of the last group (if `n_paths` is not a multiple of [`LANES`]) hold
/// the streams of the following path ids and are never stepped or read; lanes never
/// interact, so they cannot influence the real paths.
#[derive(Clone, Debug)]
pub struct BlockNormals {
    seed: u64,
    first_path: u64,
    n_paths: usize,
    s0: Vec<[u64; LANES]>,
    s1: Vec<[u64; LANES]>,
    s2: Vec<[u64; LANES]>,
    s3: Vec<[u64; LANES]>,
    /// Sink for the sin branch of the last pair when `m` is odd (contents
    /// meaningless; kept so that a call does not zero a stack buffer).
    spare: Box<[f64; CHUNK]>,
}

impl BlockNormals {
    /// Streams for paths `first_path .. first_path + n_paths` of run `seed`.
    pub fn new(seed: u64, first_path: u64, n_paths: usize) -> Self {
        Self::in_domain(seed, DOMAIN_PATHS, first_path, n_paths)
    }

    /// Like [`new`](Self::new) with the streams of another domain: path
    /// `first_path + i` is served by [`stream_state`]`(seed, domain, first_path + i)`.
    /// [`new`](Self::new) is `in_domain(seed, DOMAIN_PATHS, …)`.
    pub fn in_domain(seed: u64, domain: u64, first_path: u64, n_paths: usize) -> Self {
        let groups = n_paths.div_ceil(LANES);
        let mut s0 = vec![[0u64; LANES]; groups];
        let mut s1 = s0.clone();
        let mut s2 = s0.clone();
        let mut s3 = s0.clone();
        for g in 0..groups {
            for l in 0..LANES {
                let path = first_path.wrapping_add((g * LANES + l) as u64);
                let s = stream_state(seed, domain, path);
                s0[g][l] = s[0];
                s1[g][l] = s[1];
                s2[g][l] = s[2];
                s3[g][l] = s[3];
            }
        }
        Self {
            seed,
            first_path,
            n_paths,
            s0,
            s1,
            s2,
            s3,
            spare: Box::new([0.0; CHUNK]),
        }
    }

    /// Number of (real) paths in the block.
    pub fn n_paths(&self) -> usize {
        self.n_paths
    }

    /// Global id of the block's first path.
    pub fn first_path(&self) -> u64 {
        self.first_path
    }

    /// The run seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// One step's `N(0, I_m)` draws for every path of the block.
    ///
    /// `out.len()` must be `m * n_paths`; the layout is coordinate-major:
    /// `out[c * n_paths + i]` is coordinate `c` of path `first_path + i`. Each path
    /// consumes `ceil(m / 2)` Box–Muller pairs (two words each) from its own stream;
    /// pair `j` gives coordinate `2j` (cos branch) and `2j + 1` (sin branch, dropped
    /// when `2j + 1 == m`).
    ///
    /// # Panics
    /// If `out.len() != m * n_paths`.
    pub fn fill(&mut self, m: usize, out: &mut [f64]) {
        let n = self.n_paths;
        assert_eq!(
            out.len(),
            m * n,
            "BlockNormals::fill: out.len() must be m * n_paths"
        );
        let pairs = m.div_ceil(2);
        if pairs == 0 || n == 0 {
            return;
        }
        let s0 = self.s0.as_flattened_mut();
        let s1 = self.s1.as_flattened_mut();
        let s2 = self.s2.as_flattened_mut();
        let s3 = self.s3.as_flattened_mut();
        let mut p0 = 0;
        while p0 < n {
            let len = CHUNK.min(n - p0);
            let st = p0..p0 + len;
            for j in 0..pairs {
                let c = 2 * j;
                let row = &mut out[c * n..];
                let (zc, zs) = if c + 1 < m {
                    let (rc, rs) = row.split_at_mut(n);
                    (&mut rc[st.clone()], &mut rs[st.clone()])
                } else {
                    (&mut row[st.clone()], &mut self.spare[..len])
                };
                pass_pair(
                    &mut s0[st.clone()],
                    &mut s1[st.clone()],
                    &mut s2[st.clone()],
                    &mut s3[st.clone()],
                    zc,
                    zs,
                );
            }
            p0 += len;
        }
    }

    /// `k` raw 64-bit words per path, coordinate-major like [`fill`](Self::fill):
    /// `out[c * n_paths + i]` is the `c`-th next word of path `first_path + i`'s stream.
    ///
    /// Shares the streams with `fill` (a pair of normals costs two words), and equals
    /// [`scalar_stream`](crate::scalar_stream)`(seed, DOMAIN_PATHS, path)`'s `next_u64`.
    ///
    /// # Panics
    /// If `out.len() != k * n_paths`.
    pub fn fill_raw(&mut self, k: usize, out: &mut [u64]) {
        let n = self.n_paths;
        assert_eq!(
            out.len(),
            k * n,
            "BlockNormals::fill_raw: out.len() must be k * n_paths"
        );
        let s0 = self.s0.as_flattened_mut();
        let s1 = self.s1.as_flattened_mut();
        let s2 = self.s2.as_flattened_mut();
        let s3 = self.s3.as_flattened_mut();
        for c in 0..k {
            xoshiro_words(
                &mut s0[..n],
                &mut s1[..n],
                &mut s2[..n],
                &mut s3[..n],
                &mut out[c * n..(c + 1) * n],
            );
        }
    }
}

/// The scalar twin of [`BlockNormals`] for a single path: bit-identical draws.
#[derive(Clone, Debug)]
pub struct PathNormals {
    s: [u64; 4],
}

impl PathNormals {
    /// The noise stream of path `path` of run `seed`.
    pub fn new(seed: u64, path: u64) -> Self {
        Self {
            s: stream_state(seed, DOMAIN_PATHS, path),
        }
    }

    /// One step's `N(0, I_m)` draw for this path into `out` (`out.len() == m`), the same
    /// values [`BlockNormals::fill`] gives this path.
    pub fn fill(&mut self, m: usize, out: &mut [f64]) {
        assert_eq!(out.len(), m, "PathNormals::fill: out.len() must be m");
        for j in 0..m.div_ceil(2) {
            let a = xoshiro_next(&mut self.s);
            let b = xoshiro_next(&mut self.s);
            let (zc, zs) = box_muller(a, b);
            out[2 * j] = zc;
            if 2 * j + 1 < m {
                out[2 * j + 1] = zs;
            }
        }
    }

    /// The next raw word of the stream (see [`BlockNormals::fill_raw`]).
    pub fn next_u64(&mut self) -> u64 {
        xoshiro_next(&mut self.s)
    }
}
