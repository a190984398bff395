//! `MrfPolicy` (Eq. 2 in pairwise form) against brute-force enumeration on tiny problems.

use mrf_graph::{Graph, Potts, StateActionKernel, Threshold};
use mrf_infer::{ExactParams, Label, log_partition, marginals};
use policy_search::{ActionTransitions, MrfPolicy, MrfPolicyInputs};
use proptest::prelude::*;
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

/// A random tiny instance: `n` states on a random graph, `labels` actions, random signs of λ
/// and w, random successor distributions over `n_next` states (one pair left unobserved).
struct Instance {
    kernel: StateActionKernel<Potts>,
    actions: Vec<u32>,
    q: Vec<f64>,
    lambda: Vec<f64>,
    w: Vec<f64>,
    next_values: Vec<f64>,
    transitions: ActionTransitions,
    gamma: f64,
}

impl Instance {
    fn random(n: usize, labels: usize, seed: u64) -> Instance {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut edges = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                if j == i + 1 || rng.random_bool(0.4) {
                    edges.push((i as u32, j as u32, rng.random_range(0.2..1.0)));
                }
            }
        }
        let kernel = StateActionKernel::new(Graph::from_edges(n, &edges).unwrap(), Potts);
        let n_next = n + 1;
        let mut counts = Vec::new();
        for s in 0..n {
            for a in 0..labels {
                if s == 0 && a == 0 {
                    continue; // an unobserved pair: no bootstrap
                }
                for s_next in 0..n_next {
                    if rng.random_bool(0.5) {
                        counts.push((s, a, s_next, rng.random_range(1..5) as f64));
                    }
                }
            }
        }
        let signed = |rng: &mut ChaCha8Rng| rng.random_range(-1.5..1.5);
        Instance {
            kernel,
            actions: (0..labels as u32).collect(),
            q: (0..n * labels).map(|_| signed(&mut rng)).collect(),
            lambda: (0..n).map(|_| signed(&mut rng)).collect(),
            w: (0..n).map(|_| signed(&mut rng)).collect(),
            next_values: (0..n_next).map(|_| signed(&mut rng)).collect(),
            transitions: ActionTransitions::from_counts(n, labels, n_next, &counts).unwrap(),
            gamma: 0.9,
        }
    }

    fn inputs(&self) -> MrfPolicyInputs<'_> {
        MrfPolicyInputs {
            q: &self.q,
            lambda: &self.lambda,
            w: &self.w,
            next_values: &self.next_values,
            transitions: &self.transitions,
            gamma: self.gamma,
        }
    }

    fn policy(&self) -> MrfPolicy<'_, Potts> {
        MrfPolicy::new(&self.kernel, &self.actions, self.inputs()).unwrap()
    }
}

/// Every joint action of `n` sites with `labels` labels, in lexicographic order.
fn joint_actions(n: usize, labels: usize) -> Vec<Vec<Label>> {
    let total = labels.pow(n as u32);
    (0..total)
        .map(|mut k| {
            (0..n)
                .map(|_| {
                    let a = (k % labels) as Label;
                    k /= labels;
                    a
                })
                .collect()
        })
        .collect()
}

/// The exact distribution `P(π) ∝ exp(log_score(π)/τ)` by enumeration, with the joint actions.
fn brute_force(policy: &MrfPolicy<'_, Potts>, n: usize, labels: usize, tau: f64) -> Vec<f64> {
    let scores: Vec<f64> = joint_actions(n, labels)
        .iter()
        .map(|x| policy.log_score(x).unwrap() / tau)
        .collect();
    let max = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let weights: Vec<f64> = scores.iter().map(|s| (s - max).exp()).collect();
    let total: f64 = weights.iter().sum();
    weights.iter().map(|w| w / total).collect()
}

/// The exponent of Eq. 2 from its definition with dense loops, independent of both the
/// pairwise decomposition and the sparse matrices of `log_score`.
fn dense_score(inst: &Instance, x: &[Label]) -> f64 {
    let n = x.len();
    let labels = inst.actions.len();
    let mut score = 0.0;
    for i in 0..n {
        score += inst.q[i * labels + x[i] as usize];
        for j in 0..n {
            let k = inst.kernel.value(i, &x[i], j, &x[j]);
            score += inst.lambda[i] * k * inst.w[j];
        }
        let (next, prob) = inst.transitions.row(i, x[i] as usize);
        let boot: f64 = next
            .iter()
            .zip(prob)
            .map(|(&s, &p)| p * inst.next_values[s as usize])
            .sum();
        score -= inst.gamma * inst.lambda[i] * boot;
    }
    score
}

fn check_energy_identity(inst: &Instance, n: usize, labels: usize) {
    let policy = inst.policy();
    let mut constant = None;
    for x in joint_actions(n, labels) {
        let e = policy.energy(&x).unwrap();
        let score = policy.log_score(&x).unwrap();
        let dense = dense_score(inst, &x);
        assert!((score - dense).abs() < 1e-10, "{x:?}: {score} vs {dense}");
        let c = *constant.get_or_insert(e + score);
        assert!(
            (e + score - c).abs() < 1e-10,
            "{x:?}: E + score = {}",
            e + score
        );
    }
    // The pairwise form drops nothing: the constant is 0.
    assert!(constant.unwrap().abs() < 1e-10);
}

