//! Graph builders: symmetric and mutual k-NN graphs, radius graphs, and their edge weights.

use kiddo::SquaredEuclidean;
use rayon::prelude::*;

use crate::geodesic::knn_geodesic;
use crate::knn::{
    BadDistance, as_rows, build_tree, check_kd_input, knn_brute_force, knn_euclidean,
    nan_distance_error, widen, with_kd_dim,
};
use crate::metric::{Euclidean, Metric, squared_euclidean};
use crate::{Graph, GraphError, KD_TREE_MAX_DIM, Knn, Points};

/// The edges `(j, d)` from node `i` to nodes `j > i`, sorted by `j`.
type Row = Vec<(u32, f64)>;

/// How an edge's weight is computed from the distance `d` between its ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WeightFn {
    /// `w = 1` for every edge: the graph records adjacency only.
    Unit,
    /// The Gaussian (heat) kernel `w = exp(−d² / 2σ²)`, in `(0, 1]`; `sigma` must be finite and
    /// positive.
    Gaussian {
        /// The bandwidth σ.
        sigma: f64,
    },
    /// `w = d`, the raw distance, for graphs whose weights are lengths (geodesics).
    Distance,
}

impl WeightFn {
    /// Checks the parameters: `Gaussian` needs `0 < σ < ∞`.
    pub fn check(&self) -> Result<(), GraphError> {
        if let WeightFn::Gaussian { sigma } = *self
            && !(sigma.is_finite() && sigma > 0.0)
        {
            return Err(GraphError::InvalidParameter {
                name: "sigma",
                reason: format!("the Gaussian bandwidth must be finite and positive, got {sigma}"),
            });
        }
        Ok(())
    }

    /// The weight of an edge of length `d`.
    #[inline]
    pub fn weight(&self, d: f64) -> f64 {
        match *self {
            WeightFn::Unit => 1.0,
            WeightFn::Gaussian { sigma } => (-(d * d) / (2.0 * sigma * sigma)).exp(),
            WeightFn::Distance => d,
        }
    }
}

/// Which pairs a k-NN graph joins.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum KnnMode {
    /// `i ~ j` if `j ∈ kNN(i)` or `i ∈ kNN(j)`: every node has degree at least k.
    #[default]
    Symmetric,
    /// `i ~ j` if `j ∈ kNN(i)` and `i ∈ kNN(j)`: a subgraph of the symmetric one, degree at most k.
    Mutual,
}

impl Knn {
    /// The k-NN graph of these neighbour lists, each edge weighted by `weight` of its distance.
    ///
    /// Distances are taken as symmetric; where both ends list each other, the distance recorded
    /// by the lower-indexed end is used. Errors: invalid `weight` parameters, or a weight that is
    /// not finite (an infinite distance with [`WeightFn::Distance`]).
    pub fn to_graph(&self, mode: KnnMode, weight: WeightFn) -> Result<Graph, GraphError> {
        weight.check()?;
        let n = self.len();
        // Bucket every listed pair by its lower end (a counting sort), then sort each bucket by
        // the higher end: edges come out in lexicographic order without a global sort.
        let mut offsets = vec![0usize; n + 1];
        for i in 0..n {
            for &j in self.neighbors(i) {
                offsets[(j as usize).min(i) + 1] += 1;
            }
        }
        for v in 0..n {
            offsets[v + 1] += offsets[v];
        }
        // (higher end, listed by the lower end?, distance)
        let mut entries = vec![(0u32, false, 0f64); offsets[n]];
        let mut cursor = offsets[..n].to_vec();
        for i in 0..n {
            for (&j, &d) in self.neighbors(i).iter().zip(self.distances(i)) {
                let (lo, hi) = ((j as usize).min(i), (j as usize).max(i));
                entries[cursor[lo]] = (hi as u32, lo == i, d);
                cursor[lo] += 1;
            }
        }
        let mut edges = Vec::with_capacity(offsets[n]);
        for lo in 0..n {
            let bucket = &mut entries[offsets[lo]..offsets[lo + 1]];
            // The lower end's own record first within a pair.
            bucket.sort_unstable_by_key(|&(hi, by_lo, _)| (hi, !by_lo));
            let mut s = 0;
            while s < bucket.len() {
                let (hi, _, d) = bucket[s];
                let both = s + 1 < bucket.len() && bucket[s + 1].0 == hi;
                if both || mode == KnnMode::Symmetric {
                    let w = weight.weight(d);
                    if !w.is_finite() {
                        return Err(GraphError::NonFinite {
                            what: format!("weight of edge ({lo}, {hi})"),
                            value: w,
                        });
                    }
                    edges.push((lo as u32, hi, w));
                }
                s += if both { 2 } else { 1 };
            }
        }
        Ok(Graph::from_sorted_unique(n, &edges))
    }
}

