//! The success test of a grasp on the true mesh (docs/design.md §5, paper §5.2): a grasp succeeds iff
//! it is collision-free on approach, closes with finger 3 and at least one of fingers 1/2 on the
//! object, touches the object only on handle triangles, and its closing and approach directions
//! are orthogonal to the handle's grip axis within a tolerance (±22.5°).
//!
//! The learners only ever see the noisy, self-occluded cloud; this module is the ground truth
//! against which their grasps (and the expert's labels) are judged. It works on the object's
//! exact mesh, prepared once in a [`TrueMesh`].
//!
//! # Choices the paper and docs/design.md leave open
//!
//! * **Dense surface sampling.** The closing simulation ([`BarrettHand::close`]) runs against
//!   points, so the mesh is sampled, deterministically (triangle order, then a fixed order
//!   within each triangle), each sample remembering its triangle and hence its handle flag.
//!   Real meshes are full of long slivers (the pybullet mug's body is made of 100 mm × 2 mm
//!   triangles), so a triangle is sampled as a fan from the corner `a` opposite its shortest
//!   edge `bc`: `P(s, w) = a + s ((b − a) + w (c − b))`, `s, w ∈ [0, 1]`, cut into
//!   `n_s = ⌈max(|ab|, |ac|) / h⌉` strips in `s`, strip `i` into
//!   `m_i = ⌈(i + 1) |bc| / (n_s h)⌉` cells in `w`, one sample at the centre of each cell. A
//!   point of a cell differs from its sample by `Δs · D(w) + s_i Δw (c − b)` with
//!   `|Δs| ≤ 1/(2 n_s)`, `|D(w)| ≤ max(|ab|, |ac|)`, `s_i |Δw| |bc| ≤ (i + 1)|bc| / (2 n_s m_i)`:
//!   every point of the surface lies within `h` of a sample. A triangle gets about
//!   `max(|ab|, |ac|) · |bc| / (2h²)` samples, close to `area / h²` for slivers and
//!   well-shaped triangles alike (a subdivision into `n²` sub-triangles, sized by the longest
//!   edge, spends `n²` samples on a sliver whatever its area); only flat obtuse triangles (three nearly collinear corners with no short edge)
//!   are oversampled. Contacts are therefore detected when the true surface comes
//!   within between `c − h` and `c` of a finger point. The default `h = 1.5 mm` keeps that
//!   below the camera's noise at working range and a quarter of the 6 mm contact distance, at
//!   about 34,000 samples for the pybullet mug (`cargo bench -p mfp-benches --bench
//!   grasp_success` prints the count).
//! * **Collision-free approach.** The open hand (all joints 0, the given spread) is taken to
//!   have travelled along its own `+z` from infinitely far to the pose. Every point of the hand
//!   sweeps a half-line behind it, so the approach is clear iff no such half-line meets the mesh.
//!   The hand is represented by its centrelines and its palm disc, as the hand model has them:
//!   the knuckle links in the palm plane (fingers 1/2 from their spread axes to their proximal
//!   joints, finger 3 from the palm's rim to its joint), the proximal and distal links, each
//!   sampled at spacing `≤ s`, and the palm disc sampled on concentric rings `s` apart with
//!   points `≤ s` apart on each. One ray is cast per sample, from the sample at the final pose
//!   backwards along `−z` (parry's BVH, both faces, hits at any distance, including a sample
//!   inside a closed mesh, whose ray leaves through the surface). A mesh feature thinner than
//!   `s` across the swept surfaces can slip through; the default `s = 2 mm` is below the
//!   thickness of any handle we model. The fingers' 25 × 21 mm
//!   cross-section is not swept, as the closing does not model it either beyond its contact
//!   distance.
//! * **Closing.** [`BarrettHand::close`] against the dense samples, from the open hand at the
//!   pose. The fingers must touch as the paper says: finger 3 and at least one of fingers 1/2.
//! * **Contacts.** A contact is a pair of a hand part and a mesh sample within the hand's
//!   contact distance `c` of it: a finger point flagged by the closing with every sample within
//!   `c` of it (plus the 1 µm slack the closing reads contacts with), and the palm disc with
//!   every sample within `c` of the disc. "All contacts on the handle" means every such sample
//!   lies on a handle triangle: a finger resting on the handle but also within `c` of the body
//!   where the handle meets it fails.
//! * **The grip axis.** The grasp's reference point is the centroid of the finger points in
//!   contact (the palm centre when none is), the axis is the unit tangent of the grip polyline
//!   segment nearest to that point (over all polylines; on a tie the first segment in order).
//! * **Orthogonality.** The angle between a direction `d` and the axis `a` is
//!   `acos |d · a| ∈ [0°, 90°]` (the axis has no sign); orthogonal within the tolerance `τ`
//!   means `|angle − 90°| ≤ τ`. The closing direction is the palm's `+y` (from finger 3 towards
//!   fingers 1/2), the approach the palm's `+z`. The *slack* of a direction is
//!   `τ − |angle − 90°|` (≥ 0 when it passes) and the grasp's *margin* the smaller of the two
//!   slacks: the expert prefers grasps with the larger margin.
//! * **Handleless objects** never succeed: with no grip axis there is no handle to grasp (the
//!   angles are reported as `None`).

