//! The 3-step grasp MDP of paper §5.2 (docs/design.md §5, "Grasp"): per view of an object, the
//! processed cloud, the approach and closing of the hand at every (point, orientation), the
//! reward features R1 and R2, the state graphs the Markov field policies are defined on, the
//! explicit finite MDP for dynamic programming, and the episodic environment.
//!
//! # Views
//!
//! The camera protocol: `views` cameras (default 8) on a ring around the centre of the
//! object's bounding box, at 30° elevation and 0.8 m ([`DepthCamera::ring`]; view `k` at azimuth
//! `2πk/views`). A capture is processed in this order: voxel downsampling (the surface points,
//! the MDP's states), normals by local PCA over the downsampled points, oriented towards the
//! camera (outward), and the scatter descriptors over the downsampled points. The order keeps
//! the normals' patches at about three voxels: on the raw cloud, 10 neighbours at the sensor's
//! ~1.5 mm pixel footprint span a patch the size of the axial noise. The ground-truth handle
//! labels ride along for evaluation only. A view with no handle point is reported apart by the
//! protocol ([`GraspView::has_handle_points`]).
//!
//! # The MDP and its layered indexing
//!
//! With `P` points and `O` orientations (`o_k = kπ/O`, `k = 0..O`, over 180°):
//!
//! * `t = 0`: one start state. Actions `0..P` choose point `p` (approach along its normal);
//!   any action `≥ P` restarts.
//! * `t = 1`: state = point `p`. Actions `0..O` choose orientation `o` and pay `R1(p)`; any
//!   action `≥ O` restarts.
//! * `t = 2`: state = `(p, o)`. Action `0` closes the hand and pays `R2(p, o)`; any action
//!   `≥ 1` restarts.
//!
//! Restart pays 0 and ends the episode: we read "restart" as giving up on this attempt (the
//! robot goes back and a new episode starts), not as a jump back to `t = 0` within the
//! episode, which would make the horizon unbounded. Closing also ends the episode. The canonical
//! restart action of a state is its number of choices ([`GraspMdp::choices`]), and every larger
//! action index behaves like it (these are the padding of the finite MDP, below).
//!
//! State indices: the start is `0`; point `p` is `1 + p`; `(p, o)` is `1 + P + p·O + o`; after
//! the episode ends, the absorbing state `Done` is `1 + P + P·O`. `S = P·O + P + 2`. The `(p, o)`
//! pairs are indexed `p·O + o` everywhere (rewards, features, success flags, the product graph).
//!
//! A pair whose approach found no pose (the hand reaches the point without meeting the cloud,
//! see the approach module; it does not happen for points of the cloud) is kept as a state so
//! that the indexing stays regular, with no closing simulated: its collision features are those
//! of an empty closing (no contact) and closing there pays nothing, whatever reward is given for
//! it ([`GraspMdp::to_finite_mdp`], [`GraspEnv`]).
//!
//! # The approach's stop
//!
//! docs/design.md §5 stops the approach "when the palm or a finger point is within 5 mm of the
//! cloud". The closing counts a finger point as touching when a cloud point is within the
//! contact distance (6 mm, the fingers' modelled half-thickness), so a stop at 5 mm from the
//! points themselves would leave the hand touching before it closes — on a mug approached
//! over its handle, with the open fingertips touching the body behind it, and every such grasp
//! failing. We read the 5 mm as the gap between the cloud and the hand's modelled surface: the
//! approach stops when a finger point or the palm disc comes within
//! [`ValidGraspParams::approach_clearance`] = clearance + contact distance (11 mm) of the
//! cloud.
//!
//! # Features
//!
//! **R1** (per point): the descriptor `x = (λ₁, λ₂, λ₃)/r²`, the sorted eigenvalues of the
//! scatter matrix of the cloud points within the descriptor radius `r` (default 15 mm), made
//! dimensionless by `r²` (each lies in `[0, 1]`: the points are within `r` of the centre). Its
//! feature vector is the primal form of the quadratic kernel `k(x, y) = (1 + xᵀy)²`:
//! `φ₁(x) = (1, √2 x₁, √2 x₂, √2 x₃, x₁², x₂², x₃², √2 x₁x₂, √2 x₁x₃, √2 x₂x₃)`, so that
//! `φ₁(x)ᵀφ₁(y) = k(x, y)` exactly ([`R1_DIM`] = 10 entries, [`r1_features`]). The shape ratios
//! of [`ScatterDescriptor`] are left out: they are functions of the same eigenvalues (and
//! linearity + planarity + scattering = 1), while the paper names the eigenvalues.
//!
//! **R2** (per `(p, o)`): the 30 binary collision features `b` of the closing at the approach
//! pose (finger-major, base to tip, as [`BarrettHand::finger_points`]), then their complements
//! `1 − b`: `φ₂(b)ᵀφ₂(b′) = 30 − Hamming(b, b′)`, the Hamming kernel in primal form
//! ([`R2_DIM`] = 60 entries, [`r2_features`]).
//!
//! The closing runs against the view's downsampled surface points (the cloud the learner sees),
//! at the approach pose and the hand's spread.
//!
//! # Graphs (unit weights)
//!
//! * Points: the symmetric k-NN graph, k = 6, Euclidean ([`ValidCloudParams::knn_graph`]).
//! * Orientations: the symmetric angular k-NN graph, k = 2 (capped at `O − 1`). The metric is
//!   the angle between the *closing lines* of two orientations, `d(o, o′) = min(δ, π − δ)` with
//!   `δ = |o − o′| mod π`: computed as [`mrf_graph::Angular`] on the doubled angles `2o`, which
//!   is twice that and orders neighbours the same. So with 8 orientations 157.5° *is* a
//!   neighbour of 0°, and the graph is the cycle `0 ~ 1 ~ … ~ 7 ~ 0`. Why: the orientations
//!   cover 180° because a grasp is decided by the line along which the hand closes (finger 3
//!   against fingers 1/2); turning the hand by 180° closes along the same line from the other
//!   side. 157.5° closes along a line 22.5° from that of 0° — as near as 22.5° is — and the
//!   success test's tolerance (closing direction within ±22.5° of orthogonal to the grip axis)
//!   is blind to the side, so the two are as alike for the task as any adjacent pair. A linear
//!   metric would instead cut the cycle at 0°/157.5° and leave the two ends with one neighbour
//!   each.
//! * `(p, o)` at `t = 2`: the Cartesian product of the two, `(p, o) ~ (p′, o)` for
//!   neighbouring points and `(p, o) ~ (p, o′)` for neighbouring orientations, nodes `p·O + o`.
//!
//! # Parallelism and determinism
//!
//! The approaches and closings run in parallel over the points (rayon); every output is
//! collected in index order and no floating-point reduction crosses threads, so the MDP is the
//! same whatever the number of threads.

