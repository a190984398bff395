//! The success test on the true mesh: handle grasps of the real pybullet mug accepted, rotated,
//! body and penetrating grasps rejected for the documented reasons; the dense surface sampling
//! against its covering bound; determinism; handleless objects.
//!
//! Hand poses are found from the geometry alone. The pybullet mug's body is a cylinder of radius
//! 41 mm and height 100 mm about the `z` axis; its handle is a vertical bar at
//! `y ∈ [73.7, 80.6]` mm, `|x| ≤ 5.5` mm, joined to the body by two arms near `z = 21` and
//! `79` mm, with the vertical grip axis `x = 0, y = 75.1` mm. The open Barrett hand is 100 mm
//! wide at its proximal links (fingers at palm `y = ±50` mm) but its distal links bend 42°
//! inwards, to fingertips 33 mm apart and 107 mm in front of the palm: approaching the handle
//! horizontally along `−y`, the fingers straddle the 82 mm body only as far as the tips, which
//! meet the body before the palm comes anywhere near the handle. The palm therefore stops
//! about 70 mm short of the handle, where the fingertips hang in the gap between handle and
//! body, and closing curls them onto the handle from behind (finger 3 onto the bar, fingers
//! 1/2 onto the arms). The stop is computed from the mesh: the first contact of the open hand
//! along the approach (brute-force ray–triangle intersections, independent of the BVH), backed
//! off by a standoff.
//!
//! The expert's labels are checked against `evaluate` itself on a small grid of such poses.

use std::f64::consts::PI;
use std::path::Path;

use envs::grasp::{
    BarrettHand, FingerJoints, GraspObject, HandParams, POINTS_PER_FINGER, SuccessParams, TrueMesh,
    hand_pose, load_object, sphere_mesh,
};
use envs::grasp::{ExpertLabels, GraspOutcome, Mesh, expert_labels};
use nalgebra::{Isometry3, Point3, Vector3};
use proptest::prelude::*;
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;

const MM: f64 = 1e-3;

fn pybullet_mug() -> GraspObject {
    load_object(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/objects/pybullet_mug.object.toml"),
    )
    .unwrap()
}

fn hand() -> BarrettHand {
    HandParams::default().check().unwrap()
}

fn true_mesh(obj: &GraspObject) -> TrueMesh {
    TrueMesh::new(obj, SuccessParams::default().check().unwrap()).unwrap()
}

/// Distance along `dir` from `o` to triangle `[a, b, c]` (Möller–Trumbore), if hit ahead.
fn ray_triangle(o: &Point3<f64>, dir: &Vector3<f64>, [a, b, c]: [Point3<f64>; 3]) -> Option<f64> {
    let (e1, e2) = (b - a, c - a);
    let p = dir.cross(&e2);
    let det = e1.dot(&p);
    if det.abs() < 1e-15 {
        return None;
    }
    let s = o - a;
    let u = s.dot(&p) / det;
    let q = s.cross(&e1);
    let v = dir.dot(&q) / det;
    let t = e2.dot(&q) / det;
    (u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t >= 0.0).then_some(t)
}

/// Points of the open hand in the palm frame: each finger's centreline from its proximal joint
/// through its 10 points at 2 mm steps, and the palm disc on rings 4 mm apart.
fn open_hand_points(hand: &BarrettHand) -> Vec<Point3<f64>> {
    let pts = hand
        .finger_points(0.0, &[FingerJoints::default(); 3])
        .unwrap();
    let mut out = Vec::new();
    for f in 0..3 {
        let line = &pts[f * POINTS_PER_FINGER..(f + 1) * POINTS_PER_FINGER];
        let joint = Point3::new(line[0].x, line[0].y, 0.0);
        for w in std::iter::once(&joint)
            .chain(line)
            .collect::<Vec<_>>()
            .windows(2)
        {
            let n = ((w[1] - w[0]).norm() / (2.0 * MM)).ceil() as usize;
            out.extend((0..=n).map(|i| w[0] + (w[1] - w[0]) * (i as f64 / n as f64)));
        }
    }
    let r = hand.palm().radius;
    for k in 0..=11 {
        let rho = r * k as f64 / 11.0;
        let n = ((2.0 * PI * rho / (4.0 * MM)).ceil() as usize).max(1);
        out.extend((0..n).map(|i| {
            let a = 2.0 * PI * i as f64 / n as f64;
            Point3::new(rho * a.cos(), rho * a.sin(), 0.0)
        }));
    }
    out
}

