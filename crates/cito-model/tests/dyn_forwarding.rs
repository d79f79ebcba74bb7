//! [`DynDrift`] and [`DynPotential`] (the trait objects every scenario's model is run
//! through, see `Scenario::visit`) forward each method to the wrapped object's own
//! method, not to the trait's default built on the others: a spy records which of its
//! methods a call through the wrapper reached. A method added to `Drift` or
//! `Potential` without a forward in the wrappers fails here (the default would call
//! the spy's scalar methods instead, or nothing). Then the built-ins' values through
//! a scenario's `visit` are their own, bit for bit.

use cito_model::traits::{LinearizationMut, LinearizationShape};
use cito_model::{At, Drift, DynDrift, DynPotential, LoadOptions, Model, ModelVisitor, Scenario};
use std::sync::Mutex;

/// Records the name of each of its methods that is called; its flags are the
/// opposite of the trait defaults, so a flag that is not forwarded shows.
#[derive(Default)]
struct Spy(Mutex<Vec<&'static str>>);

impl Spy {
    fn hit(&self, name: &'static str) {
        self.0.lock().unwrap().push(name);
    }
    /// The calls since the last `take`.
    fn take(&self) -> Vec<&'static str> {
        std::mem::take(&mut *self.0.lock().unwrap())
    }
}

impl Drift for Spy {
    fn dim(&self) -> usize {
        self.hit("dim");
        1
    }
    fn eval(&self, _: f64, _: &[f64], _: &mut [f64]) {
        self.hit("eval")
    }
    fn jacobian(&self, _: f64, _: &[f64], _: &mut [f64]) {
        self.hit("jacobian")
    }
    fn is_affine(&self) -> bool {
        self.hit("is_affine");
        true
    }
    fn eval_block(&self, _: f64, _: &[f64], _: usize, _: &mut [f64]) {
        self.hit("eval_block")
    }
    fn euler_block(
        &self,
        _: f64,
        _: f64,
        _: &[f64],
        _: &[f64],
        _: &mut [f64],
        _: usize,
        _: &mut [f64],
    ) -> bool {
        self.hit("euler_block");
        false
    }
    fn eval_jacobian_block(&self, _: f64, _: &[f64], _: usize, _: &mut [f64], _: &mut [f64]) {
        self.hit("eval_jacobian_block")
    }
}

impl cito_model::Potential for Spy {
    fn residual_dim(&self) -> usize {
        self.hit("residual_dim");
        1
    }
    fn residual(&self, _: At, _: &[f64], _: &mut [f64]) {
        self.hit("residual")
    }
    fn residual_jacobian(&self, _: At, _: &[f64], _: &mut [f64]) {
        self.hit("residual_jacobian")
    }
    fn residual_curvature(&self, _: At, _: &[f64], _: &[f64], _: &mut [f64]) {
        self.hit("residual_curvature")
    }
    fn value(&self, _: At, _: &[f64]) -> f64 {
        self.hit("value");
        7.0
    }
    fn gradient(&self, _: At, _: &[f64], _: &mut [f64]) {
        self.hit("gradient")
    }
    fn hessian(&self, _: At, _: &[f64], _: &mut [f64]) {
        self.hit("hessian")
    }
    fn residual_is_affine(&self) -> bool {
        self.hit("residual_is_affine");
        true
    }
    fn value_is_quadratic(&self) -> bool {
        self.hit("value_is_quadratic");
        true
    }
    fn sigma_nu_is_constant(&self) -> bool {
        self.hit("sigma_nu_is_constant");
        false
    }
    fn value_block(&self, _: At, _: usize, _: &[f64], _: usize, _: &mut [f64]) {
        self.hit("value_block")
    }
    fn gradient_block(
        &self,
        _: At,
        _: usize,
        _: &[f64],
        _: usize,
        _: &mut [f64],
        _: &mut [f64],
        _: &mut [f64],
    ) {
        self.hit("gradient_block")
    }
    fn linearize_block(
        &self,
        _: At,
        _: usize,
        _: &[f64],
        _: usize,
        _: LinearizationMut<'_>,
    ) -> LinearizationShape {
        self.hit("linearize_block");
        LinearizationShape {
            identity_jacobian: true,
            constant_hessian: true,
        }
    }
    fn linearize_block_lean(
        &self,
        _: At,
        _: usize,
        _: &[f64],
        _: usize,
        _: LinearizationMut<'_>,
    ) -> LinearizationShape {
        self.hit("linearize_block_lean");
        LinearizationShape {
            identity_jacobian: false,
            constant_hessian: true,
        }
    }
}

