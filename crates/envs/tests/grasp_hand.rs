//! The Barrett hand: kinematics against the published dimensions, the coupling and joint
//! limits, and the analytic closing simulation against a brute-force fine-step reference.

use std::f64::consts::PI;

use envs::grasp::{
    BarrettHand, ClosingCloud, FINGER_POINTS, FingerJoints, HandParams, POINTS_PER_FINGER,
    hand_pose,
};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;

const MM: f64 = 1e-3;

fn hand() -> BarrettHand {
    HandParams::default().check().unwrap()
}

fn open() -> [FingerJoints; 3] {
    [FingerJoints::default(); 3]
}

fn assert_close(a: &Point3<f64>, b: &Point3<f64>, tol: f64) {
    assert!((a - b).norm() <= tol, "{a} vs {b}");
}

/// Proximal joint and outward direction of each finger, re-derived from docs/design.md §5 and the
/// conventions documented in the hand module.
fn base(finger: usize, spread: f64) -> (Point3<f64>, Vector3<f64>) {
    let (s, c) = spread.sin_cos();
    match finger {
        0 => (
            Point3::new(25.0 * MM + 50.0 * MM * s, 50.0 * MM * c, 0.0),
            Vector3::new(s, c, 0.0),
        ),
        1 => (
            Point3::new(-25.0 * MM - 50.0 * MM * s, 50.0 * MM * c, 0.0),
            Vector3::new(-s, c, 0.0),
        ),
        _ => (
            Point3::new(0.0, -50.0 * MM, 0.0),
            Vector3::new(0.0, -1.0, 0.0),
        ),
    }
}

#[test]
fn open_hand_fingertips_match_the_published_dimensions() {
    let h = hand();
    let (s42, c42) = 42f64.to_radians().sin_cos();
    // Open: proximal link straight along +z (70 mm), distal link bent 42° inwards (50 mm).
    let tip_z = 70.0 * MM + 50.0 * MM * c42;
    let pts = h.finger_points(0.0, &open()).unwrap();
    let tip = |f: usize| pts[f * POINTS_PER_FINGER + POINTS_PER_FINGER - 1];
    assert_close(
        &tip(0),
        &Point3::new(25.0 * MM, 50.0 * MM - 50.0 * MM * s42, tip_z),
        1e-12,
    );
    assert_close(
        &tip(1),
        &Point3::new(-25.0 * MM, 50.0 * MM - 50.0 * MM * s42, tip_z),
        1e-12,
    );
    assert_close(
        &tip(2),
        &Point3::new(0.0, -50.0 * MM + 50.0 * MM * s42, tip_z),
        1e-12,
    );
    // ≈ (0, −16.54, 107.16) mm for finger 3.
    assert!((tip(2).y + 0.016544).abs() < 1e-5 && (tip(2).z - 0.107157).abs() < 1e-5);
    // The last proximal point is 60 mm up the proximal link.
    assert_close(&pts[24], &Point3::new(0.0, -50.0 * MM, 60.0 * MM), 1e-12);
    // Spread 90°: finger 1's knuckle points along +x, its joint at (75, 0, 0) mm.
    let pts = h.finger_points(PI / 2.0, &open()).unwrap();
    assert_close(
        &pts[9],
        &Point3::new(75.0 * MM - 50.0 * MM * s42, 0.0, tip_z),
        1e-12,
    );
    assert_close(
        &pts[19],
        &Point3::new(-75.0 * MM + 50.0 * MM * s42, 0.0, tip_z),
        1e-12,
    );
    // Fully closed proximal (140°) on finger 3, distal coupled at 140°/3.
    let mut j = open();
    j[2] = h.coupled(140f64.to_radians()).unwrap();
    let pts = h.finger_points(0.0, &j).unwrap();
    let th = 140f64.to_radians();
    let psi = th + 42f64.to_radians() + th / 3.0;
    let expect = Point3::new(
        0.0,
        -50.0 * MM + 70.0 * MM * th.sin() + 50.0 * MM * psi.sin(),
        70.0 * MM * th.cos() + 50.0 * MM * psi.cos(),
    );
    assert_close(&pts[29], &expect, 1e-12);
}

