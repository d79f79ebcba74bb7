//! Tests that pin the README's claims (issue 14): the steps at which the difference
//! equations fail, derived here step by step with independent 2 × 2 arithmetic and
//! checked against the library and the CLI; a few cheaply checkable numbers of the
//! README (the first closed-loop control of the quadratic target, the barrier's
//! failed paths, the weighted `log Ẑ`, the `cito expect` and `cito plan` examples);
//! and the size and power of the validation at a reduced size, each with a stated
//! false-failure probability, plus the full runs (`#[ignore]`) asserting the rates the
//! README quotes.
//!
//! The statistical decisions go through one set of functions ([`check_size`],
//! [`check_power`], [`check_median_count`], [`calibration_verdict`]); the twin tests
//! feed them the verdicts of a validator that never rejects and of one that always
//! rejects, and assert that the calibration reports failure.

mod common;

use cito::engine::registry;
use cito::model::{Drift, LoadOptions, Model, ModelVisitor, Potential, Scenario};
use cito::moments::{Gaussian, MomentError, UpdateForm, predict, update};
use cito::validate::{CaseSpec, Perturbation, Statistic, Suite, ValidationRun, finish, run_case};
use common::*;
use std::path::{Path, PathBuf};

// ---------------------------------------------------------------------------------
// Small helpers.
// ---------------------------------------------------------------------------------

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The README with its line breaks as spaces (prose claims wrap anywhere).
fn readme() -> String {
    std::fs::read_to_string(root().join("README.md"))
        .unwrap()
        .replace('\n', " ")
}

fn stdout(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The number after the first `step ` in `text`.
fn step_in(text: &str) -> usize {
    let i = text
        .find("step ")
        .unwrap_or_else(|| panic!("no `step ` in {text}"));
    let digits: String = text[i + 5..]
        .chars()
        .take_while(|c| c.is_ascii_digit())
        .collect();
    digits
        .parse()
        .unwrap_or_else(|_| panic!("no step number in {text}"))
}

/// 2 × 2 row-major matrices.
type M2 = [f64; 4];

fn mm(a: &M2, b: &M2) -> M2 {
    [
        a[0] * b[0] + a[1] * b[2],
        a[0] * b[1] + a[1] * b[3],
        a[2] * b[0] + a[3] * b[2],
        a[2] * b[1] + a[3] * b[3],
    ]
}

fn tr(a: &M2) -> M2 {
    [a[0], a[2], a[1], a[3]]
}

fn add(a: &M2, b: &M2) -> M2 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3]]
}

fn scale(a: &M2, s: f64) -> M2 {
    [a[0] * s, a[1] * s, a[2] * s, a[3] * s]
}

fn det(a: &M2) -> f64 {
    a[0] * a[3] - a[1] * a[2]
}

fn inv(a: &M2) -> M2 {
    let d = det(a);
    [a[3] / d, -a[1] / d, -a[2] / d, a[0] / d]
}

fn mv(a: &M2, v: &[f64; 2]) -> [f64; 2] {
    [a[0] * v[0] + a[1] * v[1], a[2] * v[0] + a[3] * v[1]]
}

/// Positive definiteness of a symmetric 2 × 2 matrix (Sylvester: `a₁₁ > 0`, `det > 0`),
/// on its symmetric part.
fn is_pd(a: &M2) -> bool {
    let s = [a[0], 0.5 * (a[1] + a[2]), 0.5 * (a[1] + a[2]), a[3]];
    s[0] > 0.0 && det(&s) > 0.0
}

/// The smaller eigenvalue of the symmetric part of a 2 × 2 matrix.
fn min_eig(a: &M2) -> f64 {
    let (p, q, r) = (a[0], 0.5 * (a[1] + a[2]), a[3]);
    0.5 * (p + r) - (0.25 * (p - r) * (p - r) + q * q).sqrt()
}

const I2: M2 = [1.0, 0.0, 0.0, 1.0];

// ---------------------------------------------------------------------------------
// 1. The steps at which the difference equations fail, derived.
// ---------------------------------------------------------------------------------

/// What the independent recursion found.
#[derive(Debug)]
struct Derivation {
    /// The first step whose update cannot be taken (None: all steps done).
    fail_step: Option<usize>,
    /// `x̂⁻_k` for `k = 1..` (index `k − 1`), up to and including the failing step.
    predicted: Vec<[f64; 2]>,
    /// The smaller eigenvalue of the no-counter-term information matrix, per step.
    info_min_eig: Vec<f64>,
    /// The step of the library's error when stepping `predict`/`update` in lockstep.
    library_fail_step: Option<usize>,
    /// Largest relative difference of the updated means, independent vs library.
    worst_mean_diff: f64,
}

/// The prediction `x̂⁻ = x̂ + f Δt`, `P⁻ = F P Fᵀ + QΔt` and, without the counter term,
/// `P⁺ = (P⁻⁻¹ + (HᵀWH + C)Δt)⁻¹`, `x̂⁺ = x̂⁻ + P⁺Hᵀg Δt` (failing when the information
/// matrix is not positive definite); with it, `S = Σ_ν/Δt + HP⁻Hᵀ`, `K = P⁻HᵀS⁻¹`,
/// `x̂⁺ = x̂⁻ + KΣ_ν g`, Joseph `P⁺` (failing when `x̂⁻` leaves the domain `x > 0` of the
/// barrier, tested on the coordinates themselves, not through `V`). Written with 2 × 2
/// arithmetic from the model's drift and potential only; `cito::moments::{predict,
/// update}` run in lockstep for comparison.
struct Derive {
    counter_term: bool,
    barrier_domain: bool,
}

