//! Exact k-nearest-neighbour search: brute force for any metric, a k-d tree for Euclidean.
//!
//! Both searches order candidates by `(distance, index)`: among points at equal distance the
//! lower index is nearer. That makes the neighbour lists a function of the input alone, whatever
//! the thread count or the k-d tree's internal order.

use std::num::NonZeroUsize;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use crate::metric::{Euclidean, Metric, squared_euclidean};
use crate::{GraphError, Points};

/// Calls `$f::<D>(args…)` for the runtime dimension `$dim` in `1..=KD_TREE_MAX_DIM`.
macro_rules! with_kd_dim {
    ($dim:expr, $f:ident, $($arg:expr),*) => {
        match $dim {
            1 => $f::<1>($($arg),*),
            2 => $f::<2>($($arg),*),
            3 => $f::<3>($($arg),*),
            4 => $f::<4>($($arg),*),
            5 => $f::<5>($($arg),*),
            6 => $f::<6>($($arg),*),
            7 => $f::<7>($($arg),*),
            8 => $f::<8>($($arg),*),
            d => unreachable!("dimension {d} was checked against KD_TREE_MAX_DIM"),
        }
    };
}
pub(crate) use with_kd_dim;

/// The largest dimension for which [`knn_kdtree`] and the Euclidean builders use a k-d tree.
/// Beyond it a k-d tree prunes too little to beat brute force.
pub const KD_TREE_MAX_DIM: usize = 8;

/// Coordinates above this magnitude could overflow the squared distances the k-d tree compares.
const KD_TREE_MAX_COORDINATE: f64 = 1e150;

/// Relative slack on the k-d tree's squared distances. The tree sums `(a_k − b_k)²` in its own
/// order, so its value for a pair can differ from [`Euclidean`]'s by a few ulps; every bound taken
/// from the tree is widened by this much before the exact distances decide.
const KD_TREE_SLACK: f64 = 1e-9;

/// The `k` nearest neighbours of every point (the point itself excluded), nearest first.
#[derive(Debug, Clone, PartialEq)]
pub struct Knn {
    k: usize,
    indices: Vec<u32>,
    distances: Vec<f64>,
}

impl Knn {
    /// Wraps row-major neighbour lists of `k` entries per point.
    pub(crate) fn from_parts(k: usize, indices: Vec<u32>, distances: Vec<f64>) -> Knn {
        assert!(k > 0 && indices.len() == distances.len() && indices.len().is_multiple_of(k));
        Knn {
            k,
            indices,
            distances,
        }
    }

    /// The number of neighbours per point.
    pub fn k(&self) -> usize {
        self.k
    }

    /// The number of points.
    pub fn len(&self) -> usize {
        self.indices.len() / self.k
    }

    /// Whether there are no points.
    pub fn is_empty(&self) -> bool {
        self.indices.is_empty()
    }

    /// The neighbours of point `i`, ordered by `(distance, index)`.
    ///
    /// # Panics
    /// If `i ≥ len()`, like slice indexing.
    pub fn neighbors(&self, i: usize) -> &[u32] {
        &self.indices[i * self.k..(i + 1) * self.k]
    }

    /// The distances to `neighbors(i)`, aligned with it (non-decreasing).
    ///
    /// # Panics
    /// If `i ≥ len()`, like slice indexing.
    pub fn distances(&self, i: usize) -> &[f64] {
        &self.distances[i * self.k..(i + 1) * self.k]
    }
}

/// `k` must leave every point `k` others to choose from: `1 ≤ k < n`.
pub(crate) fn check_k(k: usize, n: usize) -> Result<(), GraphError> {
    if k == 0 {
        return Err(GraphError::InvalidParameter {
            name: "k",
            reason: "k must be at least 1".into(),
        });
    }
    if k >= n {
        return Err(GraphError::InvalidParameter {
            name: "k",
            reason: format!("k = {k} needs more than {k} points, got {n}"),
        });
    }
    Ok(())
}

/// A NaN distance, as `(i, j, value)`.
pub(crate) type BadDistance = (usize, usize, f64);

pub(crate) fn nan_distance_error((i, j, value): BadDistance) -> GraphError {
    GraphError::NonFinite {
        what: format!("distance between points {i} and {j}"),
        value,
    }
}