#[test]
fn coupling_and_joint_limits() {
    let h = hand();
    for deg in [0.0, 30.0, 90.0, 140.0] {
        let j = h.coupled(f64::to_radians(deg)).unwrap();
        assert_eq!(j.distal, j.proximal / 3.0);
        assert!(j.distal <= 48f64.to_radians());
    }
    assert!(h.coupled(141f64.to_radians()).is_err());
    assert!(h.coupled(-0.01).is_err());
    assert!(h.coupled(f64::NAN).is_err());
    let with = |f: usize, j: FingerJoints| {
        let mut js = open();
        js[f] = j;
        h.finger_points(0.0, &js)
    };
    let ok = FingerJoints {
        proximal: 140f64.to_radians(),
        distal: 48f64.to_radians(),
    };
    assert!(with(1, ok).is_ok());
    assert!(
        with(
            0,
            FingerJoints {
                proximal: 141f64.to_radians(),
                distal: 0.0
            }
        )
        .is_err()
    );
    assert!(
        with(
            2,
            FingerJoints {
                proximal: 0.0,
                distal: 49f64.to_radians()
            }
        )
        .is_err()
    );
    assert!(h.finger_points(-0.01, &open()).is_err());
    assert!(h.finger_points(PI + 0.01, &open()).is_err());
    assert!(h.finger_points(PI, &open()).is_ok());
    let bad = |p: HandParams| p.check().is_err();
    let d = HandParams::default();
    assert!(bad(HandParams {
        proximal_length: 0.0,
        ..d
    }));
    assert!(bad(HandParams {
        contact_distance: f64::NAN,
        ..d
    }));
    assert!(bad(HandParams {
        distal_max: 40f64.to_radians(),
        ..d
    }));
    assert!(bad(HandParams {
        spread_max: 4.0,
        ..d
    }));
    assert!(bad(HandParams {
        distal_bend: -0.1,
        ..d
    }));
}

#[test]
fn spread_zero_puts_fingers_1_and_2_side_by_side_opposite_finger_3() {
    let h = hand();
    let mut j = open();
    for f in &mut j {
        *f = h.coupled(PI / 2.0).unwrap();
    }
    let open_pts = h.finger_points(0.0, &open()).unwrap();
    let pts = h.finger_points(0.0, &j).unwrap();
    for k in 0..POINTS_PER_FINGER {
        // Side by side: finger 2 is finger 1 shifted by 50 mm along −x.
        let d = pts[k] - pts[10 + k];
        assert!((d - Vector3::new(0.05, 0.0, 0.0)).norm() < 1e-12);
        // Fingers 1/2 stand at y > 0, finger 3 at y < 0 when open, and closing moves them
        // towards each other.
        assert!(open_pts[k].y > 0.0 && open_pts[20 + k].y < 0.0);
        assert!(pts[k].y < open_pts[k].y && pts[20 + k].y > open_pts[20 + k].y);
        assert!(pts[20 + k].x.abs() < 1e-12);
    }
}

proptest! {
    #[test]
    fn points_are_equidistant_along_the_links(
        spread in 0.0..PI,
        th in proptest::array::uniform3(0.0..140f64.to_radians()),
        ph in proptest::array::uniform3(0.0..48f64.to_radians()),
    ) {
        let h = hand();
        let j = [0, 1, 2].map(|f| FingerJoints { proximal: th[f], distal: ph[f] });
        let pts = h.finger_points(spread, &j).unwrap();
        for f in 0..3 {
            let (b, _) = base(f, spread);
            let p = &pts[f * 10..f * 10 + 10];
            prop_assert!(((p[0] - b).norm() - 12.0 * MM).abs() < 1e-12);
            for k in 0..9 {
                let d = (p[k + 1] - p[k]).norm();
                if k == 4 {
                    // Across the distal joint: 10 mm before it, 2 mm after, at an interior
                    // angle π − (42° + φ): law of cosines.
                    let a = 42f64.to_radians() + ph[f];
                    let e = (100.0 + 4.0 + 40.0 * a.cos()).sqrt() * MM;
                    prop_assert!((d - e).abs() < 1e-12, "{} vs {}", d, e);
                } else {
                    prop_assert!((d - 12.0 * MM).abs() < 1e-12, "{}", d);
                }
            }
        }
    }
}

#[test]
fn hand_pose_puts_the_palm_on_the_approach() {
    let p = Point3::new(0.1, -0.2, 0.3);
    let a = Vector3::new(1.0, 2.0, -2.0);
    let z = a / 3.0;
    let pose0 = hand_pose(&p, &a, 0.0).unwrap();
    assert_close(&(pose0 * Point3::origin()), &p, 1e-12);
    assert!((pose0 * Vector3::z() - z).norm() < 1e-12);
    for o in [0.3, 1.0, -2.0] {
        let pose = hand_pose(&p, &a, o).unwrap();
        assert!((pose * Vector3::z() - z).norm() < 1e-12);
        let (x0, x) = (pose0 * Vector3::x(), pose * Vector3::x());
        assert!((x0.dot(&x) - o.cos()).abs() < 1e-12);
        // Counter-clockwise about the approach direction.
        assert!((x0.cross(&x).dot(&z) - o.sin()).abs() < 1e-12);
    }
    // Near-±x approaches fall back to the world y reference and stay orthonormal.
    let pose = hand_pose(&p, &Vector3::new(-1.0, 0.0, 1e-3), 0.0).unwrap();
    let r = pose.rotation.to_rotation_matrix();
    assert!((r.matrix().transpose() * r.matrix() - nalgebra::Matrix3::identity()).norm() < 1e-12);
    assert!(hand_pose(&p, &Vector3::zeros(), 0.0).is_err());
    assert!(hand_pose(&p, &a, f64::NAN).is_err());
    assert!(hand_pose(&Point3::new(f64::INFINITY, 0.0, 0.0), &a, 0.0).is_err());
}

