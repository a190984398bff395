//! The approach and the 3-step grasp MDP: the analytic approach against a brute-force stepping
//! reference and on a plane, the kernels of the feature maps, and on a small captured view the
//! layered indexing, the graphs, the features against the closing at the stored poses,
//! determinism across thread counts, the environment against the explicit finite MDP, and
//! backward induction against brute force.

use std::collections::HashSet;
use std::f64::consts::PI;
use std::sync::OnceLock;

use envs::grasp::{
    BarrettHand, CameraParams, ClosingCloud, CloudParams, DEFAULT_CLEARANCE, FINGER_POINTS,
    FingerJoints, GraspEnv, GraspMdp, GraspParams, GraspState, GraspView, HandParams, MugShape,
    PointCloud, R1_DIM, R2_DIM, ScatterDescriptor, ValidGraspParams, approach_pose, hand_pose,
    r1_features, r2_features,
};
use nalgebra::{Isometry3, Point3, Vector3};
use proptest::prelude::*;
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rl_core::{Env, backward_induction};

const MM: f64 = 1e-3;

fn hand() -> BarrettHand {
    HandParams::default().check().unwrap()
}

/// Smallest distance from the open hand at `pose` (palm disc and 30 finger points) to `cloud`.
fn hand_clearance(
    hand: &BarrettHand,
    pose: &Isometry3<f64>,
    spread: f64,
    cloud: &[Point3<f64>],
) -> f64 {
    let fingers = hand
        .finger_points(spread, &[FingerJoints::default(); 3])
        .unwrap();
    let palm = hand.palm();
    cloud
        .iter()
        .map(|q| {
            let local = pose.inverse_transform_point(q);
            fingers
                .iter()
                .map(|f| (local - f).norm())
                .fold(palm.distance(&local), f64::min)
        })
        .fold(f64::INFINITY, f64::min)
}

/// The first palm height `h` (palm centre at `point + h·n`), stepping down by `step` from
/// `start` to 0 (inclusive), at which the open hand is within `clearance` of the cloud.
#[allow(clippy::too_many_arguments)]
fn stepped_stop(
    hand: &BarrettHand,
    cloud: &[Point3<f64>],
    point: &Point3<f64>,
    n: &Vector3<f64>,
    orientation: f64,
    spread: f64,
    clearance: f64,
    start: f64,
    step: f64,
) -> Option<f64> {
    let steps = (start / step).ceil() as usize;
    (0..=steps)
        .map(|k| (start - k as f64 * step).max(0.0))
        .find(|&h| {
            let pose = hand_pose(&(point + h * n), &(-n), orientation).unwrap();
            hand_clearance(hand, &pose, spread, cloud) <= clearance
        })
}

fn unit(v: [f64; 3]) -> Option<Vector3<f64>> {
    Vector3::from(v).try_normalize(1e-3)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 40, .. ProptestConfig::default() })]

    /// The analytic stop against stepping: a stepped detection at clearance `c` is a state
    /// within `c`, so it cannot come before (above) the analytic stop; and below the analytic
    /// stop the hand stays within `c + η` over a stretch of at least `√(2cη + η²)` (3.3 mm), so
    /// stepping at `c + η` with 0.5 mm steps finds it within one step.
    #[test]
    fn approach_matches_stepping(
        raw in prop::collection::vec(prop::array::uniform3(-0.12f64..0.12), 1..25),
        on_cloud in any::<bool>(),
        dir in prop::array::uniform3(-1.0f64..1.0),
        orientation in 0.0f64..PI,
        spread in 0.0f64..1.5,
    ) {
        let Some(n) = unit(dir) else { return Ok(()) };
        let hand = hand();
        let cloud: Vec<Point3<f64>> = raw.iter().map(|&p| Point3::from(p)).collect();
        let point = if on_cloud { cloud[0] } else { Point3::new(0.01, -0.02, 0.0) };
        let c = DEFAULT_CLEARANCE;
        let cc = ClosingCloud::new(&cloud).unwrap();
        let got = approach_pose(&hand, &cc, &point, &n, orientation, spread, c).unwrap();
        // Above every cloud point by more than the open hand's 107 mm reach plus c.
        let start = cloud.iter().map(|q| (q - point).dot(&n)).fold(0.0, f64::max) + 0.13;
        let (step, eta) = (0.5 * MM, 1.0 * MM);
        let at_c = stepped_stop(&hand, &cloud, &point, &n, orientation, spread, c, start, step);
        let at_ce = stepped_stop(&hand, &cloud, &point, &n, orientation, spread, c + eta, start, step);
        match got {
            None => {
                prop_assert!(!on_cloud, "a cloud point is always reached");
                prop_assert!(at_c.is_none(), "stepping met the cloud at h = {at_c:?}");
            }
            Some(pose) => {
                // The pose: hand_pose on the approach line.
                let h = (pose.translation.vector - point.coords).dot(&n);
                let expected = hand_pose(&(point + h * n), &(-n), orientation).unwrap();
                prop_assert!((pose.translation.vector - expected.translation.vector).norm() < 1e-12);
                prop_assert!(pose.rotation.angle_to(&expected.rotation) < 1e-9);
                prop_assert!(h >= 0.0);
                // Exactly at the clearance.
                let d = hand_clearance(&hand, &pose, spread, &cloud);
                prop_assert!((d - c).abs() < 1e-9, "clearance at the stop {d}");
                if let Some(hc) = at_c {
                    prop_assert!(hc <= h + 1e-9, "stepping at c found {hc} above the stop {h}");
                }
                let he = at_ce.expect("stepping at c + η meets the cloud");
                prop_assert!(he >= h - step - 1e-9, "stepping at c + η: {he}, stop {h}");
            }
        }
    }
}

