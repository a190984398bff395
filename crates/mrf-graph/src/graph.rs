//! The undirected weighted graph in compressed sparse row (CSR) form.

use crate::GraphError;

/// An undirected, weighted graph without self loops or parallel edges, stored in CSR form.
///
/// Node ids are `u32` in `0..num_nodes()`. Each undirected edge `{i, j}` is stored twice, once in
/// the row of each end, so that `neighbors(i)` lists every node adjacent to `i`. Rows are sorted by
/// neighbour id, which makes [`Graph::weight`] a binary search and [`Graph::edges`] come out in
/// lexicographic order.
#[derive(Debug, Clone, PartialEq)]
pub struct Graph {
    /// `offsets[i]..offsets[i + 1]` is the row of node `i` in `targets` / `weights`.
    offsets: Vec<usize>,
    targets: Vec<u32>,
    weights: Vec<f64>,
}

impl Graph {
    /// A graph with `num_nodes` nodes and no edges.
    pub fn empty(num_nodes: usize) -> Result<Graph, GraphError> {
        check_node_count(num_nodes)?;
        Ok(Graph {
            offsets: vec![0; num_nodes + 1],
            targets: Vec::new(),
            weights: Vec::new(),
        })
    }

    /// Builds the graph from an undirected edge list `(i, j, w)`, in any order and orientation.
    ///
    /// The input is validated edge by edge in order: an endpoint `≥ num_nodes`
    /// ([`GraphError::NodeOutOfRange`]), a self loop `i = j` ([`GraphError::SelfLoop`]) or a NaN or
    /// infinite weight ([`GraphError::NonFinite`]) is reported at the first edge that has it. Then
    /// the same unordered pair given twice (as `(i, j)` and `(i, j)` or `(j, i)`) is a
    /// [`GraphError::DuplicateEdge`], reported at the earliest repetition. Weights may have any
    /// sign; builders that need lengths check for negative ones themselves.
    pub fn from_edges(num_nodes: usize, edges: &[(u32, u32, f64)]) -> Result<Graph, GraphError> {
        check_node_count(num_nodes)?;
        for (e, &(i, j, w)) in edges.iter().enumerate() {
            for node in [i, j] {
                if node as usize >= num_nodes {
                    return Err(GraphError::NodeOutOfRange {
                        edge: e,
                        node: node as usize,
                        nodes: num_nodes,
                    });
                }
            }
            if i == j {
                return Err(GraphError::SelfLoop {
                    edge: e,
                    node: i as usize,
                });
            }
            if !w.is_finite() {
                return Err(GraphError::NonFinite {
                    what: format!("weight of edge {e} ({i}, {j})"),
                    value: w,
                });
            }
        }
        // Each edge goes into the rows of both ends with its input position; sorting each row
        // by (neighbour, position) puts repetitions of a pair next to one another, led by the
        // first occurrence. Rows are short, so this beats one global sort of the edge list.
        let mut offsets = vec![0usize; num_nodes + 1];
        for &(i, j, _) in edges {
            offsets[i as usize + 1] += 1;
            offsets[j as usize + 1] += 1;
        }
        for v in 0..num_nodes {
            offsets[v + 1] += offsets[v];
        }
        let mut cursor = offsets[..num_nodes].to_vec();
        let mut entries = vec![(0u32, 0usize); 2 * edges.len()];
        for (e, &(i, j, _)) in edges.iter().enumerate() {
            entries[cursor[i as usize]] = (j, e);
            cursor[i as usize] += 1;
            entries[cursor[j as usize]] = (i, e);
            cursor[j as usize] += 1;
        }
        // Within a group the second entry is its earliest repetition; report the earliest of all.
        let mut duplicate: Option<(usize, usize, usize, usize)> = None;
        for v in 0..num_nodes {
            let row = &mut entries[offsets[v]..offsets[v + 1]];
            row.sort_unstable();
            for p in 1..row.len() {
                let ((u, first), (u2, edge)) = (row[p - 1], row[p]);
                let group_leader = p == 1 || row[p - 2].0 != u;
                if u == u2 && group_leader && duplicate.is_none_or(|(d, ..)| edge < d) {
                    duplicate = Some((edge, first, v.min(u as usize), v.max(u as usize)));
                }
            }
        }
        if let Some((edge, first, i, j)) = duplicate {
            return Err(GraphError::DuplicateEdge { edge, first, i, j });
        }
        let targets = entries.iter().map(|&(u, _)| u).collect();
        let weights = entries.iter().map(|&(_, e)| edges[e].2).collect();
        Ok(Graph {
            offsets,
            targets,
            weights,
        })
    }

