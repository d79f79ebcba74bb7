//! The built-ins' multiversioned block functions (`cito_paths::multiversion!`) give the
//! same bits at either vector width: the limit cycle's Euler step and drift Jacobian and
//! the quadratic target's value and linearisation (full and lean), AVX-512 copy against
//! x86-64-v3 copy, on
//! states spread over many magnitudes (with a non-finite one), for lengths with every
//! remainder. Deterministic (no α); the twin perturbs one input, which must change the
//! output, so the comparison can see a difference.

use cito_model::drift::LimitCycle;
use cito_model::potential::{QuadraticTarget, Target};
use cito_model::traits::LinearizationMut;
use cito_model::{At, Drift, Potential};
use cito_paths::simd::force_wide;
use std::sync::Mutex;

/// The vector width is one choice per process: the tests take turns with it.
static WIDTH: Mutex<()> = Mutex::new(());

fn states(n: usize, salt: u64) -> Vec<f64> {
    let mut s = 0x9e37_79b9_7f4a_7c15u64 ^ salt;
    (0..2 * n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let u = (s >> 11) as f64 / (1u64 << 53) as f64;
            (u - 0.5) * 10f64.powi((s % 7) as i32 - 3)
        })
        .collect()
}

fn euler_bits(f: &LimitCycle, n: usize, xs0: &[f64], eps: &[f64]) -> (Vec<u64>, bool) {
    let mut xs = xs0.to_vec();
    let mut scratch = vec![0.0; 2 * n];
    let b = [0.3, 0.0, -0.7, 1.1];
    let ok = f.euler_block(17.0, 0.5, &b, eps, &mut xs, n, &mut scratch);
    (xs.iter().map(|v| v.to_bits()).collect(), ok)
}

fn jacobian_bits(f: &LimitCycle, n: usize, xs: &[f64]) -> Vec<u64> {
    let (mut fo, mut jac) = (vec![0.0; 2 * n], vec![0.0; 4 * n]);
    f.eval_jacobian_block(3.0, xs, n, &mut fo, &mut jac);
    fo.iter().chain(&jac).map(|v| v.to_bits()).collect()
}

#[test]
fn the_limit_cycle_blocks_do_not_depend_on_the_vector_width() {
    let _turn = WIDTH.lock().unwrap_or_else(|e| e.into_inner());
    let f = LimitCycle::paper();
    for n in [1, 3, 8, 15, 16, 17, 128, 1001] {
        let (xs, eps) = (states(n, n as u64), states(n, 7 + n as u64));
        assert!(force_wide(false));
        let (narrow, ok) = euler_bits(&f, n, &xs, &eps);
        assert!(ok, "n = {n}: finite states step to finite states");
        let jac = jacobian_bits(&f, n, &xs);
        let mut moved = xs.clone();
        moved[n - 1] = moved[n - 1] * 1.001 + 0.01;
        assert_ne!(euler_bits(&f, n, &moved, &eps).0, narrow, "n = {n}: twin");
        let mut bad = xs.clone();
        bad[n / 2] = f64::NAN;
        assert!(!euler_bits(&f, n, &bad, &eps).1, "n = {n}: NaN not flagged");
        if !force_wide(true) {
            eprintln!("no AVX-512 on this CPU: only the narrow copy runs");
            return;
        }
        assert_eq!(
            euler_bits(&f, n, &xs, &eps),
            (narrow, true),
            "n = {n}: Euler"
        );
        assert_eq!(
            jacobian_bits(&f, n, &xs),
            jac,
            "n = {n}: drift and Jacobian"
        );
        assert!(
            !euler_bits(&f, n, &bad, &eps).1,
            "n = {n}: NaN not flagged (wide)"
        );
    }
}

/// `V` at every point and the full and lean linearisations, as bits.
fn quadratic_bits(p: &QuadraticTarget, n: usize, xs: &[f64]) -> Vec<u64> {
    let at = At { step: 3, t: 0.03 };
    let mut v = vec![0.0; n];
    p.value_block(at, 2, xs, n, &mut v);
    let mut bits: Vec<u64> = v.iter().map(|x| x.to_bits()).collect();
    for lean in [false, true] {
        let (mut l, mut dl, mut vl) = (vec![0.0; 2 * n], vec![0.0; 4 * n], vec![0.0; n]);
        let (mut g, mut w) = (vec![0.0; 2 * n], vec![0.0; 4 * n]);
        let out = LinearizationMut {
            l: &mut l,
            dl: &mut dl,
            v: &mut vl,
            g: &mut g,
            w: &mut w,
        };
        if lean {
            p.linearize_block_lean(at, 2, xs, n, out);
        } else {
            p.linearize_block(at, 2, xs, n, out);
        }
        for c in [&l, &dl, &vl, &g, &w] {
            bits.extend(c.iter().map(|x| x.to_bits()));
        }
    }
    bits
}

#[test]
fn the_quadratic_target_blocks_do_not_depend_on_the_vector_width() {
    let p = QuadraticTarget::new(
        Target::Constant(vec![0.2, -0.1]),
        vec![1e3, 30.0, 30.0, 1e4],
    )
    .expect("a positive-definite weight");
    let _turn = WIDTH.lock().unwrap_or_else(|e| e.into_inner());
    for n in [1, 3, 8, 15, 16, 17, 128, 1001] {
        let xs = states(n, 11 + n as u64);
        assert!(force_wide(false));
        let narrow = quadratic_bits(&p, n, &xs);
        let mut moved = xs.clone();
        moved[2 * n - 1] = moved[2 * n - 1] * 1.001 + 0.01;
        assert_ne!(quadratic_bits(&p, n, &moved), narrow, "n = {n}: twin");
        if !force_wide(true) {
            eprintln!("no AVX-512 on this CPU: only the narrow copy runs");
            return;
        }
        assert_eq!(
            quadratic_bits(&p, n, &xs),
            narrow,
            "n = {n}: quadratic target"
        );
    }
}
