//! Benches: the success test on the true mesh (`envs::grasp`).
//!
//! - one `TrueMesh::evaluate` on the real pybullet mug (approach sweep of ≈ 1,000 backward rays
//!   on parry's BVH, closing against ≈ 34,000 surface samples, contact and grip-axis checks),
//!   for a successful handle grasp (the sweep runs to the end) and for a grasp whose approach
//!   collides (the sweep stops at its first hit);
//! - its two main parts alone: the approach sweep, and the closing against the samples;
//! - preparing the mug's `TrueMesh` (BVH, dense sampling, k-d tree, grid), for scale.

use std::f64::consts::PI;
use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use envs::grasp::{HandParams, SuccessParams, TrueMesh, hand_pose, load_object};
use nalgebra::{Point3, Vector3};

fn bench_success(c: &mut Criterion) {
    let obj = load_object(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/objects/pybullet_mug.object.toml"),
    )
    .unwrap();
    let params = SuccessParams::default().check().unwrap();
    let tm = TrueMesh::new(&obj, params).unwrap();
    eprintln!("pybullet mug: {} surface samples", tm.samples().len());
    let hand = HandParams::default().check().unwrap();
    // Approaching the handle along −y, closing along −x, the palm 155 mm out (the fingertips
    // clear of the body; see the success tests), and the same hand 70 mm closer (fingertips
    // through the body).
    let grasp = hand_pose(&Point3::new(0.0, 0.155, 0.05), &-Vector3::y(), PI / 2.0).unwrap();
    let collide = hand_pose(&Point3::new(0.0, 0.085, 0.05), &-Vector3::y(), PI / 2.0).unwrap();
    assert!(tm.evaluate(&hand, &grasp, 0.0).unwrap().success);
    assert!(!tm.evaluate(&hand, &collide, 0.0).unwrap().approach_clear);
    let mut g = c.benchmark_group("grasp_success");
    g.measurement_time(Duration::from_secs(3));
    g.bench_function("evaluate_pybullet_mug_success", |b| {
        b.iter(|| black_box(tm.evaluate(&hand, &grasp, 0.0).unwrap()))
    });
    g.bench_function("evaluate_pybullet_mug_collision", |b| {
        b.iter(|| black_box(tm.evaluate(&hand, &collide, 0.0).unwrap()))
    });
    // Its two main parts alone.
    g.bench_function("approach_sweep_pybullet_mug", |b| {
        b.iter(|| black_box(tm.approach_clear(&hand, &grasp, 0.0).unwrap()))
    });
    g.bench_function("close_pybullet_mug_samples", |b| {
        b.iter(|| black_box(hand.close(tm.closing_cloud(), &grasp, 0.0).unwrap()))
    });
    g.sample_size(10);
    g.bench_function("true_mesh_pybullet_mug", |b| {
        b.iter(|| black_box(TrueMesh::new(&obj, params).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, bench_success);
criterion_main!(benches);