#[test]
fn dyn_drift_forwards_every_method_to_the_drifts_own() {
    let spy = Spy::default();
    let d = DynDrift(&spy);
    let (x, mut out, mut jac) = ([0.5], [0.0], [0.0]);
    let check = |name: &str, got: Vec<&'static str>| assert_eq!(got, [name], "{name}");
    assert_eq!(d.dim(), 1);
    check("dim", spy.take());
    d.eval(0.0, &x, &mut out);
    check("eval", spy.take());
    d.jacobian(0.0, &x, &mut out);
    check("jacobian", spy.take());
    assert!(d.is_affine());
    check("is_affine", spy.take());
    d.eval_block(0.0, &x, 1, &mut out);
    check("eval_block", spy.take());
    let mut xs = [0.5];
    assert!(!d.euler_block(0.0, 0.1, &[1.0], &[0.0], &mut xs, 1, &mut out));
    check("euler_block", spy.take());
    d.eval_jacobian_block(0.0, &x, 1, &mut out, &mut jac);
    check("eval_jacobian_block", spy.take());
}

#[test]
fn dyn_potential_forwards_every_method_to_the_potentials_own() {
    use cito_model::Potential;
    let spy = Spy::default();
    let p = DynPotential(&spy);
    let at = At { step: 0, t: 0.0 };
    let (x, mut a, mut b, mut c, mut d, mut e) = ([0.5], [0.0], [0.0], [0.0], [0.0], [0.0]);
    let check = |name: &str, got: Vec<&'static str>| assert_eq!(got, [name], "{name}");
    assert_eq!(p.residual_dim(), 1);
    check("residual_dim", spy.take());
    p.residual(at, &x, &mut a);
    check("residual", spy.take());
    p.residual_jacobian(at, &x, &mut a);
    check("residual_jacobian", spy.take());
    p.residual_curvature(at, &x, &x, &mut a);
    check("residual_curvature", spy.take());
    assert_eq!(p.value(at, &x), 7.0);
    check("value", spy.take());
    p.gradient(at, &x, &mut a);
    check("gradient", spy.take());
    p.hessian(at, &x, &mut a);
    check("hessian", spy.take());
    assert!(p.residual_is_affine());
    check("residual_is_affine", spy.take());
    assert!(p.value_is_quadratic());
    check("value_is_quadratic", spy.take());
    // The spy says false where the default would follow `value_is_quadratic` (true).
    assert!(!p.sigma_nu_is_constant());
    check("sigma_nu_is_constant", spy.take());
    p.value_block(at, 1, &x, 1, &mut a);
    check("value_block", spy.take());
    p.gradient_block(at, 1, &x, 1, &mut a, &mut b, &mut c);
    check("gradient_block", spy.take());
    let shape = p.linearize_block(
        at,
        1,
        &x,
        1,
        LinearizationMut {
            l: &mut a,
            dl: &mut b,
            v: &mut c,
            g: &mut d,
            w: &mut e,
        },
    );
    assert!(shape.identity_jacobian && shape.constant_hessian);
    check("linearize_block", spy.take());
    let shape = p.linearize_block_lean(
        at,
        1,
        &x,
        1,
        LinearizationMut {
            l: &mut a,
            dl: &mut b,
            v: &mut c,
            g: &mut d,
            w: &mut e,
        },
    );
    assert!(!shape.identity_jacobian && shape.constant_hessian);
    check("linearize_block_lean", spy.take());
}

/// The flags a scenario's model reports through `visit` (the wrappers) are those of
/// its built-ins: the linear-Gaussian scenarios stay linear-Gaussian (the exact
/// suite's reference depends on it), the others do not become so.
#[test]
fn visited_models_report_their_built_ins_flags() {
    struct Flags;
    impl ModelVisitor for Flags {
        type Output = (bool, Option<bool>);
        fn visit<M: Model>(self, model: &M) -> Self::Output {
            (
                model.is_linear_gaussian(),
                model
                    .potential()
                    .map(cito_model::Potential::sigma_nu_is_constant),
            )
        }
    }
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/scenarios");
    for (file, linear, sigma_const) in [
        ("linear-target.toml", true, Some(true)),
        ("linear-free.toml", true, None),
        ("paper-quadratic-target.toml", false, Some(true)),
        ("paper-log-barrier.toml", false, Some(false)),
        ("paper-free.toml", false, None),
    ] {
        let path = dir.join(file);
        let scenario = Scenario::load(&path, &LoadOptions::default())
            .unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(scenario.visit(Flags), (linear, sigma_const), "{file}");
    }
}
