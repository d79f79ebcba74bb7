//! The weighted sampler with adaptive tempering and resample-move (`--tempering α`).
//!
//! The target is the bootstrap's Feynman–Kac distribution (MODEL.md §4.2). The step
//! `k → k + 1` proposes `x_{k+1} ~ p(·|x_k)` (the free process) and then applies its
//! factor `G(x_{k+1}) = exp(−V(t_{k+1}, l(x_{k+1})) Δt)` not at once but in
//! increments `G^{Δλ}`, `Σ Δλ = 1`. The engine chooses each `Δλ` by bisection so that
//! the ESS after it is `α N` (or takes the rest of the step at once when that keeps
//! the ESS at or above `α N`), and between increments resamples the particles
//! (systematic) and moves them with Metropolis–Hastings sweeps that leave the
//! tempered target invariant.
//!
//! **The window.** A move of `x_{k+1}` alone cannot repair a poor past: on the paper's
//! log barrier the weight of step 1 wants `x₀` near 3.4 while the particles come from
//! `N((0.5, 0.5), I)`. So each particle carries a window of its last `ℓ ≤ L`
//! transitions (`L` = `--tempering-lag`): the head `s₀ = x_{j₀}`, `j₀ = k + 1 − ℓ`, the
//! mean `μ(x_{j₀−1})` it was drawn around (`x̂₀` while `j₀ = 0`), the noises
//! `ηᵢ = x_{j₀+i} − μ(x_{j₀+i−1})` and `V(t_{j₀+i}, x_{j₀+i}) Δt` of its states
//! (`μ(y) = y + f(t, y) Δt`). With `x_{j₀−1}` fixed, the window's target at
//! temperature `λ`, written in the head and the noises, is
//!
//! `π_λ ∝ h(s₀) ∏ᵢ N(ηᵢ; 0, B Bᵀ) ∏_{i<ℓ} G(x_{j₀+i}) G(x_{k+1})^λ`,
//!
//! `h(s₀) = p(s₀ | x_{j₀−1}) G(s₀)`, or `p(x₀)` when `j₀ = 0` (step 0 is not weighted),
//! `B = L √Δt`; the map from `(s₀, η)` to the path has unit Jacobian. Two kinds of
//! sweep leave it invariant: a random walk of the head, `s₀' = s₀ + τ s ⊙ ε` (`s` the
//! particles' spread of each coordinate of `s₀`), and a Crank–Nicolson step of the
//! noises, `ηᵢ' = √(1 − β²) ηᵢ + β B ξᵢ`, reversible for their own law. Either way the
//! path is re-simulated from the head with the noises, and the acceptance ratio is
//! `h(s₀') ∏ G' / h(s₀) ∏ G` (the noises' densities cancel). The engine alternates
//! the two and adapts `τ` and `β` from their own acceptance rates.
//!
//! When the window is full, each step slides it by one: the head moves to
//! `μ(s₀) + η₁`, whose `h` is `N(η₁; 0, B Bᵀ) G` (the additive constants of the
//! Gaussian densities are dropped everywhere; they cancel in every ratio). Resampling
//! gathers the window with the states.
//!
//! **Streams.** Every draw comes from a stream keyed by the run's seed and the
//! particle's slot (domain [`cito_paths::DOMAIN_MOVES`]), and every slot draws the
//! same amount per sweep (`m (ℓ + 1)` normals and one word), so draw number `d` of slot `i`
//! belongs to one `(step, increment, sweep)`: the bits depend neither on the block
//! size nor on the thread count. The increments' resampling uniforms come from
//! `(seed, DOMAIN_TEMPER, (step << 32) | increment)`.

use super::{WeightedBlock, solve_lower};
use crate::em::refresh_noise_factor;
use crate::kernels::max_and_dead;
use crate::{
    BlockRange, BlockReport, Particles, SampleError, Sampler, SamplerInfo, Sweep, Tempered,
};
use cito_model::dense::{add_lower_times, cholesky_lower};
use cito_model::{Drift, Model, ModelSpec, Potential};
use cito_paths::{BlockNormals, DOMAIN_MOVES};

