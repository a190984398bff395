//! Benches: the grasp environment's depth camera and cloud processing (`envs::grasp`).
//!
//! - one 640×480 capture of a sphere (r = 0.25 m, 64×128 UV tessellation) filling the view at
//!   0.6 m, and of a box, with noise and dropout (target ≤ 100 ms);
//! - voxel downsampling of that capture to about 5 000 points, then the normals (10-NN PCA), the
//!   15 mm scatter descriptors and the 6-NN graph of the result.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use envs::grasp::{BoxShape, CameraParams, CloudParams, DepthCamera, ScanTarget, sphere_mesh};
use nalgebra::{Point3, Vector3};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;

fn capture(c: &mut Criterion) {
    let params = CameraParams::new().check().expect("defaults are valid");
    let centre = Point3::new(0.0, 0.0, 0.0);
    let cam =
        DepthCamera::look_at(params, centre, Vector3::new(1.0, 0.3, 0.6), 0.6).expect("valid view");
    let sphere = ScanTarget::from_mesh(&sphere_mesh(centre, 0.25, 64, 128).expect("valid sphere"))
        .expect("valid target");
    // A 0.5 × 0.4 × 0.36 m box on the floor, seen from the same side at the same distance.
    let block = ScanTarget::from_object(
        &BoxShape {
            size: [0.5, 0.4, 0.36],
        }
        .build()
        .expect("valid box"),
    )
    .expect("valid target");
    let box_cam = DepthCamera::look_at(
        params,
        Point3::new(0.0, 0.0, 0.18),
        Vector3::new(1.0, 0.3, 0.6),
        0.6,
    )
    .expect("valid view");
    let mut group = c.benchmark_group("grasp_capture_640x480");
    group.sample_size(20);
    group.measurement_time(Duration::from_secs(5));
    group.bench_function("sphere", |b| {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        b.iter(|| black_box(cam.capture(&sphere, &mut rng)))
    });
    group.bench_function("box", |b| {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        b.iter(|| black_box(box_cam.capture(&block, &mut rng)))
    });
    group.finish();
}

fn processing(c: &mut Criterion) {
    let params = CameraParams::new().check().expect("defaults are valid");
    let centre = Point3::new(0.0, 0.0, 0.0);
    let cam =
        DepthCamera::look_at(params, centre, Vector3::new(1.0, 0.3, 0.6), 0.6).expect("valid view");
    let target = ScanTarget::from_mesh(&sphere_mesh(centre, 0.25, 64, 128).expect("valid sphere"))
        .expect("valid target");
    let raw = cam.capture(&target, &mut ChaCha8Rng::seed_from_u64(3));
    // The voxel edge that leaves about 5 000 points: start from the visible hemisphere's area
    // (2π r² / 5000) and rescale by the count a few times.
    let mut edge = (std::f64::consts::TAU * 0.25 * 0.25 / 5000.0).sqrt();
    let mut cp = CloudParams::new().voxel(edge).check().expect("valid");
    let mut cloud = cp.downsample(&raw);
    for _ in 0..4 {
        edge *= (cloud.len() as f64 / 5000.0).sqrt();
        cp = CloudParams::new().voxel(edge).check().expect("valid");
        cloud = cp.downsample(&raw);
    }
    eprintln!("processing cloud: {} points", cloud.len());
    let mut group = c.benchmark_group(format!("grasp_cloud_{}", cloud.len()));
    group.sample_size(20);
    group.measurement_time(Duration::from_secs(4));
    group.bench_function("downsample_from_capture", |b| {
        b.iter(|| black_box(cp.downsample(&raw)))
    });
    group.bench_function("normals_10nn", |b| {
        let mut c2 = cloud.clone();
        b.iter(|| {
            cp.estimate_normals(&mut c2, cam.position()).expect("valid");
            black_box(c2.normals.as_ref().map(Vec::len))
        })
    });
    group.bench_function("descriptors_15mm", |b| {
        b.iter(|| black_box(cp.descriptors(&cloud.points).expect("valid")))
    });
    group.bench_function("knn_graph_6", |b| {
        b.iter(|| black_box(cp.knn_graph(&cloud.points).expect("valid")))
    });
    group.finish();
}

criterion_group!(benches, capture, processing);
criterion_main!(benches);
