//! A simulated pinhole depth camera (docs/design.md §5, "Depth camera"): ray casting against the
//! object's mesh, axial depth noise, grazing-ray and random dropout, optional depth quantisation.
//!
//! Camera frame (optical convention): `+z` forward along the optical axis, `+x` right, `+y` down
//! in the image. The camera's pose is the world-from-camera isometry. Pixel `(u, v)` (column,
//! row) casts its ray through its centre: direction `((u + ½ − c_x)/f, (v + ½ − c_y)/f, 1)`.
//!
//! Randomness: `capture` draws one `u64` from the caller's generator and derives every pixel's
//! noise and dropout from a hash of (that seed, pixel index), so a capture is the same for a
//! seed whatever the number of threads that cast the rows.

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use parry3d::math::Vector as PVector;
use parry3d::query::Ray;
use parry3d::shape::{CompositeShapeRef, TriMesh};
use rand::Rng;
use rayon::prelude::*;

use super::mesh::{GraspObject, Mesh, PointCloud};
use crate::error::EnvError;

/// Constant term of the axial noise, metres (σ_z(z) = 1.2 mm + 1.9 mm·(z − 0.4 m)²).
pub const NOISE_SIGMA_0: f64 = 1.2e-3;
/// Quadratic coefficient of the axial noise, metres per square metre.
pub const NOISE_SIGMA_2: f64 = 1.9e-3;
/// Depth at which the axial noise is smallest, metres.
pub const NOISE_Z_0: f64 = 0.4;

/// The standard deviation of the axial depth noise at depth `z` (metres):
/// σ_z(z) = 1.2 mm + 1.9 mm·(z − 0.4 m)² (docs/design.md §5, a Kinect-style sensor model).
pub fn sigma_z(z: f64) -> f64 {
    NOISE_SIGMA_0 + NOISE_SIGMA_2 * (z - NOISE_Z_0).powi(2)
}

/// Parameters of the depth camera; [`CameraParams::check`] validates them.
///
/// Defaults: 640×480 pixels, focal length 525 px, principal point at the image centre, noise on,
/// 2 % random dropout, rays hitting more than 80° from the surface normal dropped, no depth
/// quantisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraParams {
    width: u32,
    height: u32,
    focal: f64,
    principal: Option<(f64, f64)>,
    noise: bool,
    dropout: f64,
    grazing_limit_deg: f64,
    quantisation: Option<f64>,
}

impl Default for CameraParams {
    fn default() -> Self {
        CameraParams {
            width: 640,
            height: 480,
            focal: 525.0,
            principal: None,
            noise: true,
            dropout: 0.02,
            grazing_limit_deg: 80.0,
            quantisation: None,
        }
    }
}

impl CameraParams {
    /// The defaults (see the type's documentation).
    pub fn new() -> CameraParams {
        CameraParams::default()
    }

    /// Image size in pixels.
    pub fn resolution(mut self, width: u32, height: u32) -> CameraParams {
        self.width = width;
        self.height = height;
        self
    }

    /// Focal length in pixels (square pixels).
    pub fn focal(mut self, focal: f64) -> CameraParams {
        self.focal = focal;
        self
    }

    /// Principal point `(c_x, c_y)` in pixels; the image centre unless set.
    pub fn principal_point(mut self, cx: f64, cy: f64) -> CameraParams {
        self.principal = Some((cx, cy));
        self
    }

    /// Whether axial depth noise is added.
    pub fn noise(mut self, on: bool) -> CameraParams {
        self.noise = on;
        self
    }

    /// Probability that a valid return is dropped, in `[0, 1)`.
    pub fn dropout(mut self, p: f64) -> CameraParams {
        self.dropout = p;
        self
    }

    /// Largest angle (degrees, in `(0, 90]`) between the reversed ray and the surface normal at
    /// which a return is kept.
    pub fn grazing_limit_deg(mut self, deg: f64) -> CameraParams {
        self.grazing_limit_deg = deg;
        self
    }

    /// Depth quantisation step in metres (`None`: continuous depth).
    pub fn quantisation(mut self, step: Option<f64>) -> CameraParams {
        self.quantisation = step;
        self
    }

