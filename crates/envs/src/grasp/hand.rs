//! The Barrett hand (docs/design.md §5, paper §5.2): kinematics, the 30 finger points, the palm disc,
//! hand poses from an approach, and the closing simulation against a point cloud that yields
//! the 30 binary collision features of the grasp MDP's reward R2.
//!
//! # The palm frame and the choices the published numbers leave open
//!
//! Origin at the centre of the palm face, `+z` the approach direction (the fingers point along
//! `+z` when the hand is open), `+y` from the spread axes towards where fingers 1 and 2 stand at
//! spread 0, `x = y × z`. Lengths are in metres, angles in radians.
//!
//! * **Spread.** The spread axes of fingers 1 and 2 are parallel to `z` through `(±25, 0, 0)` mm.
//!   Each carries a 50 mm knuckle link in the palm plane whose outward direction is
//!   `u₁ = (sin s, cos s, 0)` for finger 1 (at `x = +25` mm) and `u₂ = (−sin s, cos s, 0)` for
//!   finger 2, so the two turn symmetrically. The proximal joint sits at the knuckle link's end,
//!   in the palm plane: `(±25 mm, 0, 0) + 50 mm · uᵢ`. Finger 3 is fixed: its proximal joint is at
//!   `(0, −50, 0)` mm and its outward direction is `u₃ = (0, −1, 0)`. Hence spread 0 puts fingers
//!   1 and 2 side by side at `y = +50` mm, both opposing finger 3 at `y = −50` mm (the default
//!   grasp of docs/design.md §5); spread 90° makes fingers 1 and 2 oppose each other; spread 180°
//!   brings them beside finger 3. The joints lie in the palm plane: the real knuckles stand a
//!   little above the palm face, a few millimetres we leave out rather than guess.
//! * **Closing direction.** Every finger closes inwards, in the plane spanned by `z` and its
//!   `uᵢ` through its proximal joint: a link at angle `ψ` from `+z` points along
//!   `cos ψ · z − sin ψ · uᵢ`, so closing moves the fingertips towards the palm's axis and the
//!   opposing finger(s).
//! * **Joint angles.** The proximal link is at angle `θ ∈ [0, 140°]` (0 = straight along the
//!   approach). The distal joint angle `φ ∈ [0, 48°]` is measured relative to the proximal link
//!   *on top of* the fixed 42° bend of the distal link, so the distal link is at angle
//!   `θ + 42° + φ` from `+z`: the open hand (θ = φ = 0) has its fingertips bent 42° inwards, as
//!   the real hand has, and full closure of the coupled drive (θ = 140°, φ = 46.7°) stays within
//!   the 48° limit.
//! * **Coupling and breakaway.** While closing, `φ = θ/3`. When the proximal link is blocked
//!   (one of its points touches) or reaches its limit, it stops and the distal link closes
//!   alone up to its limit or its own contact. When the distal link touches first, the whole
//!   finger stops (the distal link cannot move, and the coupled drive stalls).
//!
//! # Finger points and contacts
//!
//! Each finger carries 10 points spaced 12 mm apart along its centreline, `(k + 1) · 12` mm from
//! the proximal joint for `k = 0..10` (the 120 mm of proximal + distal link): 5 on the proximal
//! link (12 … 60 mm), 5 on the distal link (2 … 50 mm past the distal joint, the last one the
//! fingertip). The 30 points are ordered finger-major: finger 1's points `0..10`, finger 2's
//! `10..20`, finger 3's `20..30`, each from the base to the tip. A finger point is in contact
//! when a cloud point lies within the contact distance of it; the default, 6 mm, is half the
//! point spacing, so the balls around the points cover the whole centreline past the first
//! 6 mm and no cloud point on a link's path slips between two of its points. The 25 × 21 mm
//! cross-section of the real fingers is not modelled beyond that.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI, TAU};

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::error::EnvError;

/// Number of points on each finger.
pub const POINTS_PER_FINGER: usize = 10;
/// Number of finger points of the hand (and of binary collision features).
pub const FINGER_POINTS: usize = 3 * POINTS_PER_FINGER;
/// Number of points on the proximal link of a finger (the rest are on the distal link).
const PROXIMAL_POINTS: usize = 5;
/// Slack on the contact distance when reading contacts off a final configuration: the analytic
/// sweep stops with a point exactly at (or, for coupled distal points, up to 0.1 µm beyond) the
/// contact distance, and rounding must not drop that contact.
pub(crate) const CONTACT_SLACK: f64 = 1e-6;
/// The coupled-distal sweep stops advancing when the gap to contact is below this (metres).
const ADVANCE_TOLERANCE: f64 = 1e-7;

/// The hand's dimensions and limits (metres, radians); defaults are the Barrett BH8 numbers of
/// docs/design.md §5. Check with [`HandParams::check`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandParams {
    /// Distance of the spread axes of fingers 1 and 2 from the palm's centre line (25 mm).
    pub spread_axis_offset: f64,
    /// Knuckle link length, from a spread axis to its proximal joint (50 mm).
    pub knuckle_length: f64,
    /// Distance of finger 3's proximal joint from the palm centre, along `−y` (50 mm).
    pub finger3_offset: f64,
    /// Proximal link length (70 mm).
    pub proximal_length: f64,
    /// Distal link length (50 mm).
    pub distal_length: f64,
    /// Fixed inward bend of the distal link at distal joint angle 0 (42°).
    pub distal_bend: f64,
    /// Upper spread limit (180°); the lower one is 0.
    pub spread_max: f64,
    /// Upper proximal joint limit (140°); the lower one is 0.
    pub proximal_max: f64,
    /// Upper distal joint limit relative to the proximal link (48°); the lower one is 0.
    pub distal_max: f64,
    /// Palm disc radius (44.5 mm, the palm's ≈ Ø 89 mm).
    pub palm_radius: f64,
    /// A finger point touches the cloud when a cloud point is within this distance (6 mm, half
    /// the 12 mm point spacing; see the module documentation).
    pub contact_distance: f64,
}

impl Default for HandParams {
    fn default() -> Self {
        HandParams {
            spread_axis_offset: 0.025,
            knuckle_length: 0.050,
            finger3_offset: 0.050,
            proximal_length: 0.070,
            distal_length: 0.050,
            distal_bend: 42f64.to_radians(),
            spread_max: PI,
            proximal_max: 140f64.to_radians(),
            distal_max: 48f64.to_radians(),
            palm_radius: 0.0445,
            contact_distance: 0.006,
        }
    }
}

