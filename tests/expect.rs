//! The dual backward formula (the paper's §2.3): the closed-form backward recursion
//! against exact moments and against Monte Carlo, and the identity
//! `∫ C_N P_N = ∫ C_0 P_0`. Each statistical test states α, N and seed, and has a twin
//! on a deliberately wrong model that must be rejected.

mod common;
use cito::engine::{Estimate, ExpectConfig, RunConfig};
use cito::model::terminal::Terminal;
use cito::model::{Model, ModelVisitor, Scenario};
use cito::moments::{
    BackwardFunction, Gaussian, StepMoments, UpdateForm, backward_trajectory,
    backward_trajectory_with, predict, trajectory,
};
use cito_engine::registry::WEIGHTED;
use statrs::distribution::{ContinuousCDF, Normal, StudentsT};

const NAMES: [&str; 2] = ["x1", "x2"];

fn names() -> Vec<String> {
    NAMES.iter().map(|s| s.to_string()).collect()
}

fn bonferroni_z(alpha: f64, tests: usize) -> f64 {
    Normal::standard().inverse_cdf(1.0 - alpha / (2.0 * tests as f64))
}

/// The scenario text with `from` replaced by `to` (a deliberately wrong model).
fn perturbed(name: &str, steps: usize, from: &str, to: &str) -> Scenario {
    let text = std::fs::read_to_string(common::scenario_path(name)).unwrap();
    assert!(text.contains(from), "{from} not in {name}");
    Scenario::from_toml(
        &text.replace(from, to),
        &common::scenario_path(name),
        &cito::model::LoadOptions {
            steps: Some(steps),
            observations: None,
            ..Default::default()
        },
    )
    .unwrap()
}

struct Forward;
impl ModelVisitor for Forward {
    type Output = Vec<StepMoments>;
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        trajectory(model, UpdateForm::CounterTerm, false).unwrap()
    }
}

/// The closed-form `C_0` of each terminal.
struct Closed<'a>(&'a [Terminal]);
impl ModelVisitor for Closed<'_> {
    type Output = Vec<BackwardFunction>;
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        let rows = trajectory(model, UpdateForm::CounterTerm, false).unwrap();
        self.0
            .iter()
            .map(|t| {
                let form = t.gaussian_form(2).unwrap();
                backward_trajectory(model, &rows, &form).unwrap().remove(0)
            })
            .collect()
    }
}

/// Monte Carlo `C_0` at the start points (`None`: drawn from `N(x̂₀, P₀)`), with the
/// normaliser `log Π N_k = −log Z_K − shift`.
struct Mc<'a> {
    terminal: &'a Terminal,
    starts: &'a [Option<Vec<f64>>],
    cfg: ExpectConfig,
    shift: f64,
}
impl ModelVisitor for Mc<'_> {
    type Output = Vec<Estimate>;
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        let rows = trajectory(model, UpdateForm::CounterTerm, false).unwrap();
        let log_n = -rows.last().unwrap().log_z.unwrap() - self.shift;
        cito::engine::expect(model, self.terminal, self.starts, log_n, &self.cfg).unwrap()
    }
}

struct WeightedMean<'a>(&'a Terminal, u64, u64);
impl ModelVisitor for WeightedMean<'_> {
    type Output = f64;
    fn visit<M: Model>(self, model: &M) -> Self::Output {
        let cfg = RunConfig::new(WEIGHTED, self.1, self.2);
        cito::engine::weighted_terminal_mean(model, &cfg, self.0)
            .unwrap()
            .0
    }
}

