//! The expert of the grasp experiment (docs/design.md §5, paper §5.2): it knows the object's true
//! mesh and handle, labels every (surface point, orientation) of the MDP with whether closing
//! there succeeds, picks at every point the orientation it would use, and draws the
//! demonstrations (the paper trains on six) from its successful grasps.
//!
//! # Choices the paper and docs/design.md leave open
//!
//! * **Labels.** Every `(p, o)` with an approach pose is judged by the success test of
//!   [`TrueMesh::evaluate`]; the expert closes exactly where the grasp succeeds and restarts
//!   elsewhere (docs/design.md §5's default full labelling). A point whose approach failed (no
//!   pose) is labelled restart at every orientation. The cheap criteria go first and a grasp
//!   that fails one is not simulated further: a handleless object, directions that pass the
//!   axis test against no segment of the grip polylines (with 8 orientations over 180°, most
//!   of them), then a colliding approach; the labels are those of the full test (a unit test
//!   compares them). The evaluations run in parallel; each is deterministic and the results are
//!   collected in index order, so the labels do not depend on the thread count.
//! * **The orientation at a point.** Among the orientations that succeed at `p`, the one with
//!   the largest *margin* — the smaller of the closing and approach directions' slacks to the
//!   ±22.5° axis test, see [`GraspOutcome::margin`] — so the expert prefers the grasp that is
//!   the most robustly orthogonal to the handle; ties go to the smaller orientation index. No
//!   successful orientation: `None`, the expert restarts at that point.
//! * **Demonstrations.** `n` successful grasps at distinct points, spread over the handle by
//!   farthest-point sampling on the grasp points (the contacts' centroids) of the points'
//!   chosen grasps: the first point is drawn uniformly from the caller's generator, each next
//!   one is the point farthest from those already chosen (ties to the smaller index). Fewer
//!   than `n` when fewer points succeed, none for an object the expert cannot grasp.

use nalgebra::{Isometry3, Point3};
use rand::{Rng, RngExt};
use rayon::prelude::*;

use super::hand::{BarrettHand, FingerJoints};
use super::success::{GraspOutcome, TrueMesh};
use crate::error::EnvError;

/// The expert's labels on the states of one object's MDP.
#[derive(Debug, Clone, PartialEq)]
pub struct ExpertLabels {
    /// Number of surface points.
    pub n_points: usize,
    /// Number of hand orientations per point.
    pub n_orientations: usize,
    /// `success[p · n_orientations + o]`: closing at point `p` with orientation `o` succeeds on
    /// the true mesh (the expert closes there, and restarts elsewhere).
    pub success: Vec<bool>,
    /// Per point, the orientation the expert uses there (`None`: it restarts at that point).
    pub orientation: Vec<Option<usize>>,
    /// Per point, the grasp point of the chosen orientation's grasp (`None` where the expert
    /// restarts).
    pub grasp_point: Vec<Option<Point3<f64>>>,
    /// Per point, the joint angles of the chosen grasp's hand closed on the true mesh (`None`
    /// where the expert restarts): what a picture of the expert's grasp draws.
    pub joints: Vec<Option<[FingerJoints; 3]>>,
}

