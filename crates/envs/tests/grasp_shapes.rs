//! The procedural objects of every kind (`procedural_object`, the ring mug, pitcher, kettle,
//! bucket, teapot and bottle): closed outward meshes, exact handles and grips, seeded
//! parameters within their documented ranges, typed errors, and visible handles.

use std::collections::HashMap;
use std::f64::consts::PI;

use envs::EnvError;
use envs::grasp::{
    BottleShape, BucketShape, CameraParams, DepthCamera, GraspObject, KettleShape, MugShape,
    PROCEDURAL_KINDS, PanShape, PitcherShape, RingMugShape, ScanTarget, TeapotShape,
    procedural_object,
};
use nalgebra::{Point3, Vector3};
use proptest::prelude::*;
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

use crate::mesh_checks::{assert_watertight, signed_volume};

const HANDLELESS: [&str; 3] = ["cup", "bottle", "box"];

/// The triangles of each connected component (triangles sharing a vertex are connected).
fn components(o: &GraspObject) -> Vec<Vec<usize>> {
    let n = o.mesh.vertices().len();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    for t in o.mesh.triangles() {
        let r0 = find(&mut parent, t[0] as usize);
        for &k in &t[1..] {
            let r = find(&mut parent, k as usize);
            parent[r] = r0;
        }
    }
    let mut by_root: HashMap<usize, Vec<usize>> = HashMap::new();
    for (i, t) in o.mesh.triangles().iter().enumerate() {
        by_root
            .entry(find(&mut parent, t[0] as usize))
            .or_default()
            .push(i);
    }
    let mut comps: Vec<Vec<usize>> = by_root.into_values().collect();
    comps.sort();
    comps
}

/// Distance from `p` to the triangle `abc` (closest point by regions, Ericson §5.1.5).
fn point_triangle(p: Point3<f64>, [a, b, c]: [Point3<f64>; 3]) -> f64 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return ap.norm();
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return bp.norm();
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return (p - (a + ab * (d1 / (d1 - d3)))).norm();
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return cp.norm();
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return (p - (a + ac * (d2 / (d2 - d6)))).norm();
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (p - (b + (c - b) * w)).norm();
    }
    let denom = 1.0 / (va + vb + vc);
    let q = a + ab * (vb * denom) + ac * (vc * denom);
    (p - q).norm()
}

/// Nearest distances from `p` to the handle and to the other triangles.
fn distances(o: &GraspObject, p: Point3<f64>) -> (f64, f64) {
    let (mut dh, mut db) = (f64::INFINITY, f64::INFINITY);
    for t in 0..o.handle.len() {
        let d = point_triangle(p, o.mesh.triangle(t));
        if o.handle[t] {
            dh = dh.min(d);
        } else {
            db = db.min(d);
        }
    }
    (dh, db)
}

#[test]
fn every_kind_is_closed_outward_and_labelled_by_part() {
    for &kind in PROCEDURAL_KINDS {
        for seed in 0..3 {
            let o = procedural_object(kind, seed).unwrap();
            assert_eq!(
                o.name,
                format!("procedural_{}_{seed}", kind.replace('-', "_"))
            );
            assert_watertight(o.mesh.triangles(), &o.name);
            let comps = components(&o);
            for c in &comps {
                let v = signed_volume(&o, c.iter().copied());
                assert!(v > 0.0, "{kind} {seed}: a component of volume {v}");
                // A handle is a whole part: no component mixes handle and body triangles.
                assert!(
                    c.iter().all(|&t| o.handle[t] == o.handle[c[0]]),
                    "{kind} {seed}"
                );
            }
            let n_handle = o.handle.iter().filter(|&&h| h).count();
            let handled = !HANDLELESS.contains(&kind);
            assert_eq!(n_handle > 0, handled, "{kind}");
            assert_eq!(o.has_handle(), handled, "{kind}");
            // Bodies, handles, and the teapot's spout.
            let expected = match kind {
                "cup" | "bottle" | "box" => 1,
                "teapot" => 3,
                _ => 2,
            };
            assert_eq!(comps.len(), expected, "{kind}");
            // Base at z = 0.
            let (lo, _) = o.mesh.bounding_box();
            assert!(lo.z.abs() < 1e-12, "{kind}: base at {}", lo.z);
        }
    }
}

