//! The depth camera and cloud processing of the grasp environment, on hand-built meshes (a
//! plane, boxes, a sphere) whose images are known analytically.

use envs::grasp::{CameraParams, DepthCamera, GraspObject, Mesh, ScanTarget, sigma_z, sphere_mesh};
use nalgebra::{Isometry3, Point3, Vector3};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;

/// A rectangle centred at `c` spanning `c ± u ± v`, normal along `u × v`.
fn quad(c: Point3<f64>, u: Vector3<f64>, v: Vector3<f64>) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
    let vs = vec![c - u - v, c + u - v, c + u + v, c - u + v];
    (vs, vec![[0, 1, 2], [0, 2, 3]])
}

/// An axis-aligned box, outward normals.
fn cuboid(c: Point3<f64>, h: Vector3<f64>) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
    let vs = (0..8)
        .map(|k| {
            let s = |b: usize| if k >> b & 1 == 1 { 1.0 } else { -1.0 };
            c + Vector3::new(s(0) * h.x, s(1) * h.y, s(2) * h.z)
        })
        .collect();
    // Corner k has x = bit 0, y = bit 1, z = bit 2.
    let tris = vec![
        [0, 2, 1],
        [1, 2, 3], // z−
        [4, 5, 6],
        [5, 7, 6], // z+
        [0, 1, 4],
        [1, 5, 4], // y−
        [2, 6, 3],
        [3, 6, 7], // y+
        [0, 4, 2],
        [2, 4, 6], // x−
        [1, 3, 5],
        [3, 7, 5], // x+
    ];
    (vs, tris)
}

fn mesh((v, t): (Vec<Point3<f64>>, Vec<[u32; 3]>)) -> Mesh {
    Mesh::new(v, t).unwrap()
}

/// Two parts in one mesh; the triangles of the second are flagged as handle.
fn two_parts(
    a: (Vec<Point3<f64>>, Vec<[u32; 3]>),
    b: (Vec<Point3<f64>>, Vec<[u32; 3]>),
) -> GraspObject {
    let (mut vs, mut ts) = a;
    let off = vs.len() as u32;
    let na = ts.len();
    vs.extend(b.0);
    ts.extend(b.1.into_iter().map(|t| t.map(|k| k + off)));
    let nt = ts.len();
    let handle = (0..nt).map(|t| t >= na).collect();
    let grip = vec![vec![Point3::new(0.0, 0.0, 0.0), Point3::new(0.0, 0.0, 0.1)]];
    GraspObject::new("test", Mesh::new(vs, ts).unwrap(), handle, grip).unwrap()
}

/// The camera at the origin looking along world +z (optical frame = world frame).
fn camera(params: CameraParams) -> DepthCamera {
    DepthCamera::new(params.check().unwrap(), Isometry3::identity())
}

/// A 4 m × 4 m plane at z = 1 m facing the camera (normal −z): it fills the 640×480 view.
fn wall() -> Mesh {
    mesh(quad(
        Point3::new(0.0, 0.0, 1.0),
        Vector3::new(2.0, 0.0, 0.0),
        Vector3::new(0.0, -2.0, 0.0),
    ))
}

