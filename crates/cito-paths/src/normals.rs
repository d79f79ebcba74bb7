//! Standard-normal generators: the 8-lane block generator and its scalar twin.

use crate::LANES;
use crate::math::{box_muller, ln_finish, ln_reduce, sincos_finish, sincos_reduce, unit_open0};
use crate::stream::{DOMAIN_PATHS, stream_state, xoshiro_next, xoshiro_words};

/// Paths per inner chunk: the chunk's intermediate arrays stay in L1.
const CHUNK: usize = 256;

/// Per-chunk intermediate arrays of the Box–Muller pipeline, kept with the block (on
/// the heap) so that a call to [`BlockNormals::fill`] does not zero ~14 kB of stack.
#[derive(Clone)]
struct Scratch {
    /// `ln` reduction of `u1`: exponent, `f`, `s = f / (2 + f)`.
    k: [f64; CHUNK],
    f: [f64; CHUNK],
    s: [f64; CHUNK],
    /// `-2 ln u1`.
    l: [f64; CHUNK],
    /// `sincos` reduction of `u2`: remainder angle and table offset.
    x: [f64; CHUNK],
    i: [u64; CHUNK],
    /// Sink for the sin branch of the last pair when `m` is odd.
    spare: [f64; CHUNK],
}

impl std::fmt::Debug for Scratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Scratch")
    }
}

impl Scratch {
    fn new() -> Self {
        Self {
            k: [0.0; CHUNK],
            f: [0.0; CHUNK],
            s: [0.0; CHUNK],
            l: [0.0; CHUNK],
            x: [0.0; CHUNK],
            i: [0; CHUNK],
            spare: [0.0; CHUNK],
        }
    }
}

/// Pass 1 for one chunk: two xoshiro256++ steps per generator (`a`, `b`), then the
/// reductions `ln_reduce(u1(a))` and `sincos_reduce(b)` into the scratch arrays.
///
/// `s0..s3` are the chunk's state slices (length `n`, padding lanes included).
#[inline(always)]
fn pass_draw_reduce(
    s0: &mut [u64],
    s1: &mut [u64],
    s2: &mut [u64],
    s3: &mut [u64],
    sc: &mut Scratch,
) {
    let n = s0.len();
    let (s1, s2, s3) = (&mut s1[..n], &mut s2[..n], &mut s3[..n]);
    let (k, f, s) = (&mut sc.k[..n], &mut sc.f[..n], &mut sc.s[..n]);
    let (x, idx) = (&mut sc.x[..n], &mut sc.i[..n]);
    for j in 0..n {
        let mut st = [s0[j], s1[j], s2[j], s3[j]];
        let a = xoshiro_next(&mut st);
        let b = xoshiro_next(&mut st);
        (s0[j], s1[j], s2[j], s3[j]) = (st[0], st[1], st[2], st[3]);
        (k[j], f[j], s[j]) = ln_reduce(unit_open0(a));
        (x[j], idx[j]) = sincos_reduce(b);
    }
}

/// Passes 2 and 3 for one chunk: `l = -2 ln u1`, then `r = sqrt(l)`, `sincos` and
/// the products `zc = r cos`, `zs = r sin` (`zc.len()` real paths; `zs = None`: the
/// sin branch goes to the scratch's sink).
///
/// (One fused pass from the state words to the normals saves ~2 instructions per
/// pair but is ~15 % slower in wall time: its dependency chain through the division
/// of `ln_reduce` and the square root is longer than the out-of-order window covers.)
#[inline(always)]
fn pass_finish(sc: &mut Scratch, zc: &mut [f64], zs: Option<&mut [f64]>) {
    let n = zc.len();
    let Scratch {
        k,
        f,
        s,
        l,
        x,
        i: idx,
        spare,
    } = sc;
    let zs = match zs {
        Some(zs) => &mut zs[..n],
        None => &mut spare[..n],
    };
    let (k, f, s, l) = (&k[..n], &f[..n], &s[..n], &mut l[..n]);
    for j in 0..n {
        l[j] = -2.0 * ln_finish(k[j], f[j], s[j]);
    }
    let (x, idx) = (&x[..n], &idx[..n]);
    for j in 0..n {
        let r = l[j].sqrt();
        let (sn, cs) = sincos_finish(x[j], idx[j]);
        zc[j] = r * cs;
        zs[j] = r * sn;
    }
}

crate::multiversion! {
    /// The chunks of [`BlockNormals::fill`]: `pairs = ceil(m / 2)` pairs per path for
    /// the `n = out.len() / m` paths whose xoshiro words are `s0..s3` (padding lanes
    /// included), compiled for both vector widths ([`crate::simd`]).
    fn fill_chunks(
        s0: &mut [u64],
        s1: &mut [u64],
        s2: &mut [u64],
        s3: &mut [u64],
        sc: &mut Scratch,
        m: usize,
        out: &mut [f64],
    ) {
        let n = out.len() / m;
        let pairs = m.div_ceil(2);
        let mut p0 = 0;
        while p0 < n {
            let len = CHUNK.min(n - p0);
            // Padding lanes of the last group are stepped too (their output is never
            // read), keeping the first pass's trip count a multiple of LANES.
            let st = p0..p0 + len.next_multiple_of(LANES);
            for j in 0..pairs {
                pass_draw_reduce(
                    &mut s0[st.clone()],
                    &mut s1[st.clone()],
                    &mut s2[st.clone()],
                    &mut s3[st.clone()],
                    sc,
                );
                let c = 2 * j;
                let row = &mut out[c * n..];
                if c + 1 < m {
                    let (rc, rs) = row.split_at_mut(n);
                    pass_finish(sc, &mut rc[p0..p0 + len], Some(&mut rs[p0..p0 + len]));
                } else {
                    pass_finish(sc, &mut row[p0..p0 + len], None);
                }
            }
            p0 += len;
        }
    }
}

/// Standard normals for the contiguous range of paths `[first_path, first_path + n_paths)`.
///
/// Path `first_path + i` is served by xoshiro256++ lane `i % LANES` of group
/// `i / LANES`, started at [`stream_state`]`(seed, DOMAIN_PATHS, first_path + i)`. The
/// padding lanes of the last group (if `n_paths` is not a multiple of [`LANES`]) run
/// the streams of the following path ids; their output is discarded, and lanes never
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
    /// Intermediates of [`fill`](Self::fill) (contents meaningless between calls).
    scratch: Box<Scratch>,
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
            scratch: Box::new(Scratch::new()),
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
        fill_chunks(
            self.s0.as_flattened_mut(),
            self.s1.as_flattened_mut(),
            self.s2.as_flattened_mut(),
            self.s3.as_flattened_mut(),
            &mut self.scratch,
            m,
            out,
        );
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