/// Each handled kind with its tube radius and sections: from the shape drawn by the factory's
/// documented seeding.
fn handled(seed: u64) -> Vec<(GraspObject, f64, usize, bool)> {
    let mug = MugShape::random(&mut rng(seed));
    let ring = RingMugShape::random(&mut rng(seed));
    let pitcher = PitcherShape::random(&mut rng(seed));
    let pan = PanShape::random(&mut rng(seed));
    let kettle = KettleShape::random(&mut rng(seed));
    let bucket = BucketShape::random(&mut rng(seed));
    let teapot = TeapotShape::random(&mut rng(seed));
    // (object, tube radius, tube sections, bail over the top)
    vec![
        (
            mug.build().unwrap(),
            mug.tube_radius,
            mug.tube_segments,
            false,
        ),
        (
            ring.build().unwrap(),
            ring.tube_radius,
            ring.tube_segments,
            false,
        ),
        (
            pitcher.build().unwrap(),
            pitcher.tube_radius,
            pitcher.tube_segments,
            false,
        ),
        (
            pan.build().unwrap(),
            pan.tube_radius,
            pan.tube_segments,
            false,
        ),
        (
            kettle.build().unwrap(),
            kettle.tube_radius,
            kettle.tube_segments,
            true,
        ),
        (
            bucket.build().unwrap(),
            bucket.wire_radius,
            bucket.tube_segments,
            true,
        ),
        (
            teapot.build().unwrap(),
            teapot.tube_radius,
            teapot.tube_segments,
            false,
        ),
    ]
}

#[test]
fn grips_lie_on_the_handles_centreline_on_the_right_side() {
    for seed in 0..3 {
        for (o, a, n, bail) in handled(seed) {
            assert!(!o.grip.is_empty());
            let body: Vec<Point3<f64>> = (0..o.handle.len())
                .filter(|&t| !o.handle[t])
                .flat_map(|t| o.mesh.triangle(t))
                .collect();
            let body_top = body.iter().map(|p| p.z).fold(f64::MIN, f64::max);
            let body_right = body.iter().map(|p| p.x).fold(f64::MIN, f64::max);
            for line in &o.grip {
                assert!(line.len() >= 2);
                for &p in line {
                    // A centreline vertex of a mitred n-gon tube is at the section's inradius
                    // a·cos(π/n) from the nearest face (on the inside of any bend the face's
                    // foot lies within the piece), and farther from everything else.
                    // The pan's grip runs to the handle's free end, the centre of its cap.
                    let (dh, db) = distances(&o, p);
                    let inradius = a * (PI / n as f64).cos();
                    let at_cap = o.name == "procedural_pan" && p == line[line.len() - 1];
                    let expected = if at_cap { 0.0 } else { inradius };
                    assert!(
                        (dh - expected).abs() < 1e-9,
                        "{}: grip {p} at {dh} from the handle, expected {expected}",
                        o.name
                    );
                    assert!(db > inradius, "{}: grip {p} near the body ({db})", o.name);
                    assert!(p.y.abs() < 1e-15, "{}: grip in the xz plane", o.name);
                    if bail {
                        assert!(
                            p.z > body_top + a,
                            "{}: the bail's grip over the top",
                            o.name
                        );
                    } else {
                        assert!(p.x > body_right + a, "{}: the grip beside the body", o.name);
                    }
                }
                if bail {
                    // Symmetric about the axis, +x to −x.
                    let (f, l) = (line[0], line[line.len() - 1]);
                    assert!((f.x + l.x).abs() < 1e-12 && f.x > 0.0 && (f.z - l.z).abs() < 1e-12);
                }
            }
        }
    }
}