    /// Checks: a non-empty image, a finite positive focal length, a finite principal point, a
    /// dropout in `[0, 1)`, a grazing limit in `(0°, 90°]`, a finite positive quantisation step.
    pub fn check(self) -> Result<ValidCameraParams, EnvError> {
        if self.width == 0 || self.height == 0 {
            return Err(EnvError::param(
                "resolution",
                format!("{}×{}", self.width, self.height),
                "the image needs at least one pixel",
            ));
        }
        if !(self.focal.is_finite() && self.focal > 0.0) {
            return Err(EnvError::param(
                "focal",
                self.focal,
                "must be finite and positive",
            ));
        }
        let (cx, cy) = self
            .principal
            .unwrap_or((f64::from(self.width) / 2.0, f64::from(self.height) / 2.0));
        if !(cx.is_finite() && cy.is_finite()) {
            return Err(EnvError::param(
                "principal_point",
                format!("({cx}, {cy})"),
                "must be finite",
            ));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(EnvError::param(
                "dropout",
                self.dropout,
                "must lie in [0, 1)",
            ));
        }
        if !(self.grazing_limit_deg > 0.0 && self.grazing_limit_deg <= 90.0) {
            return Err(EnvError::param(
                "grazing_limit_deg",
                self.grazing_limit_deg,
                "must lie in (0, 90]",
            ));
        }
        if let Some(q) = self.quantisation
            && !(q.is_finite() && q > 0.0)
        {
            return Err(EnvError::param(
                "quantisation",
                q,
                "the step must be finite and positive",
            ));
        }
        Ok(ValidCameraParams {
            width: self.width,
            height: self.height,
            focal: self.focal,
            cx,
            cy,
            noise: self.noise,
            dropout: self.dropout,
            cos_grazing: self.grazing_limit_deg.to_radians().cos(),
            quantisation: self.quantisation,
        })
    }
}

/// Checked [`CameraParams`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidCameraParams {
    width: u32,
    height: u32,
    focal: f64,
    cx: f64,
    cy: f64,
    noise: bool,
    dropout: f64,
    cos_grazing: f64,
    quantisation: Option<f64>,
}

impl ValidCameraParams {
    /// Image width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Image height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Focal length in pixels.
    pub fn focal(&self) -> f64 {
        self.focal
    }

    /// Principal point `(c_x, c_y)` in pixels.
    pub fn principal_point(&self) -> (f64, f64) {
        (self.cx, self.cy)
    }

    /// Whether axial noise is on.
    pub fn noise(&self) -> bool {
        self.noise
    }

    /// Random dropout probability.
    pub fn dropout(&self) -> f64 {
        self.dropout
    }

    /// Cosine of the grazing limit: returns with `cos(incidence)` below it are dropped.
    pub fn cos_grazing(&self) -> f64 {
        self.cos_grazing
    }

    /// Depth quantisation step, metres.
    pub fn quantisation(&self) -> Option<f64> {
        self.quantisation
    }
}

/// A mesh prepared for ray casting: parry's triangle mesh with its bounding-volume hierarchy
/// (built once, reused by every capture), the outward unit normals and the handle flags.
///
/// The mesh is in the world frame (objects sit at the world origin).
#[derive(Clone)]
pub struct ScanTarget {
    trimesh: TriMesh,
    normals: Vec<Vector3<f64>>,
    handle: Vec<bool>,
}

impl std::fmt::Debug for ScanTarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ScanTarget")
            .field("triangles", &self.normals.len())
            .field(
                "handle_triangles",
                &self.handle.iter().filter(|&&h| h).count(),
            )
            .finish()
    }
}

/// The mesh as a parry3d `TriMesh` (with its BVH), for ray casting. parry3d computes in f32:
/// the boundary conversion loses ~0.1 µm at 1 m, far below the sensor noise and the success
/// test's sampling. Errors: parry rejecting the mesh.
pub(crate) fn parry_trimesh(mesh: &Mesh) -> Result<TriMesh, EnvError> {
    let vertices: Vec<PVector> = mesh
        .vertices()
        .iter()
        .map(|v| PVector::new(v.x as f32, v.y as f32, v.z as f32))
        .collect();
    TriMesh::new(vertices, mesh.triangles().to_vec()).map_err(|e| {
        EnvError::param(
            "mesh",
            mesh.triangles().len(),
            format!("parry rejected it: {e:?}"),
        )
    })
}

impl ScanTarget {
    /// A target from a mesh and one handle flag per triangle. Errors: a flag count different
    /// from the triangle count, or parry rejecting the mesh.
    pub fn new(mesh: &Mesh, handle: &[bool]) -> Result<ScanTarget, EnvError> {
        let nt = mesh.triangles().len();
        if handle.len() != nt {
            return Err(EnvError::param(
                "handle",
                handle.len(),
                format!("one flag per triangle ({nt} triangles)"),
            ));
        }
        let trimesh = parry_trimesh(mesh)?;
        let normals = (0..nt).map(|t| mesh.triangle_normal(t)).collect();
        Ok(ScanTarget {
            trimesh,
            normals,
            handle: handle.to_vec(),
        })
    }

