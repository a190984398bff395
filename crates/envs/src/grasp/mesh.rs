//! Triangle meshes, objects with known handles, and labelled point clouds.

use nalgebra::{Point3, Vector3};

use crate::error::EnvError;

/// An indexed triangle mesh (metres), validated: finite vertices, triangles with three distinct
/// in-range vertex indices.
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    vertices: Vec<Point3<f64>>,
    triangles: Vec<[u32; 3]>,
}

impl Mesh {
    /// A mesh from vertices and triangles (counter-clockwise seen from outside, so normals point
    /// out). Errors: no triangle, a non-finite coordinate, an index out of range or repeated in
    /// a triangle, more than `u32::MAX` vertices.
    pub fn new(vertices: Vec<Point3<f64>>, triangles: Vec<[u32; 3]>) -> Result<Mesh, EnvError> {
        if triangles.is_empty() {
            return Err(EnvError::param(
                "triangles",
                0,
                "a mesh needs at least one triangle",
            ));
        }
        if vertices.len() > u32::MAX as usize {
            return Err(EnvError::param(
                "vertices",
                vertices.len(),
                "more vertices than u32 indices can name",
            ));
        }
        if let Some((i, v)) = vertices
            .iter()
            .enumerate()
            .find(|(_, v)| !v.coords.iter().all(|x| x.is_finite()))
        {
            return Err(EnvError::param(
                "vertices",
                format!("{v} at index {i}"),
                "coordinates must be finite",
            ));
        }
        for (t, tri) in triangles.iter().enumerate() {
            if tri.iter().any(|&k| k as usize >= vertices.len()) {
                return Err(EnvError::param(
                    "triangles",
                    format!("{tri:?} at index {t}"),
                    format!("vertex index out of range ({} vertices)", vertices.len()),
                ));
            }
            if tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] {
                return Err(EnvError::param(
                    "triangles",
                    format!("{tri:?} at index {t}"),
                    "a triangle needs three distinct vertices",
                ));
            }
        }
        Ok(Mesh {
            vertices,
            triangles,
        })
    }

    /// The vertices.
    pub fn vertices(&self) -> &[Point3<f64>] {
        &self.vertices
    }

    /// The triangles, as vertex indices.
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// The corners of triangle `t`.
    ///
    /// # Panics
    /// If `t` is out of range, like slice indexing.
    pub fn triangle(&self, t: usize) -> [Point3<f64>; 3] {
        self.triangles[t].map(|k| self.vertices[k as usize])
    }

    /// The unit normal of triangle `t` (right-hand rule over its corners; zero if degenerate).
    pub fn triangle_normal(&self, t: usize) -> Vector3<f64> {
        let [a, b, c] = self.triangle(t);
        (b - a)
            .cross(&(c - a))
            .try_normalize(0.0)
            .unwrap_or_else(Vector3::zeros)
    }

    /// The axis-aligned bounding box `(min, max)`.
    pub fn bounding_box(&self) -> (Point3<f64>, Point3<f64>) {
        let mut lo = Point3::from([f64::INFINITY; 3]);
        let mut hi = Point3::from([f64::NEG_INFINITY; 3]);
        for v in &self.vertices {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        (lo, hi)
    }
}

/// An object to grasp: its mesh, which triangles are the handle, and the grip axis of the
/// handle as one or more polylines (docs/design.md §4). Handleless objects (distractors) have no
/// handle triangle and no grip polyline.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspObject {
    /// A name for reports.
    pub name: String,
    /// The mesh, in metres, `+z` up.
    pub mesh: Mesh,
    /// `handle[t]` is whether triangle `t` belongs to the handle.
    pub handle: Vec<bool>,
    /// The graspable part of the handle, as polylines of at least two points each.
    pub grip: Vec<Vec<Point3<f64>>>,
}

impl GraspObject {
    /// Validates the shapes: one handle flag per triangle, polylines of at least two finite
    /// points, and a grip polyline if and only if some triangle is a handle triangle.
    pub fn new(
        name: impl Into<String>,
        mesh: Mesh,
        handle: Vec<bool>,
        grip: Vec<Vec<Point3<f64>>>,
    ) -> Result<GraspObject, EnvError> {
        if handle.len() != mesh.triangles().len() {
            return Err(EnvError::param(
                "handle",
                handle.len(),
                format!(
                    "one flag per triangle ({} triangles)",
                    mesh.triangles().len()
                ),
            ));
        }
        for (k, line) in grip.iter().enumerate() {
            if line.len() < 2 || !line.iter().all(|p| p.coords.iter().all(|x| x.is_finite())) {
                return Err(EnvError::param(
                    "grip",
                    format!("polyline {k}"),
                    "a grip polyline needs at least two finite points",
                ));
            }
        }
        if handle.iter().any(|&h| h) == grip.is_empty() {
            return Err(EnvError::param(
                "grip",
                grip.len(),
                "an object has grip polylines exactly when it has handle triangles",
            ));
        }
        Ok(GraspObject {
            name: name.into(),
            mesh,
            handle,
            grip,
        })
    }

    /// Whether the object has a handle.
    pub fn has_handle(&self) -> bool {
        !self.grip.is_empty()
    }
}

/// A point cloud in the world frame with, per point, the mesh triangle it was sampled from and
/// its ground-truth handle label (for evaluation only: learners never see it), and optionally
/// estimated surface normals.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PointCloud {
    /// The points.
    pub points: Vec<Point3<f64>>,
    /// The triangle of the object's mesh each point lies on.
    pub triangles: Vec<u32>,
    /// Ground truth: the point lies on the handle.
    pub handle: Vec<bool>,
    /// Unit surface normals, oriented towards the camera, when estimated.
    pub normals: Option<Vec<Vector3<f64>>>,
}

impl PointCloud {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether there is no point.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn meshes_are_validated() {
        let v = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
        ];
        let m = Mesh::new(v.clone(), vec![[0, 1, 2]]).unwrap();
        assert_eq!(m.triangle_normal(0), Vector3::new(0.0, 0.0, 1.0));
        assert!(Mesh::new(v.clone(), vec![[0, 1, 3]]).is_err());
        assert!(Mesh::new(v.clone(), vec![[0, 1, 1]]).is_err());
        assert!(Mesh::new(v.clone(), vec![]).is_err());
        let mut bad = v;
        bad[1].x = f64::NAN;
        assert!(Mesh::new(bad, vec![[0, 1, 2]]).is_err());
        assert!(GraspObject::new("x", m.clone(), vec![true], vec![]).is_err());
        assert!(GraspObject::new("x", m, vec![false], vec![]).is_ok());
    }
}
