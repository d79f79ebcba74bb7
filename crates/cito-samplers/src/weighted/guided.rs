//! The weighted sampler with the guided proposal (`--proposal guided`): the paper's
//! update as an exact-weight importance proposal.
//!
//! The target is the bootstrap's Feynman–Kac distribution (MODEL.md §4.2): the step
//! `k → k + 1` moves a particle at `x` by `p(x'|x) = N(x'; μ(x), Q Δt)`, `μ(x) = x +
//! f(t_k, x) Δt`, and weights it by `G(x') = exp(−V(t_{k+1}, l(x')) Δt)`. Instead of
//! drawing from `p`, each particle runs the update of the difference equations
//! (MODEL.md §3) from its own prediction, `x̂⁻ = μ(x)` and `P⁻ = Q Δt`, with the
//! potential linearised at `μ(x)`; that gives `x̂⁺(x), P⁺(x)`, and the particle moves
//! to `x' ~ q(·|x) = N(x̂⁺, P⁺)` with the log-weight increment
//!
//! `ln p(x'|x) − V(t_{k+1}, l(x')) Δt − ln q(x'|x)`
//!
//! (the exact potential, no expansion). So the weighted means, covariances and
//! `Ẑ_k = Σ wᵢ Gᵢ / Σ wᵢ` estimate the same quantities as the bootstrap's (`Ẑ`
//! unbiased for `Z`), only with less variance where `N(x̂⁺, P⁺)` is close to the
//! weighted one-step distribution. With a linear drift, a linear residual and a
//! quadratic potential it is that distribution exactly, so the increment depends on
//! `x` alone (the optimal proposal): the weight is the predictive likelihood
//! `N(l(μ); 0, S)` up to a constant.
//!
//! Where the update fails for a particle (a Hessian or `S` not positive definite, a
//! prediction outside the potential's domain, a non-finite value), the particle takes
//! the bootstrap move `x' = μ + L √Δt ε` with increment `−V Δt`, and is counted
//! ([`crate::BlockReport::n_fallback`]); a proposal mixing the two per particle is
//! still exact, since each particle's choice depends only on its own `x`. Particles of
//! weight zero take the bootstrap move without the update's cost, uncounted.
//!
//! Both moves use the particle's one `N(0, I)` draw of the step from its stream, so
//! the bits depend neither on the block size nor on the thread count.
//!
//! **Defensive mixture** (`--defensive β`, `0 < β < 1`): the proposal becomes
//! `q = (1 − β) N(x̂⁺, P⁺) + β p`, so `p/q ≤ 1/β` however poor the Gaussian is (a
//! bounded weight where one linearisation is far off, as on the double well). Each
//! particle takes the bootstrap move with probability `β` (one uniform per particle
//! and step, from the slot's own stream of the domain [`cito_paths::DOMAIN_MIXTURE`]),
//! the guided move otherwise, and either way gets the increment
//! `ln p − ln q − V Δt = −ln((1 − β) g/p + β) − V Δt` with `g = N(x'; x̂⁺, P⁺)`
//! evaluated at the drawn `x'`. `β = 0` is the pure guided proposal, bit for bit
//! (no uniform is drawn).

use super::{WeightedBlock, solve_lower};
use crate::closed_loop::general::{Scratch, update_at_prediction};
use crate::em::refresh_noise_factor;
use crate::kernels::{Dims, Dynamic, Fixed, cholesky_in_place, max_and_dead};
use crate::{BlockRange, BlockReport, Particles, SampleError, Sampler, SamplerInfo};
use cito_model::dense::add_lower_times;
use cito_model::{Drift, Model, Potential};
use cito_paths::{BlockNormals, DOMAIN_MIXTURE};

/// The weighted sampler with the guided proposal (see the module docs).
#[derive(Debug, Clone, Copy)]
pub struct Guided {
    density_ratio: bool,
    /// The defensive mixture's weight `β` of the bootstrap move (0: none).
    defensive: f64,
    /// Weight the mixture's draws by the mixture density (false only in the tests'
    /// wrong twin).
    mixture_density: bool,
}

impl Guided {
    /// Checks that the model has a potential (without one there is nothing to guide
    /// by: the weighted distribution is the free process).
    pub fn new<M: Model>(model: &M) -> Result<Self, SampleError> {
        model.potential().ok_or(SampleError::NothingToGuide)?;
        Ok(Guided {
            density_ratio: true,
            defensive: 0.0,
            mixture_density: true,
        })
    }

