//! `Graph`: validation of every bad-input class, and the CSR round trip.

use std::collections::BTreeMap;

use mrf_graph::{Graph, GraphError};
use proptest::prelude::*;

#[test]
fn out_of_range_node_names_the_edge() {
    let err = Graph::from_edges(3, &[(0, 1, 1.0), (2, 3, 1.0)]).unwrap_err();
    assert_eq!(
        err,
        GraphError::NodeOutOfRange {
            edge: 1,
            node: 3,
            nodes: 3
        }
    );
    // The first end is checked too.
    let err = Graph::from_edges(3, &[(7, 0, 1.0)]).unwrap_err();
    assert_eq!(
        err,
        GraphError::NodeOutOfRange {
            edge: 0,
            node: 7,
            nodes: 3
        }
    );
    // An empty graph has no valid ids at all.
    assert!(matches!(
        Graph::from_edges(0, &[(0, 0, 1.0)]),
        Err(GraphError::NodeOutOfRange { edge: 0, .. })
    ));
}

#[test]
fn self_loop_names_the_edge() {
    let err = Graph::from_edges(3, &[(0, 1, 1.0), (1, 2, 1.0), (2, 2, 0.5)]).unwrap_err();
    assert_eq!(err, GraphError::SelfLoop { edge: 2, node: 2 });
}

#[test]
fn non_finite_weights_name_the_edge() {
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let err = Graph::from_edges(3, &[(0, 1, 1.0), (1, 2, bad)]).unwrap_err();
        match err {
            GraphError::NonFinite { what, value } => {
                assert!(what.contains("edge 1"), "{what}");
                assert_eq!(value.is_nan(), bad.is_nan());
                if !bad.is_nan() {
                    assert_eq!(value, bad);
                }
            }
            other => panic!("expected NonFinite, got {other:?}"),
        }
    }
}

#[test]
fn duplicates_in_either_orientation() {
    let err = Graph::from_edges(4, &[(0, 1, 1.0), (1, 2, 1.0), (2, 1, 3.0)]).unwrap_err();
    assert_eq!(
        err,
        GraphError::DuplicateEdge {
            edge: 2,
            first: 1,
            i: 1,
            j: 2
        }
    );
    let err = Graph::from_edges(4, &[(3, 0, 1.0), (1, 2, 1.0), (3, 0, 1.0)]).unwrap_err();
    assert_eq!(
        err,
        GraphError::DuplicateEdge {
            edge: 2,
            first: 0,
            i: 0,
            j: 3
        }
    );
}

#[test]
fn messages_say_what_and_where() {
    let err = Graph::from_edges(3, &[(0, 1, 1.0), (1, 0, 2.0)]).unwrap_err();
    assert_eq!(
        err.to_string(),
        "edge 1 duplicates edge 0 between nodes 0 and 1"
    );
}

#[test]
fn too_many_nodes_for_u32_ids() {
    let nodes = u32::MAX as usize + 1;
    assert_eq!(
        Graph::from_edges(nodes, &[]).unwrap_err(),
        GraphError::TooManyNodes { nodes }
    );
    assert_eq!(
        Graph::empty(nodes).unwrap_err(),
        GraphError::TooManyNodes { nodes }
    );
}

#[test]
fn empty_graph_and_isolated_nodes() {
    let g = Graph::from_edges(3, &[]).unwrap();
    assert_eq!((g.num_nodes(), g.num_edges()), (3, 0));
    assert!(g.neighbors(2).is_empty());
    assert_eq!(g.edges().count(), 0);
    assert_eq!(g, Graph::empty(3).unwrap());
    let g = Graph::from_edges(0, &[]).unwrap();
    assert_eq!(g.num_nodes(), 0);
}

/// Random simple graphs: `n` nodes and a set of distinct unordered pairs with arbitrary
/// orientation and finite weights.
fn simple_graph() -> impl Strategy<Value = (usize, Vec<(u32, u32, f64)>)> {
    (1usize..25).prop_flat_map(|n| {
        let edge = (0..n as u32, 0..n as u32, -10.0f64..10.0);
        prop::collection::vec(edge, 0..80).prop_map(move |raw| {
            let mut seen = std::collections::HashSet::new();
            let edges: Vec<_> = raw
                .into_iter()
                .filter(|&(i, j, _)| i != j && seen.insert((i.min(j), i.max(j))))
                .collect();
            (n, edges)
        })
    })
}

proptest! {
    #[test]
    fn csr_round_trip((n, edges) in simple_graph()) {
        let g = Graph::from_edges(n, &edges).unwrap();
        prop_assert_eq!(g.num_nodes(), n);
        prop_assert_eq!(g.num_edges(), edges.len());
        // edges() gives back the input, normalised to i < j and sorted.
        let expected: BTreeMap<(u32, u32), f64> = edges
            .iter()
            .map(|&(i, j, w)| ((i.min(j), i.max(j)), w))
            .collect();
        let got: Vec<_> = g.edges().collect();
        let want: Vec<_> = expected.iter().map(|(&(i, j), &w)| (i, j, w)).collect();
        prop_assert_eq!(got, want);
        // Every row lists exactly the adjacent nodes, sorted, with aligned weights.
        for v in 0..n as u32 {
            let mut adj: Vec<(u32, f64)> = expected
                .iter()
                .filter_map(|(&(i, j), &w)| {
                    if i == v { Some((j, w)) } else if j == v { Some((i, w)) } else { None }
                })
                .collect();
            adj.sort_by_key(|&(u, _)| u);
            let row: Vec<(u32, f64)> = g
                .neighbors(v as usize)
                .iter()
                .copied()
                .zip(g.weights(v as usize).iter().copied())
                .collect();
            prop_assert_eq!(g.degree(v as usize), adj.len());
            prop_assert_eq!(row, adj);
        }
        for i in 0..n {
            for j in 0..n {
                let want = expected.get(&(i.min(j) as u32, i.max(j) as u32)).copied();
                prop_assert_eq!(g.weight(i, j), want);
            }
        }
    }

    #[test]
    fn any_repeated_pair_is_rejected((n, edges) in simple_graph(), pick in any::<prop::sample::Index>(), flip in any::<bool>()) {
        prop_assume!(!edges.is_empty());
        let at = pick.index(edges.len());
        let (i, j, w) = edges[at];
        let mut bad = edges.clone();
        bad.push(if flip { (j, i, w) } else { (i, j, w + 1.0) });
        let err = Graph::from_edges(n, &bad).unwrap_err();
        prop_assert_eq!(
            err,
            GraphError::DuplicateEdge {
                edge: edges.len(),
                first: at,
                i: i.min(j) as usize,
                j: i.max(j) as usize
            }
        );
    }
}
