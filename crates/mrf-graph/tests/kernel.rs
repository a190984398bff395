//! State–action kernels and the policy Gram matrix `K_π` against dense brute force.

use std::collections::HashMap;

use mrf_graph::{
    ActionSimilarity, Angular, Gaussian, Graph, GraphError, HammingSimilarity, KnnActions, Points,
    Potts, Quadratic, StateActionKernel, Threshold, knn_brute_force, policy_gram,
};
use proptest::prelude::*;

/// Edge weights by unordered pair `(min, max)`.
type EdgeMap = HashMap<(usize, usize), f64>;

/// A random simple graph with positive weights, and its edges as a map `(min, max) → w`.
fn weighted_graph() -> impl Strategy<Value = (Graph, EdgeMap)> {
    (1usize..30).prop_flat_map(|n| {
        prop::collection::vec((0..n as u32, 0..n as u32, 0.01f64..2.0), 0..90).prop_map(
            move |raw| {
                let mut map = HashMap::new();
                let edges: Vec<_> = raw
                    .into_iter()
                    .filter(|&(i, j, w)| {
                        i != j
                            && !map.contains_key(&(i.min(j) as usize, i.max(j) as usize))
                            && map
                                .insert((i.min(j) as usize, i.max(j) as usize), w)
                                .is_none()
                    })
                    .collect();
                (Graph::from_edges(n, &edges).unwrap(), map)
            },
        )
    })
}

/// `K_π` from scratch: `(δ_ij + [i ~ j] w_ij) · sim(a_i, a_j)` over all pairs.
fn dense_gram<A>(
    n: usize,
    edges: &EdgeMap,
    actions: &[A],
    sim: impl Fn(&A, &A) -> f64,
) -> Vec<Vec<f64>> {
    (0..n)
        .map(|i| {
            (0..n)
                .map(|j| {
                    let w = if i == j {
                        1.0
                    } else {
                        edges.get(&(i.min(j), i.max(j))).copied().unwrap_or(0.0)
                    };
                    w * sim(&actions[i], &actions[j])
                })
                .collect()
        })
        .collect()
}

fn check_gram<S: ActionSimilarity>(
    graph: &Graph,
    edges: &EdgeMap,
    sim: S,
    actions: &[S::Action],
    reference: impl Fn(&S::Action, &S::Action) -> f64,
    w: &[f64],
) -> Result<(), TestCaseError> {
    let n = graph.num_nodes();
    let kernel = StateActionKernel::new(graph.clone(), sim);
    let gram = policy_gram(&kernel, actions).unwrap();
    let dense = dense_gram(n, edges, actions, reference);
    prop_assert_eq!(gram.nnz(), 2 * graph.num_edges() + n);
    for i in 0..n {
        prop_assert_eq!(gram.get(i, i), 1.0, "diagonal at {}", i);
        for j in 0..n {
            prop_assert_eq!(gram.get(i, j), gram.get(j, i));
            prop_assert!((gram.get(i, j) - dense[i][j]).abs() < 1e-12);
            let v = kernel.value(i, &actions[i], j, &actions[j]);
            prop_assert!((v - dense[i][j]).abs() < 1e-12);
        }
    }
    let kw = gram.apply(w).unwrap();
    for i in 0..n {
        let want: f64 = (0..n).map(|j| dense[i][j] * w[j]).sum();
        prop_assert!(
            (kw[i] - want).abs() <= 1e-9 * (1.0 + want.abs()),
            "row {}: {} vs {}",
            i,
            kw[i],
            want
        );
    }
    let lambda: Vec<f64> = (0..n).map(|i| (i as f64).sin()).collect();
    let want: f64 = (0..n)
        .map(|i| lambda[i] * (0..n).map(|j| dense[i][j] * w[j]).sum::<f64>())
        .sum();
    let got = gram.bilinear(&lambda, w).unwrap();
    prop_assert!((got - want).abs() <= 1e-9 * (1.0 + want.abs()));
    Ok(())
}

