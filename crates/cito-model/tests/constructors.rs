//! Every validating constructor returns a [`ModelError`] naming the parameter for bad
//! input (wrong length, too small a dimension, non-finite, not positive, asymmetric,
//! not positive definite), never a panic, and accepts good input.

use cito_model::ModelError;
use cito_model::ModelSpec;
use cito_model::drift::Affine;
use cito_model::potential::{
    DoubleWell, LinearMeasurement, LogBarrier, Observation, QuadraticTarget, RangeBearing, Ranges,
    Target,
};

/// The error's parameter (every variant has one).
fn param(e: &ModelError) -> &str {
    match e {
        ModelError::WrongLength { param, .. }
        | ModelError::NotMultiple { param, .. }
        | ModelError::DimensionTooSmall { param, .. }
        | ModelError::NonFinite { param, .. }
        | ModelError::NotPositive { param, .. }
        | ModelError::NotSymmetric { param, .. }
        | ModelError::NotPositiveDefinite { param, .. }
        | ModelError::DiffusionAtStep { param, .. } => param,
    }
}

fn expect_err<T: std::fmt::Debug>(r: Result<T, ModelError>, want_param: &str) -> ModelError {
    let e = r.expect_err("the input should be refused");
    assert_eq!(param(&e), want_param, "{e}");
    assert!(
        e.to_string().contains(want_param),
        "message `{e}` names the parameter"
    );
    e
}

#[test]
fn affine() {
    assert!(Affine::new(vec![1.0], vec![0.0]).is_ok());
    let e = expect_err(Affine::new(vec![1.0, 0.0, 0.0], vec![0.0, 0.0]), "a");
    assert!(matches!(
        e,
        ModelError::WrongLength {
            expected: 4,
            found: 3,
            ..
        }
    ));
    assert_eq!(e.to_string(), "`a` must have 4 entries, found 3");
    expect_err(Affine::new(vec![], vec![]), "b.len()");
    let e = expect_err(
        Affine::new(vec![1.0, f64::NAN, 0.0, 1.0], vec![0.0; 2]),
        "a[1]",
    );
    assert!(matches!(e, ModelError::NonFinite { .. }));
    expect_err(Affine::new(vec![1.0], vec![f64::INFINITY]), "b[0]");
}

const W: [f64; 4] = [2.0, 0.5, 0.5, 1.0];

fn constant(d: &[f64]) -> Target {
    Target::Constant(d.to_vec())
}

#[test]
fn quadratic_target_and_double_well() {
    type New = fn(Target, Vec<f64>) -> Result<(), ModelError>;
    let ctors: [(&str, New); 2] = [
        ("quadratic target", |t, w| {
            QuadraticTarget::new(t, w).map(drop)
        }),
        ("double well", |t, w| DoubleWell::new(t, w).map(drop)),
    ];
    for (name, new) in ctors {
        assert!(new(constant(&[0.2, -0.1]), W.to_vec()).is_ok(), "{name}");
        let e = expect_err(new(constant(&[0.2, -0.1]), vec![1.0; 3]), "w");
        assert!(matches!(e, ModelError::WrongLength { .. }), "{name}");
        let e = expect_err(new(constant(&[0.2, -0.1]), vec![1.0, 0.2, 0.3, 1.0]), "w");
        assert!(matches!(e, ModelError::NotSymmetric { .. }), "{name}");
        let e = expect_err(new(constant(&[0.2, -0.1]), vec![1.0, 2.0, 2.0, 1.0]), "w");
        assert!(
            matches!(e, ModelError::NotPositiveDefinite { .. }),
            "{name}"
        );
        expect_err(
            new(constant(&[0.2, -0.1]), vec![1.0, 0.0, 0.0, f64::NAN]),
            "w[3]",
        );
        expect_err(new(constant(&[0.2, f64::NAN]), W.to_vec()), "target[1]");
        expect_err(new(constant(&[]), vec![]), "target dimension");
        let tanh = |scale: Vec<f64>, rate: f64, center: f64| Target::Tanh {
            scale,
            rate,
            center,
        };
        assert!(new(tanh(vec![0.2, 0.2], 0.01, 2500.0), W.to_vec()).is_ok());
        expect_err(
            new(tanh(vec![0.2, f64::INFINITY], 0.01, 2500.0), W.to_vec()),
            "target.scale[1]",
        );
        expect_err(
            new(tanh(vec![0.2, 0.2], f64::NAN, 2500.0), W.to_vec()),
            "target.rate",
        );
        expect_err(
            new(tanh(vec![0.2, 0.2], 0.01, f64::NAN), W.to_vec()),
            "target.center",
        );
    }
}