    /// Builds the CSR arrays from edges `(i, j, w)` with `i < j`, sorted lexicographically and
    /// without repetitions, all endpoints in range and all weights finite (checked by the caller).
    ///
    /// Because edges come in lexicographic order, every row receives its neighbours in increasing
    /// order: row `i` first gets the `j < i` (from edges `(j, i)`, ordered by `j`, all of which
    /// precede the edges `(i, ·)`), then the `j > i` (from edges `(i, j)`, ordered by `j`).
    pub(crate) fn from_sorted_unique(num_nodes: usize, edges: &[(u32, u32, f64)]) -> Graph {
        let num_edges = edges.len();
        let mut offsets = vec![0usize; num_nodes + 1];
        for &(i, j, _) in edges {
            offsets[i as usize + 1] += 1;
            offsets[j as usize + 1] += 1;
        }
        for v in 0..num_nodes {
            offsets[v + 1] += offsets[v];
        }
        let mut cursor = offsets[..num_nodes].to_vec();
        let mut targets = vec![0u32; 2 * num_edges];
        let mut weights = vec![0f64; 2 * num_edges];
        for &(i, j, w) in edges {
            let (iu, ju) = (i as usize, j as usize);
            targets[cursor[iu]] = j;
            weights[cursor[iu]] = w;
            cursor[iu] += 1;
            targets[cursor[ju]] = i;
            weights[cursor[ju]] = w;
            cursor[ju] += 1;
        }
        Graph {
            offsets,
            targets,
            weights,
        }
    }

    /// Number of nodes.
    pub fn num_nodes(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Number of undirected edges.
    pub fn num_edges(&self) -> usize {
        self.targets.len() / 2
    }

    /// The neighbours of node `i`, in increasing order.
    ///
    /// # Panics
    /// If `i ≥ num_nodes()`, like slice indexing.
    pub fn neighbors(&self, i: usize) -> &[u32] {
        &self.targets[self.offsets[i]..self.offsets[i + 1]]
    }

    /// The weights of the edges to `neighbors(i)`, aligned with it.
    ///
    /// # Panics
    /// If `i ≥ num_nodes()`, like slice indexing.
    pub fn weights(&self, i: usize) -> &[f64] {
        &self.weights[self.offsets[i]..self.offsets[i + 1]]
    }

    /// Number of neighbours of node `i`.
    ///
    /// # Panics
    /// If `i ≥ num_nodes()`, like slice indexing.
    pub fn degree(&self, i: usize) -> usize {
        self.offsets[i + 1] - self.offsets[i]
    }

    /// The weight of edge `{i, j}`, or `None` if there is no such edge (or a node is out of range).
    pub fn weight(&self, i: usize, j: usize) -> Option<f64> {
        if i >= self.num_nodes() || j >= self.num_nodes() {
            return None;
        }
        let row = self.neighbors(i);
        row.binary_search(&(j as u32))
            .ok()
            .map(|p| self.weights(i)[p])
    }

    /// Every undirected edge once, as `(i, j, w)` with `i < j`, in lexicographic order.
    pub fn edges(&self) -> impl Iterator<Item = (u32, u32, f64)> + '_ {
        (0..self.num_nodes()).flat_map(move |i| {
            let start = self.neighbors(i).partition_point(|&j| (j as usize) < i);
            self.neighbors(i)[start..]
                .iter()
                .zip(&self.weights(i)[start..])
                .map(move |(&j, &w)| (i as u32, j, w))
        })
    }

    /// The raw CSR arrays `(offsets, neighbours, weights)`: the row of node `i` is
    /// `offsets[i]..offsets[i + 1]`, and every undirected edge appears in both of its rows.
    pub fn csr(&self) -> (&[usize], &[u32], &[f64]) {
        (&self.offsets, &self.targets, &self.weights)
    }
}

/// Node ids are `u32`, so at most `u32::MAX` nodes (ids `0..u32::MAX`) fit.
pub(crate) fn check_node_count(num_nodes: usize) -> Result<(), GraphError> {
    if num_nodes > u32::MAX as usize {
        return Err(GraphError::TooManyNodes { nodes: num_nodes });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_sorted_and_symmetric() {
        let g =
            Graph::from_edges(4, &[(3, 1, 0.5), (0, 2, 1.0), (2, 1, 2.0), (0, 3, -1.0)]).unwrap();
        assert_eq!(g.neighbors(0), &[2, 3]);
        assert_eq!(g.weights(0), &[1.0, -1.0]);
        assert_eq!(g.neighbors(1), &[2, 3]);
        assert_eq!(g.neighbors(2), &[0, 1]);
        assert_eq!(g.weights(2), &[1.0, 2.0]);
        assert_eq!(g.neighbors(3), &[0, 1]);
        assert_eq!(g.weight(1, 3), Some(0.5));
        assert_eq!(g.weight(3, 1), Some(0.5));
        assert_eq!(g.weight(0, 1), None);
        assert_eq!(g.weight(0, 9), None);
        assert_eq!(g.num_edges(), 4);
    }

    #[test]
    fn duplicate_reports_earliest_repetition_and_its_first_occurrence() {
        let err = Graph::from_edges(
            5,
            &[
                (0, 1, 1.0),
                (2, 3, 1.0),
                (3, 2, 1.0),
                (1, 0, 1.0),
                (0, 1, 1.0),
            ],
        )
        .unwrap_err();
        assert_eq!(
            err,
            GraphError::DuplicateEdge {
                edge: 2,
                first: 1,
                i: 2,
                j: 3
            }
        );
        let err = Graph::from_edges(3, &[(0, 1, 1.0), (1, 0, 1.0), (0, 1, 1.0)]).unwrap_err();
        assert_eq!(
            err,
            GraphError::DuplicateEdge {
                edge: 1,
                first: 0,
                i: 0,
                j: 1
            }
        );
    }
}