    /// The defensive mixture `(1 − β) N(x̂⁺, P⁺) + β p` (see the module docs);
    /// `β = 0` is the pure guided proposal. An error unless `0 ≤ β < 1`.
    pub fn with_defensive(self, beta: f64) -> Result<Self, SampleError> {
        if !(0.0..1.0).contains(&beta) {
            return Err(SampleError::DefensiveWeight(beta));
        }
        Ok(Guided {
            defensive: beta,
            ..self
        })
    }

    /// A deliberately wrong sampler, for the twins of the tests only: the defensive
    /// mixture's draws weighted by `p/g` of the Gaussian alone, as if every particle
    /// had taken the guided move (biased).
    #[doc(hidden)]
    pub fn without_mixture_density(self) -> Self {
        Guided {
            mixture_density: false,
            ..self
        }
    }

    /// A deliberately wrong sampler, for the twins of the tests only: the guided
    /// moves weighted by `exp(−V Δt)` alone, without `p/q` (biased: it targets
    /// another distribution, and its `Ẑ` is not an estimate of `Z`).
    #[doc(hidden)]
    pub fn without_density_ratio(self) -> Self {
        Guided {
            density_ratio: false,
            ..self
        }
    }
}

/// Per-block scratch of the guided proposal.
#[derive(Debug, Clone)]
pub(super) struct GuidedScratch {
    /// One particle's update (the closed-loop sampler's scratch, `p = 0`).
    s: Scratch,
    /// `ln p(x'|x) − ln q(x'|x)` of each particle at this step.
    ratio: Vec<f64>,
    /// Live particles of this step that took the bootstrap move.
    pub(super) fallbacks: u64,
    /// The defensive mixture: `β`, the slots' uniform streams and this step's words.
    mixture: Option<Mixture>,
}

/// The defensive mixture's draws (see the module docs).
#[derive(Debug, Clone)]
struct Mixture {
    beta: f64,
    /// Weight by the mixture density (see [`Guided::without_mixture_density`]).
    density: bool,
    streams: BlockNormals,
    words: Vec<u64>,
}

impl<M: Model> Sampler<M> for Guided {
    type Block = WeightedBlock;

    /// The weighted sampler's registration: the proposal is an option of it.
    fn info(&self) -> &'static SamplerInfo {
        &super::INFO
    }

    fn init(&self, model: &M, range: BlockRange) -> WeightedBlock {
        let mut b = WeightedBlock::init(model, range);
        let n_res = model.potential().map_or(0, |p| p.residual_dim());
        let mixture = (self.defensive > 0.0).then(|| Mixture {
            beta: self.defensive,
            density: self.mixture_density,
            streams: BlockNormals::in_domain(
                b.normals.seed(),
                DOMAIN_MIXTURE,
                range.first_path,
                range.n,
            ),
            words: vec![0; range.n],
        });
        b.guided = Some(Box::new(GuidedScratch {
            s: Scratch::new(b.m, n_res, 0),
            ratio: vec![0.0; range.n],
            fallbacks: 0,
            mixture,
        }));
        b
    }

    /// Killing is never an error, and a failed update falls back to the bootstrap
    /// move, so `strict` does not apply here.
    fn step(&self, model: &M, b: &mut WeightedBlock, k: usize, _: bool) -> Result<(), SampleError> {
        step(model, b, k, self.density_ratio)
    }

    fn report<'a>(&self, b: &'a WeightedBlock, _k: usize) -> BlockReport<'a> {
        b.report()
    }

    fn particles_mut<'a>(&self, b: &'a mut WeightedBlock) -> Option<&'a mut dyn Particles> {
        Some(b)
    }
}

