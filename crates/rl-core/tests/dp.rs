//! Dynamic programming against brute force, independent derivations and its own invariants.

use proptest::prelude::*;
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rl_core::{
    DeterministicPolicy, Dynamics, FeatureTable, FiniteMdp, NonStationaryPolicy, Representation,
    Reward, RlError, StochasticPolicy, TabularPolicy, ValueIterationParams, backward_induction,
    evaluate_discounted, evaluate_policy, evaluate_policy_with, feature_expectations,
    soft_backward_induction, soft_backward_induction_with, state_action_occupancy, state_occupancy,
    state_occupancy_with, value_iteration,
};

/// A random MDP: each row `(s, a)` has a random non-empty set of successors with random
/// weights; state–action rewards in [−1, 1]; a random initial distribution.
fn random_mdp(seed: u64, s: usize, a: usize, h: usize, gamma: f64) -> FiniteMdp {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut dense = vec![0.0; s * a * s];
    for row in dense.chunks_exact_mut(s) {
        let forced = rng.random_range(0..s);
        for (k, p) in row.iter_mut().enumerate() {
            if k == forced || rng.random_bool(0.5) {
                *p = rng.random_range(0.05..1.0);
            }
        }
        let z: f64 = row.iter().sum();
        row.iter_mut().for_each(|p| *p /= z);
    }
    let reward = (0..s * a).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut init: Vec<f64> = (0..s).map(|_| rng.random_range(0.0..1.0)).collect();
    init[0] += 0.1;
    let z: f64 = init.iter().sum();
    init.iter_mut().for_each(|p| *p /= z);
    FiniteMdp::from_dense(s, a, &dense, Reward::StateAction(reward), gamma, h, init).unwrap()
}

/// A random non-stationary stochastic policy.
fn random_policy(seed: u64, s: usize, a: usize, h: usize) -> NonStationaryPolicy<StochasticPolicy> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9);
    let rules = (0..h)
        .map(|_| {
            let mut p: Vec<f64> = (0..s * a).map(|_| rng.random_range(0.0..1.0)).collect();
            for row in p.chunks_exact_mut(a) {
                let z: f64 = row.iter().sum();
                row.iter_mut().for_each(|x| *x /= z);
            }
            StochasticPolicy::new(s, a, p).unwrap()
        })
        .collect();
    NonStationaryPolicy::new(rules).unwrap()
}

/// Finite-horizon values by plain recursion over the dense tensor, written independently of
/// the library: `V_t(s) = Σ_a π_t(a|s) [r(s,a) + γ Σ_{s′} T(s,a,s′) V_{t+1}(s′)]`.
fn reference_values<P: TabularPolicy + ?Sized>(mdp: &FiniteMdp, policy: &P) -> Vec<Vec<f64>> {
    let (s_count, a_count, h) = (mdp.num_states(), mdp.num_actions(), mdp.horizon());
    let t_dense = mdp.transition_dense();
    let mut v = vec![vec![0.0; s_count]; h + 1];
    let mut probs = vec![0.0; a_count];
    for t in (0..h).rev() {
        for s in 0..s_count {
            policy.probs_into(t, s, &mut probs);
            let mut acc = 0.0;
            for a in 0..a_count {
                let row = &t_dense[(s * a_count + a) * s_count..(s * a_count + a + 1) * s_count];
                let next: f64 = row.iter().zip(&v[t + 1]).map(|(p, x)| p * x).sum();
                acc += probs[a] * (mdp.reward(s, a) + mdp.gamma() * next);
            }
            v[t][s] = acc;
        }
    }
    v
}