#[test]
fn a_wall_at_one_metre_fills_the_image_up_to_dropout_with_the_model_noise() {
    let target = ScanTarget::from_mesh(&wall()).unwrap();
    let n = 640.0 * 480.0;

    let exact = camera(CameraParams::new().noise(false).dropout(0.0))
        .capture(&target, &mut ChaCha8Rng::seed_from_u64(1));
    assert_eq!(exact.len(), 640 * 480);
    assert!(exact.points.iter().all(|p| (p.z - 1.0).abs() < 1e-6));
    // The first and last pixels' rays through their centres.
    let f = 525.0;
    let first = Point3::new((0.5 - 320.0) / f, (0.5 - 240.0) / f, 1.0);
    assert!((exact.points[0] - first).norm() < 1e-6);
    let last = Point3::new((639.5 - 320.0) / f, (479.5 - 240.0) / f, 1.0);
    assert!((exact.points[640 * 480 - 1] - last).norm() < 1e-6);

    let cloud = camera(CameraParams::new()).capture(&target, &mut ChaCha8Rng::seed_from_u64(2));
    // Binomial(n, 0.98) kept: within 5 standard deviations.
    let sd = (n * 0.02 * 0.98_f64).sqrt();
    assert!(
        (cloud.len() as f64 - 0.98 * n).abs() < 5.0 * sd,
        "{} points",
        cloud.len()
    );
    let m = cloud.len() as f64;
    let mean = cloud.points.iter().map(|p| p.z - 1.0).sum::<f64>() / m;
    let var = cloud
        .points
        .iter()
        .map(|p| (p.z - 1.0 - mean).powi(2))
        .sum::<f64>()
        / (m - 1.0);
    // σ_z(1 m) = 1.2 mm + 1.9 mm · 0.6² = 1.884 mm.
    let expected = 1.2e-3 + 1.9e-3 * 0.36;
    assert!((sigma_z(1.0) - expected).abs() < 1e-15);
    assert!(
        (var.sqrt() / expected - 1.0).abs() < 0.02,
        "std {} mm",
        var.sqrt() * 1e3
    );
    assert!(mean.abs() < 4.0 * expected / m.sqrt(), "mean {mean}");
    // Noise is along the rays: every point stays on its pixel's ray (x/z, y/z unchanged).
    for p in &cloud.points {
        let (u, v) = (p.x / p.z * f + 320.0, p.y / p.z * f + 240.0);
        assert!((u - u.floor() - 0.5).abs() < 1e-3 && (v - v.floor() - 0.5).abs() < 1e-3);
    }
}

#[test]
fn quantisation_rounds_depths_to_the_step() {
    let target = ScanTarget::from_mesh(&wall()).unwrap();
    let cloud = camera(
        CameraParams::new()
            .resolution(64, 48)
            .focal(52.5)
            .quantisation(Some(0.004)),
    )
    .capture(&target, &mut ChaCha8Rng::seed_from_u64(3));
    assert!(!cloud.is_empty());
    for p in &cloud.points {
        let k = p.z / 0.004;
        assert!((k - k.round()).abs() < 1e-6, "{}", p.z);
    }
}

/// A 0.2 m square 1 m in front of the camera whose normal is `deg` away from the reversed
/// optical axis.
fn tilted(deg: f64) -> ScanTarget {
    let th = deg.to_radians();
    let n = Vector3::new(0.0, th.sin(), -th.cos());
    let u = Vector3::new(0.1, 0.0, 0.0);
    let v = n.cross(&u);
    ScanTarget::from_mesh(&mesh(quad(Point3::new(0.0, 0.0, 1.0), u, v))).unwrap()
}

#[test]
fn grazing_returns_beyond_eighty_degrees_are_dropped() {
    let cam = camera(CameraParams::new());
    let seen_at_85 = cam.capture(&tilted(85.0), &mut ChaCha8Rng::seed_from_u64(4));
    assert_eq!(seen_at_85.len(), 0);
    let seen_at_75 = cam.capture(&tilted(75.0), &mut ChaCha8Rng::seed_from_u64(4));
    assert!(seen_at_75.len() > 100, "{}", seen_at_75.len());
    // Lowering the limit below 75° drops those too.
    let strict = camera(CameraParams::new().grazing_limit_deg(70.0));
    assert_eq!(
        strict
            .capture(&tilted(75.0), &mut ChaCha8Rng::seed_from_u64(4))
            .len(),
        0
    );
}