/// One guided step `k → k + 1` of a block made by [`Guided`]'s `init`.
fn step<M: Model>(
    model: &M,
    b: &mut WeightedBlock,
    k: usize,
    density_ratio: bool,
) -> Result<(), SampleError> {
    let pot = model.potential().ok_or(SampleError::NothingToGuide)?;
    let spec = model.spec();
    let (m, n, dt) = (b.m, b.range.n, spec.dt);
    b.log_w_in = b.log_sum;
    b.normals.fill(m, &mut b.eps);
    refresh_noise_factor(spec, k, &mut b.b);
    let g = b
        .guided
        .as_deref_mut()
        .expect("a guided step takes a block made by Guided::init");
    // Every particle's prediction μ = x + f(t_k, x) Δt, kept in `f`.
    model.drift().eval_block(spec.time(k), &b.x, n, &mut b.f);
    for (f, x) in b.f.iter_mut().zip(&b.x) {
        *f = x + *f * dt;
    }
    // P⁻ = Q(t_k) Δt, the same for every particle; B = L √Δt is its Cholesky factor.
    let q = spec.diffusion_at(k);
    let s = &mut g.s;
    for (pp, q) in s.pp.iter_mut().zip(q.iter()) {
        *pp = q * dt;
    }
    let log_det_b: f64 = (0..m).map(|c| b.b[c * m + c].ln()).sum();
    if let Some(mix) = &mut g.mixture {
        mix.streams.fill_raw(1, &mut mix.words);
    }
    let at = spec.at(k + 1);
    let moves = Moves {
        at,
        dt,
        log_det_b,
        density_ratio,
        mu: &b.f,
        eps: &b.eps,
        bf: &b.b,
        log_w: &b.log_w,
    };
    // The common small dimensions with compile-time loop bounds (the same operations
    // in the same order as the general case, so the same bits).
    match (m, pot.residual_dim()) {
        (1, 1) => moves.run(Fixed::<1, 1, 0>, pot, &mut b.x, g),
        (2, 1) => moves.run(Fixed::<2, 1, 0>, pot, &mut b.x, g),
        (2, 2) => moves.run(Fixed::<2, 2, 0>, pot, &mut b.x, g),
        (m, n) => moves.run(Dynamic { m, n, p: 0 }, pot, &mut b.x, g),
    }
    pot.value_block(at, m, &b.x, n, &mut b.v);
    for ((lw, v), r) in b.log_w.iter_mut().zip(&b.v).zip(&g.ratio) {
        *lw = if v.is_finite() {
            *lw + r - v * dt
        } else {
            f64::NEG_INFINITY
        };
    }
    if !b.x.iter().all(|x| x.is_finite()) {
        b.kill_non_finite();
    }
    let (lmax, killed) = max_and_dead(&b.log_w);
    b.finish_weights(lmax, killed);
    Ok(())
}

/// What every particle's move of one step reads.
struct Moves<'a> {
    at: cito_model::At,
    dt: f64,
    /// `Σ ln B_cc`, `B = L √Δt` the Cholesky factor of `Q Δt`.
    log_det_b: f64,
    density_ratio: bool,
    /// The predictions `μ = x + f Δt` (`mu[c * n + i]`).
    mu: &'a [f64],
    /// This step's normals, in the same layout.
    eps: &'a [f64],
    /// `B`, `m × m` lower triangular.
    bf: &'a [f64],
    log_w: &'a [f64],
}

impl Moves<'_> {
    /// Moves every particle: the guided move where its update and `chol(P⁺)` succeed,
    /// the bootstrap move otherwise (a live particle counted in `g.fallbacks`); the
    /// states go to `x`, the log density ratios to `g.ratio`.
    #[inline(always)]
    fn run<D: Dims, P: Potential>(&self, d: D, pot: &P, x: &mut [f64], g: &mut GuidedScratch) {
        let (m, n) = (d.m(), self.log_w.len());
        let (mu, bf) = (self.mu, self.bf);
        let s = &mut g.s;
        g.fallbacks = 0;
        for i in 0..n {
            for c in 0..m {
                s.xu[c] = mu[c * n + i];
                s.eps[c] = self.eps[c * n + i];
            }
            let live = self.log_w[i] > f64::NEG_INFINITY;
            let ratio =
                if live && update_at_prediction(d, pot, &[], self.at, self.dt, s).is_ok() && {
                    s.a[..m * m].copy_from_slice(&s.p[..m * m]);
                    cholesky_in_place(&mut s.a[..m * m], m)
                } {
                    match &g.mixture {
                        None => guided_move(bf, self.log_det_b, mu, i, n, m, s),
                        Some(mix) => {
                            let r = if uniform(mix.words[i]) < mix.beta {
                                bootstrap_move(bf, self.log_det_b, mu, i, n, m, s)
                            } else {
                                guided_move(bf, self.log_det_b, mu, i, n, m, s)
                            };
                            r.map(|r| {
                                if mix.density {
                                    defensive_ratio(r, mix.beta)
                                } else {
                                    r
                                }
                            })
                        }
                    }
                } else {
                    None
                };
            if let Some(r) = ratio {
                g.ratio[i] = if self.density_ratio { r } else { 0.0 };
                for c in 0..m {
                    x[c * n + i] = s.x[c];
                }
            } else {
                // The bootstrap move x' = μ + B ε, increment −V Δt.
                g.fallbacks += u64::from(live);
                g.ratio[i] = 0.0;
                for c in 0..m {
                    x[c * n + i] =
                        mu[c * n + i] + (0..=c).map(|j| bf[c * m + j] * s.eps[j]).sum::<f64>();
                }
            }
        }
    }
}

