//! Connected components, used to split inference and partition functions into independent parts.

use crate::{Graph, GraphError};

/// A partition of the nodes into connected components.
///
/// Components are numbered in order of their first node: node 0 is in component 0, the lowest
/// node outside component 0 is in component 1, and so on. Two graphs with the same components
/// therefore get identical labels.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Components {
    /// The component of each node, in `0..count`.
    pub labels: Vec<u32>,
    /// The number of components.
    pub count: usize,
}

impl Components {
    /// The number of components.
    pub fn count(&self) -> usize {
        self.count
    }

    /// The component of each node.
    pub fn labels(&self) -> &[u32] {
        &self.labels
    }

    /// The number of nodes.
    pub fn num_nodes(&self) -> usize {
        self.labels.len()
    }

    /// The number of nodes in each component.
    pub fn sizes(&self) -> Vec<usize> {
        let mut sizes = vec![0usize; self.count];
        for &c in &self.labels {
            sizes[c as usize] += 1;
        }
        sizes
    }

    /// The nodes of each component, in increasing order.
    pub fn members(&self) -> Vec<Vec<u32>> {
        let mut members: Vec<Vec<u32>> = self.sizes().into_iter().map(Vec::with_capacity).collect();
        for (v, &c) in self.labels.iter().enumerate() {
            members[c as usize].push(v as u32);
        }
        members
    }

    /// The members in CSR form `(offsets, nodes)`: component `c` is
    /// `nodes[offsets[c]..offsets[c + 1]]`, in increasing order. One allocation per array.
    pub fn members_csr(&self) -> (Vec<usize>, Vec<u32>) {
        let mut offsets = vec![0usize; self.count + 1];
        for &c in &self.labels {
            offsets[c as usize + 1] += 1;
        }
        for c in 0..self.count {
            offsets[c + 1] += offsets[c];
        }
        let mut cursor = offsets[..self.count].to_vec();
        let mut nodes = vec![0u32; self.labels.len()];
        for (v, &c) in self.labels.iter().enumerate() {
            nodes[cursor[c as usize]] = v as u32;
            cursor[c as usize] += 1;
        }
        (offsets, nodes)
    }
}

/// Disjoint sets with union by size and path halving (near-constant amortised time per operation).
struct DisjointSets {
    parent: Vec<u32>,
    size: Vec<u32>,
}

impl DisjointSets {
    fn new(n: usize) -> DisjointSets {
        DisjointSets {
            parent: (0..n as u32).collect(),
            size: vec![1; n],
        }
    }

    fn find(&mut self, mut v: u32) -> u32 {
        while self.parent[v as usize] != v {
            let grandparent = self.parent[self.parent[v as usize] as usize];
            self.parent[v as usize] = grandparent;
            v = grandparent;
        }
        v
    }

    fn union(&mut self, a: u32, b: u32) {
        let (mut ra, mut rb) = (self.find(a), self.find(b));
        if ra == rb {
            return;
        }
        if self.size[ra as usize] < self.size[rb as usize] {
            std::mem::swap(&mut ra, &mut rb);
        }
        self.parent[rb as usize] = ra;
        self.size[ra as usize] += self.size[rb as usize];
    }

    /// Labels by first node: scanning nodes in order, each new root gets the next id.
    fn into_components(mut self) -> Components {
        let n = self.parent.len();
        let mut root_label = vec![u32::MAX; n];
        let mut labels = Vec::with_capacity(n);
        let mut count = 0u32;
        for v in 0..n as u32 {
            let r = self.find(v) as usize;
            if root_label[r] == u32::MAX {
                root_label[r] = count;
                count += 1;
            }
            labels.push(root_label[r]);
        }
        Components {
            labels,
            count: count as usize,
        }
    }
}

/// The connected components of `graph` keeping only edges with `|w| ≥ min_weight`.
///
/// The test is on the magnitude: an edge couples its ends whatever the sign of its weight (MRF
/// coefficients may be negative). `min_weight ≤ 0` keeps every edge; a NaN `min_weight` keeps none,
/// as every comparison with NaN is false.
pub fn components(graph: &Graph, min_weight: f64) -> Components {
    let mut sets = DisjointSets::new(graph.num_nodes());
    for (i, j, w) in graph.edges() {
        if w.abs() >= min_weight {
            sets.union(i, j);
        }
    }
    sets.into_components()
}

/// The connected components of `num_nodes` nodes joined by `edges`, which may repeat pairs and
/// contain self loops (both are harmless here).
///
/// # Panics
/// If an endpoint is `≥ num_nodes`; use [`try_connected_components`] for untrusted edge lists.
pub fn connected_components(
    num_nodes: usize,
    edges: impl IntoIterator<Item = (u32, u32)>,
) -> Components {
    match try_connected_components(num_nodes, edges) {
        Ok(c) => c,
        Err(e) => panic!("connected_components: {e}"),
    }
}

/// As [`connected_components`], with an out-of-range endpoint reported as
/// [`GraphError::NodeOutOfRange`] (naming the edge's position in the input) and too many nodes
/// for `u32` ids as [`GraphError::TooManyNodes`].
pub fn try_connected_components(
    num_nodes: usize,
    edges: impl IntoIterator<Item = (u32, u32)>,
) -> Result<Components, GraphError> {
    crate::graph::check_node_count(num_nodes)?;
    let mut sets = DisjointSets::new(num_nodes);
    for (e, (i, j)) in edges.into_iter().enumerate() {
        for node in [i, j] {
            if node as usize >= num_nodes {
                return Err(GraphError::NodeOutOfRange {
                    edge: e,
                    node: node as usize,
                    nodes: num_nodes,
                });
            }
        }
        sets.union(i, j);
    }
    Ok(sets.into_components())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_follow_first_nodes() {
        let c = connected_components(6, [(4, 5), (1, 3), (3, 1), (2, 2), (5, 4)]);
        assert_eq!(c.labels, vec![0, 1, 2, 1, 3, 3]);
        assert_eq!(c.count, 4);
        assert_eq!(c.sizes(), vec![1, 2, 1, 2]);
        assert_eq!(c.members(), vec![vec![0], vec![1, 3], vec![2], vec![4, 5]]);
        let (off, nodes) = c.members_csr();
        assert_eq!(off, vec![0, 1, 3, 4, 6]);
        assert_eq!(nodes, vec![0, 1, 3, 2, 4, 5]);
        assert!(matches!(
            try_connected_components(3, [(0, 1), (1, 3)]),
            Err(GraphError::NodeOutOfRange {
                edge: 1,
                node: 3,
                nodes: 3
            })
        ));
    }

    #[test]
    fn threshold_is_on_magnitude() {
        let g = Graph::from_edges(4, &[(0, 1, -2.0), (1, 2, 0.5), (2, 3, 1.0)]).unwrap();
        assert_eq!(components(&g, 1.0).labels, vec![0, 0, 1, 1]);
        assert_eq!(components(&g, 0.0).count, 1);
        assert_eq!(components(&g, 3.0).count, 4);
        assert_eq!(components(&g, f64::NAN).count, 4);
    }
}