#[test]
fn a_box_hidden_behind_another_yields_no_point() {
    let big = cuboid(Point3::new(0.0, 0.0, 1.0), Vector3::new(0.2, 0.2, 0.05));
    let small = cuboid(Point3::new(0.0, 0.0, 1.2), Vector3::new(0.05, 0.05, 0.05));
    let hidden = two_parts(big, small.clone());
    let cam = camera(
        CameraParams::new()
            .resolution(160, 120)
            .focal(131.25)
            .noise(false),
    );
    let cloud = cam.capture(
        &ScanTarget::from_object(&hidden).unwrap(),
        &mut ChaCha8Rng::seed_from_u64(5),
    );
    assert!(cloud.len() > 1000);
    assert!(cloud.handle.iter().all(|&h| !h));
    // Only the big box's front face (z = 0.95, triangles 0 and 1) is visible.
    assert!(cloud.triangles.iter().all(|&t| t < 2));
    assert!(cloud.points.iter().all(|p| (p.z - 0.95).abs() < 1e-6));

    // Control: the same small box beside the big one is seen and labelled.
    let beside = cuboid(Point3::new(0.3, 0.0, 1.2), Vector3::new(0.05, 0.05, 0.05));
    let both = two_parts(
        cuboid(Point3::new(0.0, 0.0, 1.0), Vector3::new(0.2, 0.2, 0.05)),
        beside,
    );
    let target = ScanTarget::from_object(&both).unwrap();
    let cloud = cam.capture(&target, &mut ChaCha8Rng::seed_from_u64(5));
    let on_handle = cloud.handle.iter().filter(|&&h| h).count();
    assert!(on_handle > 50, "{on_handle}");
    // Every point lies on the triangle it is labelled with, and the label follows the triangle.
    for ((p, &t), &h) in cloud.points.iter().zip(&cloud.triangles).zip(&cloud.handle) {
        let [a, b, c] = both.mesh.triangle(t as usize);
        let n = both.mesh.triangle_normal(t as usize);
        assert!((p - a).dot(&n).abs() < 1e-5);
        let inside = |x: Point3<f64>, y: Point3<f64>| (y - x).cross(&(p - x)).dot(&n) >= -1e-6;
        assert!(inside(a, b) && inside(b, c) && inside(c, a));
        assert_eq!(h, both.handle[t as usize]);
    }
}

#[test]
fn a_sphere_is_sampled_on_its_surface_from_every_ring_view() {
    let c = Point3::new(0.0, 0.0, 0.1);
    let r = 0.1;
    let m = sphere_mesh(c, r, 24, 48).unwrap();
    let target = ScanTarget::from_mesh(&m).unwrap();
    let params = CameraParams::new()
        .resolution(160, 120)
        .focal(131.25)
        .noise(false)
        .check()
        .unwrap();
    let views = DepthCamera::ring(params, c, 8, 30f64.to_radians(), 0.8).unwrap();
    assert_eq!(views.len(), 8);
    // The chordal sagitta of the tessellation bounds how far inside the points may lie.
    let inner = r * (std::f64::consts::PI / 24.0).cos();
    for cam in &views {
        let eye = cam.position();
        assert!(((eye - c).norm() - 0.8).abs() < 1e-12);
        assert!(((eye.z - c.z) / 0.8 - 0.5).abs() < 1e-12);
        let cloud = cam.capture(&target, &mut ChaCha8Rng::seed_from_u64(6));
        assert!(cloud.len() > 500, "{}", cloud.len());
        for p in &cloud.points {
            let d = (p - c).norm();
            assert!(d <= r + 1e-6 && d >= inner - 1e-6, "{d}");
            // Only the half facing the camera is seen.
            assert!((p - c).dot(&(eye - c)) > 0.0);
        }
    }
}

#[test]
fn captures_are_reproducible_for_a_seed_whatever_the_thread_count() {
    let m = sphere_mesh(Point3::new(0.0, 0.0, 0.8), 0.2, 16, 32).unwrap();
    let target = ScanTarget::from_mesh(&m).unwrap();
    let cam = camera(CameraParams::new().resolution(200, 150).focal(164.0));
    let a = cam.capture(&target, &mut ChaCha8Rng::seed_from_u64(9));
    let b = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| cam.capture(&target, &mut ChaCha8Rng::seed_from_u64(9)));
    assert_eq!(a, b);
    let c = cam.capture(&target, &mut ChaCha8Rng::seed_from_u64(10));
    assert_ne!(a.points, c.points);
}