#[test]
fn log_barrier() {
    assert!(LogBarrier::new(vec![10.0, 10.0]).is_ok());
    let e = expect_err(LogBarrier::new(vec![10.0, -1.0]), "a[1]");
    assert!(matches!(e, ModelError::NotPositive { value: -1.0, .. }));
    expect_err(LogBarrier::new(vec![0.0]), "a[0]");
    let e = expect_err(LogBarrier::new(vec![f64::NAN]), "a[0]");
    assert!(matches!(e, ModelError::NonFinite { .. }));
    expect_err(LogBarrier::new(vec![]), "a.len()");
}

#[test]
fn measurements() {
    assert!(LinearMeasurement::new(1, 2, vec![1.0, 0.0]).is_ok());
    expect_err(LinearMeasurement::new(1, 2, vec![1.0]), "c");
    expect_err(LinearMeasurement::new(0, 2, vec![]), "n");
    expect_err(LinearMeasurement::new(1, 0, vec![]), "m");
    expect_err(LinearMeasurement::new(1, 1, vec![f64::NAN]), "c[0]");

    assert!(RangeBearing::new(2, [-3.0, 0.0]).is_ok());
    let e = expect_err(RangeBearing::new(1, [-3.0, 0.0]), "m");
    assert!(matches!(
        e,
        ModelError::DimensionTooSmall {
            min: 2,
            found: 1,
            ..
        }
    ));
    expect_err(RangeBearing::new(2, [0.0, f64::NEG_INFINITY]), "origin[1]");

    assert!(Ranges::new(3, vec![[0.0, 0.0], [1.0, 1.0]]).is_ok());
    expect_err(Ranges::new(1, vec![[0.0, 0.0]]), "m");
    expect_err(Ranges::new(2, vec![]), "origins.len()");
    expect_err(
        Ranges::new(2, vec![[0.0, 0.0], [f64::NAN, 1.0]]),
        "origins[1][0]",
    );
}

#[test]
fn observation() {
    let h = || RangeBearing::new(2, [-3.0, 0.0]).unwrap();
    let y = vec![f64::NAN, f64::NAN, 3.4, 0.1];
    assert!(Observation::new(h(), W.to_vec(), y.clone()).is_ok());
    // Missing observations (NaN rows) are allowed; a ragged series is not.
    let e = expect_err(Observation::new(h(), W.to_vec(), vec![1.0, 2.0, 3.0]), "y");
    assert!(matches!(
        e,
        ModelError::NotMultiple {
            of: 2,
            found: 3,
            ..
        }
    ));
    expect_err(
        Observation::new(h(), vec![1.0, 0.0, 0.0, -1.0], y.clone()),
        "w",
    );
    expect_err(Observation::new(h(), vec![1.0], y), "w");
}

#[test]
fn model_spec() {
    let names = || vec!["a".to_string(), "b".to_string()];
    let i2 = || vec![1.0, 0.0, 0.0, 1.0];
    let new = |names: Vec<String>, dt: f64, t0: f64, mean: Vec<f64>, cov: Vec<f64>, q: Vec<f64>| {
        ModelSpec::new(names, dt, t0, 10, mean, cov, q)
    };
    let spec = new(names(), 0.5, 1.0, vec![0.0; 2], i2(), i2()).unwrap();
    assert_eq!(spec.q_chol, i2());
    assert_eq!(spec.b, i2());
    assert_eq!(spec.control_names, names());
    expect_err(
        new(vec![], 0.5, 0.0, vec![], vec![], vec![]),
        "state_names.len()",
    );
    let e = expect_err(new(names(), 0.0, 0.0, vec![0.0; 2], i2(), i2()), "dt");
    assert_eq!(e.to_string(), "`dt` must be positive, found 0");
    expect_err(new(names(), f64::NAN, 0.0, vec![0.0; 2], i2(), i2()), "dt");
    expect_err(
        new(names(), 1.0, f64::INFINITY, vec![0.0; 2], i2(), i2()),
        "t0",
    );
    expect_err(new(names(), 1.0, 0.0, vec![0.0; 3], i2(), i2()), "mean0");
    expect_err(
        new(names(), 1.0, 0.0, vec![0.0, f64::NAN], i2(), i2()),
        "mean0[1]",
    );
    expect_err(
        new(names(), 1.0, 0.0, vec![0.0; 2], vec![1.0; 3], i2()),
        "cov0",
    );
    expect_err(
        new(names(), 1.0, 0.0, vec![0.0; 2], vec![0.0; 4], i2()),
        "cov0",
    );
    let e = expect_err(
        new(
            names(),
            1.0,
            0.0,
            vec![0.0; 2],
            i2(),
            vec![1.0, 2.0, 2.0, 1.0],
        ),
        "q",
    );
    assert!(matches!(e, ModelError::NotPositiveDefinite { .. }));
}