use std::f64::consts::{PI, SQRT_2};

use mrf_graph::{Angular, Graph, KnnGraphParams, Points};
use nalgebra::{Isometry3, Point3, Vector3};
use rand::Rng;
use rayon::prelude::*;
use rl_core::{Discrete, Env, FiniteMdp, Reward, RlError, Step};

use super::approach::{ApproachModel, ApproachScratch, DEFAULT_CLEARANCE};
use super::camera::{CameraParams, DepthCamera, ScanTarget, ValidCameraParams};
use super::cloud::{CloudParams, ScatterDescriptor, ValidCloudParams};
use super::hand::{BarrettHand, Closing, ClosingCloud, FINGER_POINTS, HandParams};
use super::mesh::{GraspObject, PointCloud};
use crate::error::EnvError;

/// Length of the R1 feature vector (the degree-≤2 monomials of 3 eigenvalues).
pub const R1_DIM: usize = 10;
/// Length of the R2 feature vector (30 collision features and their complements).
pub const R2_DIM: usize = 2 * FINGER_POINTS;

/// The R1 features of a descriptor: `φ₁(x)` for `x = eigenvalues / radius²`, the quadratic
/// kernel `(1 + xᵀy)²` in primal form (see the module documentation for the order).
pub fn r1_features(descriptor: &ScatterDescriptor, radius: f64) -> [f64; R1_DIM] {
    let [x1, x2, x3] = descriptor.eigenvalues.map(|l| l / (radius * radius));
    [
        1.0,
        SQRT_2 * x1,
        SQRT_2 * x2,
        SQRT_2 * x3,
        x1 * x1,
        x2 * x2,
        x3 * x3,
        SQRT_2 * x1 * x2,
        SQRT_2 * x1 * x3,
        SQRT_2 * x2 * x3,
    ]
}

/// The R2 features of 30 collision features: `(b, 1 − b)` as 0/1 numbers, the Hamming kernel in
/// primal form.
pub fn r2_features(contacts: &[bool; FINGER_POINTS]) -> [f64; R2_DIM] {
    std::array::from_fn(|k| {
        let b = contacts[k % FINGER_POINTS];
        if (k < FINGER_POINTS) == b { 1.0 } else { 0.0 }
    })
}

/// Parameters of the grasp MDP; [`GraspParams::check`] validates them.
///
/// Defaults (docs/design.md §5): the default camera, 8 views at 30° elevation and 0.8 m, the default
/// cloud processing (5 mm voxels, 10-NN normals, 15 mm descriptors, 6-NN graph), the Barrett
/// hand at spread 0, 8 orientations over 180° with an angular 2-NN graph, a 5 mm approach
/// clearance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspParams {
    camera: CameraParams,
    views: usize,
    elevation: f64,
    distance: f64,
    cloud: CloudParams,
    hand: HandParams,
    orientations: usize,
    orientation_k: usize,
    clearance: f64,
    spread: f64,
}

