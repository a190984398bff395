//! Geodesic (shortest-path) distances over a graph whose edge weights are lengths.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use rayon::prelude::*;

use crate::knn::check_k;
use crate::{Graph, GraphError, Knn};

/// The largest graph [`all_pairs_geodesic`] accepts: its result holds `n²` distances
/// (`10 000² × 8` bytes = 800 MB).
pub const ALL_PAIRS_MAX_NODES: usize = 10_000;

/// A heap entry ordered so that `BinaryHeap` (a max-heap) pops the smallest `(dist, node)`.
#[derive(Debug, Clone, Copy)]
struct Entry {
    dist: f64,
    node: u32,
}

impl PartialEq for Entry {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for Entry {}

impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .dist
            .total_cmp(&self.dist)
            .then(other.node.cmp(&self.node))
    }
}

/// Buffers for repeated Dijkstra runs on one graph; only the touched entries are reset.
struct Dijkstra {
    dist: Vec<f64>,
    touched: Vec<u32>,
    heap: BinaryHeap<Entry>,
}

impl Dijkstra {
    fn new(n: usize) -> Dijkstra {
        Dijkstra {
            dist: vec![f64::INFINITY; n],
            touched: Vec::new(),
            heap: BinaryHeap::new(),
        }
    }

    fn reset(&mut self) {
        for &v in &self.touched {
            self.dist[v as usize] = f64::INFINITY;
        }
        self.touched.clear();
        self.heap.clear();
    }

    /// Runs from `source`, calling `settle(node, dist)` for each node in the order it becomes
    /// final (non-decreasing distance) until `settle` returns `false` or every reachable node is
    /// settled. `dist[v] = min over paths of the sum of lengths, accumulated along the path`.
    fn run(&mut self, graph: &Graph, source: usize, mut settle: impl FnMut(u32, f64) -> bool) {
        self.reset();
        self.dist[source] = 0.0;
        self.touched.push(source as u32);
        self.heap.push(Entry {
            dist: 0.0,
            node: source as u32,
        });
        while let Some(Entry { dist, node }) = self.heap.pop() {
            let v = node as usize;
            // Entries superseded by a shorter path are left in the heap and skipped here.
            if dist > self.dist[v] {
                continue;
            }
            if !settle(node, dist) {
                return;
            }
            for (&u, &w) in graph.neighbors(v).iter().zip(graph.weights(v)) {
                let nd = dist + w;
                let du = &mut self.dist[u as usize];
                if nd < *du {
                    if du.is_infinite() {
                        self.touched.push(u);
                    }
                    *du = nd;
                    self.heap.push(Entry { dist: nd, node: u });
                }
            }
        }
    }
}

/// Edge weights are lengths here: a negative one is an error.
fn check_lengths(graph: &Graph) -> Result<(), GraphError> {
    match graph.edges().find(|&(_, _, w)| w < 0.0) {
        Some((i, j, weight)) => Err(GraphError::NegativeLength {
            i: i as usize,
            j: j as usize,
            weight,
        }),
        None => Ok(()),
    }
}

fn check_source(graph: &Graph, source: usize) -> Result<(), GraphError> {
    if source >= graph.num_nodes() {
        return Err(GraphError::NodeNotInGraph {
            node: source,
            nodes: graph.num_nodes(),
        });
    }
    Ok(())
}

/// Shortest-path lengths from `source` to every node (Dijkstra with a binary heap,
/// `O((n + m) log n)`), with edge weights as lengths; `f64::INFINITY` for unreachable nodes.
///
/// Errors: `source` not in the graph, or a negative edge weight ([`GraphError::NegativeLength`]).
pub fn dijkstra(graph: &Graph, source: usize) -> Result<Vec<f64>, GraphError> {
    check_source(graph, source)?;
    check_lengths(graph)?;
    let mut search = Dijkstra::new(graph.num_nodes());
    search.run(graph, source, |_, _| true);
    Ok(search.dist)
}

/// A dense, row-major `n × n` matrix of distances.
#[derive(Debug, Clone, PartialEq)]
pub struct DistanceMatrix {
    n: usize,
    data: Vec<f64>,
}

impl DistanceMatrix {
    /// The number of rows (and columns).
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether the matrix is `0 × 0`.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The distance from `i` to `j`.
    ///
    /// # Panics
    /// If `i` or `j` is `≥ len()`.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        assert!(j < self.n, "column {j} out of range for {} nodes", self.n);
        self.data[i * self.n + j]
    }

    /// The distances from `i` to every node.
    ///
    /// # Panics
    /// If `i ≥ len()`.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.n..(i + 1) * self.n]
    }

    /// The row-major buffer.
    pub fn as_slice(&self) -> &[f64] {
        &self.data
    }
}

