//! Exact k-NN: the k-d tree against brute force, brute force against a full sort, and the
//! graphs built from neighbour lists.

use std::collections::BTreeSet;

use mrf_graph::{
    Angular, Euclidean, GraphError, KnnGraphParams, KnnMode, Metric, Points, RadiusGraphParams,
    WeightFn, knn_brute_force, knn_euclidean, knn_kdtree,
};
use proptest::prelude::*;

/// The reference: every other point sorted by `(distance, index)`, the first `k` kept.
fn sorted_knn<M: Metric>(points: Points<'_>, k: usize, metric: &M) -> Vec<Vec<(u32, f64)>> {
    (0..points.len())
        .map(|i| {
            let mut all: Vec<(f64, u32)> = (0..points.len())
                .filter(|&j| j != i)
                .map(|j| (metric.distance(points.point(i), points.point(j)), j as u32))
                .collect();
            all.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap().then(a.1.cmp(&b.1)));
            all.into_iter().take(k).map(|(d, j)| (j, d)).collect()
        })
        .collect()
}

/// `n` points of dimension `dim`, `n > k`; on a coarse integer grid (many ties and coincident
/// points) or continuous.
fn point_set(dim: usize) -> impl Strategy<Value = (Vec<f64>, usize)> {
    (1usize..9, any::<bool>()).prop_flat_map(move |(k, grid)| {
        let coord = if grid {
            (0i32..4).prop_map(f64::from).boxed()
        } else {
            (-10.0f64..10.0).boxed()
        };
        ((k + 1)..120)
            .prop_flat_map(move |n| prop::collection::vec(coord.clone(), n * dim))
            .prop_map(move |data| (data, k))
    })
}

fn check_kd_equals_brute(data: &[f64], dim: usize, k: usize) -> Result<(), TestCaseError> {
    let p = Points::new(data, dim).unwrap();
    let kd = knn_kdtree(p, k).unwrap();
    let bf = knn_brute_force(p, k, &Euclidean).unwrap();
    let reference = sorted_knn(p, k, &Euclidean);
    for i in 0..p.len() {
        let want_idx: Vec<u32> = reference[i].iter().map(|r| r.0).collect();
        let want_d: Vec<f64> = reference[i].iter().map(|r| r.1).collect();
        prop_assert_eq!(bf.neighbors(i), &want_idx[..], "brute force, point {}", i);
        prop_assert_eq!(bf.distances(i), &want_d[..]);
        prop_assert_eq!(kd.neighbors(i), &want_idx[..], "k-d tree, point {}", i);
        prop_assert_eq!(kd.distances(i), &want_d[..]);
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    #[test]
    fn kdtree_equals_brute_force_2d((data, k) in point_set(2)) {
        check_kd_equals_brute(&data, 2, k)?;
    }

    #[test]
    fn kdtree_equals_brute_force_3d((data, k) in point_set(3)) {
        check_kd_equals_brute(&data, 3, k)?;
    }

    #[test]
    fn kdtree_equals_brute_force_6d((data, k) in point_set(6)) {
        check_kd_equals_brute(&data, 6, k)?;
    }

    #[test]
    fn brute_force_with_angular_metric_equals_sorted((data, k) in point_set(1)) {
        let p = Points::new(&data, 1).unwrap();
        let bf = knn_brute_force(p, k, &Angular).unwrap();
        let reference = sorted_knn(p, k, &Angular);
        for i in 0..p.len() {
            let want: Vec<u32> = reference[i].iter().map(|r| r.0).collect();
            prop_assert_eq!(bf.neighbors(i), &want[..]);
        }
    }

    #[test]
    fn symmetric_and_mutual_knn_graphs((data, k) in point_set(2), sigma in 0.1f64..5.0) {
        let p = Points::new(&data, 2).unwrap();
        let n = p.len();
        let knn = knn_brute_force(p, k, &Euclidean).unwrap();
        let weight = WeightFn::Gaussian { sigma };
        let sym = KnnGraphParams::new(k).weight(weight).check().unwrap().build_euclidean(p).unwrap();
        let mutual = KnnGraphParams::new(k)
            .mode(KnnMode::Mutual)
            .weight(weight)
            .check()
            .unwrap()
            .build_euclidean(p)
            .unwrap();
        let lists: Vec<BTreeSet<u32>> =
            (0..n).map(|i| knn.neighbors(i).iter().copied().collect()).collect();
        for i in 0..n {
            prop_assert!(sym.degree(i) >= k, "node {} has degree {} < k = {}", i, sym.degree(i), k);
            prop_assert!(mutual.degree(i) <= k);
            for j in 0..n {
                let in_i = lists[i].contains(&(j as u32));
                let in_j = lists[j].contains(&(i as u32));
                // Symmetric: weight(i, j) == weight(j, i), present iff either list has the pair.
                prop_assert_eq!(sym.weight(i, j), sym.weight(j, i));
                prop_assert_eq!(sym.weight(i, j).is_some(), i != j && (in_i || in_j));
                prop_assert_eq!(mutual.weight(i, j).is_some(), i != j && in_i && in_j);
                // Mutual ⊆ symmetric, with the same weights.
                if let Some(w) = mutual.weight(i, j) {
                    prop_assert_eq!(sym.weight(i, j), Some(w));
                }
                if let Some(w) = sym.weight(i, j) {
                    let d = Euclidean.distance(p.point(i), p.point(j));
                    let want = (-d * d / (2.0 * sigma * sigma)).exp();
                    prop_assert!((w - want).abs() <= 1e-12 * want.max(1e-300), "{} vs {}", w, want);
                }
            }
        }
    }

    #[test]
    fn radius_graph_equals_pair_enumeration(
        (data, _k) in point_set(3),
        radius in 0.0f64..6.0,
    ) {
        let p = Points::new(&data, 3).unwrap();
        let params = RadiusGraphParams::new(radius).weight(WeightFn::Distance).check().unwrap();
        let kd = params.build_euclidean(p).unwrap();
        let bf = params.build(p, &Euclidean).unwrap();
        let mut want = Vec::new();
        for i in 0..p.len() {
            for j in i + 1..p.len() {
                let d = Euclidean.distance(p.point(i), p.point(j));
                if d <= radius {
                    want.push((i as u32, j as u32, d));
                }
            }
        }
        prop_assert_eq!(kd.edges().collect::<Vec<_>>(), want.clone());
        prop_assert_eq!(bf.edges().collect::<Vec<_>>(), want);
    }
}

#[test]
fn radius_is_inclusive_on_integer_distances() {
    let xy = [[0.0, 0.0], [3.0, 4.0], [6.0, 8.0], [0.0, 5.0]];
    let p = Points::from_rows(&xy).unwrap();
    let g = RadiusGraphParams::new(5.0)
        .check()
        .unwrap()
        .build_euclidean(p)
        .unwrap();
    let edges: Vec<_> = g.edges().map(|(i, j, _)| (i, j)).collect();
    assert_eq!(edges, vec![(0, 1), (0, 3), (1, 2), (1, 3)]);
    let tight = RadiusGraphParams::new(5.0 - 1e-12)
        .check()
        .unwrap()
        .build_euclidean(p)
        .unwrap();
    assert_eq!(
        tight.edges().map(|(i, j, _)| (i, j)).collect::<Vec<_>>(),
        vec![(1, 3)]
    );
}

#[test]
fn input_validation() {
    let data = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
    assert!(matches!(
        Points::new(&data, 4),
        Err(GraphError::DimensionMismatch { len: 6, dim: 4 })
    ));
    assert!(matches!(
        Points::new(&data, 0),
        Err(GraphError::InvalidParameter { name: "dim", .. })
    ));
    let nan = [0.0, 1.0, f64::NAN, 3.0];
    match Points::new(&nan, 2) {
        Err(GraphError::NonFinite { what, .. }) => {
            assert_eq!(what, "coordinate 0 of point 1");
        }
        other => panic!("expected NonFinite, got {other:?}"),
    }
    let p = Points::new(&data, 2).unwrap();
    for k in [0, 3, 4] {
        assert!(matches!(
            knn_kdtree(p, k),
            Err(GraphError::InvalidParameter { name: "k", .. })
        ));
        assert!(matches!(
            knn_brute_force(p, k, &Euclidean),
            Err(GraphError::InvalidParameter { name: "k", .. })
        ));
    }
    assert!(matches!(
        KnnGraphParams::new(0).check(),
        Err(GraphError::InvalidParameter { name: "k", .. })
    ));
    for sigma in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            KnnGraphParams::new(2)
                .weight(WeightFn::Gaussian { sigma })
                .check(),
            Err(GraphError::InvalidParameter { name: "sigma", .. })
        ));
    }
    for radius in [-0.5, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            RadiusGraphParams::new(radius).check(),
            Err(GraphError::InvalidParameter { name: "radius", .. })
        ));
    }
    let nine = vec![0.0; 9 * 4];
    let p9 = Points::new(&nine, 9).unwrap();
    assert!(matches!(
        knn_kdtree(p9, 2),
        Err(GraphError::InvalidParameter { name: "dim", .. })
    ));
    // Above the k-d tree's range the Euclidean search falls back to brute force.
    assert_eq!(knn_euclidean(p9, 2).unwrap().neighbors(3), &[0, 1]);
    let huge = [0.0, 1e200, 1.0, 2.0];
    let ph = Points::new(&huge, 2).unwrap();
    assert!(matches!(
        knn_kdtree(ph, 1),
        Err(GraphError::InvalidParameter { name: "points", .. })
    ));
}