impl Default for GraspParams {
    fn default() -> Self {
        GraspParams {
            camera: CameraParams::default(),
            views: 8,
            elevation: 30f64.to_radians(),
            distance: 0.8,
            cloud: CloudParams::default(),
            hand: HandParams::default(),
            orientations: 8,
            orientation_k: 2,
            clearance: DEFAULT_CLEARANCE,
            spread: 0.0,
        }
    }
}

impl GraspParams {
    /// The defaults (see the type's documentation).
    pub fn new() -> GraspParams {
        GraspParams::default()
    }

    /// The depth camera.
    pub fn camera(mut self, camera: CameraParams) -> GraspParams {
        self.camera = camera;
        self
    }

    /// Number of views on the ring around the object.
    pub fn views(mut self, n: usize) -> GraspParams {
        self.views = n;
        self
    }

    /// Elevation of the views above the horizontal plane, radians.
    pub fn elevation(mut self, radians: f64) -> GraspParams {
        self.elevation = radians;
        self
    }

    /// Distance of the cameras from the object's centre, metres.
    pub fn distance(mut self, metres: f64) -> GraspParams {
        self.distance = metres;
        self
    }

    /// The cloud processing.
    pub fn cloud(mut self, cloud: CloudParams) -> GraspParams {
        self.cloud = cloud;
        self
    }

    /// The hand.
    pub fn hand(mut self, hand: HandParams) -> GraspParams {
        self.hand = hand;
        self
    }

    /// Number of hand orientations about the approach axis, evenly over 180°.
    pub fn orientations(mut self, n: usize) -> GraspParams {
        self.orientations = n;
        self
    }

    /// Neighbours per orientation in the angular k-NN graph (capped at `orientations − 1`).
    pub fn orientation_k(mut self, k: usize) -> GraspParams {
        self.orientation_k = k;
        self
    }

    /// Gap between the hand and the cloud at which the approach stops, metres (docs/design.md §5:
    /// 5 mm). The hand's volume is modelled, as in the closing and the success test, by the
    /// balls of the contact distance around its finger points and the slab of the contact
    /// distance about the palm disc, so the approach stops when a finger point or the palm disc
    /// comes within `clearance + contact_distance` of the cloud (see
    /// [`ValidGraspParams::approach_clearance`]).
    pub fn clearance(mut self, metres: f64) -> GraspParams {
        self.clearance = metres;
        self
    }

    /// Spread of fingers 1 and 2, radians.
    pub fn spread(mut self, radians: f64) -> GraspParams {
        self.spread = radians;
        self
    }

    /// Checks the parts (camera, cloud, hand) and: at least one view, an elevation in
    /// `[−π/2, π/2]`, a finite positive distance, at least one orientation, `orientation_k ≥ 1`,
    /// a finite non-negative clearance, a spread within the hand's range.
    pub fn check(self) -> Result<ValidGraspParams, EnvError> {
        let camera = self.camera.check()?;
        let cloud = self.cloud.check()?;
        let hand = self.hand.check()?;
        if !(self.clearance.is_finite() && self.clearance >= 0.0) {
            return Err(EnvError::param(
                "clearance",
                self.clearance,
                "must be finite and non-negative",
            ));
        }
        if self.views == 0 {
            return Err(EnvError::param("views", 0, "at least one view"));
        }
        if !(self.elevation.is_finite() && self.elevation.abs() <= PI / 2.0) {
            return Err(EnvError::param(
                "elevation",
                self.elevation,
                "must lie in [−π/2, π/2]",
            ));
        }
        if !(self.distance.is_finite() && self.distance > 0.0) {
            return Err(EnvError::param(
                "distance",
                self.distance,
                "must be finite and positive",
            ));
        }
        if self.orientations == 0 {
            return Err(EnvError::param("orientations", 0, "at least one"));
        }
        if self.orientation_k == 0 {
            return Err(EnvError::param(
                "orientation_k",
                0,
                "at least one neighbour",
            ));
        }
        // The approach model checks the clearance and the spread.
        let approach = ApproachModel::new(
            &hand,
            self.spread,
            self.clearance + hand.params().contact_distance,
        )?;
        Ok(ValidGraspParams {
            camera,
            views: self.views,
            elevation: self.elevation,
            distance: self.distance,
            cloud,
            hand,
            orientations: self.orientations,
            orientation_k: self.orientation_k.min(self.orientations - 1),
            clearance: self.clearance,
            spread: self.spread,
            approach,
        })
    }
}

/// Checked [`GraspParams`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidGraspParams {
    camera: ValidCameraParams,
    views: usize,
    elevation: f64,
    distance: f64,
    cloud: ValidCloudParams,
    hand: BarrettHand,
    orientations: usize,
    orientation_k: usize,
    clearance: f64,
    spread: f64,
    approach: ApproachModel,
}