/// The weighted sampler with adaptive tempering (see the module docs).
#[derive(Debug, Clone, Copy)]
pub struct AdaptiveTempering {
    /// The transitions of each particle's window (the moves reach back this far).
    lag: usize,
    /// Weigh the moved head by its density (false only in the tests' wrong twin).
    head_density: bool,
}

impl AdaptiveTempering {
    /// Checks that the model has a potential (without one there is nothing to
    /// temper: the weighted distribution is the free process), that the ESS
    /// fraction `α` is in `(0, 1)` and that the window has at least one transition.
    pub fn new<M: Model>(model: &M, fraction: f64, lag: usize) -> Result<Self, SampleError> {
        model.potential().ok_or(SampleError::NothingToTemper)?;
        if !(fraction > 0.0 && fraction < 1.0) {
            return Err(SampleError::TemperingFraction(fraction));
        }
        if lag == 0 {
            return Err(SampleError::TemperingLag);
        }
        Ok(AdaptiveTempering {
            lag,
            head_density: true,
        })
    }

    /// A deliberately wrong sampler, for the twins of the tests only: the moves
    /// leave out the density `p(s₀ | x_{j₀−1})` (or `p(x₀)`) of the window's head, so
    /// they leave another distribution invariant.
    #[doc(hidden)]
    pub fn without_head_density(self) -> Self {
        AdaptiveTempering {
            head_density: false,
            ..self
        }
    }
}

/// Where a particle's window lives in its history (columns of `n` values; see the
/// module docs). `lag` transitions at most.
#[derive(Debug, Clone, Copy)]
struct Layout {
    m: usize,
    lag: usize,
}

impl Layout {
    /// The head `s₀`, coordinate `c`.
    fn head(self, c: usize) -> usize {
        c
    }
    /// `μ(x_{j₀−1})`, the mean the head was drawn around, coordinate `c`.
    fn mu_pre(self, c: usize) -> usize {
        self.m + c
    }
    /// `ln p(s₀ | x_{j₀−1}) − V(t_{j₀}, s₀) Δt` (`ln p(x₀)` when `j₀ = 0`).
    fn head_term(self) -> usize {
        2 * self.m
    }
    /// The noise `ηᵢ` of transition `i ∈ 1..=lag`, coordinate `c`.
    fn eta(self, i: usize, c: usize) -> usize {
        2 * self.m + 1 + (i - 1) * self.m + c
    }
    /// `V(t_{j₀+i}, sᵢ) Δt` of the window's state `i ∈ 1..=lag` (`+∞` outside the
    /// domain or for a non-finite state).
    fn vdt(self, i: usize) -> usize {
        2 * self.m + 1 + self.lag * self.m + (i - 1)
    }
    /// Number of columns.
    fn count(self) -> usize {
        2 * self.m + 1 + self.lag * (self.m + 1)
    }
}

/// One block of tempered particles: the weighted block and each particle's window.
#[derive(Debug, Clone)]
pub struct TemperedBlock {
    w: WeightedBlock,
    lay: Layout,
    /// Transitions in the window now (`min(k + 1, lag)` during step `k`).
    len: usize,
    /// The history, `lay.count()` columns of `n` values.
    h: Vec<f64>,
    h_spare: Vec<f64>,
    /// `chol(P₀)`, the factor of `p(x₀)`.
    l0: Vec<f64>,
    moves: BlockNormals,
    /// A sweep's normals (`m (len + 1)` coordinates) and uniform words.
    eps: Vec<f64>,
    words: Vec<u64>,
    /// The proposal: the head, the noises and `V Δt` of the window, the state being
    /// re-simulated, the drift, and the head's `V`.
    head_new: Vec<f64>,
    eta_new: Vec<f64>,
    vdt_new: Vec<f64>,
    x_new: Vec<f64>,
    f_new: Vec<f64>,
    v_head: Vec<f64>,
    /// The proposed heads' terms `ln h(s₀')`.
    head_terms: Vec<f64>,
    /// One solve's scratch.
    z: Vec<f64>,
}