#[test]
fn nan_distance_from_a_closure_is_an_error() {
    let data = [0.0, 1.0, 2.0, 3.0];
    let p = Points::new(&data, 1).unwrap();
    let metric = |a: &[f64], b: &[f64]| {
        if a[0] + b[0] == 5.0 {
            f64::NAN
        } else {
            (a[0] - b[0]).abs()
        }
    };
    match knn_brute_force(p, 1, &metric) {
        Err(GraphError::NonFinite { what, value }) => {
            assert_eq!(what, "distance between points 2 and 3");
            assert!(value.is_nan());
        }
        other => panic!("expected NonFinite, got {other:?}"),
    }
    let g = RadiusGraphParams::new(1.0)
        .check()
        .unwrap()
        .build(p, &metric);
    assert!(matches!(g, Err(GraphError::NonFinite { .. })));
}

#[test]
fn distance_weights_must_be_finite() {
    let data = [0.0, 1.0, 2.0];
    let p = Points::new(&data, 1).unwrap();
    let inf_metric = |a: &[f64], b: &[f64]| {
        if a[0] == 0.0 || b[0] == 0.0 {
            f64::INFINITY
        } else {
            1.0
        }
    };
    let err = KnnGraphParams::new(2)
        .weight(WeightFn::Distance)
        .check()
        .unwrap()
        .build(p, &inf_metric)
        .unwrap_err();
    assert!(matches!(err, GraphError::NonFinite { .. }));
    // A Gaussian weight of an infinite distance is 0, which is fine.
    let g = KnnGraphParams::new(2)
        .weight(WeightFn::Gaussian { sigma: 1.0 })
        .check()
        .unwrap()
        .build(p, &inf_metric)
        .unwrap();
    assert_eq!(g.weight(0, 1), Some(0.0));
}