#[test]
fn energy_is_minus_the_log_score_for_every_joint_action() {
    for (n, labels, seed) in [(3, 2, 1), (4, 3, 2), (5, 2, 3), (5, 3, 4)] {
        check_energy_identity(&Instance::random(n, labels, seed), n, labels);
    }
}

#[test]
fn exact_marginals_and_partition_match_enumeration() {
    let exact = ExactParams::default().check().unwrap();
    for (n, labels, seed, tau) in [(3, 2, 5, 1.0), (4, 3, 6, 0.5), (5, 3, 7, 2.0)] {
        let inst = Instance::random(n, labels, seed);
        let policy = inst.policy();
        let probs = brute_force(&policy, n, labels, tau);
        let mut site = vec![0.0; n * labels];
        for (x, p) in joint_actions(n, labels).iter().zip(&probs) {
            for (i, &a) in x.iter().enumerate() {
                site[i * labels + a as usize] += p;
            }
        }
        let m = marginals(policy.mrf(), tau, &exact).unwrap();
        for i in 0..n {
            for a in 0..labels {
                assert!((m.site(i)[a] - site[i * labels + a]).abs() < 1e-9);
            }
        }
        // ln Z of exp(−E/τ) = ln Σ exp(score/τ).
        let log_z: f64 = joint_actions(n, labels)
            .iter()
            .map(|x| (policy.log_score(x).unwrap() / tau).exp())
            .sum::<f64>()
            .ln();
        let got = log_partition(policy.mrf(), tau, &exact).unwrap();
        assert!((got - log_z).abs() < 1e-9, "{got} vs {log_z}");
    }
}

#[test]
fn gibbs_draws_follow_the_exact_distribution() {
    let (n, labels, tau) = (4, 2, 0.8);
    let inst = Instance::random(n, labels, 11);
    let policy = inst.policy();
    assert!(!policy.mrf().edges().is_empty());
    let probs = brute_force(&policy, n, labels, tau);
    let draws = 6000;
    let mut freq = vec![0.0; probs.len()];
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    for _ in 0..draws {
        let x = policy.sample(tau, 10, &mut rng).unwrap();
        let k = x.iter().rev().fold(0usize, |k, &a| k * labels + a as usize);
        freq[k] += 1.0 / draws as f64;
    }
    // Total variation against the exact joint distribution (16 outcomes, 6000 draws: the
    // sampling noise alone is about 0.02).
    let tv: f64 = 0.5
        * freq
            .iter()
            .zip(&probs)
            .map(|(f, p)| (f - p).abs())
            .sum::<f64>();
    assert!(tv < 0.05, "total variation {tv}");
}

#[test]
fn map_is_optimal_on_submodular_binary_models() {
    // λ, w ≥ 0 make every Potts coefficient λ_i w_j + λ_j w_i ≥ 0: the expansion moves are
    // submodular, and with two labels the first move from all zeros is the whole problem.
    for seed in 0..6 {
        let (n, labels) = (5, 2);
        let mut inst = Instance::random(n, labels, 100 + seed);
        inst.lambda.iter_mut().for_each(|l| *l = l.abs());
        inst.w.iter_mut().for_each(|w| *w = w.abs());
        let policy = inst.policy();
        let best = joint_actions(n, labels)
            .into_iter()
            .map(|x| policy.log_score(&x).unwrap())
            .fold(f64::NEG_INFINITY, f64::max);
        let sol = policy.map(Some(&vec![0; n])).unwrap();
        assert!(
            (-sol.energy - best).abs() < 1e-9,
            "seed {seed}: {} vs {best}",
            -sol.energy
        );
    }
}

#[test]
fn map_with_three_labels_is_a_local_optimum_when_submodular() {
    for seed in 0..6 {
        let (n, labels) = (5, 3);
        let mut inst = Instance::random(n, labels, 200 + seed);
        inst.lambda.iter_mut().for_each(|l| *l = l.abs());
        inst.w.iter_mut().for_each(|w| *w = w.abs());
        let policy = inst.policy();
        let sol = policy.map(None).unwrap();
        let start = policy.energy(&policy.unary_argmax()).unwrap();
        assert!(sol.energy <= start + 1e-12);
        // A single-site change is an expansion move, so none can improve a converged result.
        for i in 0..n {
            for a in 0..labels as Label {
                let mut x = sol.labels.clone();
                x[i] = a;
                assert!(policy.energy(&x).unwrap() >= sol.energy - 1e-9);
            }
        }
    }
}