/// `ln p(x₀)` up to its constant at the `n` states `x` (`x[c * n + i]`) into `out`
/// (`l0 = chol(P₀)`, `z` scratch of `m`).
fn prior_terms(l0: &[f64], mean0: &[f64], x: &[f64], out: &mut [f64], z: &mut [f64]) {
    let (m, n) = (mean0.len(), out.len());
    for (i, o) in out.iter_mut().enumerate() {
        *o = -0.5 * solve_lower(l0, m, |r| x[r * n + i] - mean0[r], z);
    }
}

/// `B = L(t_j) √Δt`, the noise factor of the step `j → j + 1`.
fn noise_factor_at(spec: &ModelSpec, j: usize) -> Vec<f64> {
    let s = spec.dt.sqrt();
    spec.diffusion_chol_at(j).iter().map(|l| l * s).collect()
}

impl TemperedBlock {
    fn init<M: Model>(model: &M, range: BlockRange, lag: usize) -> Self {
        let w = WeightedBlock::init(model, range);
        let spec = model.spec();
        let (m, n) = (w.m, range.n);
        let lay = Layout { m, lag };
        TemperedBlock {
            lay,
            len: 0,
            h: vec![0.0; lay.count() * n],
            h_spare: vec![0.0; lay.count() * n],
            l0: cholesky_lower(&spec.cov0, m).expect("P₀ validated positive definite"),
            moves: BlockNormals::in_domain(w.normals.seed(), DOMAIN_MOVES, range.first_path, n),
            eps: Vec::new(),
            words: vec![0; n],
            head_new: vec![0.0; m * n],
            eta_new: vec![0.0; lag * m * n],
            vdt_new: vec![0.0; lag * n],
            x_new: vec![0.0; m * n],
            f_new: vec![0.0; m * n],
            v_head: vec![0.0; n],
            head_terms: vec![0.0; n],
            z: vec![0.0; m],
            w,
        }
    }

    fn col(&self, c: usize) -> &[f64] {
        let n = self.w.range.n;
        &self.h[c * n..(c + 1) * n]
    }

    fn col_mut(&mut self, c: usize) -> &mut [f64] {
        let n = self.w.range.n;
        &mut self.h[c * n..(c + 1) * n]
    }

    /// The bootstrap proposal of step `k` appended to each particle's window (the
    /// head slid forward by one when the window is full); the log-weights are left
    /// as they came (`λ = 0`).
    fn step<M: Model>(&mut self, model: &M, k: usize) {
        let spec = model.spec();
        let (m, n, dt) = (self.w.m, self.w.range.n, spec.dt);
        let lay = self.lay;
        let pot = model.potential().expect("AdaptiveTempering::new checked");
        self.w.log_w_in = self.w.log_sum;
        if k == 0 {
            // The head is x₀, drawn from p(x₀).
            for c in 0..m {
                let h0 = lay.head(c) * n;
                self.h[h0..h0 + n].copy_from_slice(&self.w.x[c * n..(c + 1) * n]);
                self.col_mut(lay.mu_pre(c)).fill(spec.mean0[c]);
            }
            let t0 = lay.head_term() * n;
            let out = &mut self.h[t0..t0 + n];
            prior_terms(&self.l0, &spec.mean0, &self.w.x, out, &mut self.z);
            self.len = 0;
        } else if self.len == lay.lag {
            self.slide(model, k);
        }
        refresh_noise_factor(spec, k, &mut self.w.b);
        self.w.normals.fill(m, &mut self.w.eps);
        // x_{k+1} = μ(x_k) + η with η = B ε: the window's new transition.
        model
            .drift()
            .eval_block(spec.time(k), &self.w.x, n, &mut self.w.f);
        let i = self.len + 1;
        // η = B ε into the window's column of transition i (zeroed first).
        for c in 0..m {
            self.col_mut(lay.eta(i, c)).fill(0.0);
        }
        let e0 = lay.eta(i, 0) * n;
        add_lower_times(
            &mut self.h[e0..e0 + m * n],
            &self.w.b,
            1.0,
            &self.w.eps,
            m,
            n,
        );
        for c in 0..m {
            for j in 0..n {
                let x = &mut self.w.x[c * n + j];
                *x = *x + self.w.f[c * n + j] * dt + self.h[e0 + c * n + j];
            }
        }
        pot.value_block(spec.at(k + 1), m, &self.w.x, n, &mut self.w.v);
        let v0 = lay.vdt(i) * n;
        for j in 0..n {
            let x = (0..m).map(|c| self.w.x[c * n + j]);
            self.h[v0 + j] = checked_vdt(self.w.v[j], dt, x);
        }
        self.len = i;
        let (lmax, killed) = max_and_dead(&self.w.log_w);
        self.w.finish_weights(lmax, killed);
    }