/// The pose at which the open hand, approaching along `dir` with its palm centre on the line
/// through `target`, stops `standoff` before its first contact with the mesh (negative: that
/// far past it).
fn stop_pose(
    obj: &GraspObject,
    hand: &BarrettHand,
    target: Point3<f64>,
    dir: Vector3<f64>,
    orientation: f64,
    standoff: f64,
) -> Isometry3<f64> {
    let far = 0.5;
    let start = hand_pose(&(target - far * dir), &dir, orientation).unwrap();
    let mut first = f64::INFINITY;
    for p in open_hand_points(hand) {
        let w = start * p;
        for t in 0..obj.mesh.triangles().len() {
            if let Some(d) = ray_triangle(&w, &dir, obj.mesh.triangle(t)) {
                first = first.min(d);
            }
        }
    }
    assert!(
        first.is_finite() && first < far,
        "the hand never meets the object"
    );
    hand_pose(
        &(target - (far - first + standoff) * dir),
        &dir,
        orientation,
    )
    .unwrap()
}

/// The handle grasp: palm centre at the grip's mid-height (z = 50 mm) on the plane x = 0,
/// approaching along −y; orientation π/2 turns the palm's +y (the closing direction) onto −x.
fn handle_grasp(obj: &GraspObject, hand: &BarrettHand, turn: f64, standoff: f64) -> Isometry3<f64> {
    stop_pose(
        obj,
        hand,
        Point3::new(0.0, 0.0751, 0.05),
        -Vector3::y(),
        PI / 2.0 + turn,
        standoff,
    )
}

fn print(label: &str, o: &GraspOutcome) {
    println!(
        "{label}: clear {} touches {:?} joints {:?} palm {} on_handle {} angles {:?}/{:?} success {}",
        o.approach_clear,
        o.closing.finger_touches,
        o.closing.joints.map(|j| j.proximal.to_degrees().round()),
        o.palm_contacts,
        o.contacts_on_handle,
        o.closing_angle.map(f64::to_degrees),
        o.approach_angle.map(f64::to_degrees),
        o.success
    );
}

