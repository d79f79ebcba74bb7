//! The Lorenz-96 twin experiment (`data/scenarios/lorenz96-40-ekf.toml`: m = 40, F = 8,
//! RK4 at Δt = 0.05, every coordinate observed every step with R = I): the
//! difference equations are the EKF of the RK4 map, and their analysis mean must
//! track the hidden truth of `data/observations/lorenz96-40.csv`.
//!
//! Measured (README "Lorenz-96"): time-averaged analysis RMSE 0.219 over steps
//! 201..1000, against 0.991 for the observations themselves. The test asserts the
//! analysis RMSE is below 0.3 and below a third of the observations' RMSE. Its twin is
//! the same model without observations (`lorenz96-40.toml`), whose mean drifts off the
//! truth to the attractor's climatological error (5.0), which the same check rejects.
//! Deterministic (no Monte Carlo): the figures are those of the shipped file.

mod common;

use common::*;
use std::path::Path;

const BURN_IN: usize = 200;

/// The hidden truth and the observations: `truth[k - 1][i]` is `x_i` at step `k`.
fn truth_and_observations() -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/observations/lorenz96-40.csv");
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let cols = |prefix: &str| -> Vec<usize> {
        (1..=40)
            .map(|i| {
                header
                    .iter()
                    .position(|h| *h == format!("{prefix}{i}"))
                    .unwrap()
            })
            .collect()
    };
    let (tc, yc) = (cols("true_x"), cols("y"));
    let (mut truth, mut obs) = (Vec::new(), Vec::new());
    for line in lines {
        let v: Vec<f64> = line.split(',').map(|s| s.parse().unwrap()).collect();
        truth.push(tc.iter().map(|&c| v[c]).collect());
        obs.push(yc.iter().map(|&c| v[c]).collect());
    }
    (truth, obs)
}

/// Time-averaged RMSE of `est[k][i]` (step k = 1..K) against the truth after the burn-in.
fn rmse(est: &[Vec<f64>], truth: &[Vec<f64>]) -> f64 {
    let steps = BURN_IN..truth.len();
    let total: f64 = steps
        .clone()
        .map(|k| {
            let se: f64 = est[k]
                .iter()
                .zip(&truth[k])
                .map(|(a, b)| (a - b).powi(2))
                .sum();
            (se / 40.0).sqrt()
        })
        .sum();
    total / steps.len() as f64
}

/// The updated means `mean_x1..mean_x40` of `cito moments` for steps 1..K.
fn analysis(scenario: &str) -> Vec<Vec<f64>> {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.parquet");
    let o = cito(&[
        "moments",
        scenario_path(scenario).to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let t = cito::io::ReadTable::open(&out).unwrap();
    let cols: Vec<Vec<f64>> = (1..=40)
        .map(|i| t.f64_column(&format!("mean_x{i}")).unwrap())
        .collect();
    (1..t.num_rows())
        .map(|k| cols.iter().map(|c| c[k]).collect())
        .collect()
}

#[test]
fn the_ekf_of_lorenz96_tracks_the_hidden_truth() {
    let (truth, obs) = truth_and_observations();
    let analysis_rmse = rmse(&analysis("lorenz96-40-ekf.toml"), &truth);
    let obs_rmse = rmse(&obs, &truth);
    assert!(
        (0.8..1.2).contains(&obs_rmse),
        "observations with R = I should be ~1 off the truth, got {obs_rmse}"
    );
    assert!(
        analysis_rmse < 0.3 && analysis_rmse < obs_rmse / 3.0,
        "analysis RMSE {analysis_rmse} (observations {obs_rmse})"
    );
    // The twin: no observations, the same check fails.
    let free_rmse = rmse(&analysis("lorenz96-40.toml"), &truth);
    assert!(
        free_rmse > 1.0,
        "without observations the mean cannot track the truth, yet RMSE {free_rmse}"
    );
}