impl ModelVisitor for Derive {
    type Output = Derivation;
    fn visit<M: Model>(self, model: &M) -> Derivation {
        let spec = model.spec();
        assert_eq!(spec.dim(), 2);
        let pot = model.potential().expect("a potential");
        assert_eq!(pot.residual_dim(), 2);
        let dt = spec.dt;
        let q: M2 = [spec.q[0], spec.q[1], spec.q[2], spec.q[3]];
        let mut x = [spec.mean0[0], spec.mean0[1]];
        let mut p: M2 = [spec.cov0[0], spec.cov0[1], spec.cov0[2], spec.cov0[3]];
        let form = if self.counter_term {
            UpdateForm::CounterTerm
        } else {
            UpdateForm::NoCounterTerm
        };
        let mut lib = Some(Gaussian::initial(spec));
        let mut out = Derivation {
            fail_step: None,
            predicted: Vec::new(),
            info_min_eig: Vec::new(),
            library_fail_step: None,
            worst_mean_diff: 0.0,
        };
        for k in 1..=spec.steps {
            // The library, one step.
            if let Some(g) = lib.take() {
                let r: Result<Gaussian, MomentError> = predict(model, k - 1, &g)
                    .and_then(|pr| update(model, k, &pr.state, form).map(|u| u.state));
                match r {
                    Ok(s) => lib = Some(s),
                    Err(MomentError::Domain { step, .. })
                    | Err(MomentError::NotPositiveDefinite { step, .. })
                    | Err(MomentError::NonFinite { step, .. }) => {
                        out.library_fail_step = Some(step)
                    }
                    Err(e) => panic!("{e}"),
                }
            }
            // The independent recursion.
            let t = spec.time(k - 1);
            let (mut f, mut jf) = ([0.0; 2], [0.0; 4]);
            model.drift().eval(t, &x, &mut f);
            model.drift().jacobian(t, &x, &mut jf);
            let xp = [x[0] + f[0] * dt, x[1] + f[1] * dt];
            let fm = add(&I2, &scale(&jf, dt));
            let pp = add(&mm(&mm(&fm, &p), &tr(&fm)), &scale(&q, dt));
            out.predicted.push(xp);
            if self.barrier_domain && (xp[0] <= 0.0 || xp[1] <= 0.0) {
                out.fail_step = Some(k);
                break;
            }
            let at = spec.at(k);
            let (mut l, mut dl, mut g, mut w) = ([0.0; 2], [0.0; 4], [0.0; 2], [0.0; 4]);
            pot.residual(at, &xp, &mut l);
            pot.residual_jacobian(at, &xp, &mut dl);
            pot.gradient(at, &l, &mut g);
            pot.hessian(at, &l, &mut w);
            let h = scale(&dl, -1.0); // H = −∂l/∂x
            let ht_g = mv(&tr(&h), &g);
            if self.counter_term {
                let sigma = inv(&w);
                let s = add(&scale(&sigma, 1.0 / dt), &mm(&mm(&h, &pp), &tr(&h)));
                let gain = mm(&mm(&pp, &tr(&h)), &inv(&s));
                let dx = mv(&gain, &mv(&sigma, &g));
                x = [xp[0] + dx[0], xp[1] + dx[1]];
                let a = add(&I2, &scale(&mm(&gain, &h), -1.0));
                p = add(
                    &mm(&mm(&a, &pp), &tr(&a)),
                    &scale(&mm(&mm(&gain, &sigma), &tr(&gain)), 1.0 / dt),
                );
            } else {
                let mut c = [0.0; 4];
                pot.residual_curvature(at, &xp, &g, &mut c);
                let info = add(&inv(&pp), &scale(&add(&mm(&mm(&tr(&h), &w), &h), &c), dt));
                out.info_min_eig.push(min_eig(&info));
                if !is_pd(&info) {
                    out.fail_step = Some(k);
                    break;
                }
                p = inv(&info);
                let dx = mv(&p, &[ht_g[0] * dt, ht_g[1] * dt]);
                x = [xp[0] + dx[0], xp[1] + dx[1]];
            }
            if let Some(s) = &lib {
                for i in 0..2 {
                    let d = (s.mean[i] - x[i]).abs() / x[i].abs().max(1.0);
                    out.worst_mean_diff = out.worst_mean_diff.max(d);
                }
            }
        }
        out
    }
}

fn load_steps(name: &str, steps: usize) -> Scenario {
    load(name, Some(steps))
}