#[test]
fn on_a_plane_the_hand_stops_at_the_clearance() {
    let hand = hand();
    // A 1 mm grid on z = 0, ±130 mm.
    let g = 1.0 * MM;
    let cloud: Vec<Point3<f64>> = (-130..=130)
        .flat_map(|i| (-130..=130).map(move |j| Point3::new(i as f64 * g, j as f64 * g, 0.0)))
        .collect();
    let cc = ClosingCloud::new(&cloud).unwrap();
    // The open fingertips stand 70 mm + 50 mm·cos 42° ahead of the palm (docs/design.md §5).
    let tip = 70.0 * MM + 50.0 * MM * 42f64.to_radians().cos();
    let c = DEFAULT_CLEARANCE;
    for k in 0..8 {
        let o = k as f64 * PI / 8.0;
        let point = Point3::new(0.004, -0.003, 0.0);
        let pose = approach_pose(&hand, &cc, &point, &Vector3::z(), o, 0.0, c)
            .unwrap()
            .expect("the plane is met");
        let palm_height = pose.translation.vector.z;
        // The grid point nearest under a fingertip is within g/√2 of it laterally, so the
        // fingertip stops between √(c² − g²/2) and c above the plane.
        let lo = tip + (c * c - g * g / 2.0).sqrt();
        assert!(
            palm_height >= lo - 1e-12 && palm_height <= tip + c + 1e-12,
            "orientation {k}: palm at {palm_height}, expected [{lo}, {}]",
            tip + c
        );
        assert!((hand_clearance(&hand, &pose, 0.0, &cloud) - c).abs() < 1e-9);
        // The axis passes through the point.
        assert!((pose.translation.vector.xy() - point.coords.xy()).norm() < 1e-12);
    }
    // Off the plane's edge nothing is met.
    let far = Point3::new(1.0, 0.0, 0.0);
    assert_eq!(
        approach_pose(&hand, &cc, &far, &Vector3::z(), 0.0, 0.0, c).unwrap(),
        None
    );
    // Errors.
    let p = Point3::origin();
    assert!(approach_pose(&hand, &cc, &p, &Vector3::zeros(), 0.0, 0.0, c).is_err());
    assert!(approach_pose(&hand, &cc, &p, &Vector3::z(), f64::NAN, 0.0, c).is_err());
    assert!(approach_pose(&hand, &cc, &p, &Vector3::z(), 0.0, -0.1, c).is_err());
    assert!(approach_pose(&hand, &cc, &p, &Vector3::z(), 0.0, 0.0, 0.0).is_err());
}

#[test]
fn feature_maps_are_the_kernels_in_primal_form() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let r = 0.015;
    for _ in 0..100 {
        let l: [f64; 3] = std::array::from_fn(|_| rng.random_range(0.0..r * r));
        let m: [f64; 3] = std::array::from_fn(|_| rng.random_range(0.0..r * r));
        let (dl, dm) = (
            ScatterDescriptor::from_eigenvalues(l),
            ScatterDescriptor::from_eigenvalues(m),
        );
        let x = dl.eigenvalues.map(|v| v / (r * r));
        let y = dm.eigenvalues.map(|v| v / (r * r));
        let k = (1.0 + x[0] * y[0] + x[1] * y[1] + x[2] * y[2]).powi(2);
        let (fx, fy) = (r1_features(&dl, r), r1_features(&dm, r));
        let dot: f64 = fx.iter().zip(&fy).map(|(a, b)| a * b).sum();
        assert!((dot - k).abs() < 1e-12, "{dot} vs {k}");

        let a: [bool; FINGER_POINTS] = std::array::from_fn(|_| rng.random());
        let b: [bool; FINGER_POINTS] = std::array::from_fn(|_| rng.random());
        let hamming = a.iter().zip(&b).filter(|(u, v)| u != v).count();
        let (fa, fb) = (r2_features(&a), r2_features(&b));
        let dot: f64 = fa.iter().zip(&fb).map(|(u, v)| u * v).sum();
        assert_eq!(dot, (FINGER_POINTS - hamming) as f64);
        assert!(fa.iter().all(|&v| v == 0.0 || v == 1.0));
    }
}

