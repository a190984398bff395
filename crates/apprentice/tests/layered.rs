//! Layered MDPs against rl-core's dynamic programming on unrolled stationary MDPs.

use apprentice::{ApprenticeError, ExpertLabels, Layer, LayeredMdp, Trajectory};
use envs::{GarnetParams, GridworldParams, garnet};
use mrf_graph::Graph;
use rand::rngs::ChaCha8Rng;
use rand::{Rng, RngExt, SeedableRng};
use rl_core::{
    DeterministicPolicy, FiniteMdp, NonStationaryPolicy, Reward, backward_induction,
    evaluate_policy,
};

/// `(layered, finite)` with the same rewards: random features `φ` (d = 3) and θ, the finite MDP's
/// reward replaced by `θ·φ`.
fn pair<R: Rng + ?Sized>(
    rng: &mut R,
    finite: FiniteMdp,
    graph: &Graph,
) -> (LayeredMdp, FiniteMdp, Vec<f64>) {
    let (s, a, d) = (finite.num_states(), finite.num_actions(), 3);
    let phi: Vec<f64> = (0..s * a * d)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let theta: Vec<f64> = (0..d).map(|_| rng.random_range(-1.0..1.0)).collect();
    let r: Vec<f64> = (0..s * a)
        .map(|k| (0..d).map(|j| phi[k * d + j] * theta[j]).sum())
        .collect();
    let finite = finite.with_reward(Reward::StateAction(r)).unwrap();
    let layered = LayeredMdp::from_finite_mdp(&finite, d, &phi, graph).unwrap();
    (layered, finite, theta)
}

fn random_policy<R: Rng + ?Sized>(rng: &mut R, s: usize, a: usize, h: usize) -> Vec<Vec<u32>> {
    (0..h)
        .map(|_| (0..s).map(|_| rng.random_range(0..a as u32)).collect())
        .collect()
}

fn rl_policy(a: usize, policy: &[Vec<u32>]) -> NonStationaryPolicy<DeterministicPolicy> {
    NonStationaryPolicy::new(
        policy
            .iter()
            .map(|p| DeterministicPolicy::new(a, p.clone()).unwrap())
            .collect(),
    )
    .unwrap()
}

fn check_against_rl_core<R: Rng + ?Sized>(
    rng: &mut R,
    layered: &LayeredMdp,
    finite: &FiniteMdp,
    theta: &[f64],
) {
    let (s, a, h) = (finite.num_states(), finite.num_actions(), finite.horizon());
    let rewards = layered.rewards(theta).unwrap();
    // Evaluation of a random non-stationary policy.
    let pi = random_policy(rng, s, a, h);
    let q = layered.policy_q(&rewards, &pi).unwrap();
    let values = evaluate_policy(finite, &rl_policy(a, &pi)).unwrap();
    for t in 0..h {
        for (x, y) in q[t].iter().zip(values.q(t)) {
            assert!((x - y).abs() < 1e-10, "t {t}: {x} vs {y}");
        }
    }
    let v0: f64 = finite
        .init()
        .iter()
        .zip(values.v(0))
        .map(|(p, v)| p * v)
        .sum();
    assert!((layered.policy_value(&rewards, &pi).unwrap() - v0).abs() < 1e-10);
    // Backward induction.
    let (opt, q_opt) = layered.optimal_policy(&rewards).unwrap();
    let best = backward_induction(finite).unwrap();
    for t in 0..h {
        for (x, y) in q_opt[t].iter().zip(best.values.q(t)) {
            assert!((x - y).abs() < 1e-10);
        }
        let rl_actions: Vec<u32> = (0..s)
            .map(|st| {
                let row = &best.values.q(t)[st * a..(st + 1) * a];
                // Both take the lowest index among exact ties.
                let mut arg = 0;
                for k in 1..a {
                    if row[k] > row[arg] {
                        arg = k;
                    }
                }
                arg as u32
            })
            .collect();
        assert_eq!(opt[t], rl_actions);
    }
    // The optimal policy is at least as good as the random one, and equals its own Q.
    let v_opt = layered.policy_value(&rewards, &opt).unwrap();
    assert!(v_opt >= layered.policy_value(&rewards, &pi).unwrap() - 1e-12);
    // Feature expectations: θ'·Φ = policy_q of θ′'s rewards for any θ′ (linearity).
    let phi = layered.feature_expectations(&pi).unwrap();
    for _ in 0..3 {
        let th2: Vec<f64> = (0..layered.dim())
            .map(|_| rng.random_range(-2.0..2.0))
            .collect();
        let q2 = layered
            .policy_q(&layered.rewards(&th2).unwrap(), &pi)
            .unwrap();
        let d = layered.dim();
        for t in 0..h {
            for (row, &want) in q2[t].iter().enumerate() {
                let got: f64 = (0..d).map(|j| phi[t][row * d + j] * th2[j]).sum();
                assert!((got - want).abs() < 1e-10);
            }
        }
    }
}