impl ValidGraspParams {
    /// The camera.
    pub fn camera(&self) -> &ValidCameraParams {
        &self.camera
    }

    /// Number of views.
    pub fn views(&self) -> usize {
        self.views
    }

    /// Elevation of the views, radians.
    pub fn elevation(&self) -> f64 {
        self.elevation
    }

    /// Distance of the cameras, metres.
    pub fn distance(&self) -> f64 {
        self.distance
    }

    /// The cloud processing.
    pub fn cloud(&self) -> &ValidCloudParams {
        &self.cloud
    }

    /// The hand.
    pub fn hand(&self) -> &BarrettHand {
        &self.hand
    }

    /// Number of orientations `O`.
    pub fn num_orientations(&self) -> usize {
        self.orientations
    }

    /// Orientation `k`: `kπ/O` radians.
    pub fn orientation(&self, k: usize) -> f64 {
        k as f64 * PI / self.orientations as f64
    }

    /// All orientations, `kπ/O` for `k = 0..O`.
    pub fn orientation_angles(&self) -> Vec<f64> {
        (0..self.orientations)
            .map(|k| self.orientation(k))
            .collect()
    }

    /// Neighbours per orientation in the angular graph (after the cap at `O − 1`).
    pub fn orientation_k(&self) -> usize {
        self.orientation_k
    }

    /// Approach clearance: the gap between the hand's modelled surface and the cloud at the
    /// stop, metres.
    pub fn clearance(&self) -> f64 {
        self.clearance
    }

    /// The distance between the finger points or the palm disc and the nearest cloud point at
    /// the approach's stop: the clearance plus the hand's contact distance (the hand's modelled
    /// thickness). Stopping any closer would leave the hand touching the cloud, by the closing's
    /// own contact rule, before it starts to close.
    pub fn approach_clearance(&self) -> f64 {
        self.clearance + self.hand.params().contact_distance
    }

    /// Spread, radians.
    pub fn spread(&self) -> f64 {
        self.spread
    }

    /// The cameras of the protocol, on a ring around the centre of `object`'s bounding box.
    pub fn cameras(&self, object: &GraspObject) -> Result<Vec<DepthCamera>, EnvError> {
        let (lo, hi) = object.mesh.bounding_box();
        DepthCamera::ring(
            self.camera,
            nalgebra::center(&lo, &hi),
            self.views,
            self.elevation,
            self.distance,
        )
    }
}

/// One view's processed cloud: the surface points (downsampled), their outward normals and
/// scatter descriptors, and for evaluation only their mesh triangles and ground-truth handle
/// labels. Built by [`GraspView::capture`] or [`GraspView::from_cloud`].
#[derive(Debug, Clone, PartialEq)]
pub struct GraspView {
    points: Vec<Point3<f64>>,
    normals: Vec<Vector3<f64>>,
    descriptors: Vec<ScatterDescriptor>,
    triangles: Vec<u32>,
    handle: Vec<bool>,
    viewpoint: Point3<f64>,
}

impl GraspView {
    /// Captures view `view` (`0..views`) of `object` with the protocol's camera and processes
    /// it ([`GraspView::from_cloud`]). Errors: a view index out of range, a mesh parry rejects,
    /// a capture too small to process.
    pub fn capture<R: Rng + ?Sized>(
        object: &GraspObject,
        view: usize,
        params: &ValidGraspParams,
        rng: &mut R,
    ) -> Result<GraspView, EnvError> {
        let cameras = params.cameras(object)?;
        let camera = cameras.get(view).ok_or_else(|| {
            EnvError::param(
                "view",
                view,
                format!("out of range ({} views)", cameras.len()),
            )
        })?;
        let target = ScanTarget::from_object(object)?;
        GraspView::from_cloud(&camera.capture(&target, rng), camera.position(), params)
    }

    /// Every view of the protocol, in order (the mesh prepared once; the captures draw from
    /// `rng` in view order).
    pub fn capture_all<R: Rng + ?Sized>(
        object: &GraspObject,
        params: &ValidGraspParams,
        rng: &mut R,
    ) -> Result<Vec<GraspView>, EnvError> {
        let target = ScanTarget::from_object(object)?;
        params
            .cameras(object)?
            .iter()
            .map(|camera| {
                GraspView::from_cloud(&camera.capture(&target, rng), camera.position(), params)
            })
            .collect()
    }