#[test]
fn generic_action_similarity_matches_the_direct_score() {
    // A threshold similarity over scalar actions {0, 4, 8} (δ = 5): not a metric, and not Potts.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let n = 4;
    let graph =
        Graph::from_edges(n, &[(0, 1, 0.5), (1, 2, 0.7), (2, 3, 0.3), (0, 3, 0.9)]).unwrap();
    let kernel = StateActionKernel::new(graph, Threshold::new(5.0).unwrap());
    let actions = [0.0, 4.0, 8.0];
    let counts: Vec<_> = (0..n)
        .flat_map(|s| (0..3).map(move |a| (s, a, (s + a) % n, 1.0)))
        .collect();
    let transitions = ActionTransitions::from_counts(n, 3, n, &counts).unwrap();
    let signed: Vec<f64> = (0..3 * n + 3 * n)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let policy = MrfPolicy::new(
        &kernel,
        &actions,
        MrfPolicyInputs {
            q: &signed[..3 * n],
            lambda: &signed[3 * n..4 * n],
            w: &signed[4 * n..5 * n],
            next_values: &signed[5 * n..6 * n],
            transitions: &transitions,
            gamma: 0.95,
        },
    )
    .unwrap();
    let mut constant = None;
    for x in joint_actions(n, 3) {
        let sum = policy.energy(&x).unwrap() + policy.log_score(&x).unwrap();
        let c = *constant.get_or_insert(sum);
        assert!((sum - c).abs() < 1e-10);
    }
    let start = policy.unary_argmax();
    let sol = policy.map(Some(&start)).unwrap();
    assert!(sol.energy <= policy.energy(&start).unwrap() + 1e-12);
}

#[test]
fn bad_inputs_are_errors() {
    let inst = Instance::random(3, 2, 1);
    let mut inputs = inst.inputs();
    let short = [0.0; 2];
    inputs.lambda = &short;
    assert!(MrfPolicy::new(&inst.kernel, &inst.actions, inputs).is_err());
    let mut inputs = inst.inputs();
    inputs.gamma = 1.5;
    assert!(MrfPolicy::new(&inst.kernel, &inst.actions, inputs).is_err());
    let mut inputs = inst.inputs();
    let nan = [f64::NAN, 0.0, 0.0];
    inputs.w = &nan;
    assert!(MrfPolicy::new(&inst.kernel, &inst.actions, inputs).is_err());
    let policy = inst.policy();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    assert!(policy.sample(0.0, 1, &mut rng).is_err());
    assert!(policy.log_score(&[0, 1]).is_err());
    assert!(policy.log_score(&[0, 1, 2]).is_err());
    assert!(ActionTransitions::from_counts(2, 2, 2, &[(0, 0, 2, 1.0)]).is_err());
    assert!(ActionTransitions::from_counts(2, 2, 2, &[(0, 0, 1, -1.0)]).is_err());
}

#[test]
fn transitions_from_counts_are_normalised_per_pair() {
    let t = ActionTransitions::from_counts(
        2,
        2,
        3,
        &[
            (0, 1, 2, 1.0),
            (0, 1, 0, 3.0),
            (0, 1, 2, 4.0),
            (1, 0, 1, 2.0),
        ],
    )
    .unwrap();
    assert_eq!(t.row(0, 1), (&[0u32, 2][..], &[0.375, 0.625][..]));
    assert!(!t.is_observed(0, 0) && t.is_observed(1, 0));
    assert_eq!(
        t.expected(0, 1, &[8.0, 0.0, 1.6]),
        0.375 * 8.0 + 0.625 * 1.6
    );
    assert_eq!(t.expected(1, 1, &[8.0, 0.0, 1.6]), 0.0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Random small instances: the energy identity and the exact marginals at a random τ.
    #[test]
    fn random_instances_agree_with_brute_force(
        n in 3usize..=5, labels in 2usize..=3, seed in 0u64..10_000, tau in 0.3f64..3.0,
    ) {
        let inst = Instance::random(n, labels, seed);
        check_energy_identity(&inst, n, labels);
        let policy = inst.policy();
        let probs = brute_force(&policy, n, labels, tau);
        let m = marginals(policy.mrf(), tau, &ExactParams::default().check().unwrap()).unwrap();
        let mut site = vec![0.0; n * labels];
        for (x, p) in joint_actions(n, labels).iter().zip(&probs) {
            for (i, &a) in x.iter().enumerate() {
                site[i * labels + a as usize] += p;
            }
        }
        for i in 0..n {
            for a in 0..labels {
                prop_assert!((m.site(i)[a] - site[i * labels + a]).abs() < 1e-9);
            }
        }
        // MAP never worse than its start, and never better than the enumerated optimum.
        let best = joint_actions(n, labels)
            .into_iter()
            .map(|x| policy.log_score(&x).unwrap())
            .fold(f64::NEG_INFINITY, f64::max);
        let start = policy.unary_argmax();
        let sol = policy.map(Some(&start)).unwrap();
        prop_assert!(sol.energy <= policy.energy(&start).unwrap() + 1e-12);
        prop_assert!(-sol.energy <= best + 1e-9);
    }
}
