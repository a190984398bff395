//! Point-cloud processing for the grasp environment (docs/design.md §5): voxel downsampling, surface
//! normals by local PCA, the scatter-eigenvalue descriptors that feed the reward features R1
//! (paper §5.2), and the k-NN graph over the points that the MRF policies are defined on.

use std::num::NonZeroUsize;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use mrf_graph::{Graph, KnnGraphParams, Points};
use nalgebra::{Matrix3, Point3, SymmetricEigen, Vector3};
use rayon::prelude::*;

use super::mesh::PointCloud;
use crate::error::EnvError;

/// Parameters of the cloud processing; [`CloudParams::check`] validates them.
///
/// Defaults: 5 mm voxels, normals from the 10 nearest neighbours (the point included),
/// descriptors over a 15 mm ball, a 6-nearest-neighbour graph.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CloudParams {
    voxel: f64,
    normal_k: usize,
    descriptor_radius: f64,
    graph_k: usize,
}

impl Default for CloudParams {
    fn default() -> Self {
        CloudParams {
            voxel: 0.005,
            normal_k: 10,
            descriptor_radius: 0.015,
            graph_k: 6,
        }
    }
}

impl CloudParams {
    /// The defaults (see the type's documentation).
    pub fn new() -> CloudParams {
        CloudParams::default()
    }

    /// Edge of the downsampling voxels, metres.
    pub fn voxel(mut self, edge: f64) -> CloudParams {
        self.voxel = edge;
        self
    }

    /// Number of nearest points (the point itself included) a normal is fitted to.
    pub fn normal_k(mut self, k: usize) -> CloudParams {
        self.normal_k = k;
        self
    }

    /// Radius of the ball the scatter descriptors are computed over, metres.
    pub fn descriptor_radius(mut self, r: f64) -> CloudParams {
        self.descriptor_radius = r;
        self
    }

    /// Neighbours per point in the k-NN graph.
    pub fn graph_k(mut self, k: usize) -> CloudParams {
        self.graph_k = k;
        self
    }

    /// Checks: a finite positive voxel edge and descriptor radius, `normal_k ≥ 3` (a plane
    /// needs three points), `graph_k ≥ 1`.
    pub fn check(self) -> Result<ValidCloudParams, EnvError> {
        if !(self.voxel.is_finite() && self.voxel > 0.0) {
            return Err(EnvError::param(
                "voxel",
                self.voxel,
                "must be finite and positive",
            ));
        }
        if self.normal_k < 3 {
            return Err(EnvError::param(
                "normal_k",
                self.normal_k,
                "a plane fit needs at least 3 points",
            ));
        }
        if !(self.descriptor_radius.is_finite() && self.descriptor_radius > 0.0) {
            return Err(EnvError::param(
                "descriptor_radius",
                self.descriptor_radius,
                "must be finite and positive",
            ));
        }
        if self.graph_k == 0 {
            return Err(EnvError::param("graph_k", 0, "must be at least 1"));
        }
        Ok(ValidCloudParams(self))
    }
}

/// The scatter-eigenvalue descriptors of a point's neighbourhood: the eigenvalues
/// `λ1 ≥ λ2 ≥ λ3 ≥ 0` of the covariance `C = (1/m) Σ (p − μ)(p − μ)ᵀ` of the `m` points in the
/// ball, and the shape ratios built from them. A neighbourhood with no spread (`λ1 = 0`, e.g. a
/// lone point) has all four ratios 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScatterDescriptor {
    /// `[λ1, λ2, λ3]`, descending, square metres.
    pub eigenvalues: [f64; 3],
    /// `(λ1 − λ2)/λ1`: 1 on a line.
    pub linearity: f64,
    /// `(λ2 − λ3)/λ1`: 1 on an isotropic plane patch.
    pub planarity: f64,
    /// `λ3/λ1`: 1 for an isotropic blob.
    pub scattering: f64,
    /// `λ3/(λ1 + λ2 + λ3)`, the surface variation: 0 on a plane, at most 1/3.
    pub curvature: f64,
}