#[test]
fn ring_grip_is_the_outer_vertical_part_of_a_ring() {
    for seed in 0..5 {
        let s = RingMugShape::random(&mut rng(seed));
        let o = s.build().unwrap();
        let centre = Point3::new(s.radius + s.centre_offset, 0.0, s.handle_height);
        let grip = &o.grip[0];
        for w in grip.windows(2) {
            let d = w[1] - w[0];
            assert!(
                d.z < 0.0 && d.z.abs() >= d.x.abs(),
                "within 45° of vertical: {d}"
            );
        }
        // All on the ring's circle, and the ring more than half a circle: its handle vertices
        // reach all around the centre except towards the cup.
        for p in grip {
            assert!(((p - centre).norm() - s.ring_radius).abs() < 1e-12);
        }
        let hv: Vec<Point3<f64>> = (0..o.handle.len())
            .filter(|&t| o.handle[t])
            .flat_map(|t| o.mesh.triangle(t))
            .collect();
        let top = hv.iter().map(|p| p.z).fold(f64::MIN, f64::max);
        let bot = hv.iter().map(|p| p.z).fold(f64::MAX, f64::min);
        assert!((top - (s.handle_height + s.ring_radius + s.tube_radius)).abs() < 1e-3);
        assert!((bot - (s.handle_height - s.ring_radius - s.tube_radius)).abs() < 1e-3);
        // The ends stay within the wall: no handle vertex inside the cup's inner radius.
        let inner = s.radius - s.wall;
        assert!(
            hv.iter()
                .all(|p| p.x.hypot(p.y) > inner - 1e-12 || p.z < s.wall)
        );
    }
}

#[test]
fn factory_is_the_seeded_random_shape_and_deterministic() {
    for &kind in PROCEDURAL_KINDS {
        let a = procedural_object(kind, 7).unwrap();
        assert_eq!(a, procedural_object(kind, 7).unwrap(), "{kind}");
        assert_ne!(a.mesh, procedural_object(kind, 8).unwrap().mesh, "{kind}");
    }
    // The documented seeding: ChaCha8Rng::seed_from_u64(seed), then the shape's `random`.
    let mug = procedural_object("mug", 5).unwrap();
    assert_eq!(
        mug.mesh,
        MugShape::random(&mut rng(5)).build().unwrap().mesh
    );
    let t = procedural_object("teapot", 5).unwrap();
    assert_eq!(
        t.mesh,
        TeapotShape::random(&mut rng(5)).build().unwrap().mesh
    );
    // Different seeds, different parameters.
    let (r1, r2) = (&mut rng(1), &mut rng(2));
    assert_ne!(RingMugShape::random(r1), RingMugShape::random(r2));
    assert_ne!(PitcherShape::random(r1), PitcherShape::random(r2));
    assert_ne!(KettleShape::random(r1), KettleShape::random(r2));
    assert_ne!(BucketShape::random(r1), BucketShape::random(r2));
    assert_ne!(TeapotShape::random(r1), TeapotShape::random(r2));
    assert_ne!(BottleShape::random(r1), BottleShape::random(r2));
}

#[test]
fn unknown_kinds_are_errors_listing_the_known_ones() {
    for bad in ["", "Mug", "teacup", "procedural:mug:1", "ring_mug"] {
        match procedural_object(bad, 0) {
            Err(EnvError::InvalidParameter { name, reason, .. }) => {
                assert_eq!(name, "kind");
                for k in PROCEDURAL_KINDS {
                    assert!(reason.contains(k), "{reason}");
                }
            }
            other => panic!("{bad:?}: {other:?}"),
        }
    }
}