    /// Slides a full window by one transition before step `k`: the head moves to its
    /// successor `s₁ = μ(s₀) + η₁`, whose term is `ln p(η₁) − V(s₁) Δt`.
    fn slide<M: Model>(&mut self, model: &M, k: usize) {
        let spec = model.spec();
        let (m, n, dt) = (self.w.m, self.w.range.n, spec.dt);
        let lay = self.lay;
        let j0 = k - self.len;
        let head: Vec<f64> = (0..m)
            .flat_map(|c| self.col(lay.head(c)).to_vec())
            .collect();
        model
            .drift()
            .eval_block(spec.time(j0), &head, n, &mut self.f_new);
        let b = noise_factor_at(spec, j0);
        for c in 0..m {
            for i in 0..n {
                let mu = head[c * n + i] + self.f_new[c * n + i] * dt;
                self.h[lay.mu_pre(c) * n + i] = mu;
                self.h[lay.head(c) * n + i] = mu + self.h[lay.eta(1, c) * n + i];
            }
        }
        for i in 0..n {
            let eta = |r: usize| self.h[lay.eta(1, r) * n + i];
            let ee = solve_lower(&b, m, eta, &mut self.z);
            self.h[lay.head_term() * n + i] = -0.5 * ee - self.h[lay.vdt(1) * n + i];
        }
        // Shift the noises and the V Δt of the window down by one transition.
        let (e0, e1) = (lay.eta(1, 0) * n, lay.eta(2, 0) * n);
        self.h.copy_within(e1..e0 + lay.lag * m * n, e0);
        let (v0, v1) = (lay.vdt(1) * n, lay.vdt(2) * n);
        self.h.copy_within(v1..v0 + lay.lag * n, v0);
        self.len -= 1;
    }