/// Parameters of a k-NN graph; [`KnnGraphParams::check`] turns them into buildable ones.
///
/// ```
/// # use mrf_graph::{KnnGraphParams, KnnMode, Points, WeightFn};
/// let xy = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [5.0, 5.0]];
/// let g = KnnGraphParams::new(1)
///     .mode(KnnMode::Symmetric)
///     .weight(WeightFn::Gaussian { sigma: 1.0 })
///     .check()?
///     .build_euclidean(Points::from_rows(&xy)?)?;
/// assert_eq!(g.num_edges(), 3); // 1–0, 2–0, and 3's nearest, 1
/// # Ok::<(), mrf_graph::GraphError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KnnGraphParams {
    k: usize,
    mode: KnnMode,
    weight: WeightFn,
}

impl KnnGraphParams {
    /// `k` neighbours per node; symmetric, unit weights unless changed.
    pub fn new(k: usize) -> KnnGraphParams {
        KnnGraphParams {
            k,
            mode: KnnMode::Symmetric,
            weight: WeightFn::Unit,
        }
    }

    /// Symmetric or mutual k-NN.
    pub fn mode(mut self, mode: KnnMode) -> KnnGraphParams {
        self.mode = mode;
        self
    }

    /// The edge-weight rule.
    pub fn weight(mut self, weight: WeightFn) -> KnnGraphParams {
        self.weight = weight;
        self
    }

    /// Checks `k ≥ 1` and the weight parameters (`k < n` is checked when the points are known).
    pub fn check(self) -> Result<ValidKnnGraphParams, GraphError> {
        if self.k == 0 {
            return Err(GraphError::InvalidParameter {
                name: "k",
                reason: "k must be at least 1".into(),
            });
        }
        self.weight.check()?;
        Ok(ValidKnnGraphParams(self))
    }
}

/// Checked [`KnnGraphParams`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidKnnGraphParams(KnnGraphParams);

impl ValidKnnGraphParams {
    /// The number of neighbours per node.
    pub fn k(&self) -> usize {
        self.0.k
    }

    /// Symmetric or mutual.
    pub fn mode(&self) -> KnnMode {
        self.0.mode
    }

    /// The edge-weight rule.
    pub fn weight(&self) -> WeightFn {
        self.0.weight
    }

    /// The Euclidean k-NN graph (k-d tree up to [`KD_TREE_MAX_DIM`] dimensions, brute force above).
    pub fn build_euclidean(&self, points: Points<'_>) -> Result<Graph, GraphError> {
        knn_euclidean(points, self.0.k)?.to_graph(self.0.mode, self.0.weight)
    }

    /// The k-NN graph under any metric (brute force).
    pub fn build<M>(&self, points: Points<'_>, metric: &M) -> Result<Graph, GraphError>
    where
        M: Metric + Sync + ?Sized,
    {
        knn_brute_force(points, self.0.k, metric)?.to_graph(self.0.mode, self.0.weight)
    }

    /// The geodesic k-NN graph: neighbours by shortest-path length over `base`, whose weights are
    /// edge lengths (see [`knn_geodesic`]); the new edges are weighted by the path lengths.
    pub fn build_geodesic(&self, base: &Graph) -> Result<Graph, GraphError> {
        knn_geodesic(base, self.0.k)?.to_graph(self.0.mode, self.0.weight)
    }
}

/// Parameters of a radius graph: `i ~ j` iff `d(i, j) ≤ radius` (inclusive).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadiusGraphParams {
    radius: f64,
    weight: WeightFn,
}

impl RadiusGraphParams {
    /// Joins pairs at distance `≤ radius`; unit weights unless changed.
    pub fn new(radius: f64) -> RadiusGraphParams {
        RadiusGraphParams {
            radius,
            weight: WeightFn::Unit,
        }
    }