impl ScatterDescriptor {
    /// The descriptors from unsorted eigenvalues (sorted here, negatives from round-off clamped
    /// to 0).
    pub fn from_eigenvalues(mut l: [f64; 3]) -> ScatterDescriptor {
        l.sort_unstable_by(|a, b| b.total_cmp(a));
        let [l1, l2, l3] = l.map(|x| x.max(0.0));
        if l1 <= 0.0 {
            return ScatterDescriptor {
                eigenvalues: [l1, l2, l3],
                linearity: 0.0,
                planarity: 0.0,
                scattering: 0.0,
                curvature: 0.0,
            };
        }
        ScatterDescriptor {
            eigenvalues: [l1, l2, l3],
            linearity: (l1 - l2) / l1,
            planarity: (l2 - l3) / l1,
            scattering: l3 / l1,
            curvature: l3 / (l1 + l2 + l3),
        }
    }

    /// `[linearity, planarity, scattering, curvature]`.
    pub fn ratios(&self) -> [f64; 4] {
        [
            self.linearity,
            self.planarity,
            self.scattering,
            self.curvature,
        ]
    }
}

/// Checked [`CloudParams`], with the processing steps as methods.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidCloudParams(CloudParams);

impl ValidCloudParams {
    /// Voxel edge, metres.
    pub fn voxel(&self) -> f64 {
        self.0.voxel
    }

    /// Points per normal fit.
    pub fn normal_k(&self) -> usize {
        self.0.normal_k
    }

    /// Descriptor ball radius, metres.
    pub fn descriptor_radius(&self) -> f64 {
        self.0.descriptor_radius
    }

    /// Neighbours per point in the graph.
    pub fn graph_k(&self) -> usize {
        self.0.graph_k
    }

    /// One point per occupied voxel (cells `⌊p/edge⌋` of a grid anchored at the origin): the
    /// input point nearest the centroid of the voxel's points (ties to the lexicographically
    /// smallest coordinates, then the lowest index), with its triangle, handle label and normal.
    /// Deterministic; the chosen positions do not depend on the input order. Output sorted by
    /// voxel index.
    pub fn downsample(&self, cloud: &PointCloud) -> PointCloud {
        let e = self.0.voxel;
        let keys: Vec<[i64; 3]> = cloud
            .points
            .iter()
            .map(|p| [0, 1, 2].map(|k| (p[k] / e).floor() as i64))
            .collect();
        let mut order: Vec<u32> = (0..cloud.len() as u32).collect();
        order.sort_unstable_by_key(|&i| (keys[i as usize], i));
        let mut keep = Vec::new();
        for group in order.chunk_by(|&a, &b| keys[a as usize] == keys[b as usize]) {
            let centroid = group.iter().fold(Vector3::zeros(), |s, &i| {
                s + cloud.points[i as usize].coords
            }) / group.len() as f64;
            // Ties broken by the coordinates (lexicographic), so that the choice does not depend
            // on the input order; `group` is in index order, so identical points keep the first.
            let best = group
                .iter()
                .copied()
                .min_by(|&a, &b| {
                    let (pa, pb) = (&cloud.points[a as usize], &cloud.points[b as usize]);
                    let da = (pa.coords - centroid).norm_squared();
                    let db = (pb.coords - centroid).norm_squared();
                    da.total_cmp(&db)
                        .then(pa.x.total_cmp(&pb.x))
                        .then(pa.y.total_cmp(&pb.y))
                        .then(pa.z.total_cmp(&pb.z))
                })
                .expect("chunks are non-empty");
            keep.push(best as usize);
        }
        PointCloud {
            points: keep.iter().map(|&i| cloud.points[i]).collect(),
            triangles: keep.iter().map(|&i| cloud.triangles[i]).collect(),
            handle: keep.iter().map(|&i| cloud.handle[i]).collect(),
            normals: cloud
                .normals
                .as_ref()
                .map(|n| keep.iter().map(|&i| n[i]).collect()),
        }
    }