impl HandParams {
    /// Validates the parameters. Errors: a non-finite or non-positive length; a limit outside
    /// `(0, π]`; a distal bend outside `[0, π)`; a distal limit below a third of the proximal
    /// one (the coupling `φ = θ/3` must stay within it).
    pub fn check(&self) -> Result<BarrettHand, EnvError> {
        let lengths = [
            ("spread_axis_offset", self.spread_axis_offset),
            ("knuckle_length", self.knuckle_length),
            ("finger3_offset", self.finger3_offset),
            ("proximal_length", self.proximal_length),
            ("distal_length", self.distal_length),
            ("palm_radius", self.palm_radius),
            ("contact_distance", self.contact_distance),
        ];
        for (name, v) in lengths {
            if !(v.is_finite() && v > 0.0) {
                return Err(EnvError::param(name, v, "must be a positive finite length"));
            }
        }
        for (name, v) in [
            ("spread_max", self.spread_max),
            ("proximal_max", self.proximal_max),
            ("distal_max", self.distal_max),
        ] {
            if !(v > 0.0 && v <= PI) {
                return Err(EnvError::param(name, v, "a joint limit must lie in (0, π]"));
            }
        }
        if !(self.distal_bend >= 0.0 && self.distal_bend < PI) {
            return Err(EnvError::param(
                "distal_bend",
                self.distal_bend,
                "must lie in [0, π)",
            ));
        }
        if self.distal_max < self.proximal_max / 3.0 {
            return Err(EnvError::param(
                "distal_max",
                self.distal_max,
                format!(
                    "below proximal_max / 3 = {}: the coupled distal angle would leave its range",
                    self.proximal_max / 3.0
                ),
            ));
        }
        // A distal point at t past the distal joint is |P|² = L_p² + t² + 2 L_p t cos ω from the
        // proximal joint, ω = bend + θ/3 ∈ [bend, bend + proximal_max/3], monotone in ω there.
        let (lp, tot) = (
            self.proximal_length,
            self.proximal_length + self.distal_length,
        );
        let (cw0, cw1) = (
            self.distal_bend.cos(),
            (self.distal_bend + self.proximal_max / 3.0).cos(),
        );
        let mut rings = [[0.0; 3]; POINTS_PER_FINGER - PROXIMAL_POINTS];
        for (i, ring) in rings.iter_mut().enumerate() {
            let k = PROXIMAL_POINTS + i;
            let t = (k + 1) as f64 * tot / POINTS_PER_FINGER as f64 - lp;
            let r = |cw: f64| (lp * lp + t * t + 2.0 * lp * t * cw).max(0.0).sqrt();
            let (a, b) = (r(cw0), r(cw1));
            *ring = [t, a.min(b), a.max(b)];
        }
        Ok(BarrettHand {
            params: *self,
            rings,
            table: CoupledTable::new(self),
        })
    }
}

/// The two joint angles of one finger (radians): the proximal angle `θ` from the approach
/// direction and the distal angle `φ` relative to the proximal link, on top of the fixed bend.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FingerJoints {
    /// Proximal joint angle, `0 ≤ θ ≤ proximal_max`.
    pub proximal: f64,
    /// Distal joint angle relative to the proximal link, `0 ≤ φ ≤ distal_max`.
    pub distal: f64,
}

/// The palm as a disc, in the palm frame: centred at the origin, normal `+z`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Palm {
    /// Disc radius.
    pub radius: f64,
}

impl Palm {
    /// Euclidean distance from a point (palm frame) to the disc.
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        let radial = (p.x.hypot(p.y) - self.radius).max(0.0);
        radial.hypot(p.z)
    }
}

/// A validated Barrett hand (from [`HandParams::check`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BarrettHand {
    params: HandParams,
    /// Per distal point: `t` past the distal joint and the radii `[r_lo, r_hi]` (from the
    /// proximal joint) that the point covers under the coupled drive.
    rings: [[f64; 3]; POINTS_PER_FINGER - PROXIMAL_POINTS],
    /// The coupled drive's distal link, tabulated once for the tabulated advancement.
    table: CoupledTable,
}

/// The closing simulation's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closing {
    /// Final joint angles of fingers 1, 2, 3.
    pub joints: [FingerJoints; 3],
    /// The 30 binary collision features: finger point `k` (order of
    /// [`BarrettHand::finger_points`]) lies within the contact distance of a cloud point.
    pub contacts: [bool; FINGER_POINTS],
    /// Finger `i` (0-based: fingers 1, 2, 3) has at least one point in contact.
    pub finger_touches: [bool; 3],
}

/// A point cloud prepared for closing simulations: its k-d tree is built once and serves every
/// closing against it.
#[derive(Debug)]
pub struct ClosingCloud {
    rows: Vec<[f64; 3]>,
    /// The same coordinates as columns `[x, y, z]` (structure of arrays), for the vectorised
    /// candidate pass of [`BarrettHand::close`].
    columns: [Vec<f64>; 3],
    /// The largest coordinate magnitude (0 for an empty cloud), which scales the rounding
    /// margin of the candidate pass's prefilter.
    extent: f64,
    tree: Option<ImmutableKdTree<f64, 3>>,
}

impl ClosingCloud {
    /// Builds the k-d tree over `points` (any frame; hand poses must map into the same frame).
    /// Errors: a non-finite coordinate, or a failure of the k-d tree build.
    pub fn new(points: &[Point3<f64>]) -> Result<ClosingCloud, EnvError> {
        if points.is_empty() {
            return Ok(ClosingCloud {
                rows: Vec::new(),
                columns: Default::default(),
                extent: 0.0,
                tree: None,
            });
        }
        // The cloud processing's own checked k-d tree build.
        let rows = super::cloud::rows(points);
        let tree = super::cloud::tree(&rows)?;
        let columns = std::array::from_fn(|d| rows.iter().map(|r| r[d]).collect());
        let extent = rows.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
        Ok(ClosingCloud {
            rows,
            columns,
            extent,
            tree: Some(tree),
        })
    }

    /// Distance from `p` to the nearest cloud point (`+∞` for an empty cloud).
    fn nearest_distance(&self, p: &Point3<f64>) -> f64 {
        match &self.tree {
            None => f64::INFINITY,
            Some(tree) => tree
                .query(&[p.x, p.y, p.z])
                .nearest_one::<SquaredEuclidean<f64>>()
                .execute()
                .distance
                .sqrt(),
        }
    }