    /// Processes a raw cloud seen from `viewpoint` (the camera centre): voxel downsampling,
    /// normals oriented towards the viewpoint, descriptors (its own normals, if any, are
    /// replaced). Errors: per-point fields of different lengths, fewer than 3 points after
    /// downsampling, a non-finite point or viewpoint.
    pub fn from_cloud(
        cloud: &PointCloud,
        viewpoint: Point3<f64>,
        params: &ValidGraspParams,
    ) -> Result<GraspView, EnvError> {
        let n = cloud.len();
        if cloud.triangles.len() != n || cloud.handle.len() != n {
            return Err(EnvError::param(
                "cloud",
                format!(
                    "{n} points, {} triangles, {} labels",
                    cloud.triangles.len(),
                    cloud.handle.len()
                ),
                "one triangle and one label per point",
            ));
        }
        if let Some(i) = cloud
            .points
            .iter()
            .position(|p| !p.coords.iter().all(|x| x.is_finite()))
        {
            return Err(EnvError::param(
                "cloud",
                format!("{} at index {i}", cloud.points[i]),
                "points must be finite",
            ));
        }
        let cp = params.cloud();
        // `estimate_normals` replaces whatever normals the capture carried.
        let mut down = cp.downsample(cloud);
        cp.estimate_normals(&mut down, viewpoint)?;
        let descriptors = cp.descriptors(&down.points)?;
        let normals = down.normals.take().expect("estimated above");
        Ok(GraspView {
            points: down.points,
            normals,
            descriptors,
            triangles: down.triangles,
            handle: down.handle,
            viewpoint,
        })
    }

    /// Number of surface points `P`.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the view has no point.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The surface points (world frame).
    pub fn points(&self) -> &[Point3<f64>] {
        &self.points
    }

    /// The outward unit normals (towards the camera).
    pub fn normals(&self) -> &[Vector3<f64>] {
        &self.normals
    }

    /// The scatter descriptors.
    pub fn descriptors(&self) -> &[ScatterDescriptor] {
        &self.descriptors
    }

    /// The mesh triangle each point lies on (evaluation only).
    pub fn triangles(&self) -> &[u32] {
        &self.triangles
    }

    /// Ground truth: the point lies on the handle (evaluation only; learners never see it).
    pub fn handle(&self) -> &[bool] {
        &self.handle
    }

    /// Whether any handle point is visible (a view without is reported apart).
    pub fn has_handle_points(&self) -> bool {
        self.handle.iter().any(|&h| h)
    }

    /// The camera centre the view was taken from.
    pub fn viewpoint(&self) -> Point3<f64> {
        self.viewpoint
    }
}

/// A state of the grasp MDP (see the module documentation for its index).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GraspState {
    /// `t = 0`: the one start state.
    Start,
    /// `t = 1`: a point was chosen.
    Point(usize),
    /// `t = 2`: a point and an orientation were chosen.
    Pose {
        /// The point.
        point: usize,
        /// The orientation.
        orientation: usize,
    },
    /// The episode has ended (absorbing, pays nothing).
    Done,
}

/// Everything the learners need about one view: approach poses, closings, features, graphs.
/// Built by [`GraspMdp::build`]; see the module documentation for the indexing.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspMdp {
    n_points: usize,
    orientations: Vec<f64>,
    poses: Vec<Option<Isometry3<f64>>>,
    closings: Vec<Option<Closing>>,
    r1: Vec<f64>,
    r2: Vec<f64>,
    point_graph: Graph,
    orientation_graph: Graph,
    product_graph: Graph,
}

impl GraspMdp {
    /// Builds the MDP of `view`: for every point and orientation the approach pose (along the
    /// point's normal) and the closing against the view's points there, the R1 and R2 feature
    /// tables and the three graphs. Parallel over the points, deterministic. Errors: a view
    /// with fewer than `graph_k + 1` points (the point graph), a failure of the k-d tree build.
    pub fn build(view: &GraspView, params: &ValidGraspParams) -> Result<GraspMdp, EnvError> {
        let n_points = view.len();
        let point_graph = params.cloud().knn_graph(view.points())?;
        let cloud = ClosingCloud::new(view.points())?;
        let orientations = params.orientation_angles();
        let n_o = orientations.len();
        let hand = params.hand();
        let spread = params.spread();
        // Written in place, one chunk of O pairs per point.
        let mut poses = vec![None; n_points * n_o];
        let mut closings = vec![None; n_points * n_o];
        poses
            .par_chunks_mut(n_o)
            .zip(closings.par_chunks_mut(n_o))
            .zip(view.points().par_iter().zip(view.normals()))
            .try_for_each_init(
                ApproachScratch::default,
                |scratch, ((poses, closings), (p, n))| {
                    params.approach.poses(
                        cloud.coordinates(),
                        p,
                        n,
                        &orientations,
                        scratch,
                        poses,
                    )?;
                    for (pose, closing) in poses.iter().zip(closings.iter_mut()) {
                        if let Some(pose) = pose {
                            *closing = Some(hand.close(&cloud, pose, spread)?);
                        }
                    }
                    Ok::<(), EnvError>(())
                },
            )?;
        let radius = params.cloud().descriptor_radius();
        let r1 = view
            .descriptors()
            .iter()
            .flat_map(|d| r1_features(d, radius))
            .collect();
        let r2 = closings
            .iter()
            .flat_map(|c| r2_features(&c.map_or([false; FINGER_POINTS], |c| c.contacts)))
            .collect();
        let orientation_graph = orientation_graph(&orientations, params.orientation_k())?;
        let product_graph = product_graph(&point_graph, &orientation_graph)?;
        Ok(GraspMdp {
            n_points,
            orientations,
            poses,
            closings,
            r1,
            r2,
            point_graph,
            orientation_graph,
            product_graph,
        })
    }

