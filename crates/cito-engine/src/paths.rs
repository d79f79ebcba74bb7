//! Recorded sample paths (the first `P` paths every `E` steps), long format.

use crate::RunConfig;
use cito_samplers::{BlockRange, BlockReport};

/// Rows `(path, step, t, x…, u…, log_w, ancestor)`, sorted by path then step. A failed
/// path's values are `None`.
#[derive(Debug, Clone, PartialEq)]
pub struct PathRecord {
    m: usize,
    p: Option<usize>,
    /// Global path index.
    pub path: Vec<u64>,
    /// Step.
    pub step: Vec<u64>,
    /// Time.
    pub t: Vec<f64>,
    /// State coordinates, one column per coordinate.
    pub x: Vec<Vec<Option<f64>>>,
    /// Control inputs, one column per control (closed-loop).
    pub u: Option<Vec<Vec<Option<f64>>>>,
    /// Log-weights (weighted).
    pub log_w: Option<Vec<Option<f64>>>,
    /// Weighted runs: the particle (path index) at the previous recorded step that
    /// this row's particle descends from, through the resamplings in between; at the
    /// first recorded step, the particle itself.
    pub ancestor: Option<Vec<u64>>,
    keep: u64,
    every: usize,
    first_path: u64,
}

impl PathRecord {
    /// An empty record.
    pub fn empty(m: usize, p: Option<usize>, weighted: bool) -> Self {
        PathRecord {
            m,
            p,
            path: Vec::new(),
            step: Vec::new(),
            t: Vec::new(),
            x: vec![Vec::new(); m],
            u: p.map(|p| vec![Vec::new(); p]),
            log_w: weighted.then(Vec::new),
            ancestor: weighted.then(Vec::new),
            keep: 0,
            every: 1,
            first_path: 0,
        }
    }

    /// The recorder of one block, or `None` when it holds none of the kept paths.
    pub(crate) fn for_block(
        cfg: &RunConfig,
        range: BlockRange,
        m: usize,
        p: Option<usize>,
        weighted: bool,
    ) -> Option<Self> {
        (range.first_path < cfg.keep_paths).then(|| PathRecord {
            keep: cfg.keep_paths,
            every: cfg.every,
            first_path: range.first_path,
            ..PathRecord::empty(m, p, weighted)
        })
    }

    /// State dimension.
    pub fn dim(&self) -> usize {
        self.m
    }

    /// Control dimension (closed-loop).
    pub fn control_dim(&self) -> Option<usize> {
        self.p
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.path.len()
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.path.is_empty()
    }

    /// Whether step `k` is recorded (every `every`-th step and the last, `last`).
    pub(crate) fn records(every: usize, k: usize, last: usize) -> bool {
        k.is_multiple_of(every) || k == last
    }

    /// Records step `k` of a block from its report; `origin` (weighted runs: global,
    /// one entry per particle) holds each particle's ancestor at the previous recorded
    /// step.
    pub(crate) fn push(
        &mut self,
        k: usize,
        t: f64,
        r: &BlockReport<'_>,
        last: usize,
        origin: Option<&[u32]>,
    ) {
        if !Self::records(self.every, k, last) {
            return;
        }
        let n = r.n();
        let (x, u, live) = (r.x, r.control, r.live);
        let log_w = r.weights.map(|w| w.log);
        let count = ((self.keep - self.first_path) as usize).min(n);
        for i in 0..count {
            let alive = live.is_none_or(|l| l[i]);
            self.path.push(self.first_path + i as u64);
            self.step.push(k as u64);
            self.t.push(t);
            for c in 0..self.m {
                self.x[c].push(alive.then(|| x[c * n + i]));
            }
            if let Some(cols) = &mut self.u {
                let p = cols.len();
                for c in 0..p {
                    cols[c].push(u.filter(|_| alive).map(|u| u[c * n + i]));
                }
            }
            if let Some(w) = &mut self.log_w {
                w.push(log_w.map(|w| w[i]).filter(|w| w.is_finite()));
            }
            if let Some(a) = &mut self.ancestor {
                let path = self.first_path + i as u64;
                a.push(origin.map_or(path, |o| o[path as usize] as u64));
            }
        }
    }

    /// Appends the rows of `other` and keeps the record sorted by path, then step.
    pub(crate) fn append(&mut self, other: PathRecord) {
        self.path.extend(other.path);
        self.step.extend(other.step);
        self.t.extend(other.t);
        for (a, b) in self.x.iter_mut().zip(other.x) {
            a.extend(b);
        }
        if let (Some(a), Some(b)) = (&mut self.u, other.u) {
            for (a, b) in a.iter_mut().zip(b) {
                a.extend(b);
            }
        }
        if let (Some(a), Some(b)) = (&mut self.log_w, other.log_w) {
            a.extend(b);
        }
        if let (Some(a), Some(b)) = (&mut self.ancestor, other.ancestor) {
            a.extend(b);
        }
        self.sort();
    }

    fn sort(&mut self) {
        let mut order: Vec<usize> = (0..self.path.len()).collect();
        order.sort_by_key(|&r| (self.path[r], self.step[r]));
        if order.iter().enumerate().all(|(i, r)| i == *r) {
            return;
        }
        fn permute<T: Clone>(v: &mut Vec<T>, order: &[usize]) {
            *v = order.iter().map(|&r| v[r].clone()).collect();
        }
        permute(&mut self.path, &order);
        permute(&mut self.step, &order);
        permute(&mut self.t, &order);
        for c in &mut self.x {
            permute(c, &order);
        }
        if let Some(u) = &mut self.u {
            for c in u {
                permute(c, &order);
            }
        }
        if let Some(w) = &mut self.log_w {
            permute(w, &order);
        }
        if let Some(a) = &mut self.ancestor {
            permute(a, &order);
        }
    }
}

/// The ancestry of a particle system's recorded paths: for each particle (slot), the
/// slot at the previous recorded step that its particle descends from.
pub(crate) struct Origins {
    now: Vec<u32>,
    spare: Vec<u32>,
}

impl Origins {
    /// `n` particles, each its own origin.
    pub(crate) fn new(n: usize) -> Self {
        Origins {
            now: (0..n as u32).collect(),
            spare: vec![0; n],
        }
    }

    /// Each slot's origin.
    pub(crate) fn get(&self) -> &[u32] {
        &self.now
    }

    /// After a recorded step: every particle is its own origin.
    pub(crate) fn restart(&mut self) {
        use rayon::prelude::*;
        self.now
            .par_chunks_mut(1 << 16)
            .enumerate()
            .for_each(|(c, o)| {
                for (i, o) in o.iter_mut().enumerate() {
                    *o = ((c << 16) + i) as u32;
                }
            });
    }

    /// After a resampling in which slot `j` took the particle of slot `ancestors[j]`.
    pub(crate) fn resampled(&mut self, ancestors: &[u32]) {
        use rayon::prelude::*;
        let now = &self.now;
        self.spare
            .par_chunks_mut(1 << 16)
            .zip(ancestors.par_chunks(1 << 16))
            .for_each(|(o, a)| {
                for (o, &a) in o.iter_mut().zip(a) {
                    *o = now[a as usize];
                }
            });
        std::mem::swap(&mut self.now, &mut self.spare);
    }
}