/// Exact k-NN by comparing every pair, for any [`Metric`]; rows are computed in parallel.
///
/// Cost `O(n² · dim)`. Neighbours are ordered by `(distance, index)`. Errors: `k = 0` or
/// `k ≥ n` ([`GraphError::InvalidParameter`]), a NaN distance ([`GraphError::NonFinite`], the
/// lowest point index that met one).
pub fn knn_brute_force<M>(points: Points<'_>, k: usize, metric: &M) -> Result<Knn, GraphError>
where
    M: Metric + Sync + ?Sized,
{
    let n = points.len();
    check_k(k, n)?;
    let mut indices = vec![0u32; n * k];
    let mut distances = vec![0f64; n * k];
    let bad = indices
        .par_chunks_mut(k)
        .zip(distances.par_chunks_mut(k))
        .enumerate()
        .map_init(
            || Vec::with_capacity(k + 1),
            |best: &mut Vec<(f64, u32)>, (i, (idx_out, dist_out))| {
                best.clear();
                let p = points.point(i);
                for j in 0..n {
                    if j == i {
                        continue;
                    }
                    let d = metric.distance(p, points.point(j));
                    if d.is_nan() {
                        return Some((i, j, d));
                    }
                    // Candidates come in increasing index, so one at the same distance as the
                    // current k-th is farther by the tie rule.
                    if best.len() == k && d >= best[k - 1].0 {
                        continue;
                    }
                    let at = best.partition_point(|&(bd, _)| bd <= d);
                    best.insert(at, (d, j as u32));
                    best.truncate(k);
                }
                for (s, &(d, j)) in best.iter().enumerate() {
                    idx_out[s] = j;
                    dist_out[s] = d;
                }
                None
            },
        )
        .flatten()
        .min_by_key(|&(i, _, _)| i);
    if let Some(bad) = bad {
        return Err(nan_distance_error(bad));
    }
    Ok(Knn::from_parts(k, indices, distances))
}

/// Exact Euclidean k-NN with a k-d tree (`kiddo`), for `1 ≤ dim ≤` [`KD_TREE_MAX_DIM`].
///
/// The result equals `knn_brute_force(points, k, &Euclidean)` exactly, ties included: the tree only
/// proposes candidates (the `k + 2` nearest, or, when the `(k + 1)`-th could tie with the `k`-th,
/// every point within the `k`-th distance), and the final order is decided by [`Euclidean`]'s own
/// distances and the `(distance, index)` rule. Queries run in parallel.
///
/// Errors: as [`knn_brute_force`], plus a dimension above [`KD_TREE_MAX_DIM`] or a coordinate
/// above `1e150` in magnitude ([`GraphError::InvalidParameter`]).
pub fn knn_kdtree(points: Points<'_>, k: usize) -> Result<Knn, GraphError> {
    check_k(k, points.len())?;
    check_kd_input(points)?;
    with_kd_dim!(points.dim(), knn_kd_fixed, points, k)
}

/// Exact Euclidean k-NN: the k-d tree up to [`KD_TREE_MAX_DIM`] dimensions, brute force above.
/// Errors as [`knn_kdtree`] (below the limit) or [`knn_brute_force`] (above).
pub fn knn_euclidean(points: Points<'_>, k: usize) -> Result<Knn, GraphError> {
    if points.dim() <= KD_TREE_MAX_DIM {
        knn_kdtree(points, k)
    } else {
        knn_brute_force(points, k, &Euclidean)
    }
}

pub(crate) fn check_kd_input(points: Points<'_>) -> Result<(), GraphError> {
    if points.dim() > KD_TREE_MAX_DIM {
        return Err(GraphError::InvalidParameter {
            name: "dim",
            reason: format!(
                "the k-d tree supports dimensions 1..={KD_TREE_MAX_DIM}, got {}",
                points.dim()
            ),
        });
    }
    if let Some(x) = points
        .as_flat()
        .iter()
        .find(|x| x.abs() > KD_TREE_MAX_COORDINATE)
    {
        return Err(GraphError::InvalidParameter {
            name: "points",
            reason: format!(
                "coordinate {x} exceeds {KD_TREE_MAX_COORDINATE:e} in magnitude; squared distances would overflow"
            ),
        });
    }
    Ok(())
}

/// The squared-distance bound that surely contains every point the exact distances could place at
/// `≤ d2` (a squared distance as the tree computed it).
#[inline]
pub(crate) fn widen(d2: f64) -> f64 {
    d2 * (1.0 + KD_TREE_SLACK) + f64::MIN_POSITIVE
}

pub(crate) fn build_tree<const D: usize>(
    rows: &[[f64; D]],
) -> Result<ImmutableKdTree<f64, D>, GraphError> {
    ImmutableKdTree::new_from_slice(rows).map_err(|e| GraphError::KdTree(e.to_string()))
}

pub(crate) fn as_rows<const D: usize>(points: Points<'_>) -> &[[f64; D]] {
    let (rows, rest) = points.as_flat().as_chunks::<D>();
    assert!(rest.is_empty(), "points were checked to have dimension {D}");
    rows
}

fn knn_kd_fixed<const D: usize>(points: Points<'_>, k: usize) -> Result<Knn, GraphError> {
    let rows = as_rows::<D>(points);
    let n = rows.len();
    let tree = build_tree(rows)?;
    // Self, k neighbours, and one more to see whether the k-th distance is tied beyond the list.
    let m = NonZeroUsize::new((k + 2).min(n)).expect("n > k ≥ 1");
    let mut indices = vec![0u32; n * k];
    let mut distances = vec![0f64; n * k];
    indices
        .par_chunks_mut(k)
        .zip(distances.par_chunks_mut(k))
        .enumerate()
        .for_each_init(
            || Vec::with_capacity(k + 2),
            |cand: &mut Vec<(f64, u32)>, (i, (idx_out, dist_out))| {
                let q = &rows[i];
                let near = tree
                    .query(q)
                    .nearest_n::<SquaredEuclidean<f64>>(m)
                    .execute();
                // `near` is sorted by the tree's distances; the point itself may be missing when
                // more than m points coincide with it, so skip it wherever it is.
                let kth = near
                    .iter()
                    .filter(|r| r.item as usize != i)
                    .nth(k - 1)
                    .expect("m − 1 ≥ k others")
                    .distance;
                let bound = widen(kth);
                cand.clear();
                let complete = m.get() == n || near.last().is_some_and(|r| r.distance > bound);
                let mut push = |j: u32| {
                    if j as usize != i {
                        cand.push((squared_euclidean(q, &rows[j as usize]).sqrt(), j));
                    }
                };
                if complete {
                    near.iter().for_each(|r| push(r.item));
                } else {
                    tree.query(q)
                        .within::<SquaredEuclidean<f64>>(bound)
                        .unsorted()
                        .execute()
                        .iter()
                        .for_each(|r| push(r.item));
                }
                cand.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                for (s, &(d, j)) in cand[..k].iter().enumerate() {
                    idx_out[s] = j;
                    dist_out[s] = d;
                }
            },
        );
    Ok(Knn::from_parts(k, indices, distances))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn brute_force_breaks_ties_by_index() {
        // Points on a line at 0, 1, 2, 3: from 1, both 0 and 2 are at distance 1.
        let data = [0.0, 1.0, 2.0, 3.0];
        let p = Points::new(&data, 1).unwrap();
        let knn = knn_brute_force(p, 1, &Euclidean).unwrap();
        assert_eq!(knn.neighbors(1), &[0]);
        assert_eq!(knn.neighbors(2), &[1]);
        let knn = knn_brute_force(p, 2, &Euclidean).unwrap();
        assert_eq!(knn.neighbors(0), &[1, 2]);
        assert_eq!(knn.neighbors(1), &[0, 2]);
        assert_eq!(knn.distances(3), &[1.0, 2.0]);
        let kd = knn_kdtree(p, 2).unwrap();
        assert_eq!(kd, knn);
    }

    #[test]
    fn many_coincident_points() {
        // 40 copies of one point and a far point: the far point's neighbours are the lowest ids.
        let mut data = vec![0.5; 80];
        data.extend([9.0, 9.0]);
        let p = Points::new(&data, 2).unwrap();
        let kd = knn_kdtree(p, 3).unwrap();
        assert_eq!(kd.neighbors(40), &[0, 1, 2]);
        assert_eq!(kd.neighbors(0), &[1, 2, 3]);
        assert_eq!(kd.neighbors(7), &[0, 1, 2]);
        assert_eq!(kd, knn_brute_force(p, 3, &Euclidean).unwrap());
    }

    #[test]
    fn invalid_k_and_nan_distances() {
        let data = [0.0, 1.0, 2.0];
        let p = Points::new(&data, 1).unwrap();
        assert!(matches!(
            knn_kdtree(p, 0),
            Err(GraphError::InvalidParameter { name: "k", .. })
        ));
        assert!(matches!(
            knn_brute_force(p, 3, &Euclidean),
            Err(GraphError::InvalidParameter { name: "k", .. })
        ));
        let nan_from_1 = |a: &[f64], b: &[f64]| {
            if a[0] == 1.0 || b[0] == 1.0 {
                f64::NAN
            } else {
                (a[0] - b[0]).abs()
            }
        };
        assert!(matches!(
            knn_brute_force(p, 1, &nan_from_1),
            Err(GraphError::NonFinite { .. })
        ));
    }
}