/// README: "`--no-counter-term` … fails naming the step (the paper's EKF scenario fails
/// at step 457 this way)". Derived: the no-counter-term recursion on `paper-ekf`
/// (5000 steps), written here in 2 × 2 arithmetic, first meets an information matrix
/// `P⁻⁻¹ + (HᵀWH + C)Δt` that is not positive definite at step 457; the library's
/// `update` fails at the same step, the CLI's error names it (exit 2, no file), and the
/// README quotes it.
#[test]
fn ekf_without_counter_term_fails_at_step_457() {
    let s = load("paper-ekf.toml", None);
    let d = s.visit(Derive {
        counter_term: false,
        barrier_domain: false,
    });
    let step = d
        .fail_step
        .expect("the no-counter-term update never failed");
    let e = &d.info_min_eig;
    eprintln!(
        "EKF without counter term: fails at step {step}; smaller eigenvalue of the information matrix at steps {}..={step}: {:?}; independent vs library means ≤ {:.1e}",
        step - 2,
        &e[e.len() - 3..],
        d.worst_mean_diff
    );
    assert_eq!(step, 457);
    // Positive definite at every earlier step, indefinite at 457.
    assert!(e[..e.len() - 1].iter().all(|&v| v > 0.0));
    assert!(e[e.len() - 1] <= 0.0);
    assert_eq!(
        d.library_fail_step,
        Some(step),
        "the library fails elsewhere"
    );
    assert!(d.worst_mean_diff < 1e-9, "{}", d.worst_mean_diff);

    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.parquet");
    let sc = scenario_path("paper-ekf.toml");
    let o = cito(&[
        "moments",
        sc.to_str().unwrap(),
        "--no-counter-term",
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("is not positive definite"), "{err}");
    assert!(err.contains("without the counter term"), "{err}");
    assert_eq!(step_in(&err), step, "{err}");
    assert!(!out.exists(), "a failed run left a file");
    assert!(
        readme().contains(&format!("fails at step {step} this way")),
        "the README does not quote step {step}"
    );
}

/// README / MODEL.md §6: the barrier's equations leave the domain at step 404 with the
/// predicted mean (6.8876, −0.0229). Derived: the counter-term recursion on
/// `paper-log-barrier` at K = 5000, in 2 × 2 arithmetic, first predicts a mean with a
/// coordinate ≤ 0 at step 404, at (6.8876, −0.0229) to 4 digits, x₂ < 0, while the
/// predicted mean of step 403 is inside (both coordinates > 0); the library and the CLI
/// (exit 2, "outside the potential's domain", no file) name the same step and mean.
#[test]
fn barrier_leaves_the_domain_at_step_404() {
    let s = load_steps("paper-log-barrier.toml", 5000);
    let d = s.visit(Derive {
        counter_term: true,
        barrier_domain: true,
    });
    let step = d.fail_step.expect("the barrier never left the domain");
    let at = d.predicted[step - 1];
    let before = d.predicted[step - 2];
    eprintln!(
        "barrier: predicted mean at step {} = {before:?}, at step {step} = {at:?}; independent vs library means ≤ {:.1e}",
        step - 1,
        d.worst_mean_diff
    );
    assert_eq!(step, 404);
    assert!(
        (at[0] - 6.8876).abs() < 5e-5 && (at[1] + 0.0229).abs() < 5e-5,
        "{at:?}"
    );
    assert!(at[1] < 0.0);
    assert!(before[0] > 0.0 && before[1] > 0.0, "step 403: {before:?}");
    assert_eq!(d.library_fail_step, Some(step));
    assert!(d.worst_mean_diff < 1e-9, "{}", d.worst_mean_diff);

    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.parquet");
    let sc = scenario_path("paper-log-barrier.toml");
    let o = cito(&[
        "moments",
        sc.to_str().unwrap(),
        "--steps",
        "5000",
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("outside the potential's domain"), "{err}");
    assert_eq!(step_in(&err), step, "{err}");
    // The CLI prints the mean in full: the same as the derived one to 1e-9.
    let open = err.find('[').unwrap();
    let close = err.find(']').unwrap();
    let mean: Vec<f64> = err[open + 1..close]
        .split(',')
        .map(|v| v.trim().parse().unwrap())
        .collect();
    assert!(
        (mean[0] - at[0]).abs() < 1e-9 && (mean[1] - at[1]).abs() < 1e-9,
        "{mean:?} vs {at:?}"
    );
    assert!(!out.exists());
    let text = readme();
    assert!(text.contains(&format!("step {step}")), "README");
    assert!(
        text.contains(&format!("({:.4}, −{:.4})", at[0], -at[1])),
        "README"
    );
    // At the shipped K = 400 the equations run through.
    let ok = load("paper-log-barrier.toml", None).visit(Derive {
        counter_term: true,
        barrier_domain: true,
    });
    assert_eq!(ok.fail_step, None);
}

/// The twin of both failure tests: the same recursion with the counter term on the
/// EKF runs all 5000 steps (so "fails at 457" is a property of the no-counter-term
/// form), and on the barrier at K = 403 it never leaves the domain.
#[test]
fn with_the_counter_term_the_ekf_runs_through() {
    let s = load("paper-ekf.toml", None);
    let d = s.visit(Derive {
        counter_term: true,
        barrier_domain: false,
    });
    assert_eq!(d.fail_step, None);
    assert_eq!(d.library_fail_step, None);
    assert!(d.worst_mean_diff < 1e-9, "{}", d.worst_mean_diff);
    let b = load_steps("paper-log-barrier.toml", 403).visit(Derive {
        counter_term: true,
        barrier_domain: true,
    });
    assert_eq!(b.fail_step, None);
}

// ---------------------------------------------------------------------------------
// 1b. Other README numbers that are cheap to check.
// ---------------------------------------------------------------------------------

fn read(path: &Path) -> cito::io::ReadTable {
    cito::io::ReadTable::open(path).unwrap()
}

/// README, Figs. 2–3: "every closed-loop path jumps to the target in the first step
/// (the control of step 1 is ≈ (−0.30, −0.60))". A closed-loop run of 2000 paths
/// (seed 2, 5 steps): the mean control of step 1 is (−0.30, −0.60) to 2 digits, it is
/// the same for every path (all start at x̂₀ with P₀: control variance < 1e-20), it
/// equals the difference equations' `u` of step 1 to 1e-9, and the mean state of step 1
/// is within 0.05 of the target (0.2, −0.1).
#[test]
fn quadratic_target_first_control() {
    let dir = tempfile::tempdir().unwrap();
    let stats = dir.path().join("cl.parquet");
    let mom = dir.path().join("m.parquet");
    let sc = scenario_path("paper-quadratic-target.toml");
    let sc = sc.to_str().unwrap();
    let o = cito(&[
        "run",
        sc,
        "--sampler",
        "closed-loop",
        "--paths",
        "2000",
        "--seed",
        "2",
        "--steps",
        "5",
        "--quiet",
        "--out",
        stats.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = cito(&[
        "moments",
        sc,
        "--steps",
        "5",
        "--out",
        mom.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let t = read(&stats);
    let m = read(&mom);
    let u = |c: &str| t.opt_f64_column(c).unwrap()[1].unwrap();
    let (u1, u2) = (u("u_mean_x1"), u("u_mean_x2"));
    eprintln!("closed-loop control of step 1: ({u1:.4}, {u2:.4})");
    assert!(
        (u1 + 0.30).abs() < 0.005 && (u2 + 0.60).abs() < 0.005,
        "({u1}, {u2})"
    );
    for c in ["u_cov_x1_x1", "u_cov_x2_x2"] {
        assert!(u(c).abs() < 1e-20, "{c} = {}", u(c));
    }
    let mu = |c: &str| m.opt_f64_column(c).unwrap()[1].unwrap();
    assert!((u1 - mu("u_x1")).abs() < 1e-9 && (u2 - mu("u_x2")).abs() < 1e-9);
    let x = |c: &str| t.opt_f64_column(c).unwrap()[1].unwrap();
    assert!((x("mean_x1") - 0.2).abs() < 0.05 && (x("mean_x2") + 0.1).abs() < 0.05);
    assert!(readme().contains("≈ (−0.30, −0.60)"));
}

/// README, Figs. 4–5: "16 of the 20 shown and 7886 of the 10 000 are gone by t = 400"
/// (closed-loop, N = 10 000, seed 3, as `cito figures` runs it). Exact counts: the
/// engine is bit-reproducible, so a change is a deliberate README update.
#[test]
fn barrier_closed_loop_failures() {
    let dir = tempfile::tempdir().unwrap();
    let stats = dir.path().join("lb.parquet");
    let paths = dir.path().join("lbp.parquet");
    let sc = scenario_path("paper-log-barrier.toml");
    let o = cito(&[
        "run",
        sc.to_str().unwrap(),
        "--sampler",
        "closed-loop",
        "--paths",
        "10000",
        "--seed",
        "3",
        "--quiet",
        "--out",
        stats.to_str().unwrap(),
        "--paths-out",
        paths.to_str().unwrap(),
        "--paths-keep",
        "20",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let t = read(&stats);
    let failed = *t.u64_column("n_failed").unwrap().last().unwrap();
    let p = read(&paths);
    let step = p.u64_column("step").unwrap();
    let x1 = p.opt_f64_column("x_x1").unwrap();
    let gone = step
        .iter()
        .zip(&x1)
        .filter(|(s, x)| **s == 400 && x.is_none())
        .count();
    eprintln!("barrier closed-loop: {failed} of 10000 failed, {gone} of the 20 kept");
    assert_eq!((failed, gone), (7886, 16));
    assert!(readme().contains(&format!(
        "{gone} of the 20 shown and {failed} of the 10 000"
    )));
}

/// README, weighted band figure: "`log Ẑ` at `t = 5000` is −8619.08 against the
/// equations' −8618.17" (weighted, N = 10 000, seed 5, as `cito figures` runs it).
#[test]
fn weighted_log_z_of_the_gallery() {
    let dir = tempfile::tempdir().unwrap();
    let stats = dir.path().join("w.parquet");
    let mom = dir.path().join("m.parquet");
    let sc = scenario_path("paper-quadratic-target.toml");
    let sc = sc.to_str().unwrap();
    let o = cito(&[
        "run",
        sc,
        "--sampler",
        "weighted",
        "--paths",
        "10000",
        "--seed",
        "5",
        "--quiet",
        "--out",
        stats.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = cito(&["moments", sc, "--out", mom.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mc = read(&stats).opt_f64_column("log_z").unwrap();
    let eq = read(&mom).opt_f64_column("log_z").unwrap();
    let (mc, eq) = (mc.last().unwrap().unwrap(), eq.last().unwrap().unwrap());
    let claim = format!("is {mc:.2} against the equations' {eq:.2}");
    let text = readme().replace('−', "-");
    eprintln!("weighted log Ẑ(5000) = {mc:.2}, equations {eq:.2}");
    assert!(
        text.contains(&claim),
        "README does not quote {mc:.2} / {eq:.2}"
    );
    assert_eq!(
        (format!("{mc:.2}"), format!("{eq:.2}")),
        ("-8618.63".into(), "-8618.17".into())
    );
}

/// README, `cito expect`: the printed table of the example (linear-target, `x1`,
/// 100 000 paths, seed 1, 5 steps, three start points) appears verbatim in the README,
/// and each estimate is within 3 standard errors of its closed form.
#[test]
fn expect_example_table() {
    let sc = scenario_path("linear-target.toml");
    let o = cito(&[
        "expect",
        sc.to_str().unwrap(),
        "--terminal",
        "x1",
        "--paths",
        "100000",
        "--seed",
        "1",
        "--steps",
        "5",
        "--from",
        "0.2,-0.1",
        "--from",
        "0.35,0.1",
        "--from",
        "0.5,0.5",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    let text = readme();
    let rows: Vec<&str> = out
        .lines()
        .filter(|l| l.trim_start().starts_with(['0', '1', '2']))
        .collect();
    assert_eq!(rows.len(), 3, "{out}");
    for r in &rows {
        assert!(text.contains(r), "README lacks the row {r:?}");
        let v: Vec<f64> = r
            .split_whitespace()
            .skip(2)
            .take(3)
            .map(|x| x.parse().unwrap())
            .collect();
        assert!((v[0] - v[2]).abs() < 3.0 * v[1], "{r}");
    }
}

/// README, `cito plan`: "`linear-free`, `--detect drift=1.05`: N = 7,636".
#[test]
fn plan_example() {
    let sc = scenario_path("linear-free.toml");
    let o = cito(&[
        "plan",
        sc.to_str().unwrap(),
        "--sampler",
        "free",
        "--detect",
        "drift=1.05",
        "--power",
        "0.99",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    let line = out
        .lines()
        .find(|l| l.starts_with("paths needed"))
        .unwrap_or_else(|| panic!("{out}"));
    let n = line.rsplit("N = ").next().unwrap().trim();
    assert_eq!(n, "7,636", "{line}");
    assert!(readme().contains(&format!("`--detect drift=1.05`: N = {n}")));
}

// ---------------------------------------------------------------------------------
// 2. Size and power.
// ---------------------------------------------------------------------------------

/// The largest false-failure probability any statistical assertion here may have.
const EPS: f64 = 1e-4;
const ALPHA: f64 = 0.01;

/// `ln C(n, k)`.
fn ln_choose(n: u64, k: u64) -> f64 {
    (1..=k).map(|i| ((n - k + i) as f64 / i as f64).ln()).sum()
}

/// `P(X = k)`, `X ~ Binomial(n, p)`.
fn binom_pmf(k: u64, n: u64, p: f64) -> f64 {
    if p <= 0.0 {
        return if k == 0 { 1.0 } else { 0.0 };
    }
    if p >= 1.0 {
        return if k == n { 1.0 } else { 0.0 };
    }
    (ln_choose(n, k) + k as f64 * p.ln() + (n - k) as f64 * (1.0 - p).ln()).exp()
}

/// `P(X > r)` by the exact sum.
fn binom_above(r: u64, n: u64, p: f64) -> f64 {
    (r + 1..=n).map(|k| binom_pmf(k, n, p)).sum()
}

/// `P(X < r)` by the exact sum.
fn binom_below(r: u64, n: u64, p: f64) -> f64 {
    (0..r).map(|k| binom_pmf(k, n, p)).sum()
}

/// The smallest `r` with `P(Binomial(n, α) > r) ≤ eps`: at most `r` of `n` runs of a
/// validator of size ≤ α reject, except with probability ≤ eps (the tail is increasing
/// in α, so the bound holds for every size ≤ α).
fn size_r_max(n: u64, alpha: f64, eps: f64) -> u64 {
    (0..=n).find(|&r| binom_above(r, n, alpha) <= eps).unwrap()
}

/// The largest `r` with `P(Binomial(n, p_low) < r) ≤ eps`: at least `r` of `n` runs of a
/// test of power ≥ p_low reject, except with probability ≤ eps.
fn power_r_min(n: u64, p_low: f64, eps: f64) -> u64 {
    (0..=n)
        .rev()
        .find(|&r| binom_below(r, n, p_low) <= eps)
        .unwrap()
}

/// The size decision: `rejections` of `n` independent runs at family-wise level α.
fn check_size(rejections: u64, n: u64, alpha: f64, eps: f64) -> Result<(), String> {
    let r = size_r_max(n, alpha, eps);
    if rejections <= r {
        Ok(())
    } else {
        Err(format!(
            "size: {rejections} of {n} runs rejected, more than {r} (P(Bin({n}, {alpha}) > {r}) ≤ {eps})"
        ))
    }
}

/// The power decision: `rejections` of `n` independent runs of a wrong model.
fn check_power(rejections: u64, n: u64, p_low: f64, eps: f64) -> Result<(), String> {
    let r = power_r_min(n, p_low, eps);
    if rejections >= r {
        Ok(())
    } else {
        Err(format!(
            "power: {rejections} of {n} runs rejected, fewer than {r} (P(Bin({n}, {p_low}) < {r}) ≤ {eps})"
        ))
    }
}

/// Uniformity of `p` raw p-values, iid over seeds: the number at most ½ is
/// Binomial(n, ½); it must lie in `[lo, n − lo]` with `P(X < lo) ≤ eps/2` (so two-sided
/// ≤ eps). A validator that reports p = 1 (never rejects) fails it.
fn check_median_count(what: &str, p: &[f64], eps: f64) -> Result<(), String> {
    let n = p.len() as u64;
    let lo = power_r_min(n, 0.5, eps / 2.0);
    let k = p.iter().filter(|&&v| v <= 0.5).count() as u64;
    if k >= lo && k <= n - lo {
        Ok(())
    } else {
        Err(format!(
            "{what}: {k} of {n} raw p-values ≤ ½, outside [{lo}, {}] (two-sided probability ≤ {eps})",
            n - lo
        ))
    }
}

/// The calibration verdict of a validator: its run-level size on the correct model
/// and its power on a wrong one. A validator that never rejects passes the size half
/// and must fail the power half; one that always rejects fails the size half.
fn calibration_verdict(
    size_runs: &[bool],
    power_runs: &[bool],
    alpha: f64,
    p_low: f64,
    eps: f64,
) -> Result<(), String> {
    let count = |r: &[bool]| r.iter().filter(|&&x| x).count() as u64;
    check_size(count(size_runs), size_runs.len() as u64, alpha, eps)?;
    check_power(count(power_runs), power_runs.len() as u64, p_low, eps)
}

/// The exact suite (`data/validation/exact.toml`) as the CLI prepares it with
/// `--paths N --steps K --seed 1 [--perturb P]`.
fn exact_suite(
    paths: u64,
    steps: Option<usize>,
    perturb: Option<&str>,
) -> Vec<(Scenario, CaseSpec)> {
    suite_cases("exact.toml", Some(paths), steps, perturb)
}

fn suite_cases(
    file: &str,
    paths: Option<u64>,
    steps: Option<usize>,
    perturb: Option<&str>,
) -> Vec<(Scenario, CaseSpec)> {
    let suite = Suite::load(&root().join("data/validation").join(file)).unwrap();
    suite
        .cases
        .iter()
        .map(|c| {
            let scenario = Scenario::load(
                &c.scenario,
                &LoadOptions {
                    steps: steps.or(c.steps),
                    observations: None,
                    ..Default::default()
                },
            )
            .unwrap();
            let sampler = c.sampler;
            let name = format!("{}/{}", scenario.name, sampler.name);
            let mut spec = CaseSpec::new(
                name,
                sampler,
                paths.or(c.paths).unwrap(),
                c.seed.unwrap_or(1),
            );
            spec.replicates = c.replicates.unwrap_or(cito::validate::DEFAULT_REPLICATES);
            spec.every = c.every.unwrap_or(1);
            spec.perturb = match perturb {
                Some(p) => p.parse::<Perturbation>().unwrap(),
                None => c.perturb.clone().unwrap_or_default(),
            };
            spec.proposal = c.proposal.unwrap_or_default();
            (scenario, spec)
        })
        .collect()
}

/// The run of seed `seed` (every case's seed; the CLI's `--seed`).
fn run_seed(cases: &[(Scenario, CaseSpec)], seed: u64) -> ValidationRun {
    let results = cases
        .iter()
        .map(|(s, c)| {
            let mut c = c.clone();
            c.seed = seed;
            run_case(s, &c).unwrap()
        })
        .collect();
    finish(results, ALPHA)
}

fn raw_p_at(run: &ValidationRun, case: usize, stat: Statistic, step: usize) -> Option<f64> {
    run.cases[case]
        .records
        .iter()
        .find(|r| r.statistic == stat && r.step == step)
        .and_then(|r| r.p_raw)
}

/// Size at CI size: the exact suite (eight cases with the two guided ones, 670 tests per run) at N = 1000 (the
/// weighted sampler R = 20 × 1000), K = 30, α = 0.01, seeds 1..=100 — the README's
/// "CI-size suite (`--paths 1000 --steps 30`, 100 seeds)".
///
/// * Run level: the runs are independent and each rejects with probability ≤ α (Holm),
///   so the number rejecting is stochastically below Binomial(100, 0.01); the test
///   asserts ≤ r_max = 6, computed as the smallest r with P(Bin(100, 0.01) > r) ≤ 1e-4
///   (false-failure probability ≤ 1e-4, the exact binomial sum). The README's count
///   for these seeds, 1 of 100, is asserted exactly as well (the engine is
///   bit-reproducible: a change there is a deliberate README update).
/// * Single tests, which must not be silent: at the last step (k = 30) the raw p-values
///   of each statistic of the independent-path cases (free and closed-loop; mean-chi2
///   and u-mean-chi2 exact χ², cov-lr Bartlett-corrected with an O(n⁻²) error) are iid
///   uniform over the seeds, so the count ≤ ½ is Binomial(100, ½); each of the 10
///   (case, statistic) pairs must lie in its two-sided interval of probability ≤ 1e-5,
///   Bonferroni: false-failure ≤ 1e-4 in total. A validator that reports p = 1 fails.
///
/// What it catches: a validator that rejects too often (miscalibrated statistic,
/// missing multiplicity correction, a biased reference), and one whose single tests
/// are stuck at p = 1. About 10 s on 2 cores.
#[test]
fn ci_size_of_the_exact_suite() {
    let cases = exact_suite(1000, Some(30), None);
    let seeds = 1..=100u64;
    let runs: Vec<ValidationRun> = seeds.clone().map(|s| run_seed(&cases, s)).collect();
    let rejected: Vec<bool> = runs.iter().map(|r| r.rejected()).collect();
    let r = rejected.iter().filter(|&&x| x).count() as u64;
    eprintln!(
        "CI-size exact suite: {r} of 100 runs rejected (r_max = {}), {} tests per run",
        size_r_max(100, ALPHA, EPS),
        runs[0].n_tests
    );
    assert_eq!(size_r_max(100, ALPHA, EPS), 6);
    check_size(r, 100, ALPHA, EPS).unwrap();
    assert_eq!(runs[0].n_tests, 670);
    assert_eq!(
        r, 0,
        "README: the CI-size suite with the guided cases rejects 0 of 100"
    );
    assert!(readme().contains("670 tests per run and rejects 0 of 100"));

    let mut pairs = 0;
    for (i, (_, c)) in cases.iter().enumerate() {
        if c.sampler.interacting {
            continue;
        }
        for stat in [
            Statistic::MeanChi2,
            Statistic::CovLr,
            Statistic::ControlMeanChi2,
        ] {
            let p: Vec<f64> = runs
                .iter()
                .filter_map(|r| raw_p_at(r, i, stat, 30))
                .collect();
            if p.is_empty() {
                continue;
            }
            assert_eq!(p.len(), 100);
            pairs += 1;
            check_median_count(&format!("{} {}", c.name, stat.name()), &p, EPS / 10.0).unwrap();
        }
    }
    assert_eq!(pairs, 10);
}

/// Power at CI size, the twin of [`ci_size_of_the_exact_suite`]: the same suite and
/// size with the drift scaled by 1.2 (`--perturb drift=1.2`), seeds 1..=50. Measured
/// before this test was written: 100 of 100 runs rejected (seeds 1..=100; 99 %
/// Clopper–Pearson lower bound 0.948), so p_low = 0.9 is a conservative lower bound
/// of the power; the test asserts ≥ r_min rejections, r_min the largest r with
/// P(Bin(50, 0.9) < r) ≤ 1e-4 (false-failure ≤ 1e-4). A validator that never rejects
/// (0 of 50) fails it. About 5 s.
#[test]
fn ci_power_of_the_exact_suite() {
    let cases = exact_suite(1000, Some(30), Some("drift=1.2"));
    let rejected: Vec<bool> = (1..=50u64)
        .map(|s| run_seed(&cases, s).rejected())
        .collect();
    let r = rejected.iter().filter(|&&x| x).count() as u64;
    let r_min = power_r_min(50, 0.9, EPS);
    eprintln!("CI-size exact suite, drift × 1.2: {r} of 50 runs rejected (r_min = {r_min})");
    check_power(r, 50, 0.9, EPS).unwrap();
}

/// "A calibration test that never rejects must fail": the verdicts of a validator that
/// never rejects, fed to the same decision functions as the two tests above. Its size
/// is fine (0 of 100 — which is why a size check alone, like a Clopper–Pearson interval
/// containing α, cannot catch it: the README's full calibration measured 0 of 200), but
/// the power half fails (0 of 50 < r_min), and its single-test p-values (all 1) fail the
/// median count. Likewise a validator that always rejects fails the size half.
#[test]
fn a_validator_that_never_rejects_fails_the_calibration() {
    let never = |n: usize| vec![false; n];
    let always = |n: usize| vec![true; n];
    assert!(check_size(0, 100, ALPHA, EPS).is_ok());
    let e = calibration_verdict(&never(100), &never(50), ALPHA, 0.9, EPS).unwrap_err();
    assert!(e.starts_with("power"), "{e}");
    assert!(check_median_count("never", &[1.0; 100], EPS / 10.0).is_err());
    let e = calibration_verdict(&always(100), &always(50), ALPHA, 0.9, EPS).unwrap_err();
    assert!(e.starts_with("size"), "{e}");
    // A validator that rejects just often enough on both sides passes.
    let mut size = never(100);
    size[..6].iter_mut().for_each(|x| *x = true);
    let mut power = always(50);
    let r_min = power_r_min(50, 0.9, EPS) as usize;
    power[r_min..].iter_mut().for_each(|x| *x = false);
    calibration_verdict(&size, &power, ALPHA, 0.9, EPS).unwrap();
    size[6] = true;
    assert!(calibration_verdict(&size, &power, ALPHA, 0.9, EPS).is_err());
    size[6] = false;
    power[r_min - 1] = false;
    assert!(calibration_verdict(&size, &power, ALPHA, 0.9, EPS).is_err());
    // The binomial sums against hand values: P(Bin(100, .01) > 6) ≈ 7.4e-5 (Poisson(1)
    // gives 8.3e-5), P(Bin(100, .01) > 5) ≈ 5.0e-4.
    assert!(
        (binom_above(6, 100, 0.01) - 7.4e-5).abs() < 0.5e-5,
        "{}",
        binom_above(6, 100, 0.01)
    );
    assert!(binom_above(5, 100, 0.01) > EPS);
    let total: f64 = (0..=50).map(|k| binom_pmf(k, 50, 0.3)).sum();
    assert!((total - 1.0).abs() < 1e-12);
}

/// Counts and per-statistic raw rates of a calibration, as the README prints them.
fn raw_rates(runs: &[ValidationRun]) -> Vec<(Statistic, u64, u64)> {
    let mut out: Vec<(Statistic, u64, u64)> = Vec::new();
    for r in runs {
        for c in r.cases.iter().filter(|c| c.tested) {
            for rec in &c.records {
                if let Some(p) = rec.p_raw {
                    let i = match out.iter().position(|x| x.0 == rec.statistic) {
                        Some(i) => i,
                        None => {
                            out.push((rec.statistic, 0, 0));
                            out.len() - 1
                        }
                    };
                    out[i].2 += 1;
                    if p <= r.alpha {
                        out[i].1 += 1;
                    }
                }
            }
        }
    }
    out
}

/// The full calibration of the README: `cito validate --suite data/validation/exact.toml
/// --paths 5000 --steps 100 --seed 1 --calibrate --seeds 200`: 0 of 200 runs rejected,
/// 1606 tests per run, and the raw single-test rates the README prints (0.88 % of
/// 80,400 mean-chi2, 0.87 % of 80,400 cov-lr, 1.00 % of 39,600 u-mean-chi2, 0.96 % of
/// 40,400 mean-hotelling, 1.05 % of 40,400 cov-hotelling, 1.00 % of 40,000 logz-t).
/// Plus the statistical form: ≤ r_max = 8 of 200 (P(Bin(200, 0.01) > 8) ≤ 1e-4).
#[test]
#[ignore = "full run: N = 5000, K = 100, 200 seeds, about 6–7 minutes on 2 cores"]
fn full_calibration_rates_of_the_readme() {
    let cases = exact_suite(5000, Some(100), None);
    let runs: Vec<ValidationRun> = (1..=200u64).map(|s| run_seed(&cases, s)).collect();
    let r = runs.iter().filter(|r| r.rejected()).count() as u64;
    check_size(r, 200, ALPHA, EPS).unwrap();
    assert_eq!(r, 0, "README: 0 of 200 runs rejected");
    assert_eq!(runs[0].n_tests, 1606);
    let rates = raw_rates(&runs);
    // The rates as `cito validate --calibrate` prints them (`{:.4}` of k/n), which the
    // README quotes in per cent: 0.0100 is "1.00 %". (Formatting 100·k/n with two
    // decimals instead rounds 398/40000 = 0.995 % down to 0.99: the binary value of
    // 0.995 lies below it.)
    let want = [
        (Statistic::MeanChi2, "0.0088", 80_400),
        (Statistic::CovLr, "0.0087", 80_400),
        (Statistic::ControlMeanChi2, "0.0100", 39_600),
        (Statistic::MeanHotelling, "0.0096", 40_400),
        (Statistic::CovHotelling, "0.0105", 40_400),
        (Statistic::LogZT, "0.0100", 40_000),
    ];
    for (stat, rate, n) in want {
        let (_, k, m) = rates.iter().find(|x| x.0 == stat).unwrap();
        let got = format!("{:.4}", *k as f64 / *m as f64);
        assert_eq!(
            (got.as_str(), *m),
            (rate, n),
            "{} ({k} of {m})",
            stat.name()
        );
    }
}

/// The full power measurement of the README: the `power.toml` suite (N = 1e5 per case,
/// weighted 20 × 5000, K = 100), 50 seeds from 1, α = 0.01: `q=1.05` and `drift=1.05`
/// each reject in 50 of 50 runs, and per case (in suite order) 50, 50, 17, 50, 50, 44
/// (`q`) and 50, 48, 50, 50, 24, 50 (`drift`). Plus the statistical form: ≥ r_min of 50
/// with p_low = 0.9 (the README's 99 % lower bound), false-failure ≤ 1e-4.
#[test]
#[ignore = "full run: the power suite at N = 1e5, 2 × 50 seeds, about 35–40 minutes on 2 cores"]
fn full_power_rates_of_the_readme() {
    for (p, per_case) in [
        ("q=1.05", [50u64, 50, 17, 50, 50, 44]),
        ("drift=1.05", [50, 48, 50, 50, 24, 50]),
    ] {
        let cases = suite_cases("power.toml", None, None, Some(p));
        let runs: Vec<ValidationRun> = (1..=50u64).map(|s| run_seed(&cases, s)).collect();
        let r = runs.iter().filter(|r| r.rejected()).count() as u64;
        check_power(r, 50, 0.9, EPS).unwrap();
        assert_eq!(r, 50, "{p}: README 50 / 50");
        let got: Vec<u64> = (0..cases.len())
            .map(|i| runs.iter().filter(|r| r.cases[i].rejected(ALPHA)).count() as u64)
            .collect();
        assert_eq!(got, per_case, "{p}: per case");
    }
}

/// The sampler names of the registry used above exist (a rename would silently drop
/// cases from the suites' loops).
#[test]
fn registry_names() {
    assert_eq!(registry::FREE.name, "free");
    assert_eq!(registry::WEIGHTED.name, "weighted");
    assert_eq!(registry::CLOSED_LOOP.name, "closed-loop");
}
