//! The Euler–Maruyama step (stnc_02) over a structure-of-arrays block, shared by the
//! free and the weighted samplers: `x ← x + f(t_k, x) Δt + L ε √Δt`, with
//! `L Lᵀ = Q(t_k)` (the constant `Q` unless the model has a diffusion schedule).

use cito_model::{Drift, ModelSpec};
use cito_paths::BlockNormals;

/// Where the paths start: at one point, or drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Start<'a> {
    /// Every path at this point.
    Point(&'a [f64]),
    /// Each path at its own `x₀ ~ N(x̂₀, P₀)` (the first draw of its stream).
    Drawn,
}

/// One step `k → k + 1` of the process for the `n` paths in `x`
/// ([`Drift::euler_block`] with `B = L √Δt`); `f` is scratch of the same size, `eps`
/// already holds this step's normals. Returns whether every new coordinate is finite
/// (the common case, so callers can skip the per-path scan of [`mark_non_finite`]).
pub(crate) fn euler_maruyama<D: Drift>(
    drift: &D,
    spec: &ModelSpec,
    b: &[f64],
    k: usize,
    x: &mut [f64],
    f: &mut [f64],
    eps: &[f64],
    n: usize,
) -> bool {
    drift.euler_block(spec.time(k), spec.dt, b, eps, x, n, f)
}

/// `B = L √Δt`, the noise factor of one step (with a diffusion schedule, of the
/// first step, `L Lᵀ = Q(t_0)`: see [`refresh_noise_factor`]).
pub(crate) fn noise_factor(spec: &ModelSpec) -> Vec<f64> {
    let s = spec.dt.sqrt();
    spec.q_chol.iter().map(|l| l * s).collect()
}

/// With a diffusion schedule `Q(t)`, sets `b = L(t_k) √Δt`, `L(t_k) L(t_k)ᵀ = Q(t_k)`,
/// the noise factor of the step `k → k + 1`; without one, leaves `b` (the constant
/// [`noise_factor`]) alone. Called once per step per block, before the step.
#[inline]
pub(crate) fn refresh_noise_factor(spec: &ModelSpec, k: usize, b: &mut [f64]) {
    if spec.diffusion_schedule.is_some() {
        let s = spec.dt.sqrt();
        for (b, l) in b.iter_mut().zip(spec.diffusion_chol_at(k).iter()) {
            *b = l * s;
        }
    }
}

/// The start of a free or weighted block: its noise streams and `x₀ ~ N(x̂₀, P₀)`, one
/// `N(0, I)` draw per path (returned as `(normals, x, eps)`, `eps` the draw, reused as
/// the block's noise buffer).
pub(crate) fn initial_block(
    spec: &ModelSpec,
    range: &crate::BlockRange,
) -> (BlockNormals, Vec<f64>, Vec<f64>) {
    let mut normals = BlockNormals::new(range.seed, range.first_path, range.n);
    let (x, eps) = start_states(spec, &mut normals, Start::Drawn, range.n);
    (normals, x, eps)
}

/// The states of `n` paths at the start (`m n` values, structure of arrays) and the
/// block's noise buffer. [`Start::Drawn`] takes the first `N(0, I)` draw of each
/// path's stream (left in the buffer); [`Start::Point`] draws nothing.
pub(crate) fn start_states(
    spec: &ModelSpec,
    normals: &mut BlockNormals,
    start: Start<'_>,
    n: usize,
) -> (Vec<f64>, Vec<f64>) {
    let m = spec.dim();
    let mut eps = vec![0.0; m * n];
    let mut x = vec![0.0; m * n];
    match start {
        Start::Point(p) => {
            for c in 0..m {
                x[c * n..(c + 1) * n].fill(p[c]);
            }
        }
        Start::Drawn => {
            normals.fill(m, &mut eps);
            draw_initial(spec, &mut x, &eps, n);
        }
    }
    (x, eps)
}

/// `x = x̂₀ + L₀ ε` with `L₀ L₀ᵀ = P₀`.
pub(crate) fn draw_initial(spec: &ModelSpec, x: &mut [f64], eps: &[f64], n: usize) {
    let m = spec.dim();
    let l0 =
        cito_model::dense::cholesky_lower(&spec.cov0, m).expect("P₀ validated positive definite");
    for c in 0..m {
        x[c * n..(c + 1) * n].fill(spec.mean0[c]);
    }
    cito_model::dense::add_lower_times(x, &l0, 1.0, eps, m, n);
}

/// Marks paths with a non-finite coordinate as failed; returns the newly failed
/// count and the first such path (block-local index).
pub(crate) fn mark_non_finite(
    x: &[f64],
    m: usize,
    n: usize,
    live: &mut [bool],
) -> (u64, Option<usize>) {
    let mut newly = 0;
    let mut first = None;
    for i in 0..n {
        if live[i] && (0..m).any(|c| !x[c * n + i].is_finite()) {
            live[i] = false;
            newly += 1;
            first.get_or_insert(i);
        }
    }
    (newly, first)
}