    /// Number of points `P`.
    pub fn num_points(&self) -> usize {
        self.n_points
    }

    /// Number of orientations `O`.
    pub fn num_orientations(&self) -> usize {
        self.orientations.len()
    }

    /// The orientation angles, radians.
    pub fn orientations(&self) -> &[f64] {
        &self.orientations
    }

    /// Index `p·O + o` of a `(point, orientation)` pair.
    ///
    /// # Panics
    /// If `o ≥ O` or `p ≥ P`, like slice indexing.
    pub fn pair(&self, p: usize, o: usize) -> usize {
        assert!(
            p < self.n_points && o < self.orientations.len(),
            "({p}, {o}) out of range"
        );
        p * self.orientations.len() + o
    }

    /// Every pair's approach pose, indexed `p·O + o` (the input of
    /// [`expert_labels`](super::expert_labels)).
    pub fn poses(&self) -> &[Option<Isometry3<f64>>] {
        &self.poses
    }

    /// The approach pose of `(p, o)` (world from palm), `None` where the approach found none.
    ///
    /// # Panics
    /// If out of range.
    pub fn pose(&self, p: usize, o: usize) -> Option<&Isometry3<f64>> {
        self.poses[self.pair(p, o)].as_ref()
    }

    /// The closing at the approach pose of `(p, o)`, `None` where the approach found no pose.
    ///
    /// # Panics
    /// If out of range.
    pub fn closing(&self, p: usize, o: usize) -> Option<&Closing> {
        self.closings[self.pair(p, o)].as_ref()
    }

    /// Whether `(p, o)` has an approach pose.
    ///
    /// # Panics
    /// If out of range.
    pub fn approach_ok(&self, p: usize, o: usize) -> bool {
        self.poses[self.pair(p, o)].is_some()
    }

    /// The 30 collision features of `(p, o)` (none set where the approach found no pose).
    ///
    /// # Panics
    /// If out of range.
    pub fn contacts(&self, p: usize, o: usize) -> [bool; FINGER_POINTS] {
        self.closing(p, o)
            .map_or([false; FINGER_POINTS], |c| c.contacts)
    }

    /// The R1 features of point `p` ([`R1_DIM`] numbers).
    ///
    /// # Panics
    /// If out of range.
    pub fn r1_features(&self, p: usize) -> &[f64] {
        &self.r1[p * R1_DIM..(p + 1) * R1_DIM]
    }

    /// All R1 features, row-major `P × R1_DIM`.
    pub fn r1_table(&self) -> &[f64] {
        &self.r1
    }

    /// The R2 features of `(p, o)` ([`R2_DIM`] numbers).
    ///
    /// # Panics
    /// If out of range.
    pub fn r2_features(&self, p: usize, o: usize) -> &[f64] {
        let k = self.pair(p, o);
        &self.r2[k * R2_DIM..(k + 1) * R2_DIM]
    }

    /// All R2 features, row-major `(P·O) × R2_DIM`, rows `p·O + o`.
    pub fn r2_table(&self) -> &[f64] {
        &self.r2
    }

    /// The k-NN graph over the points.
    pub fn point_graph(&self) -> &Graph {
        &self.point_graph
    }

    /// The angular k-NN graph over the orientations.
    pub fn orientation_graph(&self) -> &Graph {
        &self.orientation_graph
    }

    /// The Cartesian product graph over the `(p, o)` pairs (nodes `p·O + o`).
    pub fn product_graph(&self) -> &Graph {
        &self.product_graph
    }

    /// Number of states `S = P·O + P + 2`.
    pub fn num_states(&self) -> usize {
        self.n_points * self.orientations.len() + self.n_points + 2
    }

    /// Number of actions `A = max(P, O, 1) + 1` (the most choices of any state, plus restart).
    pub fn num_actions(&self) -> usize {
        self.n_points.max(self.orientations.len()) + 1
    }

    /// Number of choices in `state` (`P`, `O`, 1 or 0); this action index and every larger one
    /// restart.
    pub fn choices(&self, state: GraspState) -> usize {
        match state {
            GraspState::Start => self.n_points,
            GraspState::Point(_) => self.orientations.len(),
            GraspState::Pose { .. } => 1,
            GraspState::Done => 0,
        }
    }