#[test]
fn invalid_camera_parameters_are_errors() {
    assert!(CameraParams::new().resolution(0, 480).check().is_err());
    assert!(CameraParams::new().focal(0.0).check().is_err());
    assert!(CameraParams::new().focal(f64::NAN).check().is_err());
    assert!(
        CameraParams::new()
            .principal_point(f64::INFINITY, 0.0)
            .check()
            .is_err()
    );
    assert!(CameraParams::new().dropout(1.0).check().is_err());
    assert!(CameraParams::new().dropout(-0.1).check().is_err());
    assert!(CameraParams::new().grazing_limit_deg(0.0).check().is_err());
    assert!(CameraParams::new().grazing_limit_deg(91.0).check().is_err());
    assert!(CameraParams::new().quantisation(Some(0.0)).check().is_err());
    let p = CameraParams::new().check().unwrap();
    assert_eq!((p.width(), p.height(), p.focal()), (640, 480, 525.0));
    assert_eq!(p.principal_point(), (320.0, 240.0));
    assert!((p.cos_grazing() - 80f64.to_radians().cos()).abs() < 1e-15);
    let wall = wall();
    assert!(ScanTarget::new(&wall, &[true]).is_err());
    assert!(DepthCamera::ring(p, Point3::origin(), 0, 0.5, 0.8).is_err());
}

// ---- cloud processing ----

use envs::grasp::{CloudParams, PointCloud, ScatterDescriptor};
use proptest::prelude::*;
use rand::RngExt;

fn cloud_of(points: Vec<Point3<f64>>) -> PointCloud {
    let n = points.len();
    PointCloud {
        points,
        triangles: (0..n as u32).collect(),
        handle: (0..n).map(|i| i % 3 == 0).collect(),
        normals: None,
    }
}

/// Points on the plane through `c` with unit normal `n`, jittered in the plane.
fn plane_points(
    c: Point3<f64>,
    n: Vector3<f64>,
    half: f64,
    step: f64,
    seed: u64,
) -> Vec<Point3<f64>> {
    let u = n.cross(&Vector3::new(0.3, 0.5, 0.8)).normalize();
    let v = n.cross(&u);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let m = (half / step) as i32;
    let mut out = Vec::new();
    for i in -m..=m {
        for j in -m..=m {
            let a = f64::from(i) * step + (rng.random::<f64>() - 0.5) * 0.3 * step;
            let b = f64::from(j) * step + (rng.random::<f64>() - 0.5) * 0.3 * step;
            out.push(c + a * u + b * v);
        }
    }
    out
}

/// `n` Fibonacci-spiral points on the sphere of centre `c`, radius `r`.
fn sphere_points(c: Point3<f64>, r: f64, n: usize) -> Vec<Point3<f64>> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let s = (1.0 - z * z).sqrt();
            let ph = golden * i as f64;
            c + r * Vector3::new(s * ph.cos(), s * ph.sin(), z)
        })
        .collect()
}

#[test]
fn plane_normals_are_the_plane_normal_facing_the_camera() {
    let n = Vector3::new(0.2, -0.4, 0.9).normalize();
    let c = Point3::new(0.1, 0.2, 0.7);
    let mut cloud = cloud_of(plane_points(c, n, 0.05, 0.004, 11));
    let params = CloudParams::new().check().unwrap();
    for eye in [c + 0.8 * n, c - 0.8 * n + Vector3::new(0.1, 0.0, 0.0)] {
        params.estimate_normals(&mut cloud, eye).unwrap();
        for (p, e) in cloud.points.iter().zip(cloud.normals.as_ref().unwrap()) {
            assert!((e.norm() - 1.0).abs() < 1e-9);
            assert!(e.dot(&n).abs() > 1.0 - 1e-9, "{e}");
            assert!(e.dot(&(eye - p)) > 0.0);
        }
    }
}