    /// Sets `cloud.normals`: at each point, the eigenvector of the smallest eigenvalue of the
    /// covariance of its `normal_k` nearest points (itself included; all points if fewer),
    /// flipped to face `viewpoint` (the camera centre): `n · (viewpoint − p) ≥ 0`. Errors:
    /// fewer than 3 points, a non-finite viewpoint.
    pub fn estimate_normals(
        &self,
        cloud: &mut PointCloud,
        viewpoint: Point3<f64>,
    ) -> Result<(), EnvError> {
        if cloud.len() < 3 {
            return Err(EnvError::param(
                "cloud",
                cloud.len(),
                "normals need at least 3 points",
            ));
        }
        if !viewpoint.coords.iter().all(|x| x.is_finite()) {
            return Err(EnvError::param("viewpoint", viewpoint, "must be finite"));
        }
        let rows = rows(&cloud.points);
        let tree = tree(&rows)?;
        let m = NonZeroUsize::new(self.0.normal_k.min(rows.len())).expect("k ≥ 3");
        let normals = cloud
            .points
            .par_iter()
            .map(|p| {
                let near = tree
                    .query(&[p.x, p.y, p.z])
                    .nearest_n::<SquaredEuclidean<f64>>(m)
                    .execute();
                let (values, vectors) =
                    scatter(near.iter().map(|r| &cloud.points[r.item as usize]));
                let smallest = (0..3)
                    .min_by(|&a, &b| values[a].total_cmp(&values[b]))
                    .expect("three eigenvalues");
                let n: Vector3<f64> = vectors.column(smallest).into_owned();
                if n.dot(&(viewpoint - p)) < 0.0 { -n } else { n }
            })
            .collect();
        cloud.normals = Some(normals);
        Ok(())
    }

    /// The [`ScatterDescriptor`] of the points within `descriptor_radius` of each point (itself
    /// included). Errors: a non-finite point.
    pub fn descriptors(&self, points: &[Point3<f64>]) -> Result<Vec<ScatterDescriptor>, EnvError> {
        if points.is_empty() {
            return Ok(Vec::new());
        }
        let rows = rows(points);
        let tree = tree(&rows)?;
        let r = self.0.descriptor_radius;
        Ok(points
            .par_iter()
            .map(|p| {
                let near = tree
                    .query(&[p.x, p.y, p.z])
                    .within::<SquaredEuclidean<f64>>(r * r)
                    .unsorted()
                    .execute();
                let (values, _) = scatter(near.iter().map(|n| &points[n.item as usize]));
                ScatterDescriptor::from_eigenvalues([values[0], values[1], values[2]])
            })
            .collect())
    }

    /// The symmetric `graph_k`-nearest-neighbour graph over the points (Euclidean, unit
    /// weights), built by `mrf_graph`. Errors: fewer than `graph_k + 1` points, a non-finite
    /// point.
    pub fn knn_graph(&self, points: &[Point3<f64>]) -> Result<Graph, EnvError> {
        let flat: Vec<f64> = points.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
        let graph = KnnGraphParams::new(self.0.graph_k)
            .check()?
            .build_euclidean(Points::new(&flat, 3)?)?;
        Ok(graph)
    }
}

pub(super) fn rows(points: &[Point3<f64>]) -> Vec<[f64; 3]> {
    points.iter().map(|p| [p.x, p.y, p.z]).collect()
}

/// The k-d tree over `rows`. Errors: a non-finite coordinate (naming its index), a failure of
/// the build.
pub(super) fn tree(rows: &[[f64; 3]]) -> Result<ImmutableKdTree<f64, 3>, EnvError> {
    if let Some(i) = rows.iter().position(|r| !r.iter().all(|x| x.is_finite())) {
        return Err(EnvError::param(
            "points",
            format!("{:?} at index {i}", rows[i]),
            "coordinates must be finite",
        ));
    }
    ImmutableKdTree::new_from_slice(rows)
        .map_err(|e| EnvError::param("points", rows.len(), format!("k-d tree: {e}")))
}

/// Eigen-decomposition of the covariance `(1/m) Σ (p − μ)(p − μ)ᵀ` of the points (two passes:
/// mean first, so that clouds far from the origin keep their small spreads). Eigenvalues are
/// in nalgebra's (unspecified) order, eigenvectors in the matching columns.
fn scatter<'a>(
    points: impl Iterator<Item = &'a Point3<f64>> + Clone,
) -> (Vector3<f64>, Matrix3<f64>) {
    let (sum, m) = points
        .clone()
        .fold((Vector3::zeros(), 0usize), |(s, m), p| {
            (s + p.coords, m + 1)
        });
    let mean = sum / m as f64;
    let cov = points.fold(Matrix3::zeros(), |c, p| {
        let d = p.coords - mean;
        c + d * d.transpose()
    }) / m as f64;
    let eig = SymmetricEigen::new(cov);
    (eig.eigenvalues, eig.eigenvectors)
}
