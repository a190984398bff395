//! Golden values from `imitation` 1.0.1 (`imitation.algorithms.mce_irl.mce_partition_fh` and
//! `mce_occupancy_measures`), on the random 10-state, 3-action, H = 20 MDP of
//! `tests/data/mce_random_mdp.json` (see `shared/data/golden/README.md`).
//!
//! The transition probabilities are the float32 values imitation stores, widened to f64 (rows
//! sum to 1 within ~3e-8); the MDP keeps them as given, as imitation's `T @ V` does.
//!
//! Conventions that reproduce the file:
//! - `V0`, `pi0`: [`soft_backward_induction`] at τ = 1 (imitation has no temperature).
//! - `D`: [`state_occupancy`] of that soft policy, `(H + 1) × S` (the state at `t = H` counts).
//! - `Dcum`: [`discounted_visitation`] of `D` with γ, summing `t = 0, …, H`.
//! - `gamma09`: `V0` is the soft backward induction with γ = 0.9. Its `Dcum` is reproduced by the
//!   occupancies of the soft policy computed *with* γ = 0.9 (i.e. `mce_occupancy_measures(env,
//!   pi=pi_0.9, discount=0.9)`), discounted with 0.9; the default of `mce_occupancy_measures`,
//!   which recomputes the policy undiscounted, gives a `Dcum` that differs by about 0.5.

use rl_core::{FiniteMdp, Reward, discounted_visitation, soft_backward_induction, state_occupancy};
use serde_json::Value;

const TOL: f64 = 1e-9;

fn golden() -> Value {
    let text = include_str!("data/mce_random_mdp.json");
    serde_json::from_str(text).expect("golden file parses")
}

fn floats(v: &Value) -> Vec<f64> {
    match v {
        Value::Array(items) => items.iter().flat_map(floats).collect(),
        Value::Number(x) => vec![x.as_f64().expect("a finite number")],
        other => panic!("unexpected JSON value {other}"),
    }
}

fn mdp(g: &Value, gamma: f64) -> FiniteMdp {
    let n_states = g["transition"].as_array().unwrap().len();
    let n_actions = g["transition"][0].as_array().unwrap().len();
    let horizon = g["horizon"].as_u64().unwrap() as usize;
    FiniteMdp::from_dense(
        n_states,
        n_actions,
        &floats(&g["transition"]),
        Reward::State(floats(&g["reward"])),
        gamma,
        horizon,
        floats(&g["init"]),
    )
    .expect("the golden MDP is valid")
}

fn assert_close(what: &str, got: &[f64], expected: &[f64]) {
    assert_eq!(got.len(), expected.len(), "{what}: lengths");
    for (k, (g, e)) in got.iter().zip(expected).enumerate() {
        assert!(
            (g - e).abs() <= TOL,
            "{what}[{k}]: got {g}, imitation 1.0.1 has {e} (|Δ| = {:e})",
            (g - e).abs()
        );
    }
}

#[test]
fn undiscounted_soft_values_policy_and_occupancies_match_imitation() {
    let g = golden();
    let mdp = mdp(&g, 1.0);
    let sol = soft_backward_induction(&mdp, 1.0).unwrap();
    assert_close("V0", sol.v(0), &floats(&g["V0"]));
    assert_close("pi0", sol.pi(0), &floats(&g["pi0"]));
    let d = state_occupancy(&mdp, &sol).unwrap();
    assert_close("D", &d, &floats(&g["D"]));
    let dcum = discounted_visitation(&d, mdp.num_states(), 1.0).unwrap();
    assert_close("Dcum", &dcum, &floats(&g["Dcum"]));
}

#[test]
fn discounted_soft_values_and_occupancies_match_imitation() {
    let g = golden();
    let mdp = mdp(&g, 0.9);
    let sol = soft_backward_induction(&mdp, 1.0).unwrap();
    assert_close("gamma09.V0", sol.v(0), &floats(&g["gamma09"]["V0"]));
    let d = state_occupancy(&mdp, &sol).unwrap();
    let dcum = discounted_visitation(&d, mdp.num_states(), 0.9).unwrap();
    assert_close("gamma09.Dcum", &dcum, &floats(&g["gamma09"]["Dcum"]));

    // The undiscounted policy (imitation's default inside `mce_occupancy_measures`) does not
    // give this Dcum: the convention above is the one the file was made with.
    let undiscounted = soft_backward_induction(&mdp.clone().with_gamma(1.0).unwrap(), 1.0).unwrap();
    let d1 = state_occupancy(&mdp, &undiscounted).unwrap();
    let other = discounted_visitation(&d1, mdp.num_states(), 0.9).unwrap();
    let gap = other
        .iter()
        .zip(floats(&g["gamma09"]["Dcum"]))
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(
        gap > 0.1,
        "undiscounted-policy Dcum is {gap} from the golden one"
    );
}
