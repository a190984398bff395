//! The REPS duals against golden values from numpy/scipy, themselves checked against
//! mushroom-rl 1.10.2's REPS dual to 1e-14 (`tests/data/reps_duals.json`, copied from the
//! project's shared golden data).

use policy_search::{
    RepsParams, episodic_dual, episodic_reps, kl_from_uniform, step_dual, step_reps,
};
use serde_json::Value;

fn golden() -> Value {
    let text = include_str!("data/reps_duals.json");
    serde_json::from_str(text).unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// The peer's minimisers are converged only as far as scipy's default tolerances take them:
/// its weights miss KL = ε by 1.5e-6 (ε = 0.1) and 2.4e-5 (step-based), and since the duals
/// are flat at their minima its η and v are off by up to 1e-5 relative and 4e-4. So the dual
/// *values* are compared to 1e-6 (ours must not be above the peer's), the minimisers to the
/// accuracy the peer's own stationarity allows, and stationarity itself is checked at our
/// solution to 1e-8.
#[test]
fn episodic_dual_matches_the_peer() {
    let g = golden();
    let returns = floats(&g["J"]);
    // η* from an independent bisection of KL(p_η ‖ uniform) = ε (numpy, 200 halvings of
    // [1e-3, 1e3]), the stationarity condition g′(η*) = 0.
    for (eps, key, bisection) in [
        (0.1, "episodic_eps0.1", 6.0009237096699115),
        (0.5, "episodic_eps0.5", 2.4872738329424413),
        (1.0, "episodic_eps1.0", 1.5476063249969703),
    ] {
        let want = &g["results"][key];
        let sol = episodic_reps(&returns, &RepsParams::new(eps).check().unwrap()).unwrap();
        let eta = want["eta"].as_f64().unwrap();
        let dual = want["dual"].as_f64().unwrap();
        assert!(
            (sol.dual - dual).abs() <= 1e-6,
            "{key}: g {} vs {dual}",
            sol.dual
        );
        assert!(sol.dual <= dual + 1e-12, "{key}: above the peer's dual");
        assert!(
            (sol.eta - eta).abs() <= 1e-5 * eta,
            "{key}: η {} vs {eta}",
            sol.eta
        );
        assert!(
            (sol.eta - bisection).abs() <= 1e-9 * bisection,
            "{key}: η {}",
            sol.eta
        );
        assert!((kl_from_uniform(&sol.weights) - eps).abs() < 1e-8);
        let mean: f64 = sol.weights.iter().zip(&returns).map(|(w, j)| w * j).sum();
        let want_mean = want["weighted_mean_return"].as_f64().unwrap();
        assert!((mean - want_mean).abs() < 1e-4);
        assert!((sol.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        // A minimum: the dual is higher on either side.
        for f in [0.99, 1.01] {
            assert!(episodic_dual(&returns, eps, sol.eta * f).unwrap() > sol.dual);
        }
    }
}

#[test]
fn step_based_dual_matches_the_peer() {
    let g = golden();
    let rewards = floats(&g["r"]);
    let rows: Vec<Vec<f64>> = g["fdiff"].as_array().unwrap().iter().map(floats).collect();
    let dim = rows[0].len();
    let features: Vec<f64> = rows.concat();
    let want = &g["results"]["step_based_eps0.5"];
    let sol = step_reps(
        &rewards,
        &features,
        dim,
        &RepsParams::new(0.5).check().unwrap(),
    )
    .unwrap();
    let dual = want["dual"].as_f64().unwrap();
    assert!((sol.dual - dual).abs() <= 1e-6, "g {} vs {dual}", sol.dual);
    assert!(sol.dual <= dual + 1e-12, "above the peer's dual");
    let eta = want["eta"].as_f64().unwrap();
    assert!((sol.eta - eta).abs() <= 1e-4, "η {} vs {eta}", sol.eta);
    for (got, want) in sol.v.iter().zip(floats(&want["v"])) {
        assert!((got - want).abs() <= 1e-3, "v {got} vs {want}");
    }
    let at = step_dual(&rewards, &features, 0.5, sol.eta, &sol.v).unwrap();
    assert!((at - sol.dual).abs() < 1e-12);
    // Stationarity: ∂_η g = 0 is KL(p ‖ uniform) = ε, ∇_v g = 0 is E_p[φ′ − φ] = 0.
    assert!((kl_from_uniform(&sol.weights) - 0.5).abs() < 1e-8);
    for k in 0..dim {
        let m: f64 = (0..rewards.len())
            .map(|i| sol.weights[i] * features[i * dim + k])
            .sum();
        assert!(m.abs() < 1e-9, "feature {k}: {m}");
    }
}

#[test]
fn degenerate_and_bad_inputs() {
    let params = RepsParams::new(0.5).check().unwrap();
    // All returns equal: g(η) = ηε + J, whose infimum is the limit η → 0.
    let sol = episodic_reps(&[2.0; 5], &params).unwrap();
    assert_eq!((sol.eta, sol.dual), (0.0, 2.0));
    assert!(sol.weights.iter().all(|&w| (w - 0.2).abs() < 1e-15));
    // Two maximisers of four and ε ≥ log 2: the point mass on them is the infimum.
    let sol = episodic_reps(
        &[1.0, 3.0, 3.0, 0.0],
        &RepsParams::new(0.8).check().unwrap(),
    )
    .unwrap();
    assert_eq!(sol.eta, 0.0);
    assert_eq!(sol.weights, vec![0.0, 0.5, 0.5, 0.0]);
    assert!(RepsParams::new(0.0).check().is_err());
    assert!(RepsParams::new(0.1).tolerance(0.0).check().is_err());
    assert!(episodic_reps(&[], &params).is_err());
    assert!(episodic_reps(&[1.0, f64::NAN], &params).is_err());
    assert!(step_reps(&[1.0, 2.0], &[0.0; 3], 2, &params).is_err());
}