    /// Whether a cloud point lies within `c` of `p`: `self.nearest_distance(p) <= c`, decided
    /// by a radius query (cheap where the cloud is farther than `c`, as for most finger
    /// points), the exact nearest-point query only settling distances within rounding of `c`.
    fn touches(&self, p: &Point3<f64>, c: f64) -> bool {
        let Some(tree) = &self.tree else {
            return false;
        };
        let q = [p.x, p.y, p.z];
        let (inner, outer) = (c * (1.0 - 1e-9), c * (1.0 + 1e-9));
        let (mut sure, mut unsure) = (false, false);
        tree.query(&q)
            .within::<SquaredEuclidean<f64>>(outer * outer)
            .unsorted()
            .visit(|r| {
                if r.distance.sqrt() <= inner {
                    sure = true;
                } else {
                    unsure = true;
                }
            });
        sure || (unsure && self.nearest_distance(p) <= c)
    }

    /// The cloud's points as `[x, y, z]` rows, in the order given to [`ClosingCloud::new`].
    pub fn coordinates(&self) -> &[[f64; 3]] {
        &self.rows
    }
}

/// A cloud point in a finger's plane coordinates: `(a, b)` in the plane with the link direction
/// at angle `ψ` being `(cos ψ, sin ψ)`, its polar form, and the squared out-of-plane offset.
#[derive(Debug, Clone, Copy)]
struct PlanePoint {
    a: f64,
    b: f64,
    h2: f64,
    /// `hypot(a, b)`.
    rho: f64,
}

/// Points per block of the candidate pass of [`BarrettHand::close`] (a block's hits: a `u64`).
const BLOCK: usize = 64;

/// Largest error of [`atan2_approx`] (radians), with margin; checked by a unit test.
const ATAN2_APPROX_ERROR: f64 = 0.005;

/// `atan2(y, x)` within [`ATAN2_APPROX_ERROR`], for pruning only: on the first octant
/// `atan r ≈ r (π/4 + 0.273 (1 − r))` (max error ≈ 0.0038 rad), unfolded by symmetry.
fn atan2_approx(y: f64, x: f64) -> f64 {
    let (ax, ay) = (x.abs(), y.abs());
    if ax == 0.0 && ay == 0.0 {
        return 0.0;
    }
    let (r, swap) = if ay > ax {
        (ax / ay, true)
    } else {
        (ay / ax, false)
    };
    let mut t = r * (FRAC_PI_4 + 0.273 * (1.0 - r));
    if swap {
        t = FRAC_PI_2 - t;
    }
    if x < 0.0 {
        t = PI - t;
    }
    if y < 0.0 { -t } else { t }
}

/// The first angle in `[lo, hi]` at which a point rotating on a circle of radius `s` about the
/// origin (at angle `ψ`: position `s (cos ψ, sin ψ)`) comes within `c` of the point at polar
/// coordinates `(ρ, α)` and squared out-of-plane offset `h2`.
///
/// `|P(ψ) − q|² = s² + ρ² + h2 − 2 s ρ cos(ψ − α) ≤ c²  ⇔  cos(ψ − α) ≥ κ`, with
/// `κ = (s² + ρ² + h2 − c²) / (2 s ρ)`: contact on the arc `|ψ − α| ≤ acos κ` (mod 2π).
fn circle_entry(s: f64, rho: f64, alpha: f64, h2: f64, c: f64, lo: f64, hi: f64) -> Option<f64> {
    let num = s * s + rho * rho + h2 - c * c;
    if rho <= 0.0 {
        // On the axis: the distance does not change with ψ.
        return (num <= 0.0).then_some(lo);
    }
    let kappa = num / (2.0 * s * rho);
    if kappa > 1.0 {
        return None;
    }
    let delta = kappa.max(-1.0).acos();
    let off = (lo - alpha + PI).rem_euclid(TAU) - PI;
    if off.abs() <= delta {
        return Some(lo);
    }
    let entry = lo + (alpha - delta - lo).rem_euclid(TAU);
    (entry <= hi).then_some(entry)
}

impl BarrettHand {
    /// The parameters the hand was checked from.
    pub fn params(&self) -> &HandParams {
        &self.params
    }

    /// The palm disc.
    pub fn palm(&self) -> Palm {
        Palm {
            radius: self.params.palm_radius,
        }
    }

    /// The coupled joint angles of the closing drive at proximal angle `proximal`:
    /// `φ = θ / 3`. Errors: `proximal` outside `[0, proximal_max]`.
    pub fn coupled(&self, proximal: f64) -> Result<FingerJoints, EnvError> {
        self.check_angle("proximal", proximal, self.params.proximal_max)?;
        Ok(FingerJoints {
            proximal,
            distal: proximal / 3.0,
        })
    }

    fn check_angle(&self, name: &'static str, v: f64, max: f64) -> Result<(), EnvError> {
        if !(0.0..=max).contains(&v) {
            return Err(EnvError::param(
                name,
                v,
                format!("joint angle outside [0, {max}]"),
            ));
        }
        Ok(())
    }

    /// Proximal joint position and outward direction `u` of finger `finger` (0, 1, 2) at
    /// `spread`, palm frame (see the module documentation).
    pub(crate) fn finger_base(&self, finger: usize, spread: f64) -> (Point3<f64>, Vector3<f64>) {
        let p = &self.params;
        let (sin, cos) = spread.sin_cos();
        match finger {
            0 => {
                let u = Vector3::new(sin, cos, 0.0);
                (
                    Point3::new(p.spread_axis_offset, 0.0, 0.0) + p.knuckle_length * u,
                    u,
                )
            }
            1 => {
                let u = Vector3::new(-sin, cos, 0.0);
                (
                    Point3::new(-p.spread_axis_offset, 0.0, 0.0) + p.knuckle_length * u,
                    u,
                )
            }
            _ => (
                Point3::new(0.0, -p.finger3_offset, 0.0),
                Vector3::new(0.0, -1.0, 0.0),
            ),
        }
    }

    /// Arc length of finger point `k` (0..10) from the proximal joint.
    fn point_arc(&self, k: usize) -> f64 {
        let p = &self.params;
        (k + 1) as f64 * (p.proximal_length + p.distal_length) / POINTS_PER_FINGER as f64
    }

    /// The in-plane position `(a, b)` of finger point `k` at joint angles `(θ, φ)`, relative to
    /// the proximal joint: a link at angle `ψ` from `+z` runs along `(cos ψ, sin ψ)`.
    fn plane_point(&self, k: usize, theta: f64, phi: f64) -> (f64, f64) {
        let p = &self.params;
        let s = self.point_arc(k);
        if k < PROXIMAL_POINTS {
            (s * theta.cos(), s * theta.sin())
        } else {
            let t = s - p.proximal_length;
            let psi = theta + p.distal_bend + phi;
            (
                p.proximal_length * theta.cos() + t * psi.cos(),
                p.proximal_length * theta.sin() + t * psi.sin(),
            )
        }
    }

