//! The regularised kernel Bellman error prefers smooth policies (paper §2: "policies that change
//! smoothly have a lower Bellman error as their values can be better approximated with kernel
//! K"; docs/design.md §3, the pitfall).
//!
//! On gridworlds whose border cells are all goals, the optimal first-step policy heads for the
//! nearest border: four large uniform regions (N, E, S, W), balanced, so that shuffling the
//! actions among the (non-absorbing) states — the same multiset of actions, placed without
//! regard to the grid — really destroys the structure. (In the smooth family of
//! `GridFamilyParams` one action dominates, and a shuffle changes little.) The optimum is
//! compared with its shuffles.
//!
//! Every move costs 1 and the goals pay nothing, so both policies have the same rewards
//! `R_π = −1` in every non-absorbing state; with γ = 0.5 their values have nearly the same
//! scale too (−2 up to the last few steps before a goal, whether the policy heads for it or
//! loops). What differs is `K_π` and `T_π`. (With entry rewards the comparison would mostly
//! measure how much reward each policy collects: the shuffled policy reaches fewer goals, has
//! smaller values, and pays a smaller penalty for them.) Both are scored by the stationary Bellman
//! error `min_w ‖K_π w − γ T_π K_π w − R_π‖ + ρ pen(w)` with the 4-neighbour Potts kernel,
//! the exact transitions of the chosen actions and their rewards.

use envs::{Gridworld, GridworldParams};
use mrf_graph::policy_gram;
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rand::seq::SliceRandom;
use rl_core::{
    BellmanNorm, BellmanParams, EmpiricalTransitions, Regularizer, backward_induction,
    stationary_bellman_error,
};

/// `(K_π, T_π, R_π)` of the deterministic rule `actions` on the gridworld.
fn bellman_error(grid: &Gridworld, actions: &[u32], params: &BellmanParams) -> f64 {
    let mdp = grid.mdp();
    let k = policy_gram(&grid.kernel(), actions).unwrap();
    let mut triplets = Vec::new();
    let mut rewards = Vec::with_capacity(actions.len());
    for (s, &a) in actions.iter().enumerate() {
        let (next, prob) = mdp.successors(s, a as usize);
        triplets.extend(next.iter().zip(prob).map(|(&j, &p)| (s, j as usize, p)));
        rewards.push(mdp.reward(s, a as usize));
    }
    let t = EmpiricalTransitions::from_triplets(actions.len(), actions.len(), &triplets).unwrap();
    let fit = stationary_bellman_error(&k, &t, &rewards, &params.check().unwrap()).unwrap();
    fit.objective
}

/// A `size × size` grid whose border cells are absorbing goals, each move costing 1, with slip.
fn bordered(size: usize, slip: f64) -> Gridworld {
    let mut params = GridworldParams::new(size, size)
        .slip(slip)
        .step_reward(-1.0)
        .gamma(0.5)
        .horizon(3 * size);
    let border: std::collections::BTreeSet<(usize, usize)> = (0..size)
        .flat_map(|i| [(i, 0), (i, size - 1), (0, i), (size - 1, i)])
        .collect();
    for (x, y) in border {
        params = params.goal(x, y, 0.0);
    }
    params.check().unwrap().build().unwrap()
}

fn smooth_and_shuffled(size: usize, slip: f64, seed: u64) -> (Gridworld, Vec<u32>, Vec<u32>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let grid = bordered(size, slip);
    let optimum = backward_induction(grid.mdp()).unwrap();
    let smooth = optimum.policy.step(0).actions().to_vec();
    let movable: Vec<usize> = (0..smooth.len()).filter(|&s| !grid.terminal()[s]).collect();
    let mut picked: Vec<u32> = movable.iter().map(|&s| smooth[s]).collect();
    picked.shuffle(&mut rng);
    let mut shuffled = smooth.clone();
    for (&s, &a) in movable.iter().zip(&picked) {
        shuffled[s] = a;
    }
    (grid, smooth, shuffled)
}

#[test]
fn smooth_policies_have_lower_regularised_bellman_error() {
    let settings = [
        (BellmanNorm::L1, Regularizer::L1, 0.1),
        (BellmanNorm::L1, Regularizer::L1, 1.0),
        (BellmanNorm::L2, Regularizer::Ridge, 0.1),
        (BellmanNorm::L2, Regularizer::Ridge, 1.0),
    ];
    for (seed, (size, slip)) in [(10, 0.0), (10, 0.2), (14, 0.1), (16, 0.05)]
        .into_iter()
        .enumerate()
    {
        let (grid, smooth, shuffled) = smooth_and_shuffled(size, slip, seed as u64);
        let structured = grid
            .smoothness(&rl_core::DeterministicPolicy::new(4, smooth.clone()).unwrap())
            .unwrap();
        assert!(
            structured > 0.7,
            "seed {seed}: the optimum has smoothness {structured}"
        );
        let gamma = grid.mdp().gamma();
        let rough = grid
            .smoothness(&rl_core::DeterministicPolicy::new(4, shuffled.clone()).unwrap())
            .unwrap();
        assert!(
            rough < 0.4,
            "seed {seed}: the shuffle kept smoothness {rough}"
        );
        for &(norm, reg, rho) in &settings {
            let params = BellmanParams::new()
                .gamma(gamma)
                .norm(norm)
                .regularizer(reg)
                .rho(rho);
            let be_smooth = bellman_error(&grid, &smooth, &params);
            let be_shuffled = bellman_error(&grid, &shuffled, &params);
            eprintln!(
                "seed {seed}, {norm:?} + {reg:?}, ρ = {rho}: smooth {be_smooth:.3}, shuffled {be_shuffled:.3} (smoothness {structured:.2} vs {rough:.2})"
            );
            assert!(
                be_smooth < be_shuffled,
                "seed {seed}, {norm:?} + {reg:?} ρ = {rho}: smooth {be_smooth} ≥ shuffled {be_shuffled}"
            );
        }
    }
}

/// The confound the bordered grids avoid: with entry rewards (goals that pay), the shuffled
/// policy collects less reward, has smaller values and pays a smaller penalty, and on this grid
/// of the smooth family it scores *below* the optimum.
#[test]
fn entry_rewards_can_favour_the_shuffle() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let grid = envs::GridFamilyParams::smooth(10, 10)
        .check()
        .unwrap()
        .sample(&mut rng)
        .unwrap();
    let smooth = backward_induction(grid.mdp())
        .unwrap()
        .policy
        .step(0)
        .actions()
        .to_vec();
    let movable: Vec<usize> = (0..smooth.len()).filter(|&s| !grid.terminal()[s]).collect();
    let mut picked: Vec<u32> = movable.iter().map(|&s| smooth[s]).collect();
    picked.shuffle(&mut rng);
    let mut shuffled = smooth.clone();
    for (&s, &a) in movable.iter().zip(&picked) {
        shuffled[s] = a;
    }
    let params = BellmanParams::new()
        .gamma(grid.mdp().gamma())
        .norm(BellmanNorm::L1)
        .regularizer(Regularizer::L1)
        .rho(0.1);
    let be_smooth = bellman_error(&grid, &smooth, &params);
    let be_shuffled = bellman_error(&grid, &shuffled, &params);
    eprintln!("entry rewards: smooth {be_smooth:.3}, shuffled {be_shuffled:.3}");
    assert!(be_shuffled < be_smooth);
}