/// The guided move of particle `i`: with `x̂⁺` in `s.xu` and `chol(P⁺)` in `s.a`,
/// draws `x' = x̂⁺ + chol(P⁺) ε` into `s.x` and returns `ln p(x'|x) − ln q(x'|x)`;
/// `None` if either is not finite (the caller falls back).
/// `mu` holds the predictions (`mu[c * n + i]`), `bf` the factor `B` of `Q Δt`.
fn guided_move(
    bf: &[f64],
    log_det_b: f64,
    mu: &[f64],
    i: usize,
    n: usize,
    m: usize,
    s: &mut Scratch,
) -> Option<f64> {
    s.x[..m].copy_from_slice(&s.xu[..m]);
    add_lower_times(&mut s.x, &s.a, 1.0, &s.eps, m, 1);
    // ln q = −½|ε|² − Σ ln chol(P⁺)_cc; ln p = −½|z|² − Σ ln B_cc with B z = x' − μ
    // (z kept in `s.f`). The −(m/2) ln 2π of both cancel.
    let zz = solve_lower(bf, m, |r| s.x[r] - mu[r * n + i], &mut s.f);
    let (ee, log_det_a) = (sum_sq(&s.eps[..m]), log_diag(&s.a, m));
    let ratio = -0.5 * (zz - ee) - log_det_b + log_det_a;
    (ratio.is_finite() && s.x[..m].iter().all(|v| v.is_finite())).then_some(ratio)
}

/// The bootstrap branch of the defensive mixture for particle `i`: with `x̂⁺` in
/// `s.xu` and `chol(P⁺)` in `s.a`, moves to `x' = μ + B ε` (into `s.x`) and returns
/// `ln p(x'|x) − ln g(x')`, `g = N(x̂⁺, P⁺)`; `None` if not finite.
fn bootstrap_move(
    bf: &[f64],
    log_det_b: f64,
    mu: &[f64],
    i: usize,
    n: usize,
    m: usize,
    s: &mut Scratch,
) -> Option<f64> {
    for c in 0..m {
        s.x[c] = mu[c * n + i] + (0..=c).map(|j| bf[c * m + j] * s.eps[j]).sum::<f64>();
    }
    // ln p = −½|ε|² − Σ ln B_cc; ln g = −½|y|² − Σ ln chol(P⁺)_cc with
    // chol(P⁺) y = x' − x̂⁺ (y kept in `s.f`).
    let yy = solve_lower(&s.a, m, |r| s.x[r] - s.xu[r], &mut s.f);
    let (ee, log_det_a) = (sum_sq(&s.eps[..m]), log_diag(&s.a, m));
    let ratio = -0.5 * (ee - yy) - log_det_b + log_det_a;
    (ratio.is_finite() && s.x[..m].iter().all(|v| v.is_finite())).then_some(ratio)
}

/// `ln p − ln q` for the mixture `q = (1 − β) g + β p`, from `r = ln p − ln g`:
/// `−ln((1 − β) e^{−r} + β)`, at most `−ln β`.
fn defensive_ratio(r: f64, beta: f64) -> f64 {
    -crate::log_add_exp((1.0 - beta).ln() - r, beta.ln())
}

/// A uniform on `[0, 1)` from a 64-bit word (its top 53 bits).
fn uniform(word: u64) -> f64 {
    (word >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// `Σ vᵢ²`, in order.
#[inline(always)]
fn sum_sq(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |a, x| a + x * x)
}

/// `Σ ln L_cc` of an `m × m` factor, in order.
#[inline(always)]
fn log_diag(l: &[f64], m: usize) -> f64 {
    (0..m).fold(0.0, |a, c| a + l[c * m + c].ln())
}