    /// One sweep of window moves at the sweep's temperature; `(accepted, proposed)`.
    fn sweep<M: Model>(&mut self, model: &M, sw: &Sweep<'_>, head_density: bool) -> (u64, u64) {
        let spec = model.spec();
        let (m, n, dt, k, len) = (self.w.m, self.w.range.n, spec.dt, sw.k, self.len);
        let lay = self.lay;
        let pot = model.potential().expect("AdaptiveTempering::new checked");
        let j0 = k + 1 - len;
        self.eps.resize(m * (len + 1) * n, 0.0);
        self.moves.fill(m * (len + 1), &mut self.eps);
        self.moves.fill_raw(1, &mut self.words);
        // The head's random walk s₀' = s₀ + τ s ε₀.
        for c in 0..m {
            let step = sw.head_scale * sw.spread[c];
            for i in 0..n {
                self.head_new[c * n + i] = self.h[lay.head(c) * n + i] + step * self.eps[c * n + i];
            }
        }
        let head_terms = &mut self.head_terms;
        if j0 == 0 {
            prior_terms(
                &self.l0,
                &spec.mean0,
                &self.head_new,
                head_terms,
                &mut self.z,
            );
        } else {
            let b = noise_factor_at(spec, j0 - 1);
            pot.value_block(spec.at(j0), m, &self.head_new, n, &mut self.v_head);
            for (i, t) in head_terms.iter_mut().enumerate() {
                let d = |r: usize| self.head_new[r * n + i] - self.h[lay.mu_pre(r) * n + i];
                let ee = solve_lower(&b, m, d, &mut self.z);
                *t = -0.5 * ee - self.v_head[i] * dt;
            }
        }
        // The noises by Crank–Nicolson, η' = ρ η + √(1 − ρ²) B ξ (reversible with
        // respect to the noises' own law), and the path re-simulated from s₀'.
        let beta = sw.noise_beta;
        let rho = (1.0 - beta * beta).sqrt();
        self.x_new.copy_from_slice(&self.head_new);
        for t in 1..=len {
            let j = j0 + t - 1;
            let b = noise_factor_at(spec, j);
            let eta = &mut self.eta_new[(t - 1) * m * n..t * m * n];
            for c in 0..m {
                for i in 0..n {
                    eta[c * n + i] = rho * self.h[lay.eta(t, c) * n + i];
                }
            }
            add_lower_times(eta, &b, beta, &self.eps[t * m * n..(t + 1) * m * n], m, n);
            model
                .drift()
                .eval_block(spec.time(j), &self.x_new, n, &mut self.f_new);
            for e in 0..m * n {
                self.x_new[e] += self.f_new[e] * dt + eta[e];
            }
            pot.value_block(spec.at(j + 1), m, &self.x_new, n, &mut self.v_head);
            for i in 0..n {
                self.vdt_new[(t - 1) * n + i] =
                    checked_vdt(self.v_head[i], dt, (0..m).map(|c| self.x_new[c * n + i]));
            }
        }
        let (mut accepted, mut proposed) = (0, 0);
        for i in 0..n {
            if self.w.log_w[i] == f64::NEG_INFINITY {
                continue;
            }
            proposed += 1;
            let target = |head: f64, vdt: &dyn Fn(usize) -> f64| {
                let interior: f64 = (1..len).map(vdt).sum();
                (if head_density { head } else { 0.0 }) - interior - sw.lambda * vdt(len)
            };
            let new = target(self.head_terms[i], &|t| self.vdt_new[(t - 1) * n + i]);
            let old = target(self.h[lay.head_term() * n + i], &|t| {
                self.h[lay.vdt(t) * n + i]
            });
            let finite = new.is_finite() && (0..m).all(|c| self.head_new[c * n + i].is_finite());
            // u ∈ (0, 1]: accept when ln u < new − old.
            let u = ((self.words[i] >> 11) + 1) as f64 * (1.0 / (1u64 << 53) as f64);
            if finite && cito_paths::math::ln(u) < new - old {
                accepted += 1;
                for c in 0..m {
                    self.h[lay.head(c) * n + i] = self.head_new[c * n + i];
                    self.w.x[c * n + i] = self.x_new[c * n + i];
                    for t in 1..=len {
                        self.h[lay.eta(t, c) * n + i] = self.eta_new[(t - 1) * m * n + c * n + i];
                    }
                }
                for t in 1..=len {
                    self.h[lay.vdt(t) * n + i] = self.vdt_new[(t - 1) * n + i];
                }
                self.h[lay.head_term() * n + i] = self.head_terms[i];
            }
        }
        (accepted, proposed)
    }
}

/// `V Δt`, or `+∞` for a state outside the domain, a non-finite state or a NaN `V`.
fn checked_vdt(v: f64, dt: f64, x: impl Iterator<Item = f64>) -> f64 {
    let vdt = v * dt;
    let mut x = x;
    if vdt.is_nan() || !x.all(f64::is_finite) {
        f64::INFINITY
    } else {
        vdt
    }
}

impl<M: Model> Sampler<M> for AdaptiveTempering {
    type Block = TemperedBlock;