/// Without a potential, `C_0(x)` of `x₁`, `x₁x₂` and `exp(aᵀx)` is a moment of the
/// free process from `δ_x`, which the forward prediction gives exactly: the recursion
/// reproduces it to rounding on `linear-free` (K = 50) at three start points.
#[test]
fn backward_recursion_reproduces_exact_free_moments() {
    let s = common::load("linear-free.toml", Some(50));
    let terminals: Vec<Terminal> = ["x1", "x1*x2", "exp:0.7,-0.4", "const:2.5"]
        .iter()
        .map(|t| Terminal::parse(t, &names()).unwrap())
        .collect();
    let closed = s.visit(Closed(&terminals));
    struct Pred(Vec<f64>);
    impl ModelVisitor for Pred {
        type Output = Gaussian;
        fn visit<M: Model>(self, model: &M) -> Gaussian {
            let mut g = Gaussian {
                mean: self.0,
                cov: faer::Mat::zeros(2, 2),
            };
            for k in 0..model.spec().steps {
                g = predict(model, k, &g).unwrap().state;
            }
            g
        }
    }
    for x in [[0.5, 0.5], [-1.0, 2.0], [0.0, 0.0]] {
        let g = s.visit(Pred(x.to_vec()));
        let (mu, c) = (&g.mean, &g.cov);
        let a = [0.7, -0.4];
        let quad =
            a[0] * a[0] * c[(0, 0)] + 2.0 * a[0] * a[1] * c[(0, 1)] + a[1] * a[1] * c[(1, 1)];
        let expect = [
            mu[0],
            mu[0] * mu[1] + c[(0, 1)],
            (a[0] * mu[0] + a[1] * mu[1] + 0.5 * quad).exp(),
            2.5,
        ];
        for (f, e) in closed.iter().zip(expect) {
            let got = f.eval(&x);
            assert!(
                (got - e).abs() <= 1e-12 * e.abs().max(1.0),
                "x = {x:?}: closed form {got} vs exact {e}"
            );
        }
    }
}

/// Closed form against Monte Carlo on `linear-target` (exact: affine drift, quadratic
/// target), K = 5 steps, four terminal functions (1, x₁, x₁x₂, exp(0.5x₁ − 0.3x₂)) at
/// three start points, N = 50000 paths each, seed 7: the 12 z statistics stay below the
/// Bonferroni bound for α = 1e-3. The start points are near the target, where the
/// discount weights keep an ESS above N/5 (asserted): from far away the weights
/// degenerate (at (−0.5, 1) after 10 steps the ESS is 1 of 20000) and the iid standard
/// error means nothing. Twin: the closed form of a model whose drift offset b is
/// (0.06, 0) instead of (0.01, 0) is rejected by the same Monte Carlo.
#[test]
fn closed_form_matches_monte_carlo_on_linear_target() {
    let steps = 5;
    let s = common::load("linear-target.toml", Some(steps));
    let terminals: Vec<Terminal> = ["const", "x1", "x1*x2", "exp:0.5,-0.3"]
        .iter()
        .map(|t| Terminal::parse(t, &names()).unwrap())
        .collect();
    let points = [vec![0.2, -0.1], vec![0.35, 0.1], vec![-0.1, 0.0]];
    let starts: Vec<Option<Vec<f64>>> = points.iter().cloned().map(Some).collect();
    let closed = s.visit(Closed(&terminals));
    let wrong = perturbed(
        "linear-target.toml",
        steps,
        "b = [0.01, 0.0]",
        "b = [0.06, 0.0]",
    )
    .visit(Closed(&terminals));
    let crit = bonferroni_z(1e-3, 12);
    let (mut worst, mut worst_wrong) = (0.0f64, 0.0f64);
    for (t, (c, w)) in terminals.iter().zip(closed.iter().zip(&wrong)) {
        let est = s.visit(Mc {
            terminal: t,
            starts: &starts,
            cfg: ExpectConfig::new(50_000, 7),
            shift: 0.0,
        });
        for (x, e) in points.iter().zip(&est) {
            assert!(e.ess > 10_000.0, "ESS {} at {x:?}", e.ess);
            let (v, se) = (e.value.unwrap(), e.std_error.unwrap());
            worst = worst.max(((v - c.eval(x)) / se).abs());
            worst_wrong = worst_wrong.max(((v - w.eval(x)) / se).abs());
        }
    }
    assert!(worst < crit, "worst |z| = {worst:.2} ≥ {crit:.2}");
    assert!(
        worst_wrong > crit,
        "a wrong drift went undetected: worst |z| = {worst_wrong:.2}"
    );
}