#[test]
fn garnet_mdps_agree_with_rl_core() {
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    for _ in 0..8 {
        let s = rng.random_range(3..9);
        let a = rng.random_range(2..5);
        let params = GarnetParams::new(s, a, 2.min(s))
            .gamma(rng.random_range(0.5..1.0))
            .horizon(rng.random_range(1..7))
            .check()
            .unwrap();
        let finite = garnet(&params, &mut rng).unwrap();
        let graph = Graph::empty(s).unwrap();
        let (layered, finite, theta) = pair(&mut rng, finite, &graph);
        assert_eq!(layered.horizon(), finite.horizon());
        check_against_rl_core(&mut rng, &layered, &finite, &theta);
    }
}

#[test]
fn gridworld_mdps_agree_with_rl_core() {
    let mut rng = ChaCha8Rng::seed_from_u64(32);
    for slip in [0.0, 0.2] {
        let gw = GridworldParams::new(4, 3)
            .wall(1, 1)
            .goal(3, 0, 1.0)
            .hazard(3, 1, -1.0)
            .slip(slip)
            .horizon(6)
            .gamma(0.95)
            .check()
            .unwrap()
            .build()
            .unwrap();
        let (layered, finite, theta) = pair(&mut rng, gw.mdp().clone(), gw.graph());
        assert_eq!(layered.layer(0).graph(), gw.graph());
        check_against_rl_core(&mut rng, &layered, &finite, &theta);
    }
}

fn tiny() -> LayeredMdp {
    let g = Graph::from_edges(2, &[(0, 1, 0.5)]).unwrap();
    let l0 = Layer::new(
        &[2, 1],
        1,
        vec![1.0, 0.0, 2.0],
        vec![vec![(0, 1.0)], vec![(1, 0.5)], vec![]],
        g,
    )
    .unwrap();
    let l1 = Layer::new(
        &[2, 2],
        1,
        vec![0.0; 4],
        vec![vec![]; 4],
        Graph::empty(2).unwrap(),
    )
    .unwrap();
    LayeredMdp::new(1, 0.9, vec![l0, l1], vec![0.5, 0.5]).unwrap()
}