    /// The weighted sampler's registration: tempering is an option of it.
    fn info(&self) -> &'static SamplerInfo {
        &super::INFO
    }

    fn init(&self, model: &M, range: BlockRange) -> TemperedBlock {
        TemperedBlock::init(model, range, self.lag)
    }

    /// Killing is never an error, so `strict` does not apply here.
    fn step(&self, model: &M, b: &mut TemperedBlock, k: usize, _: bool) -> Result<(), SampleError> {
        model.potential().ok_or(SampleError::NothingToTemper)?;
        b.step(model, k);
        Ok(())
    }

    fn report<'a>(&self, b: &'a TemperedBlock, _k: usize) -> BlockReport<'a> {
        b.w.report()
    }

    fn particles_mut<'a>(&self, b: &'a mut TemperedBlock) -> Option<&'a mut dyn Particles> {
        Some(&mut b.w)
    }

    fn tempering<'a>(&self, b: &'a TemperedBlock) -> Option<&'a dyn Tempered> {
        Some(b)
    }

    fn tempering_mut<'a>(&self, b: &'a mut TemperedBlock) -> Option<&'a mut dyn Tempered> {
        Some(b)
    }

    fn rejuvenate(
        &self,
        model: &M,
        b: &mut TemperedBlock,
        sweep: &Sweep<'_>,
    ) -> Result<(u64, u64), SampleError> {
        model.potential().ok_or(SampleError::NothingToTemper)?;
        Ok(b.sweep(model, sweep, self.head_density))
    }
}

impl Tempered for TemperedBlock {
    fn ess_parts(&self, delta: f64) -> [f64; 3] {
        let vdt = self.col(self.lay.vdt(self.len));
        let level = |lw: f64, v: f64| {
            if delta == 0.0 || lw == f64::NEG_INFINITY {
                lw
            } else if v == f64::INFINITY {
                f64::NEG_INFINITY
            } else {
                lw - delta * v
            }
        };
        let max = self
            .w
            .log_w
            .iter()
            .zip(vdt)
            .fold(f64::NEG_INFINITY, |a, (&lw, &v)| a.max(level(lw, v)));
        if max == f64::NEG_INFINITY {
            return [max, 0.0, 0.0];
        }
        let (mut s1, mut s2) = (0.0, 0.0);
        for (&lw, &v) in self.w.log_w.iter().zip(vdt) {
            let e = crate::kernels::exp_nonpos(level(lw, v) - max);
            s1 += e;
            s2 += e * e;
        }
        [max, s1, s2]
    }

    fn temper(&mut self, delta: f64, log_ratio_before: f64) {
        let n = self.w.range.n;
        self.w.log_w_in = self.w.log_sum - log_ratio_before;
        let c = self.lay.vdt(self.len);
        let vdt = &self.h[c * n..(c + 1) * n];
        for (lw, &v) in self.w.log_w.iter_mut().zip(vdt) {
            if *lw == f64::NEG_INFINITY || delta == 0.0 {
                continue;
            }
            *lw = if v == f64::INFINITY {
                f64::NEG_INFINITY
            } else {
                *lw - delta * v
            };
        }
        let (lmax, killed) = max_and_dead(&self.w.log_w);
        self.w.finish_weights(lmax, killed);
    }

    fn history(&self) -> (usize, &[f64]) {
        (self.lay.count(), &self.h)
    }

    fn take_history_spare(&mut self) -> Vec<f64> {
        std::mem::take(&mut self.h_spare)
    }

    fn install_history(&mut self, h: Vec<f64>) {
        assert_eq!(h.len(), self.h.len(), "install_history: the history's size");
        self.h_spare = std::mem::replace(&mut self.h, h);
    }

    fn spread_parts(&self) -> Vec<f64> {
        let m = self.w.m;
        let mut out = vec![0.0; 2 * m];
        for c in 0..m {
            for (&y, &lw) in self.col(self.lay.head(c)).iter().zip(&self.w.log_w) {
                if lw > f64::NEG_INFINITY {
                    out[c] += y;
                    out[m + c] += y * y;
                }
            }
        }
        out
    }
}