    /// The 30 finger points in the palm frame at `spread` and the joint angles of fingers
    /// 1, 2, 3, ordered finger-major, base to tip (see the module documentation). Errors: an
    /// angle outside its limits.
    pub fn finger_points(
        &self,
        spread: f64,
        joints: &[FingerJoints; 3],
    ) -> Result<[Point3<f64>; FINGER_POINTS], EnvError> {
        self.check_angle("spread", spread, self.params.spread_max)?;
        for j in joints {
            self.check_angle("proximal", j.proximal, self.params.proximal_max)?;
            self.check_angle("distal", j.distal, self.params.distal_max)?;
        }
        let mut out = [Point3::origin(); FINGER_POINTS];
        for (f, j) in joints.iter().enumerate() {
            let (base, u) = self.finger_base(f, spread);
            for k in 0..POINTS_PER_FINGER {
                let (a, b) = self.plane_point(k, j.proximal, j.distal);
                out[f * POINTS_PER_FINGER + k] = base + a * Vector3::z() - b * u;
            }
        }
        Ok(out)
    }

    /// Closes the hand at `pose` (world-from-palm, e.g. from [`hand_pose`]) and `spread`
    /// against `cloud`, each finger from open (θ = φ = 0) as described in the module
    /// documentation, and reads the contacts off the final configuration.
    ///
    /// The sweep is analytic. Per finger, the candidates are the cloud points within reach of
    /// its proximal joint and within the contact distance of its closing plane: one pass over
    /// the cloud's coordinate columns by blocks of 64 points, where each finger's slab is a
    /// linear form of the world coordinates tested for the whole block at once (with a margin
    /// for rounding), and only the points that pass are mapped into the palm frame and tested
    /// exactly (the thin slab, not a ball, is what prunes an object-sized cloud). A proximal
    /// point moves on a circle about the proximal joint and a distal point, once the proximal
    /// link stops, on a circle about the distal joint: each candidate's contact angle is then
    /// closed-form, computed only for the finger points whose circle passes within the
    /// contact distance of it (and, for the distal link alone, only for candidates within the
    /// angular sector it sweeps, widened by `asin(c/ρ)`). A distal point under the coupled
    /// drive traces `70 (cos θ, sin θ) + t (cos(4θ/3 + 42°), sin(4θ/3 + 42°))` (mm, defaults),
    /// whose speed is at most `L_p + 4t/3`; its contact angle comes from conservative
    /// advancement (step `θ += (distance − c) / (L_p + 4t/3)`, which cannot step past a
    /// contact), started at an angular lower bound and stopped within 0.1 µm of contact. A
    /// cheaper advancement first runs on the distal link tabulated at 129 angles per closing
    /// and interpolated (its error bounded by the curvature), and drops the candidates that it
    /// proves to stay clear up to the best contact so far. The first contact over all
    /// candidates stops the link; every candidate that can decide it is evaluated from the
    /// same start as without those tests, so the result does not depend on them or on the
    /// candidates' order. The contacts are then read per finger point with a k-d tree radius
    /// query (the exact nearest-point distance only where it lies within rounding of the
    /// contact distance).
    ///
    /// Errors: `spread` outside `[0, spread_max]`.
    pub fn close(
        &self,
        cloud: &ClosingCloud,
        pose: &Isometry3<f64>,
        spread: f64,
    ) -> Result<Closing, EnvError> {
        self.check_angle("spread", spread, self.params.spread_max)?;
        let mut joints = [FingerJoints::default(); 3];
        // The candidate buffers of this thread, reused across closings (an MDP runs thousands
        // on each worker thread).
        CANDIDATES.with_borrow_mut(|bufs| {
            self.candidates(cloud, pose, spread, bufs);
            for (j, buf) in joints.iter_mut().zip(bufs.iter()) {
                *j = self.close_finger(buf, &self.table);
            }
        });
        let points = self.finger_points(spread, &joints)?;
        let c = self.params.contact_distance + CONTACT_SLACK;
        let mut contacts = [false; FINGER_POINTS];
        let mut finger_touches = [false; 3];
        for (k, p) in points.iter().enumerate() {
            contacts[k] = cloud.touches(&(pose * p), c);
            finger_touches[k / POINTS_PER_FINGER] |= contacts[k];
        }
        Ok(Closing {
            joints,
            contacts,
            finger_touches,
        })
    }

