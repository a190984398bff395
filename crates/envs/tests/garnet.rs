//! Tests: garnet.

use envs::{
    EnvError, GarnetInit, GarnetParams, GarnetReward, RewardDistribution, ValidGarnetParams, garnet,
};
use proptest::prelude::*;
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rl_core::{FiniteMdp, Reward};

/// Compile-time check that the Garnet parameters can be shared across threads.
const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<ValidGarnetParams>();
};

fn draw(params: &ValidGarnetParams, seed: u64) -> FiniteMdp {
    garnet(params, &mut ChaCha8Rng::seed_from_u64(seed)).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Every pair has exactly `b` distinct successors with positive probabilities summing to 1;
    /// the shapes, γ, H and d₀ are as asked; the same seed gives the same MDP.
    #[test]
    fn rows_have_b_successors_and_sum_to_one(
        (n, b) in (1usize..40).prop_flat_map(|n| (Just(n), 1..=n)),
        m in 1usize..5,
        per_state in any::<bool>(),
        seed in any::<u64>(),
    ) {
        let kind = if per_state { GarnetReward::PerState } else { GarnetReward::PerStateAction };
        let params = GarnetParams::new(n, m, b)
            .reward(kind)
            .gamma(0.9)
            .horizon(7)
            .init(GarnetInit::Random)
            .check()
            .unwrap();
        let mdp = draw(&params, seed);
        prop_assert_eq!((mdp.num_states(), mdp.num_actions()), (n, m));
        prop_assert_eq!(mdp.nnz(), n * m * b);
        for s in 0..n {
            for a in 0..m {
                let (next, prob) = mdp.successors(s, a);
                prop_assert_eq!(next.len(), b);
                // Successors are stored in increasing order, so strictly increasing = distinct.
                prop_assert!(next.windows(2).all(|w| w[0] < w[1]));
                prop_assert!(prob.iter().all(|&q| q > 0.0));
                prop_assert!((prob.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            }
        }
        match mdp.rewards() {
            Reward::State(r) => {
                prop_assert!(per_state);
                prop_assert_eq!(r.len(), n);
            }
            Reward::StateAction(r) => {
                prop_assert!(!per_state);
                prop_assert_eq!(r.len(), n * m);
            }
        }
        prop_assert!(mdp.reward_table().iter().all(|&r| (0.0..1.0).contains(&r)));
        prop_assert_eq!((mdp.gamma(), mdp.horizon()), (0.9, 7));
        prop_assert!((mdp.init().iter().sum::<f64>() - 1.0).abs() < 1e-12);
        prop_assert!(mdp.init().iter().all(|&q| q > 0.0));
        prop_assert_eq!(draw(&params, seed), mdp);
    }

    /// `check` accepts exactly `n ≥ 1`, `m ≥ 1`, `1 ≤ b ≤ n`, and names the first bad size.
    #[test]
    fn sizes_are_accepted_exactly_when_valid(n in 0usize..8, m in 0usize..4, b in 0usize..10) {
        let got = GarnetParams::new(n, m, b).check();
        let want = if n == 0 {
            Some("n_states")
        } else if m == 0 {
            Some("n_actions")
        } else if b == 0 || b > n {
            Some("branching")
        } else {
            None
        };
        match (got, want) {
            (Ok(_), None) => {}
            (Err(EnvError::InvalidParameter { name, .. }), Some(w)) => prop_assert_eq!(name, w),
            (got, want) => prop_assert!(false, "{n}, {m}, {b}: got {got:?}, want {want:?}"),
        }
    }
}

#[test]
fn another_seed_gives_another_mdp() {
    let params = GarnetParams::new(20, 3, 4).check().unwrap();
    let a = draw(&params, 1);
    for seed in 2..6 {
        let b = draw(&params, seed);
        assert_ne!(a.transitions_csr(), b.transitions_csr(), "seed {seed}");
        assert_ne!(a.rewards(), b.rewards(), "seed {seed}");
    }
}

#[test]
fn full_branching_reaches_every_state() {
    let params = GarnetParams::new(6, 2, 6).check().unwrap();
    let mdp = draw(&params, 9);
    for s in 0..6 {
        for a in 0..2 {
            assert_eq!(mdp.successors(s, a).0, &[0, 1, 2, 3, 4, 5][..]);
        }
    }
}

#[test]
fn successors_and_probabilities_have_the_documented_laws() {
    // n = 5, b = 3 over 20 000 rows. Successor sets uniform: each state is in a row's set with
    // probability b / n = 0.6 (binomial standard error 0.0035). Probabilities flat Dirichlet:
    // each is Beta(1, b − 1), mean 1/3 and variance (b − 1) / (b² (b + 1)) = 1/18; normalised
    // i.i.d. uniforms, a common mistake, would give a variance near 0.032 instead of 0.056.
    let (n, m, b) = (5usize, 4000usize, 3usize);
    let params = GarnetParams::new(n, m, b).check().unwrap();
    let mdp = draw(&params, 2024);
    let rows = (n * m) as f64;
    let mut hits = vec![0usize; n];
    let (mut sum, mut sum_sq, mut count) = (0.0, 0.0, 0.0);
    for s in 0..n {
        for a in 0..m {
            let (next, prob) = mdp.successors(s, a);
            for &s2 in next {
                hits[s2 as usize] += 1;
            }
            for &q in prob {
                sum += q;
                sum_sq += q * q;
                count += 1.0;
            }
        }
    }
    for (s2, &h) in hits.iter().enumerate() {
        let freq = h as f64 / rows;
        assert!((freq - 0.6).abs() < 0.02, "state {s2}: frequency {freq}");
    }
    let mean = sum / count;
    let var = sum_sq / count - mean * mean;
    assert!((mean - 1.0 / 3.0).abs() < 1e-9, "mean {mean}");
    assert!((var - 1.0 / 18.0).abs() < 0.003, "variance {var}");
}

#[test]
fn reward_distributions_and_initial_states() {
    let normal = GarnetParams::new(2000, 2, 1)
        .reward(GarnetReward::PerStateAction)
        .distribution(RewardDistribution::Normal {
            mean: 3.0,
            std: 2.0,
        })
        .init(GarnetInit::State(7))
        .check()
        .unwrap();
    let mdp = draw(&normal, 5);
    let r = mdp.reward_table();
    let mean = r.iter().sum::<f64>() / r.len() as f64;
    let var = r.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / r.len() as f64;
    // 4000 draws: standard errors 0.03 on the mean and about 0.09 on the variance.
    assert!((mean - 3.0).abs() < 0.15, "mean {mean}");
    assert!((var - 4.0).abs() < 0.45, "variance {var}");
    assert_eq!(mdp.init()[7], 1.0);
    assert_eq!(mdp.init().iter().sum::<f64>(), 1.0);

    let constant = GarnetParams::new(3, 2, 2)
        .reward(GarnetReward::PerState)
        .distribution(RewardDistribution::Uniform {
            low: -1.5,
            high: -1.5,
        })
        .check()
        .unwrap();
    let mdp = draw(&constant, 0);
    assert_eq!(mdp.rewards(), &Reward::State(vec![-1.5; 3]));
    assert_eq!(mdp.init(), &[1.0 / 3.0; 3][..]);
}

#[test]
fn bad_parameters_are_typed_errors() {
    let name = |p: GarnetParams| match p.check() {
        Err(EnvError::InvalidParameter { name, .. }) => name,
        other => panic!("expected an invalid parameter, got {other:?}"),
    };
    assert_eq!(name(GarnetParams::new(0, 2, 1)), "n_states");
    assert_eq!(name(GarnetParams::new(3, 0, 1)), "n_actions");
    assert_eq!(name(GarnetParams::new(3, 2, 0)), "branching");
    assert_eq!(name(GarnetParams::new(3, 2, 4)), "branching");
    assert_eq!(
        name(GarnetParams::new(1 << 22, 1 << 22, 1 << 22)),
        "branching"
    );
    let uniform = |low, high| RewardDistribution::Uniform { low, high };
    assert_eq!(
        name(GarnetParams::new(3, 2, 2).distribution(uniform(1.0, 0.0))),
        "distribution"
    );
    assert_eq!(
        name(GarnetParams::new(3, 2, 2).distribution(uniform(0.0, f64::INFINITY))),
        "distribution"
    );
    let normal = |mean, std| RewardDistribution::Normal { mean, std };
    assert_eq!(
        name(GarnetParams::new(3, 2, 2).distribution(normal(0.0, -1.0))),
        "distribution"
    );
    assert_eq!(
        name(GarnetParams::new(3, 2, 2).distribution(normal(f64::NAN, 1.0))),
        "distribution"
    );
    assert_eq!(name(GarnetParams::new(3, 2, 2).gamma(1.01)), "gamma");
    assert_eq!(name(GarnetParams::new(3, 2, 2).horizon(0)), "horizon");
    assert_eq!(
        name(GarnetParams::new(3, 2, 2).init(GarnetInit::State(3))),
        "init"
    );
}