fn within(v: f64, lo: f64, hi: f64) -> bool {
    (lo..hi).contains(&v)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn random_shapes_respect_their_documented_ranges_and_build(seed in any::<u64>()) {
        let s = RingMugShape::random(&mut rng(seed));
        prop_assert!(within(s.radius, 0.035, 0.05) && within(s.height, 0.075, 0.11));
        prop_assert!(within(s.wall, 0.003, 0.005) && within(s.ring_radius, 0.014, 0.02));
        prop_assert!(within(s.tube_radius, 0.0035, 0.0055));
        let max_offset = s.ring_radius * s.wall / (2.0 * s.tube_radius) - s.wall / 2.0;
        prop_assert!(within(s.centre_offset, 0.0, max_offset));
        prop_assert_eq!(s.handle_height, s.height / 2.0);
        prop_assert!(s.build().is_ok());

        let p = PitcherShape::random(&mut rng(seed));
        prop_assert!(within(p.height, 0.18, 0.25) && within(p.radius_bottom, 0.045, 0.065));
        prop_assert!(within(p.radius_top / p.radius_bottom, 0.8, 1.0));
        prop_assert!(within(p.belly, 0.0, 0.01) && within(p.wall, 0.003, 0.005));
        prop_assert!(p.lip == 0.0 || within(p.lip, 0.008, 0.015));
        prop_assert!(within(p.lip_depth, 0.02, 0.04) && within(p.reach, 0.03, 0.045));
        prop_assert!(within(p.span / p.height, 0.5, 0.65));
        prop_assert!(within(p.handle_height / p.height, 0.5, 0.6));
        prop_assert!(within(p.tube_radius, 0.006, 0.009));
        prop_assert!(within(p.corner_radius / p.reach.min(p.span / 2.0), 0.3, 0.5));
        let po = p.build();
        prop_assert!(po.is_ok());
        if p.lip > 0.0 {
            // The lip stands out on −x: the rim's meridian at φ = π moves out by `lip`.
            let (lo, _) = po.unwrap().mesh.bounding_box();
            prop_assert!((lo.x + p.radius_top + p.lip).abs() < 1e-12 || lo.x < -(p.radius_top + p.lip));
        }

        let k = KettleShape::random(&mut rng(seed));
        prop_assert!(within(k.height, 0.12, 0.17) && within(k.radius, 0.07, 0.09));
        prop_assert!(within(k.radius_base / k.radius, 0.75, 0.9));
        prop_assert!(within(k.radius_top / k.radius, 0.45, 0.6));
        prop_assert!(within(k.belly_height / k.height, 0.3, 0.45));
        prop_assert!(within(k.tube_radius, 0.004, 0.006) && within(k.leg, 0.01, 0.025));
        prop_assert!(within(k.radius_top - k.tube_radius - k.bail_width, 0.002, 0.006));
        prop_assert!(within(k.rise / k.bail_width, 0.8, 1.3));
        prop_assert!(k.build().is_ok());

        let b = BucketShape::random(&mut rng(seed));
        prop_assert!(within(b.radius_top, 0.11, 0.15) && within(b.height, 0.18, 0.28));
        prop_assert!(within(b.radius_bottom / b.radius_top, 0.75, 0.9));
        prop_assert!(within(b.wall, 0.0015, 0.003) && within(b.wire_radius, 0.002, 0.003));
        prop_assert!(within(b.ear_drop, 0.015, 0.03) && within(b.leg, 0.01, 0.03));
        let ear = b.radius_bottom
            + (b.radius_top - b.radius_bottom) * (b.height - b.ear_drop) / b.height;
        let clearance = ear + b.ear_gap - b.wire_radius - b.radius_top;
        prop_assert!(within(clearance, 0.003 - 1e-12, 0.008 + 1e-12));
        prop_assert!(within(b.rise / (ear + b.ear_gap), 0.6, 1.0));
        prop_assert!(b.build().is_ok());

        let t = TeapotShape::random(&mut rng(seed));
        prop_assert!(within(t.radius, 0.065, 0.085));
        prop_assert!(within(t.half_height / t.radius, 0.7, 0.85));
        prop_assert!(within(t.foot_angle.to_degrees(), 30.0, 45.0));
        prop_assert!(within(t.top_angle.to_degrees(), 130.0, 145.0));
        prop_assert!(within(t.knob_radius, 0.008, 0.012));
        prop_assert!(within(t.knob_height / t.knob_radius, 1.3, 2.0));
        prop_assert!(within(t.tube_radius, 0.0045, 0.0055) && within(t.reach, 0.025, 0.04));
        let body = t.body_height();
        prop_assert!(within(t.span / body, 0.45, 0.6));
        prop_assert!((t.handle_height - body / 2.0).abs() < 1e-15);
        prop_assert!(within(t.corner_radius / t.reach.min(t.span / 2.0), 0.4, 0.6));
        prop_assert!(within(t.spout_height / body, 0.25, 0.4));
        prop_assert!(within(t.spout_angle.to_degrees(), 35.0, 50.0));
        prop_assert!(within(t.spout_radius, 0.005, 0.008));
        let tip = t.spout_height + t.spout_length * t.spout_angle.sin();
        prop_assert!(within(tip / body, 0.85 - 1e-12, 1.0 + 1e-12));
        prop_assert!(t.build().is_ok());

        let o = BottleShape::random(&mut rng(seed));
        prop_assert!(within(o.radius, 0.03, 0.045) && within(o.body_height, 0.12, 0.2));
        prop_assert!(within(o.shoulder_height, 0.025, 0.05));
        prop_assert!(within(o.neck_radius, 0.01, 0.016) && within(o.neck_height, 0.03, 0.07));
        let bo = o.build().unwrap();
        prop_assert!(!bo.has_handle());
        let (lo, hi) = bo.mesh.bounding_box();
        prop_assert!((hi.z - lo.z - (o.body_height + o.shoulder_height + o.neck_height)).abs() < 1e-12);
    }
}