#[test]
fn an_empty_cloud_closes_fully_without_contact() {
    let h = hand();
    let cloud = ClosingCloud::new(&[]).unwrap();
    let far = ClosingCloud::new(&[Point3::new(5.0, 5.0, 5.0)]).unwrap();
    for c in [&cloud, &far] {
        let r = h.close(c, &Isometry3::identity(), 0.3).unwrap();
        for j in r.joints {
            assert_eq!(j.proximal, 140f64.to_radians());
            assert_eq!(j.distal, 48f64.to_radians());
        }
        assert_eq!(r.contacts, [false; FINGER_POINTS]);
        assert_eq!(r.finger_touches, [false; 3]);
    }
    assert!(ClosingCloud::new(&[Point3::new(f64::NAN, 0.0, 0.0)]).is_err());
    assert!(h.close(&cloud, &Isometry3::identity(), -1.0).is_err());
}

#[test]
fn a_cylinder_between_the_fingers_is_grasped_by_finger_3_and_fingers_1_2() {
    let h = hand();
    // Cylinder along x (across the closing planes), axis at z = 60 mm, radius 20 mm, in a
    // posed world frame.
    let pose = Isometry3::from_parts(
        Translation3::new(0.3, -0.1, 0.5),
        UnitQuaternion::from_euler_angles(0.4, -0.7, 1.1),
    );
    let mut pts = Vec::new();
    for i in 0..60 {
        for k in 0..72 {
            let x = -0.06 + 0.12 * i as f64 / 59.0;
            let a = k as f64 * 2.0 * PI / 72.0;
            pts.push(pose * Point3::new(x, 0.02 * a.cos(), 0.06 + 0.02 * a.sin()));
        }
    }
    let cloud = ClosingCloud::new(&pts).unwrap();
    let r = h.close(&cloud, &pose, 0.0).unwrap();
    assert_eq!(r.finger_touches, [true; 3]);
    let c = h.params().contact_distance;
    let fp = h.finger_points(0.0, &r.joints).unwrap();
    for (k, p) in fp.iter().enumerate() {
        let d = pts
            .iter()
            .map(|q| (pose * p - q).norm())
            .fold(f64::INFINITY, f64::min);
        assert_eq!(r.contacts[k], d <= c + 1e-6, "point {k} at {d}");
        // No finger point went into the cylinder beyond the contact distance.
        assert!(d >= c - 1e-6, "point {k} penetrates: {d}");
    }
    for j in r.joints {
        assert!(j.proximal < 140f64.to_radians());
    }
}