#[test]
fn sphere_normals_are_radial_and_face_the_camera() {
    let c = Point3::new(0.0, 0.0, 0.1);
    let eye = Point3::new(3.0, 1.0, 2.0);
    let pts: Vec<_> = sphere_points(c, 0.1, 20_000)
        .into_iter()
        .filter(|p| (p - c).normalize().dot(&(eye - c).normalize()) > 0.2)
        .collect();
    let mut cloud = cloud_of(pts);
    CloudParams::new()
        .check()
        .unwrap()
        .estimate_normals(&mut cloud, eye)
        .unwrap();
    for (p, e) in cloud.points.iter().zip(cloud.normals.as_ref().unwrap()) {
        let radial = (p - c).normalize();
        assert!(
            e.dot(&radial) > 3f64.to_radians().cos(),
            "{}",
            e.dot(&radial).acos().to_degrees()
        );
    }

    // From a capture: the visible half of a tessellated sphere, normals towards the camera and
    // within the facet angle of the radial direction.
    let m = sphere_mesh(c, 0.1, 32, 64).unwrap();
    let params = CameraParams::new()
        .resolution(160, 120)
        .focal(131.25)
        .noise(false);
    let cam =
        DepthCamera::look_at(params.check().unwrap(), c, Vector3::new(1.0, 0.5, 0.6), 0.6).unwrap();
    let mut cloud = cam.capture(
        &ScanTarget::from_mesh(&m).unwrap(),
        &mut ChaCha8Rng::seed_from_u64(12),
    );
    CloudParams::new()
        .check()
        .unwrap()
        .estimate_normals(&mut cloud, cam.position())
        .unwrap();
    for (p, e) in cloud.points.iter().zip(cloud.normals.as_ref().unwrap()) {
        assert!(e.dot(&(cam.position() - p)) >= 0.0);
        assert!(e.dot(&(p - c).normalize()) > 10f64.to_radians().cos());
    }
}

#[test]
fn descriptors_of_a_plane_and_a_line() {
    let params = CloudParams::new().check().unwrap();
    let plane = plane_points(
        Point3::new(0.3, -0.1, 0.9),
        Vector3::new(0.0, 0.6, 0.8),
        0.06,
        0.002,
        13,
    );
    let d = params.descriptors(&plane).unwrap();
    assert_eq!(d.len(), plane.len());
    // Away from the border the ball is a full disc: λ1 ≈ λ2 = r²/4, λ3 = 0.
    let centre = &d[plane.len() / 2];
    assert!(centre.planarity > 0.9, "{centre:?}");
    assert!(centre.linearity < 0.1 && centre.scattering < 1e-9 && centre.curvature < 1e-9);
    let r2_over_4 = 0.015f64.powi(2) / 4.0;
    assert!(
        (centre.eigenvalues[0] / r2_over_4 - 1.0).abs() < 0.15,
        "{centre:?}"
    );

    let line: Vec<_> = (0..200)
        .map(|i| Point3::new(0.5, 0.0, 0.2) + f64::from(i) * 0.001 * Vector3::new(0.6, 0.0, -0.8))
        .collect();
    for s in params.descriptors(&line).unwrap() {
        assert!(s.linearity > 1.0 - 1e-9 && s.planarity < 1e-9, "{s:?}");
    }
    // A lone point has no spread.
    let lone = params.descriptors(&[Point3::new(1.0, 2.0, 3.0)]).unwrap();
    assert_eq!(lone[0].ratios(), [0.0; 4]);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Sorted eigenvalues whose sum and product are the trace and determinant of the
    /// covariance, computed here independently (a ball containing every point).
    #[test]
    fn descriptor_eigenvalues_are_sorted_and_match_the_covariance(
        pts in prop::collection::vec(prop::array::uniform3(-0.01f64..0.01), 2..20),
    ) {
        let pts: Vec<Point3<f64>> = pts.into_iter().map(Point3::from).collect();
        let params = CloudParams::new().descriptor_radius(1.0).check().unwrap();
        let d = params.descriptors(&pts).unwrap();
        let m = pts.len() as f64;
        let mean = pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / m;
        let mut c = [[0.0; 3]; 3];
        for p in &pts {
            let q = p.coords - mean;
            for a in 0..3 { for b in 0..3 { c[a][b] += q[a] * q[b] / m; } }
        }
        let trace = c[0][0] + c[1][1] + c[2][2];
        let det = c[0][0] * (c[1][1] * c[2][2] - c[1][2] * c[2][1])
            - c[0][1] * (c[1][0] * c[2][2] - c[1][2] * c[2][0])
            + c[0][2] * (c[1][0] * c[2][1] - c[1][1] * c[2][0]);
        for s in &d {
            let [l1, l2, l3] = s.eigenvalues;
            prop_assert!(l1 >= l2 && l2 >= l3 && l3 >= 0.0);
            prop_assert!((l1 + l2 + l3 - trace).abs() <= 1e-9 * trace.max(1e-12));
            prop_assert!((l1 * l2 * l3 - det).abs() <= 1e-9 * trace.powi(3).max(1e-30));
            // The surface variation from the covariance's trace, independent of the sorting.
            if trace > 1e-12 {
                prop_assert!((s.curvature - l3 / trace).abs() <= 1e-9);
            }
            prop_assert!(s.curvature <= 1.0 / 3.0 + 1e-12);
        }
    }

    /// One output point per occupied voxel, each an input point with its labels, the same
    /// whatever the input order.
    #[test]
    fn voxel_downsampling_keeps_one_input_point_per_voxel(
        pts in prop::collection::vec(prop::array::uniform3(-0.05f64..0.05), 1..200),
        shift in 0usize..200,
    ) {
        let pts: Vec<Point3<f64>> = pts.into_iter().map(Point3::from).collect();
        let params = CloudParams::new().voxel(0.01).check().unwrap();
        let cloud = cloud_of(pts.clone());
        let out = params.downsample(&cloud);
        let key = |p: &Point3<f64>| [0, 1, 2].map(|k| (p[k] / 0.01).floor() as i64);
        let occupied: std::collections::BTreeSet<_> = pts.iter().map(key).collect();
        prop_assert_eq!(out.len(), occupied.len());
        let seen: std::collections::BTreeSet<_> = out.points.iter().map(key).collect();
        prop_assert_eq!(&seen, &occupied);
        for ((p, &t), &h) in out.points.iter().zip(&out.triangles).zip(&out.handle) {
            prop_assert_eq!(*p, pts[t as usize]);
            prop_assert_eq!(h, cloud.handle[t as usize]);
        }
        // A rotated input order picks the same positions.
        let s = shift % pts.len();
        let mut rotated = cloud.clone();
        rotated.points.rotate_left(s);
        rotated.triangles.rotate_left(s);
        rotated.handle.rotate_left(s);
        let again = params.downsample(&rotated);
        prop_assert_eq!(again.points, out.points);
    }
}

