//! The approach of the open hand along a surface normal (docs/design.md §5, "Grasp": "approach
//! along −normal until the palm or a finger point is within 5 mm of the cloud").
//!
//! # The motion
//!
//! The hand is open (θ = φ = 0 on every finger) at the given spread, posed by [`hand_pose`] with
//! its palm `+z` along the approach `a = −n` (`n` the outward unit normal at the chosen point
//! `p`, towards the camera) and turned by the orientation about that axis. Its palm centre
//! travels on the line `p + h·n`, from far out (`h` large) down towards the point (`h = 0`),
//! and stops at the first height `h*` at which the palm disc or one of the 30 finger points
//! comes within the clearance `c` (default [`DEFAULT_CLEARANCE`], 5 mm) of a cloud point.
//!
//! # The stop, in closed form
//!
//! In the palm frame a cloud point `q` sits at `(x, y, z₀ + h)`, where `(x, y, z₀)` are its
//! coordinates at `h = 0`: the motion only shifts it along the palm's axis. A finger point at
//! `(f_x, f_y, f_z)` is within `c` of it exactly while `|z₀ + h − f_z| ≤ √(c² − ℓ²)`, with `ℓ`
//! the lateral distance `‖(x − f_x, y − f_y)‖ ≤ c`; coming from above, the pair enters the
//! clearance at `h = f_z − z₀ + √(c² − ℓ²)`. The palm disc (radius `R`, at `z = 0`) is at
//! distance `√(e² + (z₀ + h)²)` with `e = max(‖(x, y)‖ − R, 0)`: it enters at
//! `h = −z₀ + √(c² − e²)` when `e ≤ c`. Every pair is clear above its entry height, so the stop
//! is the largest entry height over all pairs, `h* = max` — no stepping.
//!
//! Only cloud points within the hand's lateral reach (the largest lateral radius of the palm
//! and the open fingers, plus `c`) of the axis can meet it. Those are binned on a lateral grid
//! of cell `c` in the frame of orientation 0; each finger point, turned by the orientation,
//! reads the 3 × 3 cells around it. The proximal points of an open finger stand on one line
//! along the axis, so only the foremost of them can enter first: finger points with the same
//! lateral position are merged, keeping the largest `f_z` (18 lookups instead of 30 at spread 0).
//! The palm's entry does not depend on the orientation and is computed once per point.
//!
//! # The start and the cases without a pose
//!
//! The start is effectively at infinity: every pair is clear above its entry height, so a hand
//! started anywhere beyond the whole cloud (farther along `n` than every cloud point, by more
//! than the 107 mm reach of the open fingers plus `c`) stops at the same `h*`. Hence the hand is
//! never within clearance at the start. The travel ends when the palm centre reaches the point
//! (`h = 0`): when `h* < 0`, or when no pair ever comes within `c`, the hand reaches the point
//! without touching the cloud and there is no approach pose (`None`). For a point of the cloud
//! this cannot happen (the palm's centre runs into the point itself at `h = c` at the latest); it
//! happens for points off the cloud.
//!
//! Only the cloud is an obstacle: the hand is the palm disc and the 30 finger points (as in the
//! closing simulation), the arm behind the palm is not modelled.

use nalgebra::{Isometry3, Point3, Vector3};

use super::hand::{BarrettHand, ClosingCloud, FingerJoints, hand_pose};
use crate::error::EnvError;

/// The default clearance at which the approach stops (docs/design.md §5: 5 mm), metres.
pub const DEFAULT_CLEARANCE: f64 = 0.005;

/// The pose (world from palm) at which the open hand, approaching `point` along `−normal`
/// turned by `orientation` (radians, as in [`hand_pose`]) at `spread`, stops with the palm disc
/// or a finger point at `clearance` from the nearest cloud point, or `None` when it reaches the
/// point without coming that close to the cloud (see the module documentation).
///
/// `normal` is the outward normal (towards the camera); any non-zero length. Errors: a
/// non-finite point or orientation, a zero or non-finite normal, a spread outside the hand's
/// range, a clearance that is not finite and positive.
pub fn approach_pose(
    hand: &BarrettHand,
    cloud: &ClosingCloud,
    point: &Point3<f64>,
    normal: &Vector3<f64>,
    orientation: f64,
    spread: f64,
    clearance: f64,
) -> Result<Option<Isometry3<f64>>, EnvError> {
    let model = ApproachModel::new(hand, spread, clearance)?;
    let mut scratch = ApproachScratch::default();
    let mut out = [None];
    model.poses(
        cloud.coordinates(),
        point,
        normal,
        &[orientation],
        &mut scratch,
        &mut out,
    )?;
    let [pose] = out;
    Ok(pose)
}