#[test]
fn parameters_are_checked() {
    assert!(GraspParams::new().check().is_ok());
    assert!(GraspParams::new().views(0).check().is_err());
    assert!(GraspParams::new().orientations(0).check().is_err());
    assert!(GraspParams::new().orientation_k(0).check().is_err());
    assert!(GraspParams::new().clearance(-1e-3).check().is_err());
    assert!(GraspParams::new().clearance(f64::NAN).check().is_err());
    // A zero gap stops the hand exactly at the contact distance.
    let touching = GraspParams::new().clearance(0.0).check().unwrap();
    assert_eq!(
        touching.approach_clearance(),
        HandParams::default().contact_distance
    );
    assert!(GraspParams::new().clearance(f64::INFINITY).check().is_err());
    assert!(GraspParams::new().spread(4.0).check().is_err());
    assert!(GraspParams::new().elevation(2.0).check().is_err());
    assert!(GraspParams::new().distance(-1.0).check().is_err());
    assert!(
        GraspParams::new()
            .cloud(CloudParams::new().voxel(0.0))
            .check()
            .is_err()
    );
    let p = GraspParams::new().orientations(2).check().unwrap();
    assert_eq!(p.orientation_k(), 1);
    assert_eq!(p.orientation_angles(), vec![0.0, PI / 2.0]);
}

/// A small view: a procedural mug seen from view 0 (the handle side) by a 200×150 camera
/// (f = 164 px, the default field of view), 7 mm voxels, 4 orientations.
fn small_params() -> ValidGraspParams {
    GraspParams::new()
        .camera(CameraParams::new().resolution(200, 150).focal(164.0))
        .cloud(CloudParams::new().voxel(0.007))
        .orientations(4)
        .check()
        .unwrap()
}

fn small() -> &'static (ValidGraspParams, GraspView, GraspMdp) {
    static SMALL: OnceLock<(ValidGraspParams, GraspView, GraspMdp)> = OnceLock::new();
    SMALL.get_or_init(|| {
        let params = small_params();
        let mug = MugShape::random(&mut ChaCha8Rng::seed_from_u64(5))
            .build()
            .unwrap();
        let view = GraspView::capture(&mug, 0, &params, &mut ChaCha8Rng::seed_from_u64(6)).unwrap();
        let mdp = GraspMdp::build(&view, &params).unwrap();
        (params, view, mdp)
    })
}

#[test]
fn the_view_and_the_shapes() {
    let (params, view, mdp) = small();
    let (np, no) = (view.len(), params.num_orientations());
    assert!((50..=400).contains(&np), "{np} points");
    assert!(view.has_handle_points(), "view 0 faces the handle");
    assert_eq!(view.normals().len(), np);
    assert_eq!(view.descriptors().len(), np);
    assert_eq!(view.handle().len(), np);
    assert_eq!(view.triangles().len(), np);
    // Normals are unit and face the camera.
    for (p, n) in view.points().iter().zip(view.normals()) {
        assert!((n.norm() - 1.0).abs() < 1e-9);
        assert!(n.dot(&(view.viewpoint() - p)) >= 0.0);
    }
    assert_eq!((mdp.num_points(), mdp.num_orientations()), (np, no));
    assert_eq!(mdp.r1_table().len(), np * R1_DIM);
    assert_eq!(mdp.r2_table().len(), np * no * R2_DIM);
    assert_eq!(mdp.num_states(), np * no + np + 2);
    assert_eq!(mdp.num_actions(), np + 1);
    // Every point of the cloud is reached (module documentation of the approach).
    assert!((0..np).all(|p| (0..no).all(|o| mdp.approach_ok(p, o))));
    // R1 from the descriptors.
    let r = params.cloud().descriptor_radius();
    for (p, d) in view.descriptors().iter().enumerate() {
        assert_eq!(mdp.r1_features(p), r1_features(d, r));
    }
    // A view without handle labels.
    let cloud = PointCloud {
        points: view.points().to_vec(),
        triangles: view.triangles().to_vec(),
        handle: vec![false; np],
        normals: None,
    };
    let other = GraspView::from_cloud(&cloud, view.viewpoint(), params).unwrap();
    assert!(!other.has_handle_points());
    let bad = PointCloud {
        handle: vec![false; np - 1],
        ..cloud
    };
    assert!(GraspView::from_cloud(&bad, view.viewpoint(), params).is_err());
}