use std::f64::consts::PI;

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d::math::Vector as PVector;
use parry3d::query::Ray;
use parry3d::shape::{CompositeShapeRef, TriMesh};

use super::camera::parry_trimesh;
// Contact samples are collected with the closing's own slack, so a flagged finger point finds
// its samples.
use super::hand::{BarrettHand, CONTACT_SLACK, Closing, ClosingCloud, FINGER_POINTS, FingerJoints};
use super::mesh::GraspObject;
use crate::error::EnvError;

/// Parameters of the success test; check with [`SuccessParams::check`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SuccessParams {
    /// Largest deviation from orthogonality of the closing and approach directions to the grip
    /// axis, radians (22.5°, docs/design.md §5).
    pub axis_tolerance: f64,
    /// Spacing `h` of the dense surface sampling of the mesh: every surface point lies within
    /// `h` of a sample (metres, 1.5 mm; see the module documentation).
    pub sample_spacing: f64,
    /// Spacing `s` of the hand samples whose backward rays test the approach, metres (2 mm).
    pub sweep_spacing: f64,
    /// Largest number of surface samples (an object too large for the spacing is an error rather
    /// than an out-of-memory): 4 million.
    pub max_samples: usize,
}

impl Default for SuccessParams {
    fn default() -> Self {
        SuccessParams {
            axis_tolerance: 22.5f64.to_radians(),
            sample_spacing: 1.5e-3,
            sweep_spacing: 2e-3,
            max_samples: 4_000_000,
        }
    }
}

impl SuccessParams {
    /// Validates: a tolerance in `[0, π/2]`, finite positive spacings, at least one sample.
    pub fn check(&self) -> Result<ValidSuccessParams, EnvError> {
        if !(0.0..=PI / 2.0).contains(&self.axis_tolerance) {
            return Err(EnvError::param(
                "axis_tolerance",
                self.axis_tolerance,
                "must lie in [0, π/2] radians",
            ));
        }
        for (name, v) in [
            ("sample_spacing", self.sample_spacing),
            ("sweep_spacing", self.sweep_spacing),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(EnvError::param(name, v, "must be a positive finite length"));
            }
        }
        if self.max_samples == 0 {
            return Err(EnvError::param("max_samples", 0, "must be positive"));
        }
        Ok(ValidSuccessParams { params: *self })
    }
}

/// Checked [`SuccessParams`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidSuccessParams {
    params: SuccessParams,
}

impl ValidSuccessParams {
    /// The axis tolerance, radians.
    pub fn axis_tolerance(&self) -> f64 {
        self.params.axis_tolerance
    }