#[test]
fn invalid_layers_and_policies_are_typed_errors() {
    let g2 = || Graph::empty(2).unwrap();
    // Layers.
    assert!(matches!(
        Layer::new(&[2, 0], 1, vec![0.0; 2], vec![vec![]; 2], g2()),
        Err(ApprenticeError::InvalidParameter { .. })
    ));
    assert!(matches!(
        Layer::new(&[1, 1], 1, vec![0.0; 3], vec![vec![]; 2], g2()),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
    assert!(matches!(
        Layer::new(&[1, 1], 1, vec![0.0, f64::NAN], vec![vec![]; 2], g2()),
        Err(ApprenticeError::NonFinite { .. })
    ));
    assert!(Layer::new(&[1, 1], 1, vec![0.0; 2], vec![vec![(0, 1.5)], vec![]], g2()).is_err());
    assert!(
        Layer::new(
            &[1, 1],
            1,
            vec![0.0; 2],
            vec![vec![(0, 0.6), (1, 0.6)], vec![]],
            g2()
        )
        .is_err()
    );
    assert!(Layer::new(&[1, 1], 1, vec![0.0; 2], vec![vec![]], g2()).is_err());
    assert!(Layer::new(&[1, 1, 1], 1, vec![0.0; 3], vec![vec![]; 3], g2()).is_err());
    // MDPs.
    let last =
        |succ: Vec<Vec<(u32, f64)>>| Layer::new(&[1, 1], 1, vec![0.0; 2], succ, g2()).unwrap();
    assert!(matches!(
        LayeredMdp::new(
            1,
            0.9,
            vec![last(vec![vec![(0, 1.0)], vec![]])],
            vec![0.5, 0.5]
        ),
        Err(ApprenticeError::OutOfRange { .. })
    ));
    assert!(LayeredMdp::new(1, 0.9, vec![], vec![]).is_err());
    assert!(LayeredMdp::new(1, 1.5, vec![last(vec![vec![]; 2])], vec![0.5, 0.5]).is_err());
    assert!(LayeredMdp::new(1, 0.9, vec![last(vec![vec![]; 2])], vec![0.5, 0.6]).is_err());
    assert!(LayeredMdp::new(1, 0.9, vec![last(vec![vec![]; 2])], vec![1.0]).is_err());
    assert!(LayeredMdp::new(2, 0.9, vec![last(vec![vec![]; 2])], vec![0.5, 0.5]).is_err());
    // Policies, rewards, θ.
    let mdp = tiny();
    assert!(mdp.check_policy(&[vec![0, 0]]).is_err());
    assert!(mdp.check_policy(&[vec![0], vec![0, 0]]).is_err());
    assert!(matches!(
        mdp.check_policy(&[vec![0, 1], vec![0, 0]]),
        Err(ApprenticeError::OutOfRange { .. })
    ));
    mdp.check_policy(&[vec![1, 0], vec![1, 1]]).unwrap();
    assert!(mdp.rewards(&[1.0, 2.0]).is_err());
    assert!(mdp.rewards(&[f64::NAN]).is_err());
    assert!(
        mdp.policy_q(&[vec![0.0; 3]], &[vec![0, 0], vec![0, 0]])
            .is_err()
    );
    assert!(mdp.optimal_policy(&[vec![0.0; 3], vec![0.0; 3]]).is_err());
    assert!(mdp.feature_expectations(&[vec![0, 0]]).is_err());
    // Hand-computed: Q^0(0, 0) = 1 + 0.9 · Q^1(0, π(0)) = 1, Q^0(1, 0) = 2, V = 1.5.
    let r = mdp.rewards(&[1.0]).unwrap();
    let pi = vec![vec![0, 0], vec![0, 0]];
    assert!((mdp.policy_value(&r, &pi).unwrap() - 1.5).abs() < 1e-12);
    let mut rng = ChaCha8Rng::seed_from_u64(33);
    let finite = garnet(
        &GarnetParams::new(2, 2, 1).horizon(2).check().unwrap(),
        &mut rng,
    )
    .unwrap();
    assert!(matches!(
        LayeredMdp::from_finite_mdp(&finite, 1, &[0.0; 3], &Graph::empty(2).unwrap()),
        Err(ApprenticeError::LengthMismatch { .. })
    ));
}

#[test]
fn expert_labels_from_trajectories() {
    let mdp = tiny();
    let ok = Trajectory {
        steps: vec![(0, 0), (0, 1)],
    };
    let labels = ExpertLabels::from_trajectories(&mdp, std::slice::from_ref(&ok)).unwrap();
    assert_eq!(
        labels.labels,
        vec![vec![Some(0), None], vec![Some(1), None]]
    );
    assert_eq!(labels.num_labelled(), 2);
    labels.check(&mdp).unwrap();
    // (0, 0) leads to state 0 only.
    let not_successor = Trajectory {
        steps: vec![(0, 0), (1, 0)],
    };
    assert!(ExpertLabels::from_trajectories(&mdp, &[not_successor]).is_err());
    let conflicting = Trajectory {
        steps: vec![(0, 0), (0, 0)],
    };
    assert!(ExpertLabels::from_trajectories(&mdp, &[ok, conflicting]).is_err());
    let too_long = Trajectory {
        steps: vec![(0, 0), (0, 0), (0, 0)],
    };
    assert!(too_long.check(&mdp).is_err());
    assert!(
        Trajectory {
            steps: vec![(2, 0)]
        }
        .check(&mdp)
        .is_err()
    );
    assert!(
        Trajectory {
            steps: vec![(1, 1)]
        }
        .check(&mdp)
        .is_err()
    );
    let bad = ExpertLabels {
        labels: vec![vec![Some(5), None], vec![None, None]],
    };
    assert!(bad.check(&mdp).is_err());
    let full = ExpertLabels::full(&[vec![1, 0], vec![0, 1]]);
    assert_eq!(full.num_labelled(), 4);
}