    /// A target from an object (its mesh and handle flags).
    pub fn from_object(object: &GraspObject) -> Result<ScanTarget, EnvError> {
        ScanTarget::new(&object.mesh, &object.handle)
    }

    /// A target with no handle triangle.
    pub fn from_mesh(mesh: &Mesh) -> Result<ScanTarget, EnvError> {
        ScanTarget::new(mesh, &vec![false; mesh.triangles().len()])
    }

    /// Number of triangles.
    pub fn num_triangles(&self) -> usize {
        self.normals.len()
    }
}

/// A depth camera: checked parameters and a pose (world from camera).
#[derive(Debug, Clone, PartialEq)]
pub struct DepthCamera {
    params: ValidCameraParams,
    pose: Isometry3<f64>,
}

/// One kept return of a pixel before it is placed in the cloud.
type Return = (Point3<f64>, u32, bool);

impl DepthCamera {
    /// A camera at `pose` (world from camera, optical frame as in the module documentation).
    pub fn new(params: ValidCameraParams, pose: Isometry3<f64>) -> DepthCamera {
        DepthCamera { params, pose }
    }

    /// A camera at `target + distance · direction/|direction|` looking at `target`, with the
    /// image's up (−y) as close to world `+z` as the viewing direction allows (world `+y` when
    /// looking straight up or down). Errors: a non-finite or zero direction, a non-finite
    /// target, a distance that is not finite and positive.
    pub fn look_at(
        params: ValidCameraParams,
        target: Point3<f64>,
        direction: Vector3<f64>,
        distance: f64,
    ) -> Result<DepthCamera, EnvError> {
        if !(distance.is_finite() && distance > 0.0) {
            return Err(EnvError::param(
                "distance",
                distance,
                "must be finite and positive",
            ));
        }
        if !target.coords.iter().all(|x| x.is_finite()) {
            return Err(EnvError::param("target", target, "must be finite"));
        }
        let dir = direction
            .iter()
            .all(|x| x.is_finite())
            .then(|| direction.try_normalize(0.0))
            .flatten()
            .ok_or_else(|| {
                EnvError::param("direction", direction, "must be finite and non-zero")
            })?;
        let eye = target + dir * distance;
        let forward = -dir;
        let up = if forward.cross(&Vector3::z()).norm() > 1e-9 {
            Vector3::z()
        } else {
            Vector3::y()
        };
        // Optical frame: x right = forward × up, y down = forward × right, z = forward.
        let x = forward.cross(&up).normalize();
        let y = forward.cross(&x);
        let rot = Rotation3::from_basis_unchecked(&[x, y, forward]);
        let pose = Isometry3::from_parts(
            Translation3::from(eye.coords),
            UnitQuaternion::from_rotation_matrix(&rot),
        );
        Ok(DepthCamera { params, pose })
    }

    /// `n` cameras on a ring around `target`: azimuths `2πk/n` (`k = 0..n`), the given elevation
    /// (radians above the horizontal plane) and distance — the evaluation protocol of docs/design.md
    /// §5 uses 8 views at 30° and 0.8 m. Errors as [`DepthCamera::look_at`], or `n = 0`.
    pub fn ring(
        params: ValidCameraParams,
        target: Point3<f64>,
        n: usize,
        elevation: f64,
        distance: f64,
    ) -> Result<Vec<DepthCamera>, EnvError> {
        if n == 0 {
            return Err(EnvError::param("n", n, "a ring needs at least one view"));
        }
        (0..n)
            .map(|k| {
                let az = std::f64::consts::TAU * k as f64 / n as f64;
                let dir = Vector3::new(
                    elevation.cos() * az.cos(),
                    elevation.cos() * az.sin(),
                    elevation.sin(),
                );
                DepthCamera::look_at(params, target, dir, distance)
            })
            .collect()
    }

    /// The parameters.
    pub fn params(&self) -> &ValidCameraParams {
        &self.params
    }

    /// The pose (world from camera).
    pub fn pose(&self) -> &Isometry3<f64> {
        &self.pose
    }

    /// The optical centre in the world frame.
    pub fn position(&self) -> Point3<f64> {
        Point3::from(self.pose.translation.vector)
    }