/// Shortest-path lengths between every pair of nodes: one Dijkstra run per source, in parallel.
///
/// For small graphs: at most [`ALL_PAIRS_MAX_NODES`] nodes ([`GraphError::TooLarge`] otherwise).
/// Negative weights are an error, as in [`dijkstra`].
pub fn all_pairs_geodesic(graph: &Graph) -> Result<DistanceMatrix, GraphError> {
    let n = graph.num_nodes();
    if n > ALL_PAIRS_MAX_NODES {
        return Err(GraphError::TooLarge {
            what: "nodes for all-pairs geodesic distances",
            size: n,
            limit: ALL_PAIRS_MAX_NODES,
        });
    }
    check_lengths(graph)?;
    let mut data = vec![f64::INFINITY; n * n];
    if n > 0 {
        data.par_chunks_mut(n).enumerate().for_each_init(
            || Dijkstra::new(n),
            |search, (s, row)| {
                search.run(graph, s, |v, d| {
                    row[v as usize] = d;
                    true
                });
            },
        );
    }
    Ok(DistanceMatrix { n, data })
}

/// The `k` geodesically nearest nodes of every node (itself excluded), by shortest-path length
/// over `graph` with its weights as lengths, ordered by `(length, index)` like the metric k-NN.
///
/// Each node's search stops once the nodes at the `k`-th length are all settled, so the cost is
/// local. Errors: `k = 0` or `k ≥ n`, a negative weight, or a node that reaches fewer than `k`
/// others ([`GraphError::NotEnoughNeighbors`], the lowest such node).
pub fn knn_geodesic(graph: &Graph, k: usize) -> Result<Knn, GraphError> {
    let n = graph.num_nodes();
    check_k(k, n)?;
    check_lengths(graph)?;
    let mut indices = vec![0u32; n * k];
    let mut distances = vec![0f64; n * k];
    let short = indices
        .par_chunks_mut(k)
        .zip(distances.par_chunks_mut(k))
        .enumerate()
        .map_init(
            || (Dijkstra::new(n), Vec::<(f64, u32)>::new()),
            |(search, found), (s, (idx_out, dist_out))| {
                found.clear();
                search.run(graph, s, |v, d| {
                    // Nodes settle in non-decreasing length, so once one lies beyond the k-th
                    // every node tied with the k-th has been seen.
                    if found.len() >= k && d > found[k - 1].0 {
                        return false;
                    }
                    if v as usize != s {
                        found.push((d, v));
                    }
                    true
                });
                if found.len() < k {
                    return Some((s, found.len()));
                }
                found.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                for (t, &(d, v)) in found[..k].iter().enumerate() {
                    idx_out[t] = v;
                    dist_out[t] = d;
                }
                None
            },
        )
        .flatten()
        .min_by_key(|&(s, _)| s);
    if let Some((node, found)) = short {
        return Err(GraphError::NotEnoughNeighbors { node, found, k });
    }
    Ok(Knn::from_parts(k, indices, distances))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn path_with_shortcut() {
        // 0 –1– 1 –1– 2 –1– 3, and a 2.5 shortcut 0–3; 4 is isolated.
        let g =
            Graph::from_edges(5, &[(0, 1, 1.0), (1, 2, 1.0), (2, 3, 1.0), (0, 3, 2.5)]).unwrap();
        let d = dijkstra(&g, 0).unwrap();
        assert_eq!(d, vec![0.0, 1.0, 2.0, 2.5, f64::INFINITY]);
        assert!(matches!(
            dijkstra(&g, 5),
            Err(GraphError::NodeNotInGraph { node: 5, nodes: 5 })
        ));
        assert!(matches!(
            knn_geodesic(&g, 2),
            Err(GraphError::NotEnoughNeighbors {
                node: 4,
                found: 0,
                k: 2
            })
        ));
    }

    #[test]
    fn zero_lengths_keep_the_index_tie_rule() {
        // From 0: node 3 is reached at length 0 through 2 (zero-length edges), node 1 at 0 too.
        let g = Graph::from_edges(4, &[(0, 2, 0.0), (2, 3, 0.0), (0, 1, 0.0)]).unwrap();
        let knn = knn_geodesic(&g, 2).unwrap();
        assert_eq!(knn.neighbors(0), &[1, 2]);
        assert_eq!(knn.neighbors(3), &[0, 1]);
        let neg = Graph::from_edges(2, &[(0, 1, -1.0)]).unwrap();
        assert!(matches!(
            dijkstra(&neg, 0),
            Err(GraphError::NegativeLength { .. })
        ));
    }
}