    /// The candidates of each finger: the cloud points within the contact distance of its
    /// closing plane and within reach of its proximal joint, in the finger's plane coordinates.
    ///
    /// The finger moves in its plane, so only points within `c` of that plane can touch it.
    /// That slab is the selective filter: a ball around the swept region holds most of an
    /// object-sized cloud, so one linear pass over the cloud beats a range query (the k-d tree
    /// serves the contact reads). The pass goes by blocks of [`BLOCK`] points of the cloud's
    /// coordinate columns: the three slab tests are linear forms of the world coordinates,
    /// evaluated for the whole block in a loop that the compiler vectorises, with a margin
    /// that covers their rounding; the few points that pass are then mapped into the palm
    /// frame and tested exactly as before (slab and reach), so the candidates do not depend on
    /// that prefilter.
    fn candidates(
        &self,
        cloud: &ClosingCloud,
        pose: &Isometry3<f64>,
        spread: f64,
        bufs: &mut [Vec<PlanePoint>; 3],
    ) {
        let p = &self.params;
        let c = p.contact_distance;
        let reach2 = (p.proximal_length + p.distal_length + c).powi(2);
        // Palm-from-world: x_palm = Rᵀ (x − t).
        let r = pose.rotation.to_rotation_matrix().into_inner();
        let t = pose.translation.vector;
        let rt = r.transpose();
        let o = -(rt * t);
        let m = [
            [rt[(0, 0)], rt[(0, 1)], rt[(0, 2)]],
            [rt[(1, 0)], rt[(1, 1)], rt[(1, 2)]],
            [rt[(2, 0)], rt[(2, 1)], rt[(2, 2)]],
        ];
        // Per finger: the proximal joint `j`, the outward direction `u` and the plane normal
        // `w = u × z = (u_y, −u_x, 0)`, all in the palm plane.
        let fingers: [(f64, f64, f64, f64); 3] = std::array::from_fn(|f| {
            let (j, u) = self.finger_base(f, spread);
            (j.x, j.y, u.x, u.y)
        });
        // The slab offset h = (x − j_x) u_y − (y − j_y) u_x as a linear form of the world
        // coordinates q: h = n · q + n₀. Its rounding differs from the palm-frame evaluation by
        // a few ulps of the magnitudes involved (|q|, |t|, the joint), far below the margin.
        let forms: [[f64; 4]; 3] = std::array::from_fn(|f| {
            let (jx, jy, ux, uy) = fingers[f];
            [
                uy * m[0][0] - ux * m[1][0],
                uy * m[0][1] - ux * m[1][1],
                uy * m[0][2] - ux * m[1][2],
                uy * (o.x - jx) - ux * (o.y - jy),
            ]
        });
        let scale = 1.0
            + cloud.extent
            + t.norm()
            + p.spread_axis_offset
            + p.knuckle_length
            + p.finger3_offset;
        let wide = c + 1e-12 * scale;
        let [xs, ys, zs] = &cloud.columns;
        for b in bufs.iter_mut() {
            b.clear();
            // Growing the buffers costs more than the pass's arithmetic: start at an object-sized
            // share of the cloud (a no-op once the thread's buffers have grown).
            b.reserve(xs.len() / 4);
        }
        let mut tail = [[f64::NAN; BLOCK]; 3];
        let mut hit = [0u8; BLOCK];
        for ((bx, by), bz) in xs.chunks(BLOCK).zip(ys.chunks(BLOCK)).zip(zs.chunks(BLOCK)) {
            // A short last block is padded with NaN, which fails every test.
            let cols: [&[f64; BLOCK]; 3] = match [bx, by, bz].map(<&[f64; BLOCK]>::try_from) {
                [Ok(x), Ok(y), Ok(z)] => [x, y, z],
                _ => {
                    for (t, b) in tail.iter_mut().zip([bx, by, bz]) {
                        t[..b.len()].copy_from_slice(b);
                    }
                    [&tail[0], &tail[1], &tail[2]]
                }
            };
            for ((buf, n), &(jx, jy, ux, uy)) in bufs.iter_mut().zip(&forms).zip(&fingers) {
                for (((hit, x), y), z) in hit.iter_mut().zip(cols[0]).zip(cols[1]).zip(cols[2]) {
                    let h = n[0] * x + n[1] * y + n[2] * z + n[3];
                    *hit = u8::from(h.abs() <= wide);
                }
                let mut keep = 0u64;
                // Bytes 0/1 to bits: byte k times 2^(56 − 7k) lands on bit 56 + k, and no two
                // partial products share a bit.
                for (k, w) in hit.chunks_exact(8).enumerate() {
                    let w = u64::from_le_bytes(w.try_into().expect("8 bytes"));
                    keep |= (w.wrapping_mul(0x0102_0408_1020_4080) >> 56) << (8 * k);
                }
                while keep != 0 {
                    let i = keep.trailing_zeros() as usize;
                    keep &= keep - 1;
                    let (qx, qy, qz) = (bx[i], by[i], bz[i]);
                    let x = m[0][0] * qx + m[0][1] * qy + m[0][2] * qz + o.x;
                    let y = m[1][0] * qx + m[1][1] * qy + m[1][2] * qz + o.y;
                    let z = m[2][0] * qx + m[2][1] * qy + m[2][2] * qz + o.z;
                    let (dx, dy) = (x - jx, y - jy);
                    let h = dx * uy - dy * ux;
                    if h.abs() > c || dx * dx + dy * dy + z * z > reach2 {
                        continue;
                    }
                    let (a, b) = (z, -(dx * ux + dy * uy));
                    buf.push(PlanePoint {
                        a,
                        b,
                        h2: h * h,
                        rho: (a * a + b * b).sqrt(),
                    });
                }
            }
        }
    }