#[test]
fn state_indices_round_trip() {
    let (_, _, mdp) = small();
    let (np, no) = (mdp.num_points(), mdp.num_orientations());
    let mut seen = HashSet::new();
    for i in 0..mdp.num_states() {
        let s = mdp.state(i).unwrap();
        assert_eq!(mdp.state_index(s).unwrap(), i);
        assert!(seen.insert(s));
    }
    assert!(mdp.state(mdp.num_states()).is_err());
    assert_eq!(mdp.state(0).unwrap(), GraspState::Start);
    assert_eq!(mdp.state(np).unwrap(), GraspState::Point(np - 1));
    assert_eq!(
        mdp.state(1 + np).unwrap(),
        GraspState::Pose {
            point: 0,
            orientation: 0
        }
    );
    assert_eq!(
        mdp.state(2 + np).unwrap(),
        GraspState::Pose {
            point: 0,
            orientation: 1
        }
    );
    assert_eq!(mdp.state(mdp.num_states() - 1).unwrap(), GraspState::Done);
    assert!(mdp.state_index(GraspState::Point(np)).is_err());
    assert!(
        mdp.state_index(GraspState::Pose {
            point: 0,
            orientation: no
        })
        .is_err()
    );
    for p in [0, np / 2, np - 1] {
        for o in 0..no {
            assert_eq!(mdp.pair(p, o), p * no + o);
        }
    }
}

#[test]
fn graphs_have_the_documented_structure() {
    let (params, view, mdp) = small();
    let (np, no) = (mdp.num_points(), mdp.num_orientations());
    let pg = mdp.point_graph();
    assert_eq!(pg, &params.cloud().knn_graph(view.points()).unwrap());
    assert_eq!(pg.num_nodes(), np);
    for i in 0..np {
        assert!(pg.degree(i) >= 6);
        for &j in pg.neighbors(i) {
            assert_eq!(pg.weight(j as usize, i), Some(1.0));
        }
    }
    // Orientations: the cycle over the closing lines.
    let og = mdp.orientation_graph();
    assert_eq!(og.num_nodes(), no);
    for o in 0..no {
        let mut nb: Vec<usize> = og.neighbors(o).iter().map(|&j| j as usize).collect();
        nb.sort_unstable();
        let mut expected = vec![(o + 1) % no, (o + no - 1) % no];
        expected.sort_unstable();
        assert_eq!(nb, expected, "orientation {o}");
    }
    // The product: exactly the point edges at equal orientation and the orientation edges at
    // equal point.
    let prod = mdp.product_graph();
    assert_eq!(prod.num_nodes(), np * no);
    assert_eq!(prod.num_edges(), pg.num_edges() * no + og.num_edges() * np);
    for p in 0..np {
        for o in 0..no {
            let k = p * no + o;
            assert_eq!(prod.degree(k), pg.degree(p) + og.degree(o));
            for &j in prod.neighbors(k) {
                let (q, u) = (j as usize / no, j as usize % no);
                let ok =
                    (u == o && pg.weight(p, q).is_some()) || (q == p && og.weight(o, u).is_some());
                assert!(ok, "({p}, {o}) ~ ({q}, {u})");
            }
        }
    }
    // With 8 orientations, 157.5° is a neighbour of 0°.
    let p8 = GraspParams::new().check().unwrap();
    assert_eq!(p8.orientation(7), 7.0 * PI / 8.0);
}

#[test]
fn features_match_the_closing_at_the_stored_pose() {
    let (params, view, mdp) = small();
    let cloud = ClosingCloud::new(view.points()).unwrap();
    let hand = params.hand();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for _ in 0..40 {
        let p = rng.random_range(0..mdp.num_points());
        let o = rng.random_range(0..mdp.num_orientations());
        let pose = mdp.pose(p, o).unwrap();
        let again = approach_pose(
            hand,
            &cloud,
            &view.points()[p],
            &view.normals()[p],
            mdp.orientations()[o],
            params.spread(),
            params.approach_clearance(),
        )
        .unwrap()
        .unwrap();
        assert_eq!(pose, &again);
        assert!(
            (hand_clearance(hand, pose, 0.0, view.points()) - params.approach_clearance()).abs()
                < 1e-9
        );
        let closing = hand.close(&cloud, pose, params.spread()).unwrap();
        assert_eq!(mdp.closing(p, o), Some(&closing));
        assert_eq!(mdp.contacts(p, o), closing.contacts);
        let f = mdp.r2_features(p, o);
        for k in 0..FINGER_POINTS {
            let b = if closing.contacts[k] { 1.0 } else { 0.0 };
            assert_eq!((f[k], f[FINGER_POINTS + k]), (b, 1.0 - b));
        }
    }
}