    /// The edge-weight rule.
    pub fn weight(mut self, weight: WeightFn) -> RadiusGraphParams {
        self.weight = weight;
        self
    }

    /// Checks that the radius is finite and non-negative, and the weight parameters.
    pub fn check(self) -> Result<ValidRadiusGraphParams, GraphError> {
        if !(self.radius.is_finite() && self.radius >= 0.0) {
            return Err(GraphError::InvalidParameter {
                name: "radius",
                reason: format!("must be finite and non-negative, got {}", self.radius),
            });
        }
        self.weight.check()?;
        Ok(ValidRadiusGraphParams(self))
    }
}

/// Checked [`RadiusGraphParams`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidRadiusGraphParams(RadiusGraphParams);

impl ValidRadiusGraphParams {
    /// The radius.
    pub fn radius(&self) -> f64 {
        self.0.radius
    }

    /// The edge-weight rule.
    pub fn weight(&self) -> WeightFn {
        self.0.weight
    }

    /// The Euclidean radius graph: a k-d tree range search up to [`KD_TREE_MAX_DIM`] dimensions
    /// (candidates from the tree, membership decided by [`Euclidean`]'s own distance, so the
    /// result equals [`ValidRadiusGraphParams::build`] with `Euclidean`), brute force above.
    pub fn build_euclidean(&self, points: Points<'_>) -> Result<Graph, GraphError> {
        if points.dim() > KD_TREE_MAX_DIM {
            return self.build(points, &Euclidean);
        }
        check_kd_input(points)?;
        let rows = with_kd_dim!(points.dim(), radius_rows_kd, points, self.0.radius)?;
        self.assemble(rows)
    }

    /// The radius graph under any metric, by testing every pair (`O(n²)`, rows in parallel).
    /// A NaN distance is an error.
    pub fn build<M>(&self, points: Points<'_>, metric: &M) -> Result<Graph, GraphError>
    where
        M: Metric + Sync + ?Sized,
    {
        let n = points.len();
        let r = self.0.radius;
        let rows: Vec<Result<Row, BadDistance>> = (0..n)
            .into_par_iter()
            .map(|i| {
                let p = points.point(i);
                let mut row = Vec::new();
                for j in i + 1..n {
                    let d = metric.distance(p, points.point(j));
                    if d.is_nan() {
                        return Err((i, j, d));
                    }
                    if d <= r {
                        row.push((j as u32, d));
                    }
                }
                Ok(row)
            })
            .collect();
        let rows = rows
            .into_iter()
            .collect::<Result<Vec<_>, _>>()
            .map_err(nan_distance_error)?;
        self.assemble(rows)
    }

    /// Rows of `(j, d)` with `j > i`, sorted by `j`, into a graph.
    fn assemble(&self, rows: Vec<Row>) -> Result<Graph, GraphError> {
        let n = rows.len();
        let m = rows.iter().map(Vec::len).sum();
        let mut edges = Vec::with_capacity(m);
        for (i, row) in rows.into_iter().enumerate() {
            for (j, d) in row {
                let w = self.0.weight.weight(d);
                if !w.is_finite() {
                    return Err(GraphError::NonFinite {
                        what: format!("weight of edge ({i}, {j})"),
                        value: w,
                    });
                }
                edges.push((i as u32, j, w));
            }
        }
        Ok(Graph::from_sorted_unique(n, &edges))
    }
}

fn radius_rows_kd<const D: usize>(points: Points<'_>, radius: f64) -> Result<Vec<Row>, GraphError> {
    let rows = as_rows::<D>(points);
    if rows.is_empty() {
        return Ok(Vec::new());
    }
    let tree = build_tree(rows)?;
    let bound = widen(radius * radius);
    Ok((0..rows.len())
        .into_par_iter()
        .map(|i| {
            let q = &rows[i];
            let mut row: Row = tree
                .query(q)
                .within::<SquaredEuclidean<f64>>(bound)
                .unsorted()
                .execute()
                .iter()
                .filter(|r| r.item as usize > i)
                .map(|r| (r.item, squared_euclidean(q, &rows[r.item as usize]).sqrt()))
                .filter(|&(_, d)| d <= radius)
                .collect();
            row.sort_unstable_by_key(|&(j, _)| j);
            row
        })
        .collect())
}