    /// Closes one finger from open against its candidates (from [`Self::candidates`]).
    ///
    /// Every candidate's contact angle is the one of the closed forms (or of the conservative
    /// advancement) described at [`Self::close`], started from the same per-candidate lower
    /// bound whatever else is known, so the result does not depend on the order of the
    /// candidates. The cheap tests in front of those computations only skip candidates that
    /// provably cannot touch before the best contact found so far.
    fn close_finger(&self, buf: &[PlanePoint], table: &CoupledTable) -> FingerJoints {
        let p = &self.params;
        let c = p.contact_distance;
        // A finger point on a circle of radius s comes within c of a candidate only if
        // (s − ρ)² + h² ≤ c² (its closest approach); `circle_entry` finds no entry otherwise
        // (κ > 1). The relative margin keeps every point that `circle_entry` could accept in
        // spite of rounding (its errors are ~1e-16 of s² + ρ², the margin 1e-9 of c²).
        let c2 = c * c * (1.0 + 1e-9);
        // Phase 1: the coupled drive, θ from 0 to proximal_max with φ = θ/3. The proximal
        // points first (closed form), so that their first contact bounds the distal search.
        let theta_max = p.proximal_max;
        // A candidate whose lower bound on its contact angle lies past the best contact found so
        // far is skipped. A point within c of a candidate lies within μ = asin(c/ρ) ≤ (π/2)(c/ρ)
        // of its polar angle α, and a proximal point at angle θ has polar angle θ: no proximal
        // contact before α − μ. A distal point's polar angle is at most θ + off_max: no distal
        // contact before α − μ − off_max. α is taken in [0, 2π) (near 2π the bound reaches back
        // to 0) and comes from the approximation, widened by its error bound.
        let bound = |q: &PlanePoint, off: f64| {
            let mu = if q.rho > c { FRAC_PI_2 * c / q.rho } else { PI } + ATAN2_APPROX_ERROR;
            let alpha = atan2_approx(q.b, q.a);
            let alpha = if alpha < 0.0 { alpha + TAU } else { alpha };
            if alpha + mu >= TAU {
                0.0
            } else {
                (alpha - mu - off).max(0.0)
            }
        };
        let reach_p2 = (self.point_arc(PROXIMAL_POINTS - 1) + c).powi(2);
        let mut theta_prox = f64::INFINITY;
        for q in buf.iter() {
            if q.rho * q.rho + q.h2 > reach_p2 {
                continue;
            }
            let hits = (0..PROXIMAL_POINTS).fold(0u32, |m, k| {
                let d = self.point_arc(k) - q.rho;
                m | u32::from(d * d + q.h2 <= c2) << k
            });
            if hits == 0 {
                continue;
            }
            let lo = bound(q, 0.0);
            if lo > theta_prox.min(theta_max) {
                continue;
            }
            let alpha = q.b.atan2(q.a);
            for k in (0..PROXIMAL_POINTS).filter(|k| hits >> k & 1 == 1) {
                let hi = theta_prox.min(theta_max);
                if let Some(th) = circle_entry(self.point_arc(k), q.rho, alpha, q.h2, c, lo, hi) {
                    theta_prox = theta_prox.min(th);
                }
            }
        }
        // The distal points' angular offset from the proximal link, atan2(t sin ω, L_p + t cos ω)
        // with ω = bend + θ/3, grows with t and ω while ω ≤ π/2: its largest value is at t = L_d,
        // θ = proximal_max. Past π/2 we give up the angular bound.
        let omega_max = p.distal_bend + theta_max / 3.0;
        let off_max = if omega_max <= PI / 2.0 {
            (p.distal_length * omega_max.sin())
                .atan2(p.proximal_length + p.distal_length * omega_max.cos())
        } else {
            PI
        };
        let ring_lo2 = (self
            .rings
            .iter()
            .map(|r| r[1])
            .fold(f64::INFINITY, f64::min)
            - c)
            .max(0.0)
            .powi(2);
        // The tabulated advancement ([`CoupledTable::advance`]) drops, without a sine, the
        // candidates that provably miss the distal points before the best contact so far.
        let mut theta_dist = f64::INFINITY;
        for q in buf.iter() {
            if q.rho * q.rho + q.h2 < ring_lo2 {
                continue;
            }
            let hi = theta_dist.min(theta_prox).min(theta_max);
            let lo = bound(q, off_max);
            if lo > hi {
                continue;
            }
            let Some(drive) = self.coupled_drive(q) else {
                continue;
            };
            if table.advance(q, &drive, c, lo, hi).is_none() {
                continue;
            }
            if let Some(th) = self.coupled_entry(q, &drive, lo, hi) {
                theta_dist = theta_dist.min(th);
            }
        }
        if theta_dist < theta_prox && theta_dist <= theta_max {
            // The distal link touched first: the finger stops.
            return FingerJoints {
                proximal: theta_dist,
                distal: theta_dist / 3.0,
            };
        }
        // Breakaway: the proximal link stops (blocked, or at its limit); the distal closes alone.
        let theta = theta_prox.min(theta_max);
        let (ka, kb) = (
            p.proximal_length * theta.cos(),
            p.proximal_length * theta.sin(),
        );
        let psi0 = theta + p.distal_bend + theta / 3.0;
        let psi_max = theta + p.distal_bend + p.distal_max;
        let mut psi = psi_max;
        let reach_d2 = (p.distal_length + c).powi(2);
        // The distal link sweeps the angles [ψ₀, ψ_max] about the distal joint, of half-width
        // `half` about `mid`. A candidate at distance ρ > c from the joint is within c of a
        // point at angle ψ only if ψ is within μ = asin(c/ρ) of its polar angle α, so it can be
        // touched only if ∠(q, e_mid) ≤ half + μ (≤ π: half ≤ π/2), i.e.
        // q · e_mid ≥ ρ cos(half + μ) = cos(half) √(ρ² − c²) − sin(half) c.
        let half = 0.5 * (psi_max - psi0);
        let (sm, cm) = (psi0 + half).sin_cos();
        let (sh, ch) = half.sin_cos();
        for q in buf.iter() {
            let (a, b) = (q.a - ka, q.b - kb);
            let rho2 = a * a + b * b;
            if rho2 > reach_d2 {
                continue;
            }
            let rho = rho2.sqrt();
            let hits = (PROXIMAL_POINTS..POINTS_PER_FINGER).fold(0u32, |m, k| {
                let d = self.point_arc(k) - p.proximal_length - rho;
                m | u32::from(d * d + q.h2 <= c2) << k
            });
            if hits == 0
                || (rho > c && a * cm + b * sm < ch * (rho2 - c * c).sqrt() - sh * c - 1e-12)
            {
                continue;
            }
            let alpha = b.atan2(a);
            for k in (PROXIMAL_POINTS..POINTS_PER_FINGER).filter(|k| hits >> k & 1 == 1) {
                let t = self.point_arc(k) - p.proximal_length;
                if let Some(ps) = circle_entry(t, rho, alpha, q.h2, c, psi0, psi) {
                    psi = psi.min(ps);
                }
            }
        }
        FingerJoints {
            proximal: theta,
            // Untouched, the distal link ends exactly at its limit (no round trip through ψ).
            distal: if psi < psi_max {
                (psi - theta - p.distal_bend).clamp(theta / 3.0, p.distal_max)
            } else {
                p.distal_max
            },
        }
    }

    /// The distal points that can touch `q` under the coupled drive (those whose ring of
    /// radii about the proximal joint comes within the contact distance of it) and the speed
    /// bound of the fastest, or `None` when no ring does.
    fn coupled_drive(&self, q: &PlanePoint) -> Option<CoupledDrive> {
        let p = &self.params;
        let c = p.contact_distance;
        let dist = (q.rho * q.rho + q.h2).sqrt();
        let mut ts = [0.0; POINTS_PER_FINGER - PROXIMAL_POINTS];
        let mut n = 0;
        let mut t_max: f64 = 0.0;
        for &[t, r_lo, r_hi] in &self.rings {
            let ring = dist >= r_lo - c && dist <= r_hi + c;
            ts[n] = t;
            n += usize::from(ring);
            // The rings' t increase, so the last matching one is the largest.
            t_max = if ring { t } else { t_max };
        }
        // |dP/dθ| ≤ L_p + t · d(4θ/3)/dθ.
        (n > 0).then(|| CoupledDrive {
            ts,
            n,
            speed: p.proximal_length + t_max * 4.0 / 3.0,
        })
    }

    /// First coupled-drive angle in `[lo, hi]` at which a distal point of `drive` comes within
    /// the contact distance of `q`, by conservative advancement over those points together
    /// (the smallest gap over the speed bound of the fastest point), or `None`.
    fn coupled_entry(&self, q: &PlanePoint, drive: &CoupledDrive, lo: f64, hi: f64) -> Option<f64> {
        let p = &self.params;
        let c = p.contact_distance;
        let (ts, speed) = (&drive.ts[..drive.n], drive.speed);
        let mut theta = lo;
        loop {
            let (st, ct) = theta.sin_cos();
            let (sp, cp) = (theta * (4.0 / 3.0) + p.distal_bend).sin_cos();
            let (ka, kb) = (p.proximal_length * ct - q.a, p.proximal_length * st - q.b);
            let d2 = ts
                .iter()
                .map(|&t| (ka + t * cp).powi(2) + (kb + t * sp).powi(2))
                .fold(f64::INFINITY, f64::min);
            let gap = (d2 + q.h2).sqrt() - c;
            if gap <= ADVANCE_TOLERANCE {
                return Some(theta);
            }
            theta += gap / speed;
            if theta > hi {
                return None;
            }
        }
    }
}