/// Every deterministic non-stationary policy of a tiny MDP: `(A^S)^H` of them.
fn all_deterministic(
    s: usize,
    a: usize,
    h: usize,
) -> Vec<NonStationaryPolicy<DeterministicPolicy>> {
    let per_step = a.pow(s as u32);
    let rule = |mut code: usize| {
        let actions = (0..s)
            .map(|_| {
                let x = (code % a) as u32;
                code /= a;
                x
            })
            .collect();
        DeterministicPolicy::new(a, actions).unwrap()
    };
    (0..per_step.pow(h as u32))
        .map(|mut code| {
            let rules = (0..h)
                .map(|_| {
                    let r = rule(code % per_step);
                    code /= per_step;
                    r
                })
                .collect();
            NonStationaryPolicy::new(rules).unwrap()
        })
        .collect()
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn backward_induction_is_the_best_deterministic_policy(
        seed in any::<u64>(), s in 1usize..=3, a in 1usize..=2, h in 1usize..=3, gamma in 0.0..=1.0f64,
    ) {
        let mdp = random_mdp(seed, s, a, h, gamma);
        let opt = backward_induction(&mdp).unwrap();
        let mut best = vec![f64::NEG_INFINITY; s];
        for pi in all_deterministic(s, a, h) {
            let v = reference_values(&mdp, &pi);
            for (b, x) in best.iter_mut().zip(&v[0]) {
                *b = b.max(*x);
            }
        }
        prop_assert!(max_abs_diff(opt.values.v(0), &best) < 1e-12);
        // The returned policy attains the optimal values at every step.
        let attained = reference_values(&mdp, &opt.policy);
        for t in 0..=h {
            prop_assert!(max_abs_diff(opt.values.v(t), &attained[t]) < 1e-12);
        }
    }

    #[test]
    fn evaluation_matches_recursion_and_occupancy_weighted_rewards(
        seed in any::<u64>(), s in 1usize..=5, a in 1usize..=4, h in 1usize..=6, gamma in 0.0..=1.0f64,
    ) {
        let mdp = random_mdp(seed, s, a, h, gamma);
        let pi = random_policy(seed, s, a, h);
        let values = evaluate_policy(&mdp, &pi).unwrap();
        let reference = reference_values(&mdp, &pi);
        for t in 0..=h {
            prop_assert!(max_abs_diff(values.v(t), &reference[t]) < 1e-12);
        }
        // Σ_t γᵗ Σ_{s,a} d_t(s) π_t(a|s) r(s,a) = Σ_s d₀(s) V_0(s).
        let w = state_action_occupancy(&mdp, &pi).unwrap();
        let r = mdp.reward_table();
        let forward: f64 = w
            .chunks_exact(s * a)
            .enumerate()
            .map(|(t, wt)| gamma.powi(t as i32) * wt.iter().zip(&r).map(|(x, y)| x * y).sum::<f64>())
            .sum();
        let backward: f64 = mdp.init().iter().zip(values.v(0)).map(|(d, v)| d * v).sum();
        prop_assert!((forward - backward).abs() < 1e-12 * (1.0 + backward.abs()));
    }

    #[test]
    fn soft_values_bound_hard_values(
        seed in any::<u64>(), s in 1usize..=5, a in 1usize..=4, h in 1usize..=6,
        gamma in 0.0..=1.0f64, tau in 1e-3..2.0f64,
    ) {
        let mdp = random_mdp(seed, s, a, h, gamma);
        let hard = backward_induction(&mdp).unwrap();
        let soft = soft_backward_induction(&mdp, tau).unwrap();
        for t in 0..=h {
            // 0 ≤ V^soft_t − V*_t ≤ τ (H − t) log A (one log A per remaining step, γ ≤ 1).
            let bound = tau * (h - t) as f64 * (a as f64).ln() + 1e-12;
            for (vs, vh) in soft.v(t).iter().zip(hard.values.v(t)) {
                prop_assert!(vs - vh >= -1e-12, "soft {vs} < hard {vh}");
                prop_assert!(vs - vh <= bound, "gap {} > {bound}", vs - vh);
            }
        }
    }

    #[test]
    fn occupancies_are_distributions_per_step(
        seed in any::<u64>(), s in 1usize..=6, a in 1usize..=4, h in 1usize..=8,
    ) {
        let mdp = random_mdp(seed, s, a, h, 1.0);
        let pi = soft_backward_induction(&mdp, 0.7).unwrap();
        let d = state_occupancy(&mdp, &pi).unwrap();
        prop_assert_eq!(d.len(), (h + 1) * s);
        prop_assert!(max_abs_diff(&d[..s], mdp.init()) == 0.0);
        for row in d.chunks_exact(s) {
            prop_assert!((row.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            prop_assert!(row.iter().all(|&x| x >= 0.0));
        }
        prop_assert!((d.iter().sum::<f64>() - (h + 1) as f64).abs() < 1e-11);
        // The state–action occupancy marginalises to d_t.
        let w = state_action_occupancy(&mdp, &pi).unwrap();
        for t in 0..h {
            let marginal: Vec<f64> = w[t * s * a..(t + 1) * s * a]
                .chunks_exact(a)
                .map(|x| x.iter().sum())
                .collect();
            prop_assert!(max_abs_diff(&marginal, &d[t * s..(t + 1) * s]) < 1e-14);
        }
    }

    #[test]
    fn feature_expectations_of_one_hot_and_reward_features(
        seed in any::<u64>(), s in 1usize..=5, a in 1usize..=3, h in 1usize..=6, gamma in 0.0..=1.0f64,
    ) {
        let mdp = random_mdp(seed, s, a, h, gamma);
        let pi = random_policy(seed, s, a, h);
        let w = state_action_occupancy(&mdp, &pi).unwrap();
        // φ = one-hot(s, a): the initial expectation is the discounted state–action occupancy.
        let eye: Vec<f64> = (0..s * a * s * a)
            .map(|k| if k / (s * a) == k % (s * a) { 1.0 } else { 0.0 })
            .collect();
        let fe = feature_expectations(&mdp, &pi, FeatureTable::StateAction { dim: s * a, table: &eye })
            .unwrap();
        let mut discounted = vec![0.0; s * a];
        for (t, wt) in w.chunks_exact(s * a).enumerate() {
            for (x, y) in discounted.iter_mut().zip(wt) {
                *x += gamma.powi(t as i32) * y;
            }
        }
        prop_assert!(max_abs_diff(fe.initial(), &discounted) < 1e-12);
        prop_assert!(fe.at(h).iter().all(|&x| x == 0.0));
        // φ = one-hot(s) on states: Σ_{t<H} γᵗ d_t (the state at t = H earns nothing).
        let eye_s: Vec<f64> = (0..s * s).map(|k| if k / s == k % s { 1.0 } else { 0.0 }).collect();
        let fs = feature_expectations(&mdp, &pi, FeatureTable::State { dim: s, table: &eye_s }).unwrap();
        let d = state_occupancy(&mdp, &pi).unwrap();
        let mut visits = vec![0.0; s];
        for (t, dt) in d.chunks_exact(s).take(h).enumerate() {
            for (x, y) in visits.iter_mut().zip(dt) {
                *x += gamma.powi(t as i32) * y;
            }
        }
        prop_assert!(max_abs_diff(fs.initial(), &visits) < 1e-12);
        // φ = r: the feature expectations are the values.
        let r = mdp.reward_table();
        let fr = feature_expectations(&mdp, &pi, FeatureTable::StateAction { dim: 1, table: &r }).unwrap();
        let values = evaluate_policy(&mdp, &pi).unwrap();
        for t in 0..=h {
            prop_assert!(max_abs_diff(fr.at(t), values.v(t)) < 1e-12);
        }
        let v0: f64 = mdp.init().iter().zip(values.v(0)).map(|(d, v)| d * v).sum();
        prop_assert!((fr.initial()[0] - v0).abs() < 1e-12);
    }

    #[test]
    fn value_iteration_is_within_its_bound(
        seed in any::<u64>(), s in 1usize..=6, a in 1usize..=4, gamma in 0.0..0.95f64,
        tolerance in 1e-9..1e-2f64,
    ) {
        let mdp = random_mdp(seed, s, a, 1, gamma);
        let params = ValueIterationParams { tolerance, ..Default::default() }.check().unwrap();
        let vi = value_iteration(&mdp, &params).unwrap();
        prop_assert!(vi.converged);
        prop_assert!(vi.residual <= tolerance);
        let v_pi = evaluate_discounted(&mdp, &vi.policy).unwrap();
        let bound = vi.error_bound(gamma) + 1e-10;
        prop_assert!(max_abs_diff(&v_pi, &vi.v) <= bound, "{} > {bound}", max_abs_diff(&v_pi, &vi.v));
        // V* from a tight run: the loose run is within γε/(1−γ) of it, and so is V^π within 2γε/(1−γ).
        let tight = ValueIterationParams { tolerance: 1e-13, ..Default::default() }.check().unwrap();
        let star = value_iteration(&mdp, &tight).unwrap();
        prop_assert!(max_abs_diff(&star.v, &vi.v) <= bound + star.error_bound(gamma));
        prop_assert!(v_pi.iter().zip(&star.v).all(|(p, o)| *p <= o + 1e-9));
    }
}

#[test]
fn discounted_solve_is_the_limit_of_long_horizons() {
    // γ^H ≈ 3e-47 at H = 1000, γ = 0.9: the finite-horizon values are the discounted ones.
    let mdp = random_mdp(11, 6, 3, 1000, 0.9);
    let pi = StochasticPolicy::new(6, 3, {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut p: Vec<f64> = (0..18).map(|_| rng.random_range(0.0..1.0)).collect();
        for row in p.chunks_exact_mut(3) {
            let z: f64 = row.iter().sum();
            row.iter_mut().for_each(|x| *x /= z);
        }
        p
    })
    .unwrap();
    let exact = evaluate_discounted(&mdp, &pi).unwrap();
    let finite = evaluate_policy(&mdp, &pi).unwrap();
    assert!(max_abs_diff(&exact, finite.v(0)) < 1e-12);
}

#[test]
fn discounted_solve_on_many_states_uses_sparse_lu() {
    // A ring of 2500 states (beyond the dense solve) with reward 1 in state 0 only:
    // V(s) = γ^{(n − s) mod n} / (1 − γⁿ).
    let n = 2500;
    let gamma: f64 = 0.999;
    let mut b = FiniteMdp::builder(n, 1);
    for s in 0..n {
        b = b.transition(s, 0, (s + 1) % n, 1.0);
    }
    let mut r = vec![0.0; n];
    r[0] = 1.0;
    let mdp = b
        .reward(Reward::State(r))
        .init(vec![1.0 / n as f64; n])
        .gamma(gamma)
        .build()
        .unwrap();
    let v = evaluate_discounted(&mdp, &DeterministicPolicy::new(1, vec![0; n]).unwrap()).unwrap();
    let z = 1.0 - gamma.powi(n as i32);
    for (s, &x) in v.iter().enumerate() {
        let expected = gamma.powi(((n - s) % n) as i32) / z;
        assert!(
            (x - expected).abs() < 1e-9 * expected.max(1.0),
            "state {s}: {x} vs {expected}"
        );
    }
}

#[test]
fn dense_and_sparse_dynamics_give_the_same_answers() {
    let mdp = random_mdp(3, 12, 3, 15, 0.95);
    let r = mdp.reward_table();
    let sparse = Dynamics::with_representation(&mdp, Representation::Sparse);
    let dense = Dynamics::with_representation(&mdp, Representation::Dense);
    let a = soft_backward_induction_with(&sparse, &r, 0.5).unwrap();
    let b = soft_backward_induction_with(&dense, &r, 0.5).unwrap();
    for t in 0..15 {
        assert!(max_abs_diff(a.v(t), b.v(t)) < 1e-12);
        assert!(max_abs_diff(a.log_pi(t), b.log_pi(t)) < 1e-12);
    }
    let da = state_occupancy_with(&sparse, &a).unwrap();
    let db = state_occupancy_with(&dense, &a).unwrap();
    assert!(max_abs_diff(&da, &db) < 1e-14);
    let pi = random_policy(4, 12, 3, 15);
    let ea = evaluate_policy_with(&sparse, &r, &pi).unwrap();
    let eb = evaluate_policy_with(&dense, &r, &pi).unwrap();
    assert!(max_abs_diff(ea.v_table(), eb.v_table()) < 1e-12);
    // A changed reward through the prepared form equals a rebuilt MDP.
    let r2: Vec<f64> = r.iter().map(|x| 2.0 * x - 0.3).collect();
    let rebuilt = mdp
        .clone()
        .with_reward(Reward::StateAction(r2.clone()))
        .unwrap();
    let c = soft_backward_induction_with(&sparse, &r2, 0.5).unwrap();
    let d = soft_backward_induction(&rebuilt, 0.5).unwrap();
    assert!(max_abs_diff(c.values().v_table(), d.values().v_table()) < 1e-12);
}

#[test]
fn soft_values_tend_to_hard_values() {
    let mdp = random_mdp(8, 5, 3, 7, 1.0);
    let hard = backward_induction(&mdp).unwrap();
    let mut last_gap = f64::INFINITY;
    for tau in [1.0, 0.1, 1e-2, 1e-3, 1e-4] {
        let soft = soft_backward_induction(&mdp, tau).unwrap();
        let gap = max_abs_diff(soft.v(0), hard.values.v(0));
        assert!(gap <= 7.0 * tau * 3f64.ln() + 1e-12);
        assert!(gap <= last_gap);
        last_gap = gap;
    }
    assert!(last_gap < 1e-3);
    // Large rewards at a small temperature do not overflow the log-sum-exp.
    let big = mdp
        .clone()
        .with_reward(Reward::StateAction(
            mdp.reward_table().iter().map(|x| 1e6 * x).collect(),
        ))
        .unwrap();
    let soft = soft_backward_induction(&big, 1e-3).unwrap();
    assert!(soft.values().v_table().iter().all(|x| x.is_finite()));
}

#[test]
fn bad_input_is_a_typed_error() {
    let mdp = random_mdp(1, 3, 2, 4, 0.9);
    let wrong_states = StochasticPolicy::uniform(4, 2).unwrap();
    assert!(matches!(
        evaluate_policy(&mdp, &wrong_states),
        Err(RlError::LengthMismatch {
            expected: 3,
            got: 4,
            ..
        })
    ));
    let wrong_actions = StochasticPolicy::uniform(3, 3).unwrap();
    assert!(matches!(
        state_occupancy(&mdp, &wrong_actions),
        Err(RlError::LengthMismatch {
            expected: 2,
            got: 3,
            ..
        })
    ));
    let short = random_policy(1, 3, 2, 3);
    assert!(matches!(
        evaluate_policy(&mdp, &short),
        Err(RlError::HorizonMismatch {
            expected: 4,
            got: 3
        })
    ));
    assert!(matches!(
        state_action_occupancy(&mdp, &short),
        Err(RlError::HorizonMismatch { .. })
    ));
    for tau in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            soft_backward_induction(&mdp, tau),
            Err(RlError::InvalidParameter {
                name: "temperature",
                ..
            })
        ));
    }
    let undiscounted = mdp.clone().with_gamma(1.0).unwrap();
    let uniform = StochasticPolicy::uniform(3, 2).unwrap();
    assert!(matches!(
        evaluate_discounted(&undiscounted, &uniform),
        Err(RlError::InvalidParameter { name: "gamma", .. })
    ));
    let params = ValueIterationParams::default().check().unwrap();
    assert!(matches!(
        value_iteration(&undiscounted, &params),
        Err(RlError::InvalidParameter { name: "gamma", .. })
    ));
    assert!(matches!(
        evaluate_discounted(&mdp, &random_policy(1, 3, 2, 4)),
        Err(RlError::InvalidParameter { name: "policy", .. })
    ));
    for bad in [
        ValueIterationParams {
            tolerance: 0.0,
            ..Default::default()
        },
        ValueIterationParams {
            tolerance: f64::NAN,
            ..Default::default()
        },
        ValueIterationParams {
            max_iterations: 0,
            ..Default::default()
        },
    ] {
        assert!(matches!(bad.check(), Err(RlError::InvalidParameter { .. })));
    }
    let dynamics = Dynamics::new(&mdp);
    assert!(matches!(
        soft_backward_induction_with(&dynamics, &[0.0; 5], 1.0),
        Err(RlError::LengthMismatch {
            expected: 6,
            got: 5,
            ..
        })
    ));
    let mut nan = mdp.reward_table();
    nan[3] = f64::NAN;
    assert!(matches!(
        evaluate_policy_with(&dynamics, &nan, &uniform),
        Err(RlError::NonFinite { ref at, .. }) if at == "state 1, action 1"
    ));
    assert!(matches!(
        feature_expectations(
            &mdp,
            &uniform,
            FeatureTable::State {
                dim: 2,
                table: &[0.0; 5]
            }
        ),
        Err(RlError::LengthMismatch {
            expected: 6,
            got: 5,
            ..
        })
    ));
    assert!(matches!(
        feature_expectations(
            &mdp,
            &uniform,
            FeatureTable::StateAction { dim: 0, table: &[] }
        ),
        Err(RlError::InvalidParameter { name: "dim", .. })
    ));
}
