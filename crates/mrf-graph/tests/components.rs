//! Components against petgraph's `UnionFind`.

use std::collections::HashMap;

use mrf_graph::{Graph, components, connected_components};
use petgraph::unionfind::UnionFind;
use proptest::prelude::*;

/// Labels renumbered by first appearance, so that equal partitions compare equal.
fn canonical(labels: &[usize]) -> Vec<u32> {
    let mut ids = HashMap::new();
    labels
        .iter()
        .map(|l| {
            let next = ids.len() as u32;
            *ids.entry(*l).or_insert(next)
        })
        .collect()
}

fn oracle(n: usize, edges: impl IntoIterator<Item = (u32, u32)>) -> Vec<u32> {
    let mut uf = UnionFind::<u32>::new(n);
    for (i, j) in edges {
        uf.union(i, j);
    }
    let labels: Vec<usize> = uf.into_labeling().into_iter().map(|l| l as usize).collect();
    canonical(&labels)
}

fn raw_edges() -> impl Strategy<Value = (usize, Vec<(u32, u32)>)> {
    (1usize..60).prop_flat_map(|n| {
        prop::collection::vec((0..n as u32, 0..n as u32), 0..90).prop_map(move |e| (n, e))
    })
}

proptest! {
    #[test]
    fn raw_edge_lists_with_repeats_match_union_find((n, edges) in raw_edges()) {
        let c = connected_components(n, edges.iter().copied());
        let want = oracle(n, edges.iter().copied());
        prop_assert_eq!(&c.labels, &want);
        prop_assert_eq!(c.count, want.iter().max().map_or(0, |m| *m as usize + 1));
        // Members and sizes describe the same partition.
        let members = c.members();
        prop_assert_eq!(members.iter().map(Vec::len).collect::<Vec<_>>(), c.sizes());
        for (comp, nodes) in members.iter().enumerate() {
            prop_assert!(nodes.windows(2).all(|w| w[0] < w[1]));
            for &v in nodes {
                prop_assert_eq!(c.labels[v as usize] as usize, comp);
            }
        }
    }

    #[test]
    fn thresholded_graph_components_match_union_find(
        (n, edges) in raw_edges(),
        weights in prop::collection::vec(-3.0f64..3.0, 90),
        threshold in -1.0f64..3.5,
    ) {
        let mut seen = std::collections::HashSet::new();
        let edges: Vec<(u32, u32, f64)> = edges
            .into_iter()
            .zip(weights)
            .filter(|&((i, j), _)| i != j && seen.insert((i.min(j), i.max(j))))
            .map(|((i, j), w)| (i, j, w))
            .collect();
        let g = Graph::from_edges(n, &edges).unwrap();
        let c = components(&g, threshold);
        let kept = edges.iter().filter(|e| e.2.abs() >= threshold).map(|e| (e.0, e.1));
        prop_assert_eq!(c.labels, oracle(n, kept));
    }
}

#[test]
fn a_million_edges() {
    // A 1000 × 1000 grid minus every 7th horizontal edge: still one component; cutting all vertical
    // edges in a band splits it in two.
    let side = 1000u32;
    let id = |r: u32, c: u32| r * side + c;
    let mut edges = Vec::new();
    for r in 0..side {
        for c in 0..side {
            if c + 1 < side && !(r * side + c).is_multiple_of(7) {
                edges.push((id(r, c), id(r, c + 1)));
            }
            if r + 1 < side && r != 499 {
                edges.push((id(r, c), id(r + 1, c)));
            }
        }
    }
    let c = connected_components((side * side) as usize, edges.iter().copied());
    assert_eq!(c.count, 2);
    assert_eq!(c.sizes(), vec![500_000, 500_000]);
    assert_eq!(c.labels, oracle((side * side) as usize, edges));
}