/// The closed form with a wrong normaliser (log N_k − 0.02 per step, i.e. C_0 off by
/// e^{−0.2}) is rejected by the Monte Carlo of the right model, which agrees with the
/// right closed form: `linear-target`, K = 10, terminal 1 at the target (0.2, −0.1),
/// N = 20000, seed 8, α = 1e-3.
#[test]
fn a_wrong_normaliser_is_rejected() {
    let steps = 10;
    let s = common::load("linear-target.toml", Some(steps));
    let t = Terminal::parse("const", &names()).unwrap();
    struct Wrong<'a>(&'a Terminal);
    impl ModelVisitor for Wrong<'_> {
        type Output = (BackwardFunction, BackwardFunction);
        fn visit<M: Model>(self, model: &M) -> Self::Output {
            let rows = trajectory(model, UpdateForm::CounterTerm, false).unwrap();
            let form = self.0.gaussian_form(2).unwrap();
            let log_n: Vec<f64> = rows[1..].iter().map(|r| -r.log_z_step.unwrap()).collect();
            let bad: Vec<f64> = log_n.iter().map(|l| l - 0.02).collect();
            (
                backward_trajectory_with(model, &rows, &form, &log_n)
                    .unwrap()
                    .remove(0),
                backward_trajectory_with(model, &rows, &form, &bad)
                    .unwrap()
                    .remove(0),
            )
        }
    }
    let (right, bad) = s.visit(Wrong(&t));
    let x = vec![0.2, -0.1];
    let e = s.visit(Mc {
        terminal: &t,
        starts: &[Some(x.clone())],
        cfg: ExpectConfig::new(20_000, 8),
        shift: 0.0,
    });
    let (v, se) = (e[0].value.unwrap(), e[0].std_error.unwrap());
    let crit = bonferroni_z(1e-3, 1);
    assert!(((v - right.eval(&x)) / se).abs() < crit);
    assert!(((v - bad.eval(&x)) / se).abs() > crit);
}

/// The identity `∫ C_N P_N = ∫ C_0 P_0` in the exact case (`linear-target`, K = 10), for
/// the terminals 1 and x₁: the left side from R = 10 weighted runs of 20000 particles
/// (seeds 300..310; its error from their spread), the right from `expect` over N = 100000
/// free paths drawn from N(x̂₀, P₀) (seed 9). The difference over its standard error
/// stays below the t bound (9 df) for α = 1e-3 Bonferroni over 2 tests. Twin: a
/// mis-normalised right side — the normalisers of the model with Σ_ν doubled — fails
/// visibly (ratio far from 1, |t| above the bound).
#[test]
fn identity_holds_in_the_exact_case_and_fails_when_mis_normalised() {
    let steps = 10;
    let s = common::load("linear-target.toml", Some(steps));
    let wrong = perturbed(
        "linear-target.toml",
        steps,
        "sigma_nu = [[0.1, 0.0], [0.0, 0.05]]",
        "sigma_nu = [[0.2, 0.0], [0.0, 0.1]]",
    );
    let log_z = s.visit(Forward).last().unwrap().log_z.unwrap();
    let log_z_wrong = wrong.visit(Forward).last().unwrap().log_z.unwrap();
    let crit = StudentsT::new(0.0, 1.0, 9.0)
        .unwrap()
        .inverse_cdf(1.0 - 1e-3 / 4.0);
    for spec in ["const", "x1"] {
        let t = Terminal::parse(spec, &names()).unwrap();
        let lefts: Vec<f64> = (300..310)
            .map(|seed| s.visit(WeightedMean(&t, 20_000, seed)))
            .collect();
        let r = lefts.len() as f64;
        let left = lefts.iter().sum::<f64>() / r;
        let left_var = lefts.iter().map(|l| (l - left).powi(2)).sum::<f64>() / (r - 1.0) / r;
        let mc = |shift: f64| {
            s.visit(Mc {
                terminal: &t,
                starts: &[None],
                cfg: ExpectConfig::new(100_000, 9),
                shift,
            })
            .remove(0)
        };
        let stat = |e: &Estimate| {
            let (v, se) = (e.value.unwrap(), e.std_error.unwrap());
            ((left - v) / (left_var + se * se).sqrt(), left / v)
        };
        let (t_ok, ratio_ok) = stat(&mc(0.0));
        assert!(
            t_ok.abs() < crit,
            "{spec}: |t| = {t_ok:.2}, ratio {ratio_ok:.4}"
        );
        let (t_bad, ratio_bad) = stat(&mc(log_z_wrong - log_z));
        assert!(
            t_bad.abs() > crit && (ratio_bad - 1.0).abs() > 0.1,
            "{spec}: the mis-normalised identity went undetected: |t| = {t_bad:.2}, ratio {ratio_bad:.4}"
        );
    }
}