    /// The index of `state`. Errors: a point or orientation out of range.
    pub fn state_index(&self, state: GraspState) -> Result<usize, EnvError> {
        let (np, no) = (self.n_points, self.orientations.len());
        let in_range = match state {
            GraspState::Point(p) => p < np,
            GraspState::Pose { point, orientation } => point < np && orientation < no,
            GraspState::Start | GraspState::Done => true,
        };
        if !in_range {
            return Err(EnvError::param(
                "state",
                format!("{state:?}"),
                format!("out of range ({np} points, {no} orientations)"),
            ));
        }
        Ok(layered_index(np, no, state))
    }

    /// The state of index `index`. Errors: `index ≥ S`.
    pub fn state(&self, index: usize) -> Result<GraspState, EnvError> {
        let (np, no) = (self.n_points, self.orientations.len());
        match index {
            0 => Ok(GraspState::Start),
            i if i <= np => Ok(GraspState::Point(i - 1)),
            i if i <= np + np * no => {
                let k = i - 1 - np;
                Ok(GraspState::Pose {
                    point: k / no,
                    orientation: k % no,
                })
            }
            i if i == 1 + np + np * no => Ok(GraspState::Done),
            _ => Err(EnvError::param(
                "index",
                index,
                format!("out of range ({} states)", self.num_states()),
            )),
        }
    }

    /// The explicit finite MDP: the states and actions of the module documentation, horizon 3,
    /// γ = 1, starting in the start state, with `r1[p]` paid for choosing an orientation at
    /// point `p` and `r2[p·O + o]` for closing at `(p, o)` (0 where the approach found no
    /// pose); everything else pays 0. Every transition is deterministic; `Done` is absorbing.
    ///
    /// Padding: `FiniteMdp` has one action count `A` for all states, so states with fewer
    /// choices have padded actions, which behave exactly as restart (to `Done`, reward 0).
    /// The tables have `S·A ≈ P²·O` rows: exact dynamic programming on this form is for small
    /// views (a few hundred points); the structure itself is in the accessors.
    ///
    /// Errors: `r1` not of length `P`, `r2` not of length `P·O`, a non-finite reward.
    pub fn to_finite_mdp(&self, r1: &[f64], r2: &[f64]) -> Result<FiniteMdp, EnvError> {
        let (np, no) = (self.n_points, self.orientations.len());
        check_rewards("r1", r1, np)?;
        check_rewards("r2", r2, np * no)?;
        let (s_count, a_count) = (self.num_states(), self.num_actions());
        let done = s_count - 1;
        let mut reward = vec![0.0; s_count * a_count];
        let mut builder = FiniteMdp::builder(s_count, a_count)
            .gamma(1.0)
            .horizon(3)
            .init({
                let mut d0 = vec![0.0; s_count];
                d0[0] = 1.0;
                d0
            });
        for s in 0..s_count {
            let state = self.state(s)?;
            for a in 0..a_count {
                let (next, r) = match state {
                    GraspState::Start if a < np => (1 + a, 0.0),
                    GraspState::Point(p) if a < no => (1 + np + p * no + a, r1[p]),
                    GraspState::Pose { point, orientation } if a == 0 => {
                        let k = point * no + orientation;
                        (done, if self.poses[k].is_some() { r2[k] } else { 0.0 })
                    }
                    _ => (done, 0.0),
                };
                builder = builder.transition(s, a, next, 1.0);
                reward[s * a_count + a] = r;
            }
        }
        Ok(builder.reward(Reward::StateAction(reward)).build()?)
    }
}

fn check_rewards(name: &'static str, r: &[f64], n: usize) -> Result<(), EnvError> {
    if r.len() != n {
        return Err(EnvError::param(
            name,
            r.len(),
            format!("one reward per entry ({n} expected)"),
        ));
    }
    if let Some(i) = r.iter().position(|x| !x.is_finite()) {
        return Err(EnvError::param(
            name,
            format!("{} at index {i}", r[i]),
            "rewards must be finite",
        ));
    }
    Ok(())
}

/// The angular k-NN graph over orientations spanning 180°: neighbours by the angle between
/// closing lines (the [`Angular`] metric on doubled angles; see the module documentation).
fn orientation_graph(orientations: &[f64], k: usize) -> Result<Graph, EnvError> {
    if orientations.len() < 2 || k == 0 {
        return Ok(Graph::empty(orientations.len())?);
    }
    let doubled: Vec<f64> = orientations.iter().map(|o| 2.0 * o).collect();
    Ok(KnnGraphParams::new(k)
        .check()?
        .build(Points::new(&doubled, 1)?, &Angular)?)
}