/// Brute-force reference: steps finger `f` through the coupled drive and then the breakaway
/// with step `step`, refining the first contact by bisection; returns the final joints.
fn reference(
    h: &BarrettHand,
    cloud: &[Point3<f64>],
    pose: &Isometry3<f64>,
    spread: f64,
    f: usize,
    step: f64,
) -> FingerJoints {
    let p = h.params();
    let c = p.contact_distance;
    let touch = |j: FingerJoints, range: std::ops::Range<usize>| {
        let mut js = [FingerJoints::default(); 3];
        js[f] = j;
        let pts = h.finger_points(spread, &js).unwrap();
        range.into_iter().any(|k| {
            let x = pose * pts[f * 10 + k];
            cloud.iter().any(|q| (x - q).norm() <= c)
        })
    };
    let coupled = |th: f64| FingerJoints {
        proximal: th,
        distal: th / 3.0,
    };
    let first = |pred: &dyn Fn(f64) -> bool, lo: f64, hi: f64| -> Option<f64> {
        if pred(lo) {
            return Some(lo);
        }
        let n = ((hi - lo) / step).ceil() as usize;
        (1..=n)
            .map(|i| (lo + i as f64 * step).min(hi))
            .find(|&x| pred(x))
            .map(|x| {
                let (mut a, mut b) = ((x - step).max(lo), x);
                for _ in 0..60 {
                    let m = 0.5 * (a + b);
                    if pred(m) { b = m } else { a = m }
                }
                b
            })
    };
    let th_max = p.proximal_max;
    let th = match first(&|th| touch(coupled(th), 0..10), 0.0, th_max) {
        Some(th) if !touch(coupled(th), 0..5) => return coupled(th),
        Some(th) => th,
        None => th_max,
    };
    let phi = first(
        &|ph| {
            touch(
                FingerJoints {
                    proximal: th,
                    distal: ph,
                },
                5..10,
            )
        },
        th / 3.0,
        p.distal_max,
    )
    .unwrap_or(p.distal_max);
    FingerJoints {
        proximal: th,
        distal: phi,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn analytic_closing_agrees_with_a_fine_step_reference(
        spread in 0.0..PI,
        euler in proptest::array::uniform3(-3.0..3.0f64),
        raw in proptest::collection::vec(
            (0usize..3, 0.0..2.6f64, 0.0..0.13f64, -0.008..0.008f64), 0..12),
    ) {
        let h = hand();
        let pose = Isometry3::from_parts(
            Translation3::new(0.1, 0.2, -0.3),
            UnitQuaternion::from_euler_angles(euler[0], euler[1], euler[2]),
        );
        // Points near the fingers' closing planes, so that contacts are common.
        let cloud: Vec<Point3<f64>> = raw
            .iter()
            .map(|&(f, psi, r, off)| {
                let (b, u) = base(f, spread);
                let w = u.cross(&Vector3::z());
                pose * (b + r * (psi.cos() * Vector3::z() - psi.sin() * u) + off * w)
            })
            .collect();
        let r = h.close(&ClosingCloud::new(&cloud).unwrap(), &pose, spread).unwrap();
        let step = 2e-3;
        // A reference that steps past a graze (a point that the finger's contact ball barely
        // reaches between two steps) disagrees with the exact answer; a reference with a
        // contact distance 0.1 mm larger does not miss it. Where the two references agree, the
        // analytic sweep must agree with them within the step; where they do not, the case is
        // a graze, which the step cannot decide.
        let wide = HandParams {
            contact_distance: h.params().contact_distance + 1e-4,
            ..*h.params()
        }
        .check()
        .unwrap();
        for f in 0..3 {
            let e = reference(&h, &cloud, &pose, spread, f, step);
            let w = reference(&wide, &cloud, &pose, spread, f, step);
            if (e.proximal - w.proximal).abs() > step || (e.distal - w.distal).abs() > step {
                continue;
            }
            prop_assert!((r.joints[f].proximal - e.proximal).abs() <= step,
                "finger {}: {:?} vs {:?}", f, r.joints[f], e);
            prop_assert!((r.joints[f].distal - e.distal).abs() <= step,
                "finger {}: {:?} vs {:?}", f, r.joints[f], e);
        }
    }
}

#[test]
fn blocked_proximal_link_breaks_away_and_blocked_distal_link_stops_the_finger() {
    let h = hand();
    let pose = Isometry3::identity();
    let (j3, u3) = base(2, 0.0);
    let dir = |a: f64| a.cos() * Vector3::z() - a.sin() * u3;
    // A point 40 mm from finger 3's joint at 60°: the 36 mm point reaches it first, when
    // cos(60° − θ) = (36² + 40² − 6²) / (2 · 36 · 40) (mm).
    let q = j3 + 0.040 * dir(PI / 3.0);
    let r = h
        .close(&ClosingCloud::new(&[q]).unwrap(), &pose, 0.0)
        .unwrap();
    let expect = PI / 3.0 - ((1296.0f64 + 1600.0 - 36.0) / 2880.0).acos();
    assert!((r.joints[2].proximal - expect).abs() < 1e-12);
    assert!(
        r.joints[2].distal > expect / 3.0,
        "the distal link closes on alone"
    );
    assert!(r.contacts[22] && r.finger_touches == [false, false, true]);
    let e = reference(&h, &[q], &pose, 0.0, 2, 1e-3);
    assert!((r.joints[2].distal - e.distal).abs() < 1e-3);
    // A point on the path of finger 1's fingertip at θ = 0.5 rad: the finger stops short of it.
    let th = 0.5;
    let mut j = open();
    j[0] = h.coupled(th).unwrap();
    let tip = h.finger_points(0.0, &j).unwrap()[9];
    let q = tip;
    let r = h
        .close(&ClosingCloud::new(&[q]).unwrap(), &pose, 0.0)
        .unwrap();
    // The tip moves at most (70 + 4 · 50 / 3) mm/rad, so it is 6 mm off at least 0.044 rad
    // before θ = 0.5.
    assert!(
        r.joints[0].proximal < th - 0.044 && r.joints[0].proximal > 0.4,
        "{:?}",
        r.joints
    );
    assert_eq!(r.joints[0].distal, r.joints[0].proximal / 3.0);
    assert!(r.contacts[9] && !r.contacts[..5].iter().any(|&c| c));
    let e = reference(&h, &[q], &pose, 0.0, 0, 1e-3);
    assert!((r.joints[0].proximal - e.proximal).abs() < 1e-3);
}