fn graph_with_vectors<T: std::fmt::Debug + Clone>(
    action: impl Strategy<Value = T> + Clone,
) -> impl Strategy<Value = ((Graph, EdgeMap), Vec<T>, Vec<f64>)> {
    weighted_graph().prop_flat_map(move |(g, map)| {
        let n = g.num_nodes();
        (
            Just((g, map)),
            prop::collection::vec(action.clone(), n),
            prop::collection::vec(-5.0f64..5.0, n),
        )
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn threshold_gram((( g, map), actions, w) in graph_with_vectors((0i32..30).prop_map(f64::from)), delta in 0.0f64..10.0) {
        let sim = Threshold::new(delta).unwrap();
        check_gram(&g, &map, sim, &actions, |a, b| if (a - b).abs() <= delta { 1.0 } else { 0.0 }, &w)?;
    }

    #[test]
    fn potts_gram(((g, map), actions, w) in graph_with_vectors(0u32..4)) {
        check_gram(&g, &map, Potts, &actions, |a, b| f64::from(u8::from(a == b)), &w)?;
    }

    #[test]
    fn gaussian_gram(((g, map), actions, w) in graph_with_vectors(-3.0f64..3.0), sigma in 0.2f64..3.0) {
        let sim = Gaussian::new(sigma).unwrap();
        check_gram(&g, &map, sim, &actions, |a, b| (-(a - b).powi(2) / (2.0 * sigma * sigma)).exp(), &w)?;
    }

    #[test]
    fn hamming_gram(((g, map), actions, w) in graph_with_vectors(0u64..(1 << 30))) {
        let sim = HammingSimilarity::new(30).unwrap();
        let reference = |a: &u64, b: &u64| {
            let differ = (0..30).filter(|t| (a >> t) & 1 != (b >> t) & 1).count();
            1.0 - differ as f64 / 30.0
        };
        check_gram(&g, &map, sim, &actions, reference, &w)?;
    }

    #[test]
    fn normalized_quadratic_gram(((g, map), actions, w) in graph_with_vectors(prop::collection::vec(-2.0f64..2.0, 3))) {
        let sim = Quadratic::normalized(3).unwrap();
        let phi = |a: &[f64]| {
            // The explicit degree-≤2 feature map of (1 + a·b)²: 1, √2 a_i, a_i², √2 a_i a_j (i < j).
            let mut f = vec![1.0];
            f.extend(a.iter().map(|x| 2f64.sqrt() * x));
            f.extend(a.iter().map(|x| x * x));
            for i in 0..a.len() {
                for j in i + 1..a.len() {
                    f.push(2f64.sqrt() * a[i] * a[j]);
                }
            }
            f
        };
        let reference = |a: &Vec<f64>, b: &Vec<f64>| {
            let (fa, fb) = (phi(a), phi(b));
            let dot = |x: &[f64], y: &[f64]| x.iter().zip(y).map(|(p, q)| p * q).sum::<f64>();
            dot(&fa, &fb) / (dot(&fa, &fa) * dot(&fb, &fb)).sqrt()
        };
        check_gram(&g, &map, sim, &actions, reference, &w)?;
    }

    #[test]
    fn raw_quadratic_diagonal_and_primal_form(a in prop::collection::vec(-2.0f64..2.0, 4), b in prop::collection::vec(-2.0f64..2.0, 4)) {
        let q = Quadratic::raw(4).unwrap();
        let norm2: f64 = a.iter().map(|x| x * x).sum();
        prop_assert!((q.similarity(&a, &a) - (1.0 + norm2).powi(2)).abs() < 1e-9);
        prop_assert_eq!(q.similarity(&a, &b), q.similarity(&b, &a));
        let expanded = 1.0
            + 2.0 * (0..4).map(|i| a[i] * b[i]).sum::<f64>()
            + (0..4).flat_map(|i| (0..4).map(move |j| (i, j))).map(|(i, j)| a[i] * b[i] * a[j] * b[j]).sum::<f64>();
        prop_assert!((q.similarity(&a, &b) - expanded).abs() < 1e-9);
    }

    #[test]
    fn knn_action_similarity_is_symmetrised_knn(
        angles in prop::collection::vec((0i32..16).prop_map(|t| f64::from(t) * std::f64::consts::PI / 8.0), 3..12),
        k in 1usize..3,
    ) {
        let p = Points::new(&angles, 1).unwrap();
        let m = angles.len();
        let sim = KnnActions::from_points(p, k, &Angular).unwrap();
        let knn = knn_brute_force(p, k, &Angular).unwrap();
        for a in 0..m as u32 {
            for b in 0..m as u32 {
                let listed = knn.neighbors(a as usize).contains(&b) || knn.neighbors(b as usize).contains(&a);
                let want = if a == b || listed { 1.0 } else { 0.0 };
                prop_assert_eq!(sim.similarity(&a, &b), want);
            }
        }
    }
}

#[test]
fn knn_actions_over_orientations() {
    // 8 orientations over 180° on the circle of period 2π: neighbours of 0 under k = 2 are 1 and 2
    // (π/8 and π/4 away); 7 is 7π/8 away, not wrapped.
    let orient: Vec<f64> = (0..8)
        .map(|t| f64::from(t) * std::f64::consts::PI / 8.0)
        .collect();
    let sim = KnnActions::from_points(Points::new(&orient, 1).unwrap(), 2, &Angular).unwrap();
    assert_eq!(sim.similarity(&0, &1), 1.0);
    assert_eq!(sim.similarity(&0, &2), 1.0);
    assert_eq!(sim.similarity(&0, &3), 0.0);
    assert_eq!(sim.similarity(&0, &7), 0.0);
    assert_eq!(sim.similarity(&4, &4), 1.0);
}

#[test]
fn validation() {
    let g = Graph::from_edges(3, &[(0, 1, 1.0), (1, 2, 0.5)]).unwrap();
    assert!(matches!(
        Threshold::new(-1.0),
        Err(GraphError::InvalidParameter { name: "delta", .. })
    ));
    assert!(matches!(
        Threshold::new(f64::NAN),
        Err(GraphError::InvalidParameter { .. })
    ));
    assert!(matches!(
        Gaussian::new(0.0),
        Err(GraphError::InvalidParameter { name: "sigma", .. })
    ));
    assert!(matches!(
        HammingSimilarity::new(0),
        Err(GraphError::InvalidParameter { name: "bits", .. })
    ));
    assert!(matches!(
        HammingSimilarity::new(65),
        Err(GraphError::InvalidParameter { .. })
    ));
    assert!(matches!(
        Quadratic::raw(0),
        Err(GraphError::InvalidParameter { name: "dim", .. })
    ));

    let threshold = StateActionKernel::new(g.clone(), Threshold::new(1.0).unwrap());
    assert!(matches!(
        policy_gram(&threshold, &[0.0, 1.0]),
        Err(GraphError::LengthMismatch {
            expected: 3,
            got: 2,
            ..
        })
    ));
    assert!(matches!(
        policy_gram(&threshold, &[0.0, f64::NAN, 1.0]),
        Err(GraphError::InvalidAction { index: 1, .. })
    ));
    let gram = policy_gram(&threshold, &[0.0, 0.5, 3.0]).unwrap();
    assert!(matches!(
        gram.apply(&[1.0; 4]),
        Err(GraphError::LengthMismatch {
            expected: 3,
            got: 4,
            ..
        })
    ));
    assert!(matches!(
        gram.bilinear(&[1.0; 2], &[1.0; 3]),
        Err(GraphError::LengthMismatch { .. })
    ));
    // K_π of this policy: states 0, 1 similar (w = 1), 1 and 2 not (|0.5 − 3| > 1).
    assert_eq!(
        gram.to_dense(),
        vec![1.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    );
    assert_eq!(gram.diagonal(), vec![1.0; 3]);

    let hamming = StateActionKernel::new(g.clone(), HammingSimilarity::new(4).unwrap());
    assert!(matches!(
        policy_gram(&hamming, &[0b1111, 0b1_0000, 0]),
        Err(GraphError::InvalidAction { index: 1, .. })
    ));
    let quad = StateActionKernel::new(g.clone(), Quadratic::normalized(2).unwrap());
    assert!(matches!(
        policy_gram(&quad, &[vec![0.0, 1.0], vec![1.0], vec![0.0, 0.0]]),
        Err(GraphError::InvalidAction { index: 1, .. })
    ));
    let knn = KnnActions::new(
        &knn_brute_force(
            Points::new(&[0.0, 1.0, 3.0], 1).unwrap(),
            1,
            &mrf_graph::Euclidean,
        )
        .unwrap(),
    )
    .unwrap();
    let knn_kernel = StateActionKernel::new(g, knn);
    assert!(matches!(
        policy_gram(&knn_kernel, &[0, 1, 3]),
        Err(GraphError::InvalidAction { index: 2, .. })
    ));
    // Outside the graph the state weight is 0, and a state is similar to itself with weight 1.
    assert_eq!(knn_kernel.state_weight(0, 0), 1.0);
    assert_eq!(knn_kernel.state_weight(0, 2), 0.0);
    assert_eq!(knn_kernel.state_weight(5, 5), 0.0);
    assert_eq!(knn_kernel.state_weight(1, 2), 0.5);
}

#[test]
fn large_gram_uses_threads_and_matches_sequential_rows() {
    // Above the parallel threshold: a path of 40 000 states with Potts actions in runs of 3.
    let n = 40_000u32;
    let edges: Vec<_> = (0..n - 1).map(|i| (i, i + 1, 0.5)).collect();
    let g = Graph::from_edges(n as usize, &edges).unwrap();
    let actions: Vec<u32> = (0..n).map(|i| (i / 3) % 5).collect();
    let gram = policy_gram(&StateActionKernel::new(g, Potts), &actions).unwrap();
    let w: Vec<f64> = (0..n).map(|i| f64::from(i % 11) - 5.0).collect();
    let kw = gram.apply(&w).unwrap();
    for i in 0..n as usize {
        let mut want = w[i];
        if i > 0 && actions[i - 1] == actions[i] {
            want += 0.5 * w[i - 1];
        }
        if i + 1 < n as usize && actions[i + 1] == actions[i] {
            want += 0.5 * w[i + 1];
        }
        assert_eq!(kw[i], want, "row {i}");
    }
}