fn assert_rejected(what: &str, r: Result<GraspObject, EnvError>) {
    assert!(
        matches!(r, Err(EnvError::InvalidParameter { .. })),
        "{what}: {r:?}"
    );
}

#[test]
fn invalid_parameters_are_typed_errors() {
    let s = RingMugShape::random(&mut rng(3));
    for (what, bad) in [
        (
            "wall",
            RingMugShape {
                wall: s.radius,
                ..s.clone()
            },
        ),
        (
            "nan",
            RingMugShape {
                ring_radius: f64::NAN,
                ..s.clone()
            },
        ),
        (
            "offset<0",
            RingMugShape {
                centre_offset: -1e-3,
                ..s.clone()
            },
        ),
        (
            "no ends",
            RingMugShape {
                centre_offset: s.ring_radius,
                ..s.clone()
            },
        ),
        (
            "thick tube",
            RingMugShape {
                tube_radius: s.ring_radius,
                ..s.clone()
            },
        ),
        (
            "too high",
            RingMugShape {
                handle_height: s.height,
                ..s.clone()
            },
        ),
        (
            "ring segs",
            RingMugShape {
                ring_segments: 7,
                ..s.clone()
            },
        ),
    ] {
        assert_rejected(what, bad.build());
    }
    let p = PitcherShape::random(&mut rng(3));
    for (what, bad) in [
        (
            "wall",
            PitcherShape {
                wall: p.radius_top.min(p.radius_bottom) + 0.01,
                ..p.clone()
            },
        ),
        (
            "lip<0",
            PitcherShape {
                lip: -0.001,
                ..p.clone()
            },
        ),
        (
            "lip deep",
            PitcherShape {
                lip_depth: p.height,
                ..p.clone()
            },
        ),
        (
            "belly",
            PitcherShape {
                belly: f64::INFINITY,
                ..p.clone()
            },
        ),
        (
            "corner",
            PitcherShape {
                corner_radius: p.reach,
                ..p.clone()
            },
        ),
        (
            "span",
            PitcherShape {
                span: p.height,
                ..p.clone()
            },
        ),
        (
            "rings",
            PitcherShape {
                rings: 1,
                ..p.clone()
            },
        ),
    ] {
        assert_rejected(what, bad.build());
    }
    let k = KettleShape::random(&mut rng(3));
    for (what, bad) in [
        (
            "belly",
            KettleShape {
                radius_base: 2.0 * k.radius,
                ..k.clone()
            },
        ),
        (
            "belly height",
            KettleShape {
                belly_height: k.height,
                ..k.clone()
            },
        ),
        (
            "wide bail",
            KettleShape {
                bail_width: k.radius_top,
                ..k.clone()
            },
        ),
        (
            "narrow bail",
            KettleShape {
                bail_width: k.tube_radius / 2.0,
                ..k.clone()
            },
        ),
        (
            "leg<0",
            KettleShape {
                leg: -0.01,
                ..k.clone()
            },
        ),
        (
            "rise",
            KettleShape {
                rise: 0.0,
                ..k.clone()
            },
        ),
        (
            "bail segs",
            KettleShape {
                bail_segments: 5,
                ..k.clone()
            },
        ),
    ] {
        assert_rejected(what, bad.build());
    }
    let b = BucketShape::random(&mut rng(3));
    for (what, bad) in [
        (
            "wall",
            BucketShape {
                wall: b.height,
                ..b.clone()
            },
        ),
        (
            "ear high",
            BucketShape {
                ear_drop: b.wire_radius / 2.0,
                ..b.clone()
            },
        ),
        (
            "ear low",
            BucketShape {
                ear_drop: b.height,
                ..b.clone()
            },
        ),
        (
            "rim",
            BucketShape {
                ear_gap: b.wire_radius,
                ..b.clone()
            },
        ),
        (
            "wire",
            BucketShape {
                wire_radius: f64::NAN,
                ..b.clone()
            },
        ),
        (
            "segs",
            BucketShape {
                tube_segments: 2,
                ..b.clone()
            },
        ),
    ] {
        assert_rejected(what, bad.build());
    }
    let t = TeapotShape::random(&mut rng(3));
    for (what, bad) in [
        (
            "foot",
            TeapotShape {
                foot_angle: PI / 2.0,
                ..t.clone()
            },
        ),
        (
            "top",
            TeapotShape {
                top_angle: PI,
                ..t.clone()
            },
        ),
        (
            "knob wide",
            TeapotShape {
                knob_radius: t.radius,
                ..t.clone()
            },
        ),
        (
            "knob low",
            TeapotShape {
                knob_height: t.knob_radius,
                ..t.clone()
            },
        ),
        (
            "handle",
            TeapotShape {
                span: t.body_height(),
                ..t.clone()
            },
        ),
        (
            "spout low",
            TeapotShape {
                spout_height: t.spout_radius / 2.0,
                ..t.clone()
            },
        ),
        (
            "spout fat",
            TeapotShape {
                spout_radius: t.radius,
                ..t.clone()
            },
        ),
        (
            "spout angle",
            TeapotShape {
                spout_angle: 0.0,
                ..t.clone()
            },
        ),
        (
            "tube",
            TeapotShape {
                tube_radius: t.corner_radius,
                ..t.clone()
            },
        ),
    ] {
        assert_rejected(what, bad.build());
    }
    let o = BottleShape::random(&mut rng(3));
    for (what, bad) in [
        (
            "neck",
            BottleShape {
                neck_radius: o.radius,
                ..o.clone()
            },
        ),
        (
            "zero",
            BottleShape {
                neck_height: 0.0,
                ..o.clone()
            },
        ),
        (
            "segs",
            BottleShape {
                shoulder_rings: 0,
                ..o.clone()
            },
        ),
    ] {
        assert_rejected(what, bad.build());
    }
}

