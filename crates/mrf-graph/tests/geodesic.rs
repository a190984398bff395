//! Geodesic distances against Floyd–Warshall.

use mrf_graph::{Graph, GraphError, KnnGraphParams, all_pairs_geodesic, dijkstra, knn_geodesic};
use proptest::prelude::*;

fn floyd_warshall(g: &Graph) -> Vec<Vec<f64>> {
    let n = g.num_nodes();
    let mut d = vec![vec![f64::INFINITY; n]; n];
    for (i, row) in d.iter_mut().enumerate() {
        row[i] = 0.0;
    }
    for (i, j, w) in g.edges() {
        let (i, j) = (i as usize, j as usize);
        d[i][j] = d[i][j].min(w);
        d[j][i] = d[j][i].min(w);
    }
    for k in 0..n {
        for i in 0..n {
            for j in 0..n {
                let via = d[i][k] + d[k][j];
                if via < d[i][j] {
                    d[i][j] = via;
                }
            }
        }
    }
    d
}

/// Random simple graphs with non-negative lengths: small integers (exact sums, many equal paths,
/// zero lengths) or continuous.
fn length_graph() -> impl Strategy<Value = Graph> {
    (1usize..22, any::<bool>()).prop_flat_map(|(n, integer)| {
        let w = if integer {
            (0u8..4).prop_map(f64::from).boxed()
        } else {
            (0.0f64..10.0).boxed()
        };
        prop::collection::vec((0..n as u32, 0..n as u32, w), 0..70).prop_map(move |raw| {
            let mut seen = std::collections::HashSet::new();
            let edges: Vec<_> = raw
                .into_iter()
                .filter(|&(i, j, _)| i != j && seen.insert((i.min(j), i.max(j))))
                .collect();
            Graph::from_edges(n, &edges).unwrap()
        })
    })
}

fn close(a: f64, b: f64) -> bool {
    a == b || (a - b).abs() <= 1e-9 * a.abs().max(b.abs())
}

proptest! {
    #[test]
    fn dijkstra_and_all_pairs_equal_floyd_warshall(g in length_graph()) {
        let fw = floyd_warshall(&g);
        let ap = all_pairs_geodesic(&g).unwrap();
        for s in 0..g.num_nodes() {
            let d = dijkstra(&g, s).unwrap();
            for t in 0..g.num_nodes() {
                prop_assert!(close(d[t], fw[s][t]), "{} → {}: {} vs {}", s, t, d[t], fw[s][t]);
                prop_assert_eq!(ap.get(s, t), d[t]);
            }
        }
    }

    #[test]
    fn geodesic_knn_equals_sorted_floyd_warshall(g in length_graph(), k in 1usize..5) {
        // Integer lengths only, so that equal-length paths tie exactly in both computations.
        prop_assume!(g.edges().all(|(_, _, w)| w.fract() == 0.0));
        let n = g.num_nodes();
        let fw = floyd_warshall(&g);
        match knn_geodesic(&g, k) {
            Ok(knn) => {
                for i in 0..n {
                    let mut all: Vec<(f64, u32)> = (0..n)
                        .filter(|&j| j != i && fw[i][j].is_finite())
                        .map(|j| (fw[i][j], j as u32))
                        .collect();
                    all.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap().then(a.1.cmp(&b.1)));
                    let want: Vec<u32> = all.iter().take(k).map(|x| x.1).collect();
                    prop_assert_eq!(knn.neighbors(i), &want[..]);
                }
            }
            Err(GraphError::NotEnoughNeighbors { node, found, k: kk }) => {
                prop_assert_eq!(kk, k);
                let reach = |i: usize| (0..n).filter(|&j| j != i && fw[i][j].is_finite()).count();
                prop_assert_eq!(found, reach(node));
                prop_assert!(found < k);
                prop_assert!((0..node).all(|i| reach(i) >= k), "not the lowest short node");
            }
            Err(GraphError::InvalidParameter { name: "k", .. }) => prop_assert!(k >= n),
            Err(e) => return Err(TestCaseError::fail(format!("unexpected {e}"))),
        }
    }
}

#[test]
fn geodesic_knn_graph_on_a_ring() {
    // A ring of 8 nodes with unit lengths: the 2 geodesic neighbours are the ring neighbours,
    // and with k = 4 each node also reaches its second neighbours at length 2, ties by index.
    let edges: Vec<_> = (0..8u32).map(|i| (i, (i + 1) % 8, 1.0)).collect();
    let ring = Graph::from_edges(8, &edges).unwrap();
    let g2 = KnnGraphParams::new(2)
        .check()
        .unwrap()
        .build_geodesic(&ring)
        .unwrap();
    let pairs = |g: &Graph| g.edges().map(|(i, j, _)| (i, j)).collect::<Vec<_>>();
    assert_eq!(pairs(&g2), pairs(&ring));
    let knn = knn_geodesic(&ring, 4).unwrap();
    assert_eq!(knn.neighbors(0), &[1, 7, 2, 6]);
    assert_eq!(knn.distances(0), &[1.0, 1.0, 2.0, 2.0]);
    assert_eq!(knn.neighbors(5), &[4, 6, 3, 7]);
}

#[test]
fn negative_lengths_are_rejected() {
    let g = Graph::from_edges(3, &[(0, 1, 1.0), (1, 2, -0.5)]).unwrap();
    let want = GraphError::NegativeLength {
        i: 1,
        j: 2,
        weight: -0.5,
    };
    assert_eq!(dijkstra(&g, 0).unwrap_err(), want);
    assert_eq!(all_pairs_geodesic(&g).unwrap_err(), want);
    assert_eq!(knn_geodesic(&g, 1).unwrap_err(), want);
}