/// The open hand reduced to what the approach needs, for one spread and clearance: shared by
/// every approach of a grasp MDP.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ApproachModel {
    /// Finger points of the open hand `[x, y, z]` (palm frame), merged by lateral position with
    /// the largest `z` kept.
    fingers: Vec<[f64; 3]>,
    palm_radius: f64,
    clearance: f64,
    /// Lateral distance from the axis beyond which a cloud point cannot meet the hand.
    reach: f64,
    /// Cells per side of the lateral grid, and the inverse of the cell edge (the clearance).
    side: usize,
    inv_cell: f64,
}

/// Reusable buffers of [`ApproachModel::poses`].
#[derive(Debug, Default)]
pub(crate) struct ApproachScratch {
    /// Candidates `[x, y, z₀]` in the frame of orientation 0, then their cells.
    local: Vec<[f64; 3]>,
    cell_of: Vec<u32>,
    /// Grid CSR: `offsets[k]..offsets[k + 1]` indexes `sorted` for cell `k`.
    offsets: Vec<u32>,
    sorted: Vec<[f64; 3]>,
}

impl ApproachModel {
    /// Errors: a spread outside the hand's range, a clearance that is not finite and positive.
    pub(crate) fn new(
        hand: &BarrettHand,
        spread: f64,
        clearance: f64,
    ) -> Result<ApproachModel, EnvError> {
        if !(clearance.is_finite() && clearance > 0.0) {
            return Err(EnvError::param(
                "clearance",
                clearance,
                "must be finite and positive",
            ));
        }
        let open = hand.finger_points(spread, &[FingerJoints::default(); 3])?;
        let mut fingers: Vec<[f64; 3]> = Vec::with_capacity(open.len());
        for f in &open {
            match fingers.iter_mut().find(|g| g[0] == f.x && g[1] == f.y) {
                Some(g) => g[2] = g[2].max(f.z),
                None => fingers.push([f.x, f.y, f.z]),
            }
        }
        let palm_radius = hand.palm().radius;
        let lateral = fingers
            .iter()
            .map(|f| f[0].hypot(f[1]))
            .fold(palm_radius, f64::max);
        let reach = lateral + clearance;
        let side = ((2.0 * reach / clearance).ceil() as usize).max(1);
        Ok(ApproachModel {
            fingers,
            palm_radius,
            clearance,
            reach,
            side,
            inv_cell: 1.0 / clearance,
        })
    }

    /// The approach poses at `point` along `−normal` for each of `orientations` into `out`
    /// (same length), against the cloud `cloud`.
    pub(crate) fn poses(
        &self,
        cloud: &[[f64; 3]],
        point: &Point3<f64>,
        normal: &Vector3<f64>,
        orientations: &[f64],
        scratch: &mut ApproachScratch,
        out: &mut [Option<Isometry3<f64>>],
    ) -> Result<(), EnvError> {
        assert_eq!(orientations.len(), out.len(), "one pose per orientation");
        if let Some(o) = orientations.iter().find(|o| !o.is_finite()) {
            return Err(EnvError::param("orientation", o, "must be finite"));
        }
        // hand_pose checks the point and the normal.
        let frame = hand_pose(point, &(-normal), 0.0)?;
        let n = normal.normalize();
        let palm = self.bin(cloud, point, &frame, scratch);
        for (&o, slot) in orientations.iter().zip(out.iter_mut()) {
            let h = self.finger_entry(o, palm, scratch);
            *slot = if h >= 0.0 {
                Some(hand_pose(&(point + h * n), &(-n), o)?)
            } else {
                None
            };
        }
        Ok(())
    }

    /// Grid cell of a lateral coordinate `v ∈ [−reach, reach]` (clamped).
    #[inline]
    fn cell(&self, v: f64) -> usize {
        (((v + self.reach) * self.inv_cell).floor().max(0.0) as usize).min(self.side - 1)
    }