/// The Cartesian product of a point graph and an orientation graph, nodes `p·O + o`.
fn product_graph(points: &Graph, orientations: &Graph) -> Result<Graph, EnvError> {
    let (np, no) = (points.num_nodes(), orientations.num_nodes());
    let mut edges = Vec::with_capacity(points.num_edges() * no + orientations.num_edges() * np);
    for (p, q, w) in points.edges() {
        for o in 0..no as u32 {
            edges.push((p * no as u32 + o, q * no as u32 + o, w));
        }
    }
    for p in 0..np as u32 {
        for (o, o2, w) in orientations.edges() {
            edges.push((p * no as u32 + o, p * no as u32 + o2, w));
        }
    }
    Ok(Graph::from_edges(np * no, &edges)?)
}

/// The grasp MDP as an episodic environment with the task's reward: observations are state
/// indices (as [`GraspMdp::state_index`]), actions as in the module documentation, and closing
/// at `(p, o)` pays 1 where the grasp succeeds (`success[p·O + o]`, judged on the true mesh)
/// and the approach found a pose, 0 otherwise; nothing else pays. Closing or restarting ends
/// the episode (`terminated`), observed as the `Done` state.
///
/// Seeding: an episode is deterministic given the actions (the view and its MDP are fixed), so
/// the environment draws nothing and `reset(Some(seed))` and `reset(None)` start the same
/// episode — which meets the seeding convention of [`Env`] (equal seeds, equal episodes).
#[derive(Debug, Clone, PartialEq)]
pub struct GraspEnv {
    n_points: usize,
    n_orientations: usize,
    reward: Vec<f64>,
    obs_space: Discrete,
    action_space: Discrete,
    state: Option<GraspState>,
}

impl GraspEnv {
    /// The environment of `mdp` with the success flags `success` (one per `(p, o)`, index
    /// `p·O + o`). Errors: `success` of another length.
    pub fn new(mdp: &GraspMdp, success: &[bool]) -> Result<GraspEnv, EnvError> {
        let pairs = mdp.num_points() * mdp.num_orientations();
        if success.len() != pairs {
            return Err(EnvError::param(
                "success",
                success.len(),
                format!("one flag per (point, orientation) ({pairs} expected)"),
            ));
        }
        let reward = success
            .iter()
            .zip(&mdp.poses)
            .map(|(&s, pose)| if s && pose.is_some() { 1.0 } else { 0.0 })
            .collect();
        Ok(GraspEnv {
            n_points: mdp.num_points(),
            n_orientations: mdp.num_orientations(),
            reward,
            obs_space: Discrete::new(mdp.num_states())?,
            action_space: Discrete::new(mdp.num_actions())?,
            state: None,
        })
    }

    /// The current state, if an episode is running.
    pub fn state(&self) -> Option<GraspState> {
        self.state
    }

    fn index(&self, s: GraspState) -> usize {
        layered_index(self.n_points, self.n_orientations, s)
    }
}

/// The layered index of a state (module documentation), with `np` points and `no`
/// orientations; the caller keeps the state in range.
fn layered_index(np: usize, no: usize, s: GraspState) -> usize {
    match s {
        GraspState::Start => 0,
        GraspState::Point(p) => 1 + p,
        GraspState::Pose { point, orientation } => 1 + np + point * no + orientation,
        GraspState::Done => 1 + np + np * no,
    }
}

impl Env for GraspEnv {
    type Obs = usize;
    type Action = usize;
    type Info = ();
    type ObsSpace = Discrete;
    type ActionSpace = Discrete;

    fn observation_space(&self) -> &Discrete {
        &self.obs_space
    }

    fn action_space(&self) -> &Discrete {
        &self.action_space
    }

    fn reset(&mut self, _seed: Option<u64>) -> (usize, ()) {
        self.state = Some(GraspState::Start);
        (0, ())
    }

    fn step(&mut self, action: &usize) -> Result<Step<usize, ()>, RlError> {
        let state = self.state.ok_or(RlError::NeedsReset(
            "before reset or after the episode ended",
        ))?;
        let a = *action;
        if a >= self.action_space.n() {
            return Err(RlError::InvalidAction {
                reason: format!("action {a} ≥ {} actions", self.action_space.n()),
            });
        }
        let (next, reward) = match state {
            GraspState::Start if a < self.n_points => (GraspState::Point(a), 0.0),
            GraspState::Point(point) if a < self.n_orientations => (
                GraspState::Pose {
                    point,
                    orientation: a,
                },
                0.0,
            ),
            GraspState::Pose { point, orientation } if a == 0 => (
                GraspState::Done,
                self.reward[point * self.n_orientations + orientation],
            ),
            _ => (GraspState::Done, 0.0),
        };
        let terminated = next == GraspState::Done;
        self.state = (!terminated).then_some(next);
        Ok(Step {
            obs: self.index(next),
            reward,
            terminated,
            truncated: false,
            info: (),
        })
    }
}