#[test]
fn the_handle_grasp_of_the_pybullet_mug_succeeds_and_its_rotations_do_not() {
    let obj = pybullet_mug();
    let (h, tm) = (hand(), true_mesh(&obj));
    // 10 mm of standoff: no part of the open hand starts within the 6 mm contact distance of
    // the body, so whatever the fingers touch they touch by closing.
    for standoff in [10.0 * MM, 20.0 * MM] {
        let pose = handle_grasp(&obj, &h, 0.0, standoff);
        let closing_dir = pose * Vector3::y();
        assert!((closing_dir - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
        let o = tm.evaluate(&h, &pose, 0.0).unwrap();
        print(&format!("handle grasp, standoff {standoff}"), &o);
        // The palm stops about 70 mm short of the handle's outer face (y = 80.6 mm).
        assert!(pose.translation.y > 0.14, "{}", pose.translation.y);
        assert!(o.approach_clear);
        assert!(o.fingers_touch && o.closing.finger_touches[2]);
        assert!(o.contacts_on_handle);
        assert_eq!(o.palm_contacts, 0);
        assert_eq!(o.grip_axis.unwrap().z.abs(), 1.0);
        assert!((o.closing_angle.unwrap() - PI / 2.0).abs() < 1e-9);
        assert!((o.approach_angle.unwrap() - PI / 2.0).abs() < 1e-9);
        assert!((o.margin.unwrap() - 22.5f64.to_radians()).abs() < 1e-9);
        // The grasp point lies in the gap behind the bar, within a finger's reach of the axis.
        let g = o.grasp_point;
        assert!(
            (0.041..0.081).contains(&g.y) && (0.02..0.08).contains(&g.z),
            "{g}"
        );
        assert!(o.success);

        // Turned 45° about the approach: the closing direction leaves the horizontal plane and
        // makes 45° with the vertical axis, outside 90° ± 22.5° — rejected by the axis test.
        // At 10 mm of standoff it is the only criterion that fails: finger 3 and one of
        // fingers 1/2 close on the handle alone.
        for turn in [PI / 4.0, -PI / 4.0] {
            let o = tm
                .evaluate(&h, &handle_grasp(&obj, &h, turn, standoff), 0.0)
                .unwrap();
            print(&format!("turned {turn:.3}"), &o);
            if standoff == 10.0 * MM {
                assert!(o.approach_clear && o.fingers_touch && o.contacts_on_handle);
            }
            assert!((o.closing_angle.unwrap() - PI / 4.0).abs() < 1e-9);
            assert!((o.approach_angle.unwrap() - PI / 2.0).abs() < 1e-9);
            assert!(o.margin.unwrap() < 0.0);
            assert!(!o.success);
        }
        // Turned 90° (the stop recomputed for the turned hand): the closing direction is the
        // axis itself (angle 0), rejected by the axis test. (At the unturned hand's stop the
        // turned hand would not even arrive: see the next test.)
        for turn in [PI / 2.0, -PI / 2.0] {
            let o = tm
                .evaluate(&h, &handle_grasp(&obj, &h, turn, standoff), 0.0)
                .unwrap();
            print(&format!("turned {turn:.3}"), &o);
            assert!(o.closing_angle.unwrap() < 1e-9);
            assert!(o.margin.unwrap() < 0.0);
            assert!(!o.success);
        }
    }
}

#[test]
fn the_turned_hand_collides_with_the_handle_arm() {
    // The 90° turn at the unturned grasp's stop: finger 3 at the bottom, in the plane x = 0,
    // its distal link slanting up through the lower arm (z ≈ 21 mm, y from 41 to 80 mm).
    let obj = pybullet_mug();
    let (h, tm) = (hand(), true_mesh(&obj));
    let pose = handle_grasp(&obj, &h, 0.0, 10.0 * MM);
    let turned = hand_pose(&Point3::from(pose.translation.vector), &-Vector3::y(), 0.0).unwrap();
    assert!((turned * Vector3::y()).z.abs() > 1.0 - 1e-12);
    assert!(!tm.approach_clear(&h, &turned, 0.0).unwrap());
    // The unturned hand at the same place is clear.
    assert!(tm.approach_clear(&h, &pose, 0.0).unwrap());
}

#[test]
fn grasping_the_body_fails_on_its_contacts() {
    // Approach along +y on the side opposite the handle, closing along ±x: both directions
    // are orthogonal to the (vertical) grip axis, so only the contacts can reject it. The hand
    // stops as the MDP's approach does, 5 mm short of the first contact: the three fingertips
    // then rest on the body (within the 6 mm contact distance). From farther away they would
    // curl inwards and away from the convex body without touching it.
    let obj = pybullet_mug();
    let (h, tm) = (hand(), true_mesh(&obj));
    for turn in [0.0, PI] {
        let pose = stop_pose(
            &obj,
            &h,
            Point3::new(0.0, 0.0, 0.05),
            Vector3::y(),
            PI / 2.0 + turn,
            5.0 * MM,
        );
        let o = tm.evaluate(&h, &pose, 0.0).unwrap();
        print("body grasp", &o);
        assert!(o.approach_clear);
        assert!(o.fingers_touch);
        assert!(!o.contacts_on_handle);
        assert!(o.margin.unwrap() >= 0.0);
        assert!(!o.success);
    }
    // The handle grasp with the same 5 mm stop fails too, and for the same reason: its
    // fingertips rest on the body behind the handle (the stop must exceed the contact
    // distance for a handle grasp of this mug to succeed).
    let o = tm
        .evaluate(&h, &handle_grasp(&obj, &h, 0.0, 5.0 * MM), 0.0)
        .unwrap();
    print("handle grasp, 5 mm stop", &o);
    assert!(o.approach_clear && o.fingers_touch && !o.contacts_on_handle && !o.success);
}

#[test]
fn a_penetrating_pose_is_not_collision_free() {
    let obj = pybullet_mug();
    let (h, tm) = (hand(), true_mesh(&obj));
    // 5 mm past the first contact of the handle grasp's approach: the fingertips are in the body.
    let o = tm
        .evaluate(&h, &handle_grasp(&obj, &h, 0.0, -5.0 * MM), 0.0)
        .unwrap();
    print("5 mm past the first contact", &o);
    assert!(!o.approach_clear && !o.success);
    // 2 mm short of it the approach is still clear (the sweep's samples are dense enough).
    let pose = handle_grasp(&obj, &h, 0.0, 2.0 * MM);
    assert!(tm.approach_clear(&h, &pose, 0.0).unwrap());
    // The palm a few millimetres outside the handle, as one would grasp a mug by hand: the
    // fingertips have gone through the body.
    let pose = hand_pose(&Point3::new(0.0, 0.085, 0.05), &-Vector3::y(), PI / 2.0).unwrap();
    let o = tm.evaluate(&h, &pose, 0.0).unwrap();
    assert!(!o.approach_clear && !o.success);
    // And a hand inside the body: every backward ray leaves through the surface.
    let pose = hand_pose(&Point3::new(0.0, 0.0, 0.05), &-Vector3::y(), PI / 2.0).unwrap();
    assert!(!tm.approach_clear(&h, &pose, 0.0).unwrap());
}

#[test]
fn a_handleless_sphere_never_succeeds() {
    // A 40 mm ball: finger 3's tip meets it first; after closing it rests on the ball.
    let mesh = sphere_mesh(Point3::origin(), 0.02, 16, 32).unwrap();
    let n = mesh.triangles().len();
    let sphere = GraspObject::new("sphere", mesh, vec![false; n], vec![]).unwrap();
    let (h, tm) = (hand(), true_mesh(&sphere));
    assert!(!tm.has_handle() && tm.sample_handle().iter().all(|&x| !x));
    let mut touched = 0;
    for k in 0..8 {
        let a = PI * k as f64 / 8.0;
        let dir = Vector3::new(-a.cos(), -a.sin(), 0.0);
        let pose = stop_pose(&sphere, &h, Point3::origin(), dir, a, 10.0 * MM);
        let o = tm.evaluate(&h, &pose, 0.0).unwrap();
        assert!(o.approach_clear, "{k}");
        if o.closing.finger_touches.iter().any(|&t| t) {
            touched += 1;
            assert!(!o.contacts_on_handle);
        }
        assert!(o.grip_axis.is_none() && o.closing_angle.is_none() && o.margin.is_none());
        assert!(!o.success);
    }
    assert!(touched > 0);
}

#[test]
fn evaluation_is_deterministic_and_spread_is_checked() {
    let obj = pybullet_mug();
    let h = hand();
    let (a, b) = (true_mesh(&obj), true_mesh(&obj));
    assert_eq!(a.samples(), b.samples());
    assert_eq!(a.sample_triangles(), b.sample_triangles());
    let pose = handle_grasp(&obj, &h, 0.0, 10.0 * MM);
    let o = a.evaluate(&h, &pose, 0.0).unwrap();
    assert_eq!(o, a.evaluate(&h, &pose, 0.0).unwrap());
    assert_eq!(o, b.evaluate(&h, &pose, 0.0).unwrap());
    assert!(a.evaluate(&h, &pose, -0.1).is_err());
    assert!(a.evaluate(&h, &pose, 4.0).is_err());
}

#[test]
fn samples_lie_on_their_triangles_and_flags_follow_the_handle() {
    let obj = pybullet_mug();
    let tm = true_mesh(&obj);
    for ((p, &t), &hd) in tm
        .samples()
        .iter()
        .zip(tm.sample_triangles())
        .zip(tm.sample_handle())
    {
        assert_eq!(hd, obj.handle[t as usize]);
        let [a, b, c] = obj.mesh.triangle(t as usize);
        let n = (b - a).cross(&(c - a));
        // Barycentric coordinates from sub-areas: all positive and summing to one.
        let w = [
            (c - b).cross(&(p - b)).dot(&n),
            (a - c).cross(&(p - c)).dot(&n),
            (b - a).cross(&(p - a)).dot(&n),
        ];
        let n2 = n.norm_squared();
        assert!(w.iter().all(|&x| x > 0.0), "{p} outside triangle {t}");
        assert!((w.iter().sum::<f64>() / n2 - 1.0).abs() < 1e-9);
        assert!((p - a).dot(&n).abs() / n2.sqrt() < 1e-12);
    }
}

#[test]
fn params_are_checked() {
    let ok = SuccessParams::default();
    assert!(ok.check().is_ok());
    for bad in [
        SuccessParams {
            axis_tolerance: -0.1,
            ..ok
        },
        SuccessParams {
            axis_tolerance: 2.0,
            ..ok
        },
        SuccessParams {
            sample_spacing: 0.0,
            ..ok
        },
        SuccessParams {
            sweep_spacing: f64::NAN,
            ..ok
        },
        SuccessParams {
            max_samples: 0,
            ..ok
        },
    ] {
        assert!(bad.check().is_err(), "{bad:?}");
    }
    // Too fine a sampling for the limit is an error, not an allocation.
    let tight = SuccessParams {
        max_samples: 1000,
        ..ok
    };
    assert!(TrueMesh::new(&pybullet_mug(), tight.check().unwrap()).is_err());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// Every point of a triangle (slivers included) lies within the spacing `h` of a sample,
    /// and the samples number at most what the fan's strips hold.
    #[test]
    fn the_sampling_covers_every_triangle_within_h(
        corners in proptest::array::uniform3(proptest::array::uniform3(-0.05f64..0.05)),
        h in 0.002f64..0.01,
        probes in proptest::collection::vec((0.0f64..1.0, 0.0f64..1.0), 20),
    ) {
        let [a, b, c] = corners.map(Point3::from);
        let area = (b - a).cross(&(c - a)).norm() / 2.0;
        prop_assume!(area > 1e-8);
        let mesh = Mesh::new(vec![a, b, c], vec![[0, 1, 2]]).unwrap();
        let obj = GraspObject::new("triangle", mesh, vec![false], vec![]).unwrap();
        let params = SuccessParams { sample_spacing: h, ..SuccessParams::default() };
        let tm = TrueMesh::new(&obj, params.check().unwrap()).unwrap();
        // Fan from the corner opposite the shortest edge: ⌈L/h⌉ strips of at most
        // ⌈(i + 1) w / ⌈L/h⌉⌉ samples, w = shortest / h.
        let mut e = [(c - b).norm(), (a - c).norm(), (b - a).norm()];
        e.sort_by(f64::total_cmp);
        let (strips, w) = ((e[2] / h).ceil(), e[0] / h);
        prop_assert!(tm.samples().len() as f64 <= w * (strips + 1.0) / 2.0 + strips + 1e-9);
        for (u, v) in probes {
            let (u, v) = if u + v > 1.0 { (1.0 - u, 1.0 - v) } else { (u, v) };
            let q = a + u * (b - a) + v * (c - a);
            let d = tm.samples().iter().map(|s| (s - q).norm()).fold(f64::INFINITY, f64::min);
            prop_assert!(d <= h * (1.0 + 1e-9), "{q}: {d} > {h}");
        }
    }
}

/// A small labelling problem on the pybullet mug: 5 "points" (palm heights along the handle,
/// approaching along −y at 10 mm of standoff, the body side, and one failed approach) × 4
/// orientations (the closing direction at 0°, 45°, 90°, 135° from −x).
fn small_problem(obj: &GraspObject, hand: &BarrettHand) -> Vec<Option<Isometry3<f64>>> {
    let turns = [0.0, PI / 4.0, PI / 2.0, 3.0 * PI / 4.0];
    let mut poses = Vec::new();
    for z in [0.035, 0.05, 0.065] {
        for t in turns {
            let target = Point3::new(0.0, 0.0751, z);
            poses.push(Some(stop_pose(
                obj,
                hand,
                target,
                -Vector3::y(),
                PI / 2.0 + t,
                10.0 * MM,
            )));
        }
    }
    for t in turns {
        let target = Point3::new(0.0, 0.0, 0.05);
        poses.push(Some(stop_pose(
            obj,
            hand,
            target,
            Vector3::y(),
            PI / 2.0 + t,
            5.0 * MM,
        )));
    }
    poses.extend([None; 4]);
    poses
}

#[test]
fn expert_labels_agree_with_evaluate_and_demonstrations_succeed() {
    let obj = pybullet_mug();
    let (h, tm) = (hand(), true_mesh(&obj));
    let poses = small_problem(&obj, &h);
    let n_o = 4;
    let labels = expert_labels(&tm, &h, &poses, n_o, 0.0).unwrap();
    assert_eq!((labels.n_points, labels.n_orientations), (5, n_o));
    let mut margins = vec![None; poses.len()];
    for (k, pose) in poses.iter().enumerate() {
        let (p, o) = (k / n_o, k % n_o);
        match pose {
            None => assert!(!labels.succeeds(p, o)),
            Some(pose) => {
                let out = tm.evaluate(&h, pose, 0.0).unwrap();
                assert_eq!(labels.succeeds(p, o), out.success, "({p}, {o})");
                margins[k] = out.margin;
            }
        }
    }
    // The expert's orientation: a successful one with the largest margin, or none.
    for p in 0..labels.n_points {
        let ok: Vec<usize> = (0..n_o).filter(|&o| labels.succeeds(p, o)).collect();
        match labels.orientation[p] {
            None => assert!(ok.is_empty(), "{p}"),
            Some(o) => {
                assert!(ok.contains(&o));
                let m = margins[p * n_o + o].unwrap();
                assert!(ok.iter().all(|&q| margins[p * n_o + q].unwrap() <= m));
            }
        }
    }
    // Handle points grasp with the closing direction across the vertical axis (orientation 0),
    // never at 45°; the body side and the failed approach do not grasp.
    let grasping: Vec<usize> = (0..labels.n_points)
        .filter(|&p| labels.orientation[p].is_some())
        .collect();
    println!("expert orientations {:?}", labels.orientation);
    assert!(grasping.len() >= 2, "{grasping:?}");
    assert!(
        grasping
            .iter()
            .all(|&p| p < 3 && labels.orientation[p] == Some(0))
    );
    assert!((0..labels.n_points).all(|p| !labels.succeeds(p, 1) && !labels.succeeds(p, 3)));
    assert_eq!(labels.orientation[3], None);
    assert_eq!(labels.orientation[4], None);

    // Demonstrations: successful, at distinct points, as many as asked when there are enough,
    // all of them otherwise, and the same from the same seed.
    let demo = |n: usize, seed: u64| labels.demonstrations(n, &mut ChaCha8Rng::seed_from_u64(seed));
    for seed in 0..4 {
        let d = demo(2, seed);
        assert_eq!(d.len(), 2);
        assert!(d.iter().all(|&(p, o)| labels.succeeds(p, o)));
        assert_ne!(d[0].0, d[1].0);
        assert_eq!(d, demo(2, seed));
        // Farthest-point sampling: the second grasp is the farthest from the first.
        let g = |p: usize| labels.grasp_point[p].unwrap();
        let far = grasping
            .iter()
            .map(|&p| (g(p) - g(d[0].0)).norm())
            .fold(0.0, f64::max);
        assert_eq!((g(d[1].0) - g(d[0].0)).norm(), far);
        let all = demo(6, seed);
        assert_eq!(all.len(), grasping.len());
        let mut points: Vec<usize> = all.iter().map(|&(p, _)| p).collect();
        points.sort_unstable();
        assert_eq!(points, grasping);
    }
    assert!(demo(0, 1).is_empty());
}

#[test]
fn the_expert_checks_its_inputs_and_never_grasps_a_sphere() {
    let obj = pybullet_mug();
    let (h, tm) = (hand(), true_mesh(&obj));
    assert!(expert_labels(&tm, &h, &[None; 6], 0, 0.0).is_err());
    assert!(expert_labels(&tm, &h, &[None; 6], 4, 0.0).is_err());
    let pose = Some(handle_grasp(&obj, &h, 0.0, 10.0 * MM));
    assert!(expert_labels(&tm, &h, &[pose], 1, -1.0).is_err());
    let empty: ExpertLabels = expert_labels(&tm, &h, &[], 8, 0.0).unwrap();
    assert_eq!(empty.n_points, 0);
    assert!(
        empty
            .demonstrations(6, &mut ChaCha8Rng::seed_from_u64(0))
            .is_empty()
    );

    let mesh = sphere_mesh(Point3::origin(), 0.02, 12, 24).unwrap();
    let n = mesh.triangles().len();
    let sphere = GraspObject::new("sphere", mesh, vec![false; n], vec![]).unwrap();
    let ts = true_mesh(&sphere);
    let poses: Vec<_> = (0..4)
        .map(|k| {
            let a = PI * k as f64 / 4.0;
            let dir = Vector3::new(-a.cos(), -a.sin(), 0.0);
            Some(stop_pose(&sphere, &h, Point3::origin(), dir, a, 5.0 * MM))
        })
        .collect();
    let labels = expert_labels(&ts, &h, &poses, 2, 0.0).unwrap();
    assert!(labels.success.iter().all(|&s| !s));
    assert_eq!(labels.n_grasp_points(), 0);
    assert!(
        labels
            .demonstrations(6, &mut ChaCha8Rng::seed_from_u64(3))
            .is_empty()
    );
}