/// Labels every `(p, o)` of `poses` (indexed `p · n_orientations + o`; `None` where the
/// approach failed) with the success test of `true_mesh` for `hand` at `spread`, and picks the
/// expert's orientation at each point (see the module documentation). Errors:
/// `n_orientations = 0`, a pose count that is not a multiple of it, a spread outside the hand's
/// range.
pub fn expert_labels(
    true_mesh: &TrueMesh,
    hand: &BarrettHand,
    poses: &[Option<Isometry3<f64>>],
    n_orientations: usize,
    spread: f64,
) -> Result<ExpertLabels, EnvError> {
    if n_orientations == 0 {
        return Err(EnvError::param(
            "n_orientations",
            0,
            "at least one orientation per point",
        ));
    }
    if !poses.len().is_multiple_of(n_orientations) {
        return Err(EnvError::param(
            "poses",
            poses.len(),
            format!("one pose per (point, orientation): a multiple of {n_orientations}"),
        ));
    }
    // The hand's sweep points, once for every pose (this also validates the spread, whatever
    // the poses).
    let sweep = true_mesh.sweep_points(hand, spread)?;
    let outcomes: Vec<Option<GraspOutcome>> = poses
        .par_iter()
        .map(|pose| match pose {
            Some(pose) => true_mesh.evaluate_if_feasible(hand, pose, spread, &sweep),
            None => Ok(None),
        })
        .collect::<Result<_, EnvError>>()?;
    let n_points = poses.len() / n_orientations;
    let success: Vec<bool> = outcomes
        .iter()
        .map(|o| o.as_ref().is_some_and(|o| o.success))
        .collect();
    let mut orientation = Vec::with_capacity(n_points);
    let mut grasp_point = Vec::with_capacity(n_points);
    let mut joints = Vec::with_capacity(n_points);
    for p in 0..n_points {
        let mut best: Option<(usize, f64)> = None;
        for o in 0..n_orientations {
            let k = p * n_orientations + o;
            if let Some(out) = outcomes[k].as_ref().filter(|out| out.success) {
                let m = out.margin.unwrap_or(f64::NEG_INFINITY);
                if best.is_none_or(|(_, b)| m > b) {
                    best = Some((o, m));
                }
            }
        }
        let chosen = best.and_then(|(o, _)| outcomes[p * n_orientations + o].as_ref());
        orientation.push(best.map(|(o, _)| o));
        grasp_point.push(chosen.map(|out| out.grasp_point));
        joints.push(chosen.map(|out| out.closing.joints));
    }
    Ok(ExpertLabels {
        n_points,
        n_orientations,
        success,
        orientation,
        grasp_point,
        joints,
    })
}

impl ExpertLabels {
    /// Whether closing at point `p` with orientation `o` succeeds.
    ///
    /// # Panics
    /// If `p` or `o` is out of range, like slice indexing.
    pub fn succeeds(&self, p: usize, o: usize) -> bool {
        assert!(o < self.n_orientations, "orientation {o} out of range");
        self.success[p * self.n_orientations + o]
    }

    /// Number of points at which the expert grasps (has a successful orientation).
    pub fn n_grasp_points(&self) -> usize {
        self.orientation.iter().filter(|o| o.is_some()).count()
    }

    /// Up to `n` demonstrations `(point, orientation)`: successful grasps at distinct points,
    /// spread over the handle by farthest-point sampling from a first point drawn from `rng`
    /// (see the module documentation). Returns `min(n, self.n_grasp_points())` pairs, in the
    /// order chosen.
    pub fn demonstrations<R: Rng + ?Sized>(&self, n: usize, rng: &mut R) -> Vec<(usize, usize)> {
        let candidates: Vec<(usize, usize, Point3<f64>)> = (0..self.n_points)
            .filter_map(|p| {
                let o = self.orientation[p]?;
                let g = self.grasp_point[p]?;
                Some((p, o, g))
            })
            .collect();
        let n = n.min(candidates.len());
        if n == 0 {
            return Vec::new();
        }
        let mut chosen = Vec::with_capacity(n);
        let mut taken = vec![false; candidates.len()];
        // Distance of each candidate to the chosen set.
        let mut dist = vec![f64::INFINITY; candidates.len()];
        let mut next = rng.random_range(0..candidates.len());
        loop {
            taken[next] = true;
            let (p, o, g) = candidates[next];
            chosen.push((p, o));
            if chosen.len() == n {
                return chosen;
            }
            let mut best: Option<(usize, f64)> = None;
            for (i, c) in candidates.iter().enumerate() {
                dist[i] = dist[i].min((c.2 - g).norm());
                if !taken[i] && best.is_none_or(|(_, b)| dist[i] > b) {
                    best = Some((i, dist[i]));
                }
            }
            // n ≤ candidates.len(): an untaken candidate remains.
            let Some((i, _)) = best else {
                return chosen;
            };
            next = i;
        }
    }
}