/// The distal points that can touch a candidate under the coupled drive: their distances `t`
/// past the distal joint (the first `n` of `ts`) and the speed bound of the fastest.
struct CoupledDrive {
    ts: [f64; POINTS_PER_FINGER - PROXIMAL_POINTS],
    n: usize,
    speed: f64,
}

thread_local! {
    /// Per-thread candidate buffers of [`BarrettHand::close`], one per finger.
    static CANDIDATES: std::cell::RefCell<[Vec<PlanePoint>; 3]> = Default::default();
}

/// Intervals of the coupled-drive table over `[0, proximal_max]`.
const TABLE_STEPS: usize = 128;
/// Steps of the tabulated advancement before [`BarrettHand::coupled_entry`] gives up on proving
/// a miss and runs the exact one.
const TABLE_ADVANCES: usize = 4;
/// Margin (metres) on the tabulated distances for the rounding of the table's recurrence
/// (its errors are ~1e-15 m) and of the distances.
const TABLE_MARGIN: f64 = 1e-9;
/// Margin (radians) on the angles of the tabulated advancement, for their rounding.
const TABLE_ANGLE_MARGIN: f64 = 1e-9;

/// The distal link under the coupled drive, tabulated at `θᵢ = i · step`: the distal joint
/// `L_p (cos θᵢ, sin θᵢ)` and the link direction `(cos ψᵢ, sin ψᵢ)`, `ψᵢ = 4θᵢ/3 + bend`, so
/// that a distal point at `t` is `joint + t · direction` (plane coordinates, as
/// [`BarrettHand::plane_point`]).
#[derive(Debug, Clone, Copy, PartialEq)]
struct CoupledTable {
    proximal_length: f64,
    step: f64,
    /// `1 / step`.
    per_step: f64,
    rows: [[f64; 4]; TABLE_STEPS + 1],
}

impl CoupledTable {
    /// Tabulates the hand's distal link, by rotation recurrences (exact to ~1e-15 m).
    fn new(p: &HandParams) -> CoupledTable {
        let step = p.proximal_max / TABLE_STEPS as f64;
        let (s1, c1) = step.sin_cos();
        let (s2, c2) = (step * (4.0 / 3.0)).sin_cos();
        let (mut st, mut ct) = (0.0, 1.0);
        let (mut sp, mut cp) = p.distal_bend.sin_cos();
        let mut rows = [[0.0; 4]; TABLE_STEPS + 1];
        for row in rows.iter_mut() {
            *row = [p.proximal_length * ct, p.proximal_length * st, cp, sp];
            (ct, st) = (ct * c1 - st * s1, st * c1 + ct * s1);
            (cp, sp) = (cp * c2 - sp * s2, sp * c2 + cp * s2);
        }
        CoupledTable {
            proximal_length: p.proximal_length,
            step,
            per_step: 1.0 / step,
            rows,
        }
    }

    /// A lower bound on the angle that the exact advancement of
    /// [`BarrettHand::coupled_entry`] from `lo` returns, or `None` where it provably returns
    /// none up to `hi` (the distal points of `drive` stay farther than the tolerance
    /// [`ADVANCE_TOLERANCE`] from contact with `q` over `[lo, hi]`).
    ///
    /// Conservative advancement on the table: at `θ`, with `θᵢ` the nearest tabulated angle,
    /// the gap is at least `gᵢ − speed |θ − θᵢ|` (`gᵢ` the tabulated gap), so no point comes
    /// within the tolerance before `θ + (gap − tol) / speed`. The exact advancement returns an
    /// angle at which the gap is within the tolerance, so never before that.
    fn advance(
        &self,
        q: &PlanePoint,
        drive: &CoupledDrive,
        c: f64,
        lo: f64,
        hi: f64,
    ) -> Option<f64> {
        let (ts, speed) = (&drive.ts[..drive.n], drive.speed);
        let per_speed = 1.0 / speed;
        // A distal point P(θ) = L_p e(θ) + t e(4θ/3 + bend) has |P''| ≤ L_p + 16t/9, so its
        // linear interpolation between tabulated angles is off by at most |P''| step² / 8.
        let t_max = ts.last().copied().unwrap_or(0.0);
        let slack = (self.proximal_length + t_max * 16.0 / 9.0) * self.step * self.step / 8.0
            + TABLE_MARGIN
            + c;
        let mut theta = lo;
        for _ in 0..TABLE_ADVANCES {
            // The interval of θ (θ ≥ 0; past the table, its last one at its end, the rest of the
            // way bounded by the speed).
            let x = theta * self.per_step;
            let i = (x as usize).min(TABLE_STEPS - 1);
            let f = (x - i as f64).min(1.0);
            let past = (theta - (i as f64 + f) * self.step).abs();
            let ([j0, j1, e0, e1], [k0, k1, d0, d1]) = (self.rows[i], self.rows[i + 1]);
            let g = 1.0 - f;
            let (ka, kb) = (g * j0 + f * k0 - q.a, g * j1 + f * k1 - q.b);
            let (ea, eb) = (g * e0 + f * d0, g * e1 + f * d1);
            let d2 = ts
                .iter()
                .map(|&t| (ka + t * ea).powi(2) + (kb + t * eb).powi(2))
                .fold(f64::INFINITY, f64::min);
            let gap = (d2 + q.h2).sqrt() - slack - speed * past;
            if gap <= ADVANCE_TOLERANCE {
                break;
            }
            // The rounding of `per_speed` and of the sum is far below the angle margin.
            theta += (gap - ADVANCE_TOLERANCE) * per_speed;
            if theta > hi + TABLE_ANGLE_MARGIN {
                return None;
            }
        }
        Some(theta - TABLE_ANGLE_MARGIN)
    }
}