#[test]
fn the_build_does_not_depend_on_the_thread_count() {
    let (params, view, mdp) = small();
    let pool = |n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
    };
    let one = pool(1).install(|| GraspMdp::build(view, params).unwrap());
    let two = pool(2).install(|| GraspMdp::build(view, params).unwrap());
    assert_eq!(one, two);
    assert_eq!(&one, mdp);
}

#[test]
fn the_env_follows_the_finite_mdp() {
    let (_, _, mdp) = small();
    let (np, no) = (mdp.num_points(), mdp.num_orientations());
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let success: Vec<bool> = (0..np * no).map(|_| rng.random_bool(0.3)).collect();
    let r2: Vec<f64> = success.iter().map(|&s| f64::from(u8::from(s))).collect();
    let finite = mdp.to_finite_mdp(&vec![0.0; np], &r2).unwrap();
    let mut env = GraspEnv::new(mdp, &success).unwrap();
    assert!(env.step(&0).is_err(), "before reset");
    assert_eq!(env.observation_space().n(), finite.num_states());
    assert_eq!(env.action_space().n(), finite.num_actions());
    let done = mdp.num_states() - 1;
    let mut paid = 0.0;
    for episode in 0..300 {
        let (mut s, ()) = env.reset(Some(episode));
        assert_eq!(s, 0);
        assert_eq!(finite.init()[0], 1.0);
        loop {
            // Mostly choices, sometimes a restart or a padded action.
            let state = mdp.state(s).unwrap();
            let a = if rng.random_bool(0.85) && mdp.choices(state) > 0 {
                rng.random_range(0..mdp.choices(state))
            } else {
                rng.random_range(0..mdp.num_actions())
            };
            let step = env.step(&a).unwrap();
            let (next, prob) = finite.successors(s, a);
            assert_eq!((next, prob), (&[step.obs as u32][..], &[1.0][..]));
            assert_eq!(step.reward, finite.reward(s, a));
            assert_eq!(step.terminated, step.obs == done);
            assert!(!step.truncated);
            paid += step.reward;
            s = step.obs;
            if step.terminated {
                break;
            }
        }
        assert!(env.step(&0).is_err(), "after the end");
    }
    assert!(paid > 0.0, "some episodes closed on a success");
    assert!(env.step(&mdp.num_actions()).is_err());
    env.reset(None);
    assert!(
        env.step(&mdp.num_actions()).is_err(),
        "outside the action space"
    );
    assert!(GraspEnv::new(mdp, &success[1..]).is_err());
    assert!(mdp.to_finite_mdp(&vec![0.0; np + 1], &r2).is_err());
    assert!(mdp.to_finite_mdp(&vec![f64::NAN; np], &r2).is_err());
}

#[test]
fn backward_induction_finds_the_brute_force_best_grasp() {
    let (_, _, mdp) = small();
    let (np, no) = (mdp.num_points(), mdp.num_orientations());
    let mut rng = ChaCha8Rng::seed_from_u64(33);
    for _ in 0..3 {
        let r1: Vec<f64> = (0..np).map(|_| rng.random_range(-1.0..0.5)).collect();
        let r2: Vec<f64> = (0..np * no).map(|_| rng.random_range(-1.0..1.0)).collect();
        let finite = mdp.to_finite_mdp(&r1, &r2).unwrap();
        let opt = backward_induction(&finite).unwrap();
        // Every plan: restart at once (0), or point p and then restart (0), or (p, o) and then
        // restart (r1) or close (r1 + r2).
        let mut best = 0.0f64;
        for p in 0..np {
            for o in 0..no {
                let k = p * no + o;
                best = best.max(r1[p]).max(r1[p] + r2[k]);
            }
        }
        assert!((opt.values.v(0)[0] - best).abs() < 1e-12);
        // Following the optimal policy earns it.
        let (mut s, mut ret) = (0usize, 0.0);
        for t in 0..3 {
            let a = opt.policy.rules()[t].action(s);
            ret += finite.reward(s, a);
            s = finite.successors(s, a).0[0] as usize;
        }
        assert!((ret - best).abs() < 1e-12);
    }
}