    /// The surface sampling spacing, metres.
    pub fn sample_spacing(&self) -> f64 {
        self.params.sample_spacing
    }

    /// The spacing of the approach-sweep samples, metres.
    pub fn sweep_spacing(&self) -> f64 {
        self.params.sweep_spacing
    }

    /// The largest number of surface samples.
    pub fn max_samples(&self) -> usize {
        self.params.max_samples
    }
}

/// The fan sampling of one triangle (see the module documentation): apex `a` opposite the
/// shortest edge `bc`, `P(s, w) = a + s ((b − a) + w (c − b))`, `n_s` strips in `s`, strip `i`
/// holding `m_i = ⌈(i + 1) |bc| / (n_s h)⌉` samples in `w`, each at the centre of its cell.
#[derive(Debug, Clone, Copy)]
struct Fan {
    a: Point3<f64>,
    ab: Vector3<f64>,
    bc: Vector3<f64>,
    n_s: usize,
    /// `|bc| / h`.
    width: f64,
}

impl Fan {
    fn new(corners: [Point3<f64>; 3], h: f64) -> Fan {
        // Edge k is opposite corner k.
        let len = |k: usize| (corners[(k + 2) % 3] - corners[(k + 1) % 3]).norm();
        let k = (0..3)
            .min_by(|&i, &j| len(i).total_cmp(&len(j)))
            .unwrap_or(0);
        let (a, b, c) = (corners[k], corners[(k + 1) % 3], corners[(k + 2) % 3]);
        let longest = (b - a).norm().max((c - a).norm());
        Fan {
            a,
            ab: b - a,
            bc: c - b,
            n_s: ((longest / h).ceil() as usize).max(1),
            width: (c - b).norm() / h,
        }
    }

    fn strip(&self, i: usize) -> usize {
        (((i + 1) as f64 * self.width / self.n_s as f64).ceil() as usize).max(1)
    }

    fn count(&self) -> usize {
        (0..self.n_s).map(|i| self.strip(i)).sum()
    }

    fn push_samples(&self, out: &mut Vec<Point3<f64>>) {
        for i in 0..self.n_s {
            let s = (i as f64 + 0.5) / self.n_s as f64;
            let m = self.strip(i);
            for j in 0..m {
                let w = (j as f64 + 0.5) / m as f64;
                out.push(self.a + s * (self.ab + w * self.bc));
            }
        }
    }
}

/// A uniform grid over the surface samples for radius queries: cells of a fixed size, the
/// samples of each cell contiguous (CSR layout).
#[derive(Debug)]
struct SampleGrid {
    origin: Point3<f64>,
    cell: f64,
    dims: [usize; 3],
    /// `starts[c]..starts[c + 1]` indexes `order` for cell `c`.
    starts: Vec<u32>,
    order: Vec<u32>,
}

