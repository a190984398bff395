//! Loading grasp objects: the real mugs of `data/objects/`, and typed errors for malformed
//! sidecars and meshes (docs/design.md §4).

use std::path::{Path, PathBuf};

use envs::EnvError;
use envs::grasp::load_object;

use crate::mesh_checks::{assert_watertight, signed_volume};

fn data(file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/objects")
        .join(file)
}

#[test]
fn real_mugs_load_with_handle_and_grip_inside_it() {
    for stem in ["pybullet_mug", "metaworld_mug"] {
        let obj = load_object(data(&format!("{stem}.object.toml"))).unwrap();
        assert_eq!(obj.name, stem);
        let n_handle = obj.handle.iter().filter(|&&h| h).count();
        assert!(
            n_handle > 0 && n_handle < obj.handle.len(),
            "{stem}: {n_handle}"
        );
        // The handle's bounding box, from its triangles' corners.
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for t in (0..obj.handle.len()).filter(|&t| obj.handle[t]) {
            for p in obj.mesh.triangle(t) {
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
        }
        assert!(!obj.grip.is_empty());
        for line in &obj.grip {
            for p in line {
                for k in 0..3 {
                    assert!(
                        lo[k] <= p[k] && p[k] <= hi[k],
                        "{stem}: {p} outside {lo:?}..{hi:?}"
                    );
                }
            }
        }
        // A mug is a few centimetres to a few decimetres: the units were read as metres.
        let (blo, bhi) = obj.mesh.bounding_box();
        let size = (bhi - blo).norm();
        assert!((0.05..0.5).contains(&size), "{stem}: {size}");
    }
}

/// Writes `files` into a fresh directory and loads `obj.object.toml` from it.
fn load_from(
    files: &[(&str, &[u8])],
) -> (
    tempfile::TempDir,
    Result<envs::grasp::GraspObject, EnvError>,
) {
    let dir = tempfile::tempdir().unwrap();
    for (name, body) in files {
        std::fs::write(dir.path().join(name), body).unwrap();
    }
    let r = load_object(dir.path().join("obj.object.toml"));
    (dir, r)
}

/// Asserts a parse error in the file whose name ends with `file`, at `line`.
fn assert_parse(
    r: Result<envs::grasp::GraspObject, EnvError>,
    file: &str,
    line: Option<usize>,
) -> String {
    match r {
        Err(EnvError::Parse {
            file: f,
            line: l,
            expected,
        }) => {
            assert!(f.ends_with(file), "{f} vs {file}");
            assert_eq!(l, line, "{expected}");
            expected
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
}

const CUBE_OBJ: &str = "\
# a unit square pyramid with a handle group
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 0.5 0.5 1
g body
f 1 4 3 2
f 1 2 5
f 2 3 5
g handle
f 3 4 5
f -2 -1 -5
";

fn sidecar(extra: &str) -> String {
    format!("name = \"t\"\nmesh = \"obj.obj\"\nunits = \"cm\"\nup = \"y\"\n{extra}")
}

const GRIP: &str = "[[grip]]\npoints = [[0.0, 0.0, 0.0], [100.0, 0.0, 0.0]]\n";

#[test]
fn small_obj_units_up_axis_groups_and_faces() {
    let side = sidecar(&format!("handle_groups = [\"handle\"]\n{GRIP}"));
    let (_d, r) = load_from(&[
        ("obj.object.toml", side.as_bytes()),
        ("obj.obj", CUBE_OBJ.as_bytes()),
    ]);
    let o = r.unwrap();
    // The quad is fanned into two triangles: 2 + 1 + 1 + 1 + 1.
    assert_eq!(o.mesh.triangles().len(), 6);
    assert_eq!(o.handle, vec![false, false, false, false, true, true]);
    // cm → m and y-up → z-up: (x, y, z) ↦ (x, −z, y)/100.
    assert_eq!(
        o.mesh.vertices()[4],
        nalgebra::Point3::new(0.005, -0.01, 0.005)
    );
    assert_eq!(o.grip[0][1], nalgebra::Point3::new(1.0, 0.0, 0.0));
    // handle_faces counts file faces: face 0 is the quad, both of its triangles.
    let side = sidecar(&format!("handle_faces = [0]\n{GRIP}"));
    let (_d, r) = load_from(&[
        ("obj.object.toml", side.as_bytes()),
        ("obj.obj", CUBE_OBJ.as_bytes()),
    ]);
    assert_eq!(
        r.unwrap().handle,
        vec![true, true, false, false, false, false]
    );
}

#[test]
fn malformed_sidecars_are_typed_errors_with_lines() {
    let obj = CUBE_OBJ.as_bytes();
    // Missing mesh file.
    let (_d, r) = load_from(&[("obj.object.toml", sidecar("").as_bytes())]);
    assert!(
        matches!(r, Err(EnvError::Io { ref file, .. }) if file.ends_with("obj.obj")),
        "{r:?}"
    );
    // Missing `mesh` key.
    let (_d, r) = load_from(&[
        (
            "obj.object.toml",
            b"name = \"t\"\nunits = \"m\"\nup = \"z\"\n",
        ),
        ("obj.obj", obj),
    ]);
    let e = assert_parse(r, "obj.object.toml", Some(1));
    assert!(e.contains("mesh"), "{e}");
    // Bad units, on line 3.
    let side = sidecar("").replace("\"cm\"", "\"inch\"");
    let (_d, r) = load_from(&[("obj.object.toml", side.as_bytes()), ("obj.obj", obj)]);
    assert_parse(r, "obj.object.toml", Some(3));
    // Unknown group, on line 5.
    let side = sidecar(&format!(
        "handle_groups = [\"handle\",\n \"spout\"]\n{GRIP}"
    ));
    let (_d, r) = load_from(&[("obj.object.toml", side.as_bytes()), ("obj.obj", obj)]);
    let e = assert_parse(r, "obj.object.toml", Some(6));
    assert!(e.contains("body, handle"), "{e}");
    // Grip of one point, on line 7.
    let side = sidecar("handle_groups = [\"handle\"]\n[[grip]]\npoints = [[0.0, 0.0, 0.0]]\n");
    let (_d, r) = load_from(&[("obj.object.toml", side.as_bytes()), ("obj.obj", obj)]);
    assert_parse(r, "obj.object.toml", Some(7));
    // handle_faces out of range (5 faces), on line 5.
    let side = sidecar(&format!("handle_faces = [1, 5]\n{GRIP}"));
    let (_d, r) = load_from(&[("obj.object.toml", side.as_bytes()), ("obj.obj", obj)]);
    let e = assert_parse(r, "obj.object.toml", Some(5));
    assert!(e.contains("0..5"), "{e}");
    // Handle without grip: consistent shapes are required.
    let side = sidecar("handle_faces = [1]\n");
    let (_d, r) = load_from(&[("obj.object.toml", side.as_bytes()), ("obj.obj", obj)]);
    assert_parse(r, "obj.object.toml", None);
}

#[test]
fn malformed_obj_is_a_typed_error_with_line() {
    let side = sidecar("");
    for (body, line) in [
        (CUBE_OBJ.replace("f 2 3 5", "f 2 3 9"), 10),
        (CUBE_OBJ.replace("v 1 1 0", "v 1 one 0"), 4),
        (CUBE_OBJ.replace("f 1 2 5", "f 1 2"), 9),
        (CUBE_OBJ.replace("f 1 2 5", "f 1 0 5"), 9),
    ] {
        let (_d, r) = load_from(&[
            ("obj.object.toml", side.as_bytes()),
            ("obj.obj", body.as_bytes()),
        ]);
        assert_parse(r, "obj.obj", Some(line));
    }
}

/// The pyramid of `CUBE_OBJ`: vertices and faces (the quad first), for writing other formats.
const PYR_V: [[f32; 3]; 5] = [
    [0.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [1.0, 1.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.5, 0.5, 1.0],
];
const PYR_F: [&[u32]; 5] = [
    &[0, 3, 2, 1],
    &[0, 1, 4],
    &[1, 2, 4],
    &[2, 3, 4],
    &[3, 4, 0],
];

/// The pyramid's triangles (fanned as the readers do) as corner coordinates.
fn pyramid_triangles() -> Vec<[[f32; 3]; 3]> {
    let mut out = Vec::new();
    for f in PYR_F {
        for k in 1..f.len() - 1 {
            out.push([f[0], f[k], f[k + 1]].map(|i| PYR_V[i as usize]));
        }
    }
    out
}

fn corners(o: &envs::grasp::GraspObject) -> Vec<[[f32; 3]; 3]> {
    (0..o.mesh.triangles().len())
        .map(|t| {
            o.mesh
                .triangle(t)
                .map(|p| [p.x as f32, p.y as f32, p.z as f32])
        })
        .collect()
}

fn plain_sidecar(mesh: &str, extra: &str) -> String {
    format!("name = \"t\"\nmesh = \"{mesh}\"\nunits = \"m\"\nup = \"z\"\n{extra}")
}

const PYR_HANDLE: [bool; 6] = [false, false, false, false, true, true];

#[test]
fn stl_ascii_and_binary_match_the_obj_reading() {
    let tris = pyramid_triangles();
    let mut ascii = String::from("solid p\n");
    let mut binary = vec![0u8; 80];
    binary.extend_from_slice(&(tris.len() as u32).to_le_bytes());
    for t in &tris {
        ascii.push_str("facet normal 0 0 0\nouter loop\n");
        binary.extend_from_slice(&[0u8; 12]);
        for p in t {
            ascii.push_str(&format!("vertex {} {} {}\n", p[0], p[1], p[2]));
            for c in p {
                binary.extend_from_slice(&c.to_le_bytes());
            }
        }
        ascii.push_str("endloop\nendfacet\n");
        binary.extend_from_slice(&[0u8; 2]);
    }
    ascii.push_str("endsolid p\n");
    let side = plain_sidecar("obj.stl", &format!("handle_faces = [4, 5]\n{GRIP}"));
    for body in [ascii.as_bytes(), &binary[..]] {
        let (_d, r) = load_from(&[("obj.object.toml", side.as_bytes()), ("obj.stl", body)]);
        let o = r.unwrap();
        assert_eq!(corners(&o), tris);
        assert_eq!(
            o.mesh.vertices().len(),
            5,
            "corners are merged into shared vertices"
        );
        assert_eq!(o.handle, PYR_HANDLE);
    }
    let (_d, r) = load_from(&[
        ("obj.object.toml", side.as_bytes()),
        ("obj.stl", b"solid x\nfacet oops\n"),
    ]);
    assert_parse(r, "obj.stl", None);
}

/// A PLY file of the pyramid, with an extra vertex property, a scalar after the face list and
/// an extra element, in ASCII or binary little-endian.
fn pyramid_ply(binary: bool) -> Vec<u8> {
    let fmt = if binary {
        "binary_little_endian"
    } else {
        "ascii"
    };
    let mut out = format!(
        "ply\nformat {fmt} 1.0\ncomment test\nelement vertex 5\nproperty float x\nproperty float y\n\
         property double z\nproperty uchar red\nelement face 5\nproperty list uchar int vertex_indices\n\
         property short flags\nelement edge 1\nproperty int a\nproperty int b\nend_header\n"
    )
    .into_bytes();
    for v in PYR_V {
        if binary {
            out.extend_from_slice(&v[0].to_le_bytes());
            out.extend_from_slice(&v[1].to_le_bytes());
            out.extend_from_slice(&f64::from(v[2]).to_le_bytes());
            out.push(7);
        } else {
            out.extend_from_slice(format!("{} {} {} 7\n", v[0], v[1], v[2]).as_bytes());
        }
    }
    for f in PYR_F {
        if binary {
            out.push(f.len() as u8);
            for i in f {
                out.extend_from_slice(&(*i as i32).to_le_bytes());
            }
            out.extend_from_slice(&(-3i16).to_le_bytes());
        } else {
            let idx: Vec<String> = f.iter().map(|i| i.to_string()).collect();
            out.extend_from_slice(format!("{} {} -3\n", f.len(), idx.join(" ")).as_bytes());
        }
    }
    if binary {
        out.extend_from_slice(&[0u8; 8]);
    } else {
        out.extend_from_slice(b"0 1\n");
    }
    out
}

#[test]
fn ply_ascii_and_binary_match_the_obj_reading() {
    let side = plain_sidecar("obj.ply", &format!("handle_faces = [3, 4]\n{GRIP}"));
    for binary in [false, true] {
        let ply = pyramid_ply(binary);
        let (_d, r) = load_from(&[("obj.object.toml", side.as_bytes()), ("obj.ply", &ply)]);
        let o = r.unwrap();
        assert_eq!(corners(&o), pyramid_triangles());
        assert_eq!(o.handle, PYR_HANDLE);
    }
    // The OBJ reading of the same pyramid (with its groups) gives the same object.
    let obj_side = plain_sidecar("obj.obj", &format!("handle_groups = [\"handle\"]\n{GRIP}"));
    let (_d, r) = load_from(&[
        ("obj.object.toml", obj_side.as_bytes()),
        ("obj.obj", CUBE_OBJ.as_bytes()),
    ]);
    let o = r.unwrap();
    assert_eq!(corners(&o), pyramid_triangles());
    assert_eq!(o.handle, PYR_HANDLE);
}

#[test]
fn malformed_ply_and_dispatch_are_typed_errors() {
    let side = plain_sidecar("obj.ply", &format!("handle_faces = [3]\n{GRIP}"));
    let ascii = String::from_utf8(pyramid_ply(false)).unwrap();
    for (body, line) in [
        // A count far beyond the file: refused before allocating.
        (
            ascii.replace("element vertex 5", "element vertex 99999999999999"),
            Some(4),
        ),
        (
            ascii.replace("format ascii", "format binary_big_endian"),
            Some(2),
        ),
        (
            ascii.replace("property uchar red", "property quad red"),
            Some(8),
        ),
        (ascii.replace("0.5 0.5 1 7", "0.5 half 1 7"), Some(20)),
        (ascii.replace("3 3 4 0 -3", "3 3 4 5 -3"), Some(25)),
        (ascii.replace("0 1\n", ""), Some(26)),
    ] {
        let (_d, r) = load_from(&[
            ("obj.object.toml", side.as_bytes()),
            ("obj.ply", body.as_bytes()),
        ]);
        assert_parse(r, "obj.ply", line);
    }
    // Binary, cut short.
    let mut bin = pyramid_ply(true);
    bin.truncate(bin.len() - 20);
    let (_d, r) = load_from(&[("obj.object.toml", side.as_bytes()), ("obj.ply", &bin)]);
    assert_parse(r, "obj.ply", None);
    // PLY has no groups.
    let side_g = plain_sidecar("obj.ply", &format!("handle_groups = [\"handle\"]\n{GRIP}"));
    let (_d, r) = load_from(&[
        ("obj.object.toml", side_g.as_bytes()),
        ("obj.ply", ascii.as_bytes()),
    ]);
    let e = assert_parse(r, "obj.object.toml", Some(5));
    assert!(e.contains("none"), "{e}");
    // An unknown mesh format names the sidecar's `mesh` line.
    let side_x = plain_sidecar("obj.off", "");
    let (_d, r) = load_from(&[
        ("obj.object.toml", side_x.as_bytes()),
        ("obj.off", b"OFF\n"),
    ]);
    assert_parse(r, "obj.object.toml", Some(2));
}

/// Signed volume of the handle (or body) triangles of `o`.
fn volume(o: &envs::grasp::GraspObject, handle: bool) -> f64 {
    signed_volume(o, (0..o.handle.len()).filter(|&t| o.handle[t] == handle))
}

#[test]
fn procedural_mugs_are_watertight_exact_and_deterministic() {
    use envs::grasp::MugShape;
    use rand::SeedableRng;
    use rand::rngs::ChaCha8Rng;
    for seed in 0..5 {
        let shape = MugShape::random(&mut ChaCha8Rng::seed_from_u64(seed));
        let o = shape.build().unwrap();
        assert_eq!(
            o,
            MugShape::random(&mut ChaCha8Rng::seed_from_u64(seed))
                .build()
                .unwrap()
        );
        let body: Vec<[u32; 3]> = (0..o.handle.len())
            .filter(|&t| !o.handle[t])
            .map(|t| o.mesh.triangles()[t])
            .collect();
        let tube: Vec<[u32; 3]> = (0..o.handle.len())
            .filter(|&t| o.handle[t])
            .map(|t| o.mesh.triangles()[t])
            .collect();
        assert_watertight(&body, "mug body");
        assert_watertight(&tube, "mug handle");
        // Exact volumes of the polygonal solids, independent of the mesh: an n-gon of
        // circumradius ρ has area (n/2)·sin(2π/n)·ρ²; the cup is the outer prism less the inner
        // one, the mitred tube is its section's area times the centreline's length.
        let ngon = |n: usize, rho: f64| {
            n as f64 / 2.0 * (std::f64::consts::TAU / n as f64).sin() * rho * rho
        };
        let (r, h, t) = (shape.radius, shape.height, shape.wall);
        let cup = ngon(shape.segments, 1.0) * (r * r * h - (r - t) * (r - t) * (h - t));
        assert!(
            (volume(&o, false) - cup).abs() < 1e-12,
            "{} vs {cup}",
            volume(&o, false)
        );
        // Centreline: two arms from mid-wall to the corners, two polygonal corners, the grip.
        let rc = shape.corner_radius;
        let arm = shape.radius + shape.reach - rc - (shape.radius - shape.wall / 2.0);
        let m = shape.corner_segments as f64;
        let corner = m * 2.0 * rc * (std::f64::consts::FRAC_PI_4 / m).sin();
        let grip = shape.span - 2.0 * rc;
        let length = 2.0 * arm + 2.0 * corner + grip;
        let tube_v = ngon(shape.tube_segments, shape.tube_radius) * length;
        assert!(
            (volume(&o, true) - tube_v).abs() < 1e-12,
            "{} vs {tube_v}",
            volume(&o, true)
        );
        // The grip is the straight (vertical) part of the handle: its ends are centres of tube
        // sections, each at distance exactly `tube_radius` from the grip's line (a mitred
        // section, seen along the straight piece, is the circular section).
        assert_eq!(o.grip.len(), 1);
        let [g0, g1] = [o.grip[0][0], o.grip[0][1]];
        assert!(((g0 - g1).norm() - grip).abs() < 1e-15 && g0.x == g1.x && g0.y == g1.y);
        for p in [g0, g1] {
            let ring = o
                .mesh
                .vertices()
                .iter()
                .filter(|v| {
                    let off = (v.x - p.x).hypot(v.y - p.y);
                    (off - shape.tube_radius).abs() < 1e-12
                        && (v.z - p.z).abs() <= shape.tube_radius
                })
                .count();
            assert_eq!(
                ring, shape.tube_segments,
                "a section of the tube surrounds {p}"
            );
        }
    }
    let a = MugShape::random(&mut ChaCha8Rng::seed_from_u64(1));
    assert_ne!(a, MugShape::random(&mut ChaCha8Rng::seed_from_u64(2)));
    // Invalid shapes are errors, not meshes.
    for bad in [
        MugShape {
            wall: a.radius,
            ..a.clone()
        },
        MugShape {
            corner_radius: a.span,
            ..a.clone()
        },
        MugShape {
            tube_radius: a.corner_radius,
            ..a.clone()
        },
        MugShape {
            span: 2.0 * a.height,
            ..a.clone()
        },
        MugShape {
            radius: f64::NAN,
            ..a.clone()
        },
        MugShape {
            segments: 2,
            ..a.clone()
        },
    ] {
        assert!(
            matches!(bad.build(), Err(EnvError::InvalidParameter { .. })),
            "{bad:?}"
        );
    }
}

#[test]
fn procedural_pans_and_cups_are_watertight_exact_and_deterministic() {
    use envs::grasp::{CupShape, PanShape};
    use rand::SeedableRng;
    use rand::rngs::ChaCha8Rng;
    let ngon =
        |n: usize, rho: f64| n as f64 / 2.0 * (std::f64::consts::TAU / n as f64).sin() * rho * rho;
    for seed in 0..5 {
        let pan = PanShape::random(&mut ChaCha8Rng::seed_from_u64(seed));
        let o = pan.build().unwrap();
        assert_eq!(
            o,
            PanShape::random(&mut ChaCha8Rng::seed_from_u64(seed))
                .build()
                .unwrap()
        );
        for handle in [false, true] {
            let part: Vec<[u32; 3]> = (0..o.handle.len())
                .filter(|&t| o.handle[t] == handle)
                .map(|t| o.mesh.triangles()[t])
                .collect();
            assert_watertight(&part, "mesh");
        }
        let (r, h, t) = (pan.radius, pan.height, pan.wall);
        let body = ngon(pan.segments, 1.0) * (r * r * h - (r - t) * (r - t) * (h - t));
        assert!((volume(&o, false) - body).abs() < 1e-12);
        // A straight tube from mid-wall to the handle's end.
        let tube = ngon(pan.tube_segments, pan.tube_radius) * (pan.handle_length + t / 2.0);
        assert!((volume(&o, true) - tube).abs() < 1e-12);
        // The grip lies on the handle's axis, inside the handle's bounding box and outside the pan.
        let hv: Vec<_> = (0..o.handle.len())
            .filter(|&t| o.handle[t])
            .flat_map(|t| o.mesh.triangle(t))
            .collect();
        let xmax = hv.iter().map(|p| p.x).fold(f64::MIN, f64::max);
        assert_eq!(o.grip[0][1].x, xmax);
        assert!(
            o.grip[0][0].x > r
                && o.grip[0]
                    .iter()
                    .all(|p| p.y == 0.0 && p.z == pan.handle_height)
        );

        let cup = CupShape::random(&mut ChaCha8Rng::seed_from_u64(seed));
        let c = cup.build().unwrap();
        assert_eq!(
            c,
            CupShape::random(&mut ChaCha8Rng::seed_from_u64(seed))
                .build()
                .unwrap()
        );
        assert!(!c.has_handle() && c.handle.iter().all(|&h| !h));
        assert_watertight(c.mesh.triangles(), "mesh");
        let (r, h, t) = (cup.radius, cup.height, cup.wall);
        let v = ngon(cup.segments, 1.0) * (r * r * h - (r - t) * (r - t) * (h - t));
        assert!((volume(&c, false) - v).abs() < 1e-12);
    }
    let p = PanShape::random(&mut ChaCha8Rng::seed_from_u64(3));
    for bad in [
        PanShape {
            handle_height: p.height,
            ..p.clone()
        },
        PanShape {
            handle_length: 0.0,
            ..p.clone()
        },
        PanShape {
            wall: p.height,
            ..p.clone()
        },
        PanShape {
            tube_segments: 2,
            ..p.clone()
        },
    ] {
        assert!(
            matches!(bad.build(), Err(EnvError::InvalidParameter { .. })),
            "{bad:?}"
        );
    }
    let c = CupShape::random(&mut ChaCha8Rng::seed_from_u64(3));
    for bad in [
        CupShape {
            wall: c.radius,
            ..c.clone()
        },
        CupShape {
            height: f64::INFINITY,
            ..c.clone()
        },
        CupShape {
            segments: 0,
            ..c.clone()
        },
    ] {
        assert!(
            matches!(bad.build(), Err(EnvError::InvalidParameter { .. })),
            "{bad:?}"
        );
    }
}

#[test]
fn procedural_boxes_are_closed_and_exact() {
    use envs::grasp::BoxShape;
    use rand::SeedableRng;
    use rand::rngs::ChaCha8Rng;
    for seed in 0..5 {
        let b = BoxShape::random(&mut ChaCha8Rng::seed_from_u64(seed));
        let o = b.build().unwrap();
        assert_eq!(
            o,
            BoxShape::random(&mut ChaCha8Rng::seed_from_u64(seed))
                .build()
                .unwrap()
        );
        assert!(!o.has_handle());
        assert_watertight(o.mesh.triangles(), "mesh");
        let [sx, sy, sz] = b.size;
        assert!((volume(&o, false) - sx * sy * sz).abs() < 1e-15);
        // Outward normals: each triangle's normal points away from the box's centre.
        let centre = nalgebra::Point3::new(0.0, 0.0, sz / 2.0);
        for t in 0..12 {
            let [a, _, _] = o.mesh.triangle(t);
            assert!(o.mesh.triangle_normal(t).dot(&(a - centre)) > 0.0);
        }
        let (lo, hi) = o.mesh.bounding_box();
        assert_eq!((hi - lo).as_slice(), &b.size[..]);
    }
    for size in [[0.0, 0.1, 0.1], [0.1, f64::NAN, 0.1], [0.1, 0.1, -1.0]] {
        assert!(matches!(
            BoxShape { size }.build(),
            Err(EnvError::InvalidParameter { .. })
        ));
    }
}

#[test]
fn spheres_are_closed_with_every_vertex_on_the_sphere() {
    let c = nalgebra::Point3::new(0.1, -0.2, 0.3);
    let m = envs::grasp::sphere_mesh(c, 0.05, 8, 12).unwrap();
    assert_watertight(m.triangles(), "mesh");
    // 7 interior rings of 12 vertices plus two poles; 12 · 2 pole fans + 12 · 6 · 2 quads.
    assert_eq!(m.vertices().len(), 7 * 12 + 2);
    assert_eq!(m.triangles().len(), 2 * 12 + 12 * 6 * 2);
    for v in m.vertices() {
        assert!(((v - c).norm() - 0.05).abs() < 1e-15);
    }
    // Outward: each triangle's normal points away from the centre.
    for t in 0..m.triangles().len() {
        let [a, b, d] = m.triangle(t);
        let centroid = (a.coords + b.coords + d.coords) / 3.0;
        assert!(m.triangle_normal(t).dot(&(centroid - c.coords)) > 0.0);
    }
    assert!(envs::grasp::sphere_mesh(c, 0.0, 8, 12).is_err());
    assert!(envs::grasp::sphere_mesh(c, 1.0, 1, 12).is_err());
}