#[test]
fn every_kind_is_scannable_with_its_handle_in_view() {
    let params = CameraParams::new()
        .resolution(160, 120)
        .focal(200.0)
        .check()
        .unwrap();
    // From +y, a little to +x and above: side handles (+x, in the xz plane) and bails (in the
    // xz plane) are seen face-on, beside or above the body.
    let dir = Vector3::new(0.3, 1.0, 0.4);
    for &kind in PROCEDURAL_KINDS {
        let o = procedural_object(kind, 11).unwrap();
        let target = if o.has_handle() {
            let pts: Vec<&Point3<f64>> = o.grip.iter().flatten().collect();
            Point3::from(pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / pts.len() as f64)
        } else {
            let (lo, hi) = o.mesh.bounding_box();
            nalgebra::center(&lo, &hi)
        };
        let cam = DepthCamera::look_at(params, target, dir, 0.5).unwrap();
        let cloud = cam.capture(&ScanTarget::from_object(&o).unwrap(), &mut rng(0));
        let n_handle = cloud.handle.iter().filter(|&&h| h).count();
        assert!(cloud.len() > 100, "{kind}: {} points", cloud.len());
        if o.has_handle() {
            assert!(n_handle >= 10, "{kind}: {n_handle} handle points");
        } else {
            assert_eq!(n_handle, 0, "{kind}");
        }
    }
}