impl SampleGrid {
    fn new(points: &[Point3<f64>], cell: f64) -> SampleGrid {
        let mut lo = Point3::from([f64::INFINITY; 3]);
        let mut hi = Point3::from([f64::NEG_INFINITY; 3]);
        for p in points {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let dims: [usize; 3] = std::array::from_fn(|k| ((hi[k] - lo[k]) / cell) as usize + 1);
        let grid = SampleGrid {
            origin: lo,
            cell,
            dims,
            starts: Vec::new(),
            order: Vec::new(),
        };
        let n_cells = dims[0] * dims[1] * dims[2];
        let cells: Vec<usize> = points
            .iter()
            .map(|p| grid.cell_index(grid.coords(p)))
            .collect();
        let mut starts = vec![0u32; n_cells + 1];
        for &c in &cells {
            starts[c + 1] += 1;
        }
        for c in 0..n_cells {
            starts[c + 1] += starts[c];
        }
        let mut fill = starts.clone();
        let mut order = vec![0u32; points.len()];
        for (i, &c) in cells.iter().enumerate() {
            order[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        SampleGrid {
            starts,
            order,
            ..grid
        }
    }

    fn coords(&self, p: &Point3<f64>) -> [usize; 3] {
        std::array::from_fn(|k| {
            (((p[k] - self.origin[k]) / self.cell).max(0.0) as usize).min(self.dims[k] - 1)
        })
    }

    fn cell_index(&self, c: [usize; 3]) -> usize {
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    /// Calls `f` with every sample index in the cells meeting the cube of half-side `r` about
    /// `centre` (a superset of the ball of radius `r`) until `f` returns `false`; returns
    /// whether it ran to the end.
    fn visit(&self, centre: &Point3<f64>, r: f64, f: impl FnMut(usize) -> bool) -> bool {
        let r = Vector3::repeat(r);
        self.visit_box(&(centre - r), &(centre + r), f)
    }

    /// As [`SampleGrid::visit`], for the cells meeting the box `[lo, hi]`.
    fn visit_box(
        &self,
        lo: &Point3<f64>,
        hi: &Point3<f64>,
        mut f: impl FnMut(usize) -> bool,
    ) -> bool {
        let (lo, hi) = (self.coords(lo), self.coords(hi));
        for z in lo[2]..=hi[2] {
            for y in lo[1]..=hi[1] {
                let row = self.cell_index([lo[0], y, z]);
                let (a, b) = (
                    self.starts[row] as usize,
                    self.starts[row + hi[0] - lo[0] + 1] as usize,
                );
                for &i in &self.order[a..b] {
                    if !f(i as usize) {
                        return false;
                    }
                }
            }
        }
        true
    }
}

/// The ground-truth object prepared for success tests: its mesh in parry's BVH for the approach
/// rays, the dense surface samples (with their triangles and handle flags) for the closing and
/// the contacts, and the grip polylines.
pub struct TrueMesh {
    params: ValidSuccessParams,
    trimesh: TriMesh,
    samples: Vec<Point3<f64>>,
    sample_triangles: Vec<u32>,
    sample_handle: Vec<bool>,
    cloud: ClosingCloud,
    grid: SampleGrid,
    grip: Vec<Vec<Point3<f64>>>,
}

impl std::fmt::Debug for TrueMesh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TrueMesh")
            .field("params", &self.params)
            .field("samples", &self.samples.len())
            .field("grip", &self.grip)
            .finish()
    }
}

/// The outcome of the success test of one grasp, with every criterion reported.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspOutcome {
    /// No part of the open hand passed through the mesh on its way to the pose.
    pub approach_clear: bool,
    /// The closing simulation against the dense samples of the true mesh.
    pub closing: Closing,
    /// Finger 3 and at least one of fingers 1/2 touch the object after closing.
    pub fingers_touch: bool,
    /// Number of surface samples within the contact distance of the palm disc.
    pub palm_contacts: usize,
    /// Every contact (finger points and palm) is on handle triangles (true when there is none).
    pub contacts_on_handle: bool,
    /// The grasp's reference point: the centroid of the finger points in contact, or the palm
    /// centre when none is (world frame).
    pub grasp_point: Point3<f64>,
    /// The nearest point of the grip polylines to [`GraspOutcome::grasp_point`] (`None` for a
    /// handleless object).
    pub grip_point: Option<Point3<f64>>,
    /// The unit grip axis there (`None` for a handleless object).
    pub grip_axis: Option<Vector3<f64>>,
    /// Angle between the closing direction (palm `+y`) and the grip axis, radians in
    /// `[0, π/2]`.
    pub closing_angle: Option<f64>,
    /// Angle between the approach direction (palm `+z`) and the grip axis, radians in
    /// `[0, π/2]`.
    pub approach_angle: Option<f64>,
    /// The smaller of the two slacks `τ − |angle − π/2|` (radians; non-negative iff both
    /// directions pass the axis test).
    pub margin: Option<f64>,
    /// All criteria hold.
    pub success: bool,
}

impl TrueMesh {
    /// Prepares `object` for success tests. Errors: parry rejecting the mesh, more samples than
    /// `max_samples`.
    pub fn new(object: &GraspObject, params: ValidSuccessParams) -> Result<TrueMesh, EnvError> {
        let mesh = &object.mesh;
        let nt = mesh.triangles().len();
        let trimesh = parry_trimesh(mesh)?;
        let h = params.sample_spacing();
        let fans: Vec<Fan> = (0..nt).map(|t| Fan::new(mesh.triangle(t), h)).collect();
        let total = fans
            .iter()
            .try_fold(0usize, |acc, f| acc.checked_add(f.count()));
        let total = match total {
            Some(n) if n <= params.max_samples() => n,
            _ => {
                return Err(EnvError::param(
                    "sample_spacing",
                    h,
                    format!(
                        "the mesh needs more than max_samples = {} surface samples",
                        params.max_samples()
                    ),
                ));
            }
        };
        let mut samples = Vec::with_capacity(total);
        let mut sample_triangles = Vec::with_capacity(total);
        for (t, fan) in fans.iter().enumerate() {
            fan.push_samples(&mut samples);
            sample_triangles.resize(samples.len(), t as u32);
        }
        debug_assert_eq!(samples.len(), total);
        let sample_handle = sample_triangles
            .iter()
            .map(|&t| object.handle[t as usize])
            .collect();
        let cloud = ClosingCloud::new(&samples)?;
        // Cells of 4h (6 mm by default, the hand's contact distance): a contact query visits
        // a few cells.
        let grid = SampleGrid::new(&samples, 4.0 * h);
        Ok(TrueMesh {
            params,
            trimesh,
            samples,
            sample_triangles,
            sample_handle,
            cloud,
            grid,
            grip: object.grip.clone(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &ValidSuccessParams {
        &self.params
    }

    /// The dense surface samples (world frame).
    pub fn samples(&self) -> &[Point3<f64>] {
        &self.samples
    }

    /// The triangle of each surface sample.
    pub fn sample_triangles(&self) -> &[u32] {
        &self.sample_triangles
    }

    /// Whether each surface sample lies on a handle triangle.
    pub fn sample_handle(&self) -> &[bool] {
        &self.sample_handle
    }

    /// The samples prepared for closing simulations.
    pub fn closing_cloud(&self) -> &ClosingCloud {
        &self.cloud
    }

    /// The grip polylines.
    pub fn grip(&self) -> &[Vec<Point3<f64>>] {
        &self.grip
    }

    /// Whether the object has a handle (a grip polyline).
    pub fn has_handle(&self) -> bool {
        !self.grip.is_empty()
    }

    /// The nearest point of the grip polylines to `p` and the unit tangent of its segment
    /// (`None` for a handleless object; a degenerate segment is skipped).
    pub fn grip_axis_near(&self, p: &Point3<f64>) -> Option<(Point3<f64>, Vector3<f64>)> {
        let mut best: Option<(f64, Point3<f64>, Vector3<f64>)> = None;
        for line in &self.grip {
            for w in line.windows(2) {
                let d = w[1] - w[0];
                let len2 = d.norm_squared();
                if len2 == 0.0 {
                    continue;
                }
                let t = ((p - w[0]).dot(&d) / len2).clamp(0.0, 1.0);
                let q = w[0] + t * d;
                let dist = (p - q).norm_squared();
                if best.is_none_or(|(b, _, _)| dist < b) {
                    best = Some((dist, q, d / len2.sqrt()));
                }
            }
        }
        best.map(|(_, q, a)| (q, a))
    }

    /// Whether the open hand at `spread` reached `pose` (world from palm) along its `+z` without
    /// passing through the mesh (see the module documentation). Errors: `spread` outside the
    /// hand's range.
    pub fn approach_clear(
        &self,
        hand: &BarrettHand,
        pose: &Isometry3<f64>,
        spread: f64,
    ) -> Result<bool, EnvError> {
        Ok(self.approach_clear_with(pose, &self.sweep_points(hand, spread)?))
    }

    /// The points of the open hand at `spread` (palm frame) whose backward rays the approach
    /// test casts: its centreline segments sampled at the sweep spacing, then the palm disc's
    /// centre and rings (see the module documentation). Errors: `spread` outside the hand's
    /// range.
    pub(crate) fn sweep_points(
        &self,
        hand: &BarrettHand,
        spread: f64,
    ) -> Result<Vec<Point3<f64>>, EnvError> {
        let s = self.params.sweep_spacing();
        let mut out = Vec::new();
        for [a, b] in open_hand_segments(hand, spread)? {
            let m = (((b - a).norm() / s).ceil() as usize).max(1);
            out.extend((0..=m).map(|i| a + (b - a) * (i as f64 / m as f64)));
        }
        let r = hand.palm().radius;
        let rings = ((r / s).ceil() as usize).max(1);
        out.push(Point3::origin());
        for k in 1..=rings {
            let rho = r * k as f64 / rings as f64;
            let n = ((2.0 * PI * rho / s).ceil() as usize).max(3);
            out.extend((0..n).map(|i| {
                let a = 2.0 * PI * i as f64 / n as f64;
                Point3::new(rho * a.cos(), rho * a.sin(), 0.0)
            }));
        }
        Ok(out)
    }

    /// [`TrueMesh::approach_clear`] with the hand's sweep points prepared once
    /// ([`TrueMesh::sweep_points`]): no backward ray from them, at `pose`, meets the mesh.
    pub(crate) fn approach_clear_with(&self, pose: &Isometry3<f64>, sweep: &[Point3<f64>]) -> bool {
        let back = pose * -Vector3::z();
        let dir = PVector::new(back.x as f32, back.y as f32, back.z as f32);
        !sweep.iter().any(|p| {
            let w = pose * p;
            let ray = Ray::new(PVector::new(w.x as f32, w.y as f32, w.z as f32), dir);
            CompositeShapeRef(&self.trimesh)
                .cast_local_ray(&ray, f32::MAX, false)
                .is_some()
        })
    }

    /// The success test of the grasp with the hand at `pose` (world from palm, e.g. from
    /// [`super::hand_pose`]) and `spread`: every criterion of the module documentation,
    /// evaluated in full whatever fails first. Deterministic. Errors: `spread` outside the
    /// hand's range.
    pub fn evaluate(
        &self,
        hand: &BarrettHand,
        pose: &Isometry3<f64>,
        spread: f64,
    ) -> Result<GraspOutcome, EnvError> {
        let approach_clear = self.approach_clear(hand, pose, spread)?;
        self.evaluate_after_approach(hand, pose, spread, approach_clear)
    }

    /// Whether the closing and approach directions of `pose` pass the axis test against some
    /// segment of the grip polylines: when they pass against none, the grasp fails whatever
    /// it touches (the axis is always taken on one of those segments).
    fn axes_can_pass(&self, pose: &Isometry3<f64>) -> bool {
        let tol = self.params.axis_tolerance();
        let (y, z) = (pose * Vector3::y(), pose * Vector3::z());
        // |angle − 90°| ≤ τ ⟺ |d · a| ≤ sin τ for unit d, a.
        let bound = tol.sin() * (1.0 + 1e-12);
        self.grip.iter().any(|line| {
            line.windows(2).any(|w| {
                (w[1] - w[0])
                    .try_normalize(0.0)
                    .is_some_and(|a| y.dot(&a).abs() <= bound && z.dot(&a).abs() <= bound)
            })
        })
    }

    /// The outcome of the grasp at `pose` where it can succeed, `None` where it provably
    /// cannot: a handleless object, no grip segment passing the axis test, or a colliding
    /// approach (`sweep` from [`TrueMesh::sweep_points`]). The expert's short cut, kept beside
    /// the criteria it must agree with.
    pub(crate) fn evaluate_if_feasible(
        &self,
        hand: &BarrettHand,
        pose: &Isometry3<f64>,
        spread: f64,
        sweep: &[Point3<f64>],
    ) -> Result<Option<GraspOutcome>, EnvError> {
        if !(self.has_handle() && self.axes_can_pass(pose) && self.approach_clear_with(pose, sweep))
        {
            return Ok(None);
        }
        self.evaluate_after_approach(hand, pose, spread, true)
            .map(Some)
    }

    /// [`TrueMesh::evaluate`] with the approach test's result given.
    fn evaluate_after_approach(
        &self,
        hand: &BarrettHand,
        pose: &Isometry3<f64>,
        spread: f64,
        approach_clear: bool,
    ) -> Result<GraspOutcome, EnvError> {
        let closing = hand.close(&self.cloud, pose, spread)?;
        let t = closing.finger_touches;
        let fingers_touch = t[2] && (t[0] || t[1]);
        let c = hand.params().contact_distance + CONTACT_SLACK;
        let points = hand.finger_points(spread, &closing.joints)?;
        let mut on_handle = true;
        let mut centroid = Vector3::zeros();
        let mut n_touching = 0usize;
        for k in (0..FINGER_POINTS).filter(|&k| closing.contacts[k]) {
            let w = pose * points[k];
            centroid += w.coords;
            n_touching += 1;
            if on_handle {
                on_handle = self.grid.visit(&w, c, |i| {
                    self.sample_handle[i] || (self.samples[i] - w).norm() > c
                });
            }
        }
        let palm = hand.palm();
        let centre = Point3::from(pose.translation.vector);
        let inv = pose.inverse();
        let mut palm_contacts = 0;
        // The disc's bounding box, widened by c: along world axis k the disc of normal n
        // extends R √(1 − n_k²) from its centre.
        let n = pose * Vector3::z();
        let half = n.map(|nk| palm.radius * (1.0 - nk * nk).max(0.0).sqrt() + c);
        self.grid
            .visit_box(&(centre - half), &(centre + half), |i| {
                if palm.distance(&(inv * self.samples[i])) <= c {
                    palm_contacts += 1;
                    on_handle &= self.sample_handle[i];
                }
                true
            });
        let grasp_point = if n_touching > 0 {
            Point3::from(centroid / n_touching as f64)
        } else {
            centre
        };
        let tol = self.params.axis_tolerance();
        let axis = self.grip_axis_near(&grasp_point);
        let angle = |d: Vector3<f64>, a: &Vector3<f64>| d.dot(a).abs().min(1.0).acos();
        let closing_dir = pose * Vector3::y();
        let approach_dir = pose * Vector3::z();
        let closing_angle = axis.map(|(_, a)| angle(closing_dir, &a));
        let approach_angle = axis.map(|(_, a)| angle(approach_dir, &a));
        let margin = closing_angle
            .zip(approach_angle)
            .map(|(x, y)| (tol - (x - PI / 2.0).abs()).min(tol - (y - PI / 2.0).abs()));
        let success = self.has_handle()
            && approach_clear
            && fingers_touch
            && on_handle
            && margin.is_some_and(|m| m >= 0.0);
        Ok(GraspOutcome {
            approach_clear,
            closing,
            fingers_touch,
            palm_contacts,
            contacts_on_handle: on_handle,
            grasp_point,
            grip_point: axis.map(|(q, _)| q),
            grip_axis: axis.map(|(_, a)| a),
            closing_angle,
            approach_angle,
            margin,
            success,
        })
    }
}

/// The centreline segments of the open hand (palm frame) at `spread`, following the hand's
/// conventions: per finger the knuckle link in the palm plane (fingers 1/2 from the spread axis
/// to the proximal joint, finger 3 from the palm's rim to its joint), the proximal link along
/// `+z` and the distal link bent inwards by the fixed bend.
pub(crate) fn open_hand_segments(
    hand: &BarrettHand,
    spread: f64,
) -> Result<[[Point3<f64>; 2]; 9], EnvError> {
    // Validates the spread with the hand's own check.
    hand.finger_points(spread, &[FingerJoints::default(); 3])?;
    let p = hand.params();
    let (sb, cb) = p.distal_bend.sin_cos();
    Ok(std::array::from_fn(|k| {
        let (f, part) = (k / 3, k % 3);
        let (joint, u) = hand.finger_base(f, spread);
        let distal = joint + p.proximal_length * Vector3::z();
        match part {
            // The knuckle links: fingers 1/2 from their spread axes (back along `u` by the
            // knuckle length), finger 3 from the palm's rim.
            0 if f < 2 => [joint - p.knuckle_length * u, joint],
            0 => [Point3::new(0.0, -p.palm_radius, 0.0), joint],
            1 => [joint, distal],
            _ => [
                distal,
                distal + p.distal_length * (cb * Vector3::z() - sb * u),
            ],
        }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grasp::hand::{HandParams, POINTS_PER_FINGER};

    /// Distance from `p` to the segment `[a, b]`.
    fn segment_distance(p: &Point3<f64>, [a, b]: &[Point3<f64>; 2]) -> f64 {
        let d = b - a;
        let t = ((p - a).dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
        (p - (a + t * d)).norm()
    }

    #[test]
    fn the_open_hand_segments_carry_the_hand_s_own_finger_points() {
        let hand = HandParams::default().check().unwrap();
        for spread in [0.0, 0.7, PI / 2.0, PI] {
            let segs = open_hand_segments(&hand, spread).unwrap();
            let pts = hand
                .finger_points(spread, &[FingerJoints::default(); 3])
                .unwrap();
            for (k, p) in pts.iter().enumerate() {
                let f = k / POINTS_PER_FINGER;
                let d = segs[3 * f..3 * f + 3]
                    .iter()
                    .map(|s| segment_distance(p, s))
                    .fold(f64::INFINITY, f64::min);
                assert!(d < 1e-12, "spread {spread}, point {k}: {d}");
            }
            // The fingertip ends the distal segment.
            for f in 0..3 {
                let tip = pts[f * POINTS_PER_FINGER + POINTS_PER_FINGER - 1];
                assert!((segs[3 * f + 2][1] - tip).norm() < 1e-12);
            }
        }
    }

    #[test]
    fn the_grid_visits_every_sample_within_the_radius() {
        let points: Vec<Point3<f64>> = (0..2000)
            .map(|i| {
                let t = i as f64;
                Point3::new(
                    (t * 0.618).fract() * 0.1,
                    (t * 0.414).fract() * 0.07,
                    (t * 0.732).fract() * 0.05 - 0.02,
                )
            })
            .collect();
        let grid = SampleGrid::new(&points, 0.006);
        for (centre, r) in [
            (Point3::new(0.05, 0.03, 0.0), 0.006),
            (Point3::new(0.0, 0.0, -0.02), 0.02),
            (Point3::new(0.2, 0.2, 0.2), 0.01),
            (Point3::new(0.05, 0.035, 0.005), 0.2),
        ] {
            let mut seen = Vec::new();
            assert!(grid.visit(&centre, r, |i| {
                seen.push(i);
                true
            }));
            let mut inside: Vec<usize> = seen
                .iter()
                .copied()
                .filter(|&i| (points[i] - centre).norm() <= r)
                .collect();
            inside.sort_unstable();
            let brute: Vec<usize> = (0..points.len())
                .filter(|&i| (points[i] - centre).norm() <= r)
                .collect();
            assert_eq!(inside, brute, "{centre} {r}");
            let mut dedup = seen.clone();
            dedup.sort_unstable();
            dedup.dedup();
            assert_eq!(dedup.len(), seen.len(), "a sample visited twice");
        }
    }
}