/// The world-from-palm pose of a hand whose palm centre is at `approach_point`, approaching
/// along `approach` (the palm's `+z`), turned by `orientation` (radians) about the approach
/// axis.
///
/// Orientation 0 puts the palm's `+x` along the component of the world `x` axis orthogonal to
/// the approach, or of the world `y` axis when the approach is within ~25° of `±x` (where the
/// first reference degenerates); positive angles turn counter-clockwise about the approach
/// direction. Errors: a non-finite input or a zero approach direction.
pub fn hand_pose(
    approach_point: &Point3<f64>,
    approach: &Vector3<f64>,
    orientation: f64,
) -> Result<Isometry3<f64>, EnvError> {
    if !approach_point.coords.iter().all(|x| x.is_finite()) {
        return Err(EnvError::param(
            "approach_point",
            approach_point,
            "must be finite",
        ));
    }
    if !orientation.is_finite() {
        return Err(EnvError::param(
            "orientation",
            orientation,
            "must be finite",
        ));
    }
    let norm = approach.norm();
    if !(norm.is_finite() && norm > 0.0) {
        return Err(EnvError::param(
            "approach",
            approach,
            "must be a finite non-zero direction",
        ));
    }
    let z = approach / norm;
    let mut x0 = Vector3::x() - z.x * z;
    if x0.norm() < 0.4 {
        x0 = Vector3::y() - z.y * z;
    }
    let x0 = x0.normalize();
    let y0 = z.cross(&x0);
    let (sin, cos) = orientation.sin_cos();
    let x = cos * x0 + sin * y0;
    let y = z.cross(&x);
    let rot = Rotation3::from_basis_unchecked(&[x, y, z]);
    Ok(Isometry3::from_parts(
        Translation3::from(approach_point.coords),
        UnitQuaternion::from_rotation_matrix(&rot),
    ))
}

#[cfg(test)]
mod reference;

#[cfg(test)]
mod tests {
    use super::*;

    use proptest::prelude::*;

    /// The optimised closing and the reference must agree exactly, joints and contacts.
    fn assert_same(hand: &BarrettHand, cloud: &ClosingCloud, pose: &Isometry3<f64>, spread: f64) {
        let fast = hand.close(cloud, pose, spread).unwrap();
        let slow = hand.close_reference(cloud, pose, spread).unwrap();
        assert_eq!(fast, slow, "spread {spread}, pose {pose}");
    }

    #[test]
    fn closing_a_dense_cylinder_equals_the_reference() {
        // The bench's scene (a mug-sized cylinder, the palm 40 mm off its side), denser than
        // the proptest's clouds: most candidates are pruned here.
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(11);
        let pts: Vec<Point3<f64>> = (0..2000)
            .map(|_| {
                let a = rng.random_range(0.0..TAU);
                let r = 0.030 + rng.random_range(-0.001..0.001);
                Point3::new(r * a.cos(), r * a.sin(), rng.random_range(-0.06..0.06))
            })
            .collect();
        let cloud = ClosingCloud::new(&pts).unwrap();
        let hand = HandParams::default().check().unwrap();
        let mut touched = 0;
        for o in 0..8 {
            let pose = hand_pose(
                &Point3::new(0.07, 0.0, 0.0),
                &Vector3::new(-1.0, 0.0, 0.0),
                o as f64 * PI / 8.0,
            )
            .unwrap();
            for spread in [0.0, 0.7, PI / 2.0] {
                assert_same(&hand, &cloud, &pose, spread);
                touched +=
                    usize::from(hand.close(&cloud, &pose, spread).unwrap().finger_touches[2]);
            }
        }
        assert!(touched > 0, "the scene must exercise contacts");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn optimised_closing_equals_the_reference(
            spread in 0.0..PI,
            euler in proptest::array::uniform3(-3.0..3.0f64),
            shift in proptest::array::uniform3(-0.5..0.5f64),
            contact in 0.003..0.010f64,
            bend in 0.0..1.2f64,
            near in proptest::collection::vec(
                (0usize..3, -0.5..2.8f64, 0.0..0.13f64, -0.012..0.012f64), 0..60),
            far in proptest::collection::vec(proptest::array::uniform3(-0.15..0.15f64), 0..150),
        ) {
            let hand = HandParams {
                contact_distance: contact,
                distal_bend: bend,
                ..HandParams::default()
            }
            .check()
            .unwrap();
            let pose = Isometry3::from_parts(
                Translation3::new(shift[0], shift[1], shift[2]),
                UnitQuaternion::from_euler_angles(euler[0], euler[1], euler[2]),
            );
            // Points near the fingers' closing planes (contacts, grazes, points just outside a
            // slab) and points anywhere around the hand, over several blocks of the pass.
            let mut cloud: Vec<Point3<f64>> = near
                .iter()
                .map(|&(f, psi, r, off)| {
                    let (b, u) = hand.finger_base(f, spread);
                    let w = u.cross(&Vector3::z());
                    pose * (b + r * (psi.cos() * Vector3::z() - psi.sin() * u) + off * w)
                })
                .collect();
            cloud.extend(far.iter().map(|q| pose * Point3::new(q[0], q[1], q[2] + 0.06)));
            let cloud = ClosingCloud::new(&cloud).unwrap();
            let fast = hand.close(&cloud, &pose, spread).unwrap();
            let slow = hand.close_reference(&cloud, &pose, spread).unwrap();
            prop_assert_eq!(fast, slow);
        }
    }

    #[test]
    fn atan2_approx_is_within_its_error_bound() {
        let n = 100_000;
        for i in 0..n {
            let a = -PI + TAU * i as f64 / n as f64;
            for r in [1e-3, 1.0, 7.0] {
                let (y, x) = (r * a.sin(), r * a.cos());
                let err = (atan2_approx(y, x) - y.atan2(x) + PI).rem_euclid(TAU) - PI;
                assert!(err.abs() <= ATAN2_APPROX_ERROR - 1e-3, "{a}: {err}");
            }
        }
        assert_eq!(atan2_approx(0.0, 0.0), 0.0);
    }

    #[test]
    fn circle_entry_matches_the_law_of_cosines() {
        // A point 40 mm out at 60°, circle radius 36 mm, contact distance 6 mm.
        let kappa: f64 = (36.0 * 36.0 + 40.0 * 40.0 - 36.0) / (2.0 * 36.0 * 40.0);
        let e = circle_entry(36.0, 40.0, PI / 3.0, 0.0, 6.0, 0.0, PI).unwrap();
        assert!((e - (PI / 3.0 - kappa.acos())).abs() < 1e-12);
        assert_eq!(circle_entry(36.0, 40.0, PI / 3.0, 0.0, 6.0, 0.0, 0.5), None);
        assert_eq!(circle_entry(36.0, 40.0, 0.1, 0.0, 6.0, 0.0, 1.0), Some(0.0));
        assert_eq!(circle_entry(36.0, 50.0, 1.0, 0.0, 6.0, 0.0, PI), None);
        // Behind the start: reached only after going round.
        assert_eq!(circle_entry(36.0, 40.0, -1.0, 0.0, 6.0, 0.0, PI), None);
    }
}