#[test]
fn the_knn_graph_links_every_point_to_its_nearest_neighbours() {
    let pts = sphere_points(Point3::new(0.0, 0.0, 0.1), 0.1, 500);
    let params = CloudParams::new().check().unwrap();
    let g = params.knn_graph(&pts).unwrap();
    assert_eq!(g.num_nodes(), pts.len());
    for i in 0..pts.len() {
        assert!(g.degree(i) >= 6);
        // Brute force: the 6 nearest others are all neighbours.
        let mut d: Vec<(f64, usize)> = (0..pts.len())
            .filter(|&j| j != i)
            .map(|j| ((pts[i] - pts[j]).norm(), j))
            .collect();
        d.sort_by(|a, b| a.0.total_cmp(&b.0));
        for &(_, j) in &d[..6] {
            assert!(g.neighbors(i).contains(&(j as u32)));
        }
    }
    assert!(params.knn_graph(&pts[..6]).is_err());
}

#[test]
fn invalid_cloud_parameters_and_inputs_are_errors() {
    assert!(CloudParams::new().voxel(0.0).check().is_err());
    assert!(CloudParams::new().normal_k(2).check().is_err());
    assert!(
        CloudParams::new()
            .descriptor_radius(f64::NAN)
            .check()
            .is_err()
    );
    assert!(CloudParams::new().graph_k(0).check().is_err());
    let p = CloudParams::new().check().unwrap();
    let mut two = cloud_of(vec![Point3::origin(), Point3::new(1.0, 0.0, 0.0)]);
    assert!(
        p.estimate_normals(&mut two, Point3::new(0.0, 0.0, 1.0))
            .is_err()
    );
    assert!(p.descriptors(&[Point3::new(f64::NAN, 0.0, 0.0)]).is_err());
    let d = ScatterDescriptor::from_eigenvalues([1.0, 3.0, 2.0]);
    assert_eq!(d.eigenvalues, [3.0, 2.0, 1.0]);
}