    /// Collects the cloud points within the lateral reach in the frame of orientation 0 (at
    /// `h = 0`), bins them on the lateral grid, and returns the palm's entry height
    /// `max −z₀ + √(c² − e²)` over the candidates with `e ≤ c` (`−∞` if none).
    fn bin(
        &self,
        cloud: &[[f64; 3]],
        point: &Point3<f64>,
        frame: &Isometry3<f64>,
        scratch: &mut ApproachScratch,
    ) -> f64 {
        let r = frame.rotation.to_rotation_matrix().into_inner();
        let (ax, ay, az) = (r.column(0), r.column(1), r.column(2));
        let reach2 = self.reach * self.reach;
        let c = self.clearance;
        let palm_reach2 = (self.palm_radius + c).powi(2);
        let mut palm = f64::NEG_INFINITY;
        scratch.local.clear();
        scratch.cell_of.clear();
        for q in cloud {
            let d = [q[0] - point.x, q[1] - point.y, q[2] - point.z];
            let x = d[0] * ax[0] + d[1] * ax[1] + d[2] * ax[2];
            let y = d[0] * ay[0] + d[1] * ay[1] + d[2] * ay[2];
            let r2 = x * x + y * y;
            if r2 > reach2 {
                continue;
            }
            let z = d[0] * az[0] + d[1] * az[1] + d[2] * az[2];
            if r2 <= palm_reach2 {
                let e = (r2.sqrt() - self.palm_radius).max(0.0);
                if e <= c {
                    palm = palm.max(-z + (c * c - e * e).sqrt());
                }
            }
            scratch.local.push([x, y, z]);
            scratch
                .cell_of
                .push((self.cell(x) + self.side * self.cell(y)) as u32);
        }
        // Counting sort by cell.
        let cells = self.side * self.side;
        scratch.offsets.clear();
        scratch.offsets.resize(cells + 1, 0);
        for &k in &scratch.cell_of {
            scratch.offsets[k as usize + 1] += 1;
        }
        for k in 0..cells {
            scratch.offsets[k + 1] += scratch.offsets[k];
        }
        scratch.sorted.clear();
        scratch.sorted.resize(scratch.local.len(), [0.0; 3]);
        // `offsets[k]` serves as the cursor of cell k, then is restored from `offsets[k + 1]`.
        for (p, &k) in scratch.local.iter().zip(&scratch.cell_of) {
            let slot = &mut scratch.offsets[k as usize];
            scratch.sorted[*slot as usize] = *p;
            *slot += 1;
        }
        for k in (1..=cells).rev() {
            scratch.offsets[k] = scratch.offsets[k - 1];
        }
        scratch.offsets[0] = 0;
        palm
    }

    /// The larger of `floor` and the fingers' entry height at orientation `o`,
    /// `max f_z − z₀ + √(c² − ℓ²)` over pairs with lateral distance `ℓ ≤ c`.
    fn finger_entry(&self, o: f64, floor: f64, scratch: &ApproachScratch) -> f64 {
        let c = self.clearance;
        let c2 = c * c;
        let (sin, cos) = o.sin_cos();
        let mut best = floor;
        for f in &self.fingers {
            // The finger point in the frame of orientation 0: turned by o about the axis.
            let (ex, ey) = (f[0] * cos - f[1] * sin, f[0] * sin + f[1] * cos);
            let (x0, x1) = (self.cell(ex - c), self.cell(ex + c));
            let (y0, y1) = (self.cell(ey - c), self.cell(ey + c));
            for cy in y0..=y1 {
                let row = cy * self.side;
                let range =
                    scratch.offsets[row + x0] as usize..scratch.offsets[row + x1 + 1] as usize;
                for p in &scratch.sorted[range] {
                    // No pair of this point can beat `best`: skip the square root.
                    if f[2] - p[2] + c <= best {
                        continue;
                    }
                    let (dx, dy) = (p[0] - ex, p[1] - ey);
                    let l2 = dx * dx + dy * dy;
                    if l2 <= c2 {
                        best = best.max(f[2] - p[2] + (c2 - l2).sqrt());
                    }
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grasp::hand::HandParams;

    #[test]
    fn open_fingers_merge_to_six_lookups_each() {
        let hand = HandParams::default().check().unwrap();
        let m = ApproachModel::new(&hand, 0.0, DEFAULT_CLEARANCE).unwrap();
        assert_eq!(m.fingers.len(), 18);
        // The foremost proximal point of each finger, 60 mm out, survives the merge.
        assert!(
            m.fingers
                .iter()
                .filter(|f| (f[2] - 0.060).abs() < 1e-12)
                .count()
                == 3
        );
        assert!(ApproachModel::new(&hand, 0.0, 0.0).is_err());
        assert!(ApproachModel::new(&hand, -0.1, DEFAULT_CLEARANCE).is_err());
    }

    #[test]
    fn the_grid_keeps_every_candidate_once() {
        let hand = HandParams::default().check().unwrap();
        let m = ApproachModel::new(&hand, 0.3, DEFAULT_CLEARANCE).unwrap();
        let cloud: Vec<[f64; 3]> = (0..500)
            .map(|i| {
                let t = i as f64 * 0.37;
                [0.08 * t.sin(), 0.08 * (1.3 * t).cos(), 0.01 * t.cos()]
            })
            .collect();
        let mut s = ApproachScratch::default();
        let frame = hand_pose(&Point3::origin(), &Vector3::new(0.0, 0.0, -1.0), 0.0).unwrap();
        m.bin(&cloud, &Point3::origin(), &frame, &mut s);
        assert_eq!(s.sorted.len(), s.local.len());
        assert_eq!(*s.offsets.last().unwrap() as usize, s.local.len());
        for k in 0..m.side * m.side {
            for p in &s.sorted[s.offsets[k] as usize..s.offsets[k + 1] as usize] {
                assert_eq!(m.cell(p[0]) + m.side * m.cell(p[1]), k);
            }
        }
        let mut a: Vec<_> = s.local.iter().map(|p| p.map(f64::to_bits)).collect();
        let mut b: Vec<_> = s.sorted.iter().map(|p| p.map(f64::to_bits)).collect();
        a.sort_unstable();
        b.sort_unstable();
        assert_eq!(a, b);
    }
}