    /// A depth image of `target` as a world-frame point cloud, each point with the triangle its
    /// ray hit and that triangle's handle flag (no normals).
    ///
    /// Per pixel: the first hit along the ray; dropped when the angle between the reversed ray
    /// and the triangle's outward normal exceeds the grazing limit (back faces included); then
    /// dropped with the dropout probability; otherwise its depth `z` (along the optical axis)
    /// gets axial noise `ε ~ N(0, σ_z(z)²)` and, when set, is rounded to the quantisation step,
    /// and the point is moved along its ray to the new depth. Points come in row-major pixel
    /// order.
    pub fn capture<R: Rng + ?Sized>(&self, target: &ScanTarget, rng: &mut R) -> PointCloud {
        let seed = rng.next_u64();
        let p = &self.params;
        let (w, h) = (p.width as usize, p.height as usize);
        let origin = self.position();
        let rot = self.pose.rotation;
        let porigin = PVector::new(origin.x as f32, origin.y as f32, origin.z as f32);
        let rows: Vec<Vec<Return>> = (0..h)
            .into_par_iter()
            .map(|v| {
                let mut row = Vec::new();
                for u in 0..w {
                    let d_cam = Vector3::new(
                        (u as f64 + 0.5 - p.cx) / p.focal,
                        (v as f64 + 0.5 - p.cy) / p.focal,
                        1.0,
                    )
                    .normalize();
                    let d = rot * d_cam;
                    let ray = Ray::new(porigin, PVector::new(d.x as f32, d.y as f32, d.z as f32));
                    // The composite cast reports the hit triangle (the sub-shape id) and the time of
                    // impact without a per-hit normal: the grazing test uses the mesh's normals.
                    let Some((t, toi)) =
                        CompositeShapeRef(&target.trimesh).cast_local_ray(&ray, f32::MAX, false)
                    else {
                        continue;
                    };
                    if -d.dot(&target.normals[t as usize]) < p.cos_grazing {
                        continue;
                    }
                    let mut draws = PixelDraws::new(seed, (v * w + u) as u64);
                    if p.dropout > 0.0 && draws.uniform() < p.dropout {
                        continue;
                    }
                    let range = f64::from(toi);
                    let z = range * d_cam.z;
                    if z <= 0.0 {
                        // The optical centre lies on the surface: no depth to measure.
                        continue;
                    }
                    let mut z_obs = z;
                    if p.noise {
                        z_obs += sigma_z(z) * draws.normal();
                    }
                    if let Some(q) = p.quantisation {
                        z_obs = (z_obs / q).round() * q;
                    }
                    let point = origin + d * (range * z_obs / z);
                    row.push((point, t, target.handle[t as usize]));
                }
                row
            })
            .collect();
        let n = rows.iter().map(Vec::len).sum();
        let mut cloud = PointCloud {
            points: Vec::with_capacity(n),
            triangles: Vec::with_capacity(n),
            handle: Vec::with_capacity(n),
            normals: None,
        };
        for (point, t, handle) in rows.into_iter().flatten() {
            cloud.points.push(point);
            cloud.triangles.push(t);
            cloud.handle.push(handle);
        }
        cloud
    }
}

/// A counter-based stream of random numbers for one pixel: SplitMix64 outputs of
/// `hash(seed, pixel) + k`, so every pixel's draws depend on the seed and the pixel alone.
struct PixelDraws {
    state: u64,
}

impl PixelDraws {
    fn new(seed: u64, pixel: u64) -> PixelDraws {
        PixelDraws {
            state: splitmix(seed ^ splitmix(pixel)),
        }
    }

    fn next(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        splitmix(self.state)
    }

    /// Uniform on the open interval (0, 1), 53 bits.
    fn uniform(&mut self) -> f64 {
        ((self.next() >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal by Box–Muller.
    fn normal(&mut self) -> f64 {
        let (a, b) = (self.uniform(), self.uniform());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    }
}

/// The SplitMix64 finaliser (a bijective 64-bit mixer).
fn splitmix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_draws_are_uniform_and_normal() {
        let mut sum = 0.0;
        let mut sq = 0.0;
        let n = 200_000;
        for i in 0..n {
            let x = PixelDraws::new(7, i).normal();
            sum += x;
            sq += x * x;
        }
        let mean = sum / n as f64;
        let var = sq / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.01, "{var}");
    }

    #[test]
    fn look_at_points_the_optical_axis_at_the_target() {
        let params = CameraParams::new().check().unwrap();
        let target = Point3::new(0.1, -0.2, 0.3);
        for dir in [Vector3::new(1.0, 2.0, 0.5), Vector3::z(), -Vector3::z()] {
            let cam = DepthCamera::look_at(params, target, dir, 0.8).unwrap();
            let on_axis = cam.pose() * Point3::new(0.0, 0.0, 0.8);
            assert!((on_axis - target).norm() < 1e-12);
            // Image up (−y) has a non-negative world z component.
            assert!((cam.pose().rotation * -Vector3::y()).z >= -1e-12);
        }
        assert!(DepthCamera::look_at(params, target, Vector3::zeros(), 1.0).is_err());
        assert!(DepthCamera::look_at(params, target, Vector3::x(), 0.0).is_err());
    }
}
