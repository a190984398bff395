//! Benches: the Barrett hand's closing simulation (`envs::grasp`).
//!
//! - one closing (3 fingers, analytic sweep, 30 contact reads) against a 5 000-point cloud: a
//!   noisy cylinder (Ø 60 mm, 120 mm tall, a mug body's size) with the hand approaching its side
//!   and closing across the axis, at 8 orientations about the approach (as the grasp MDP's
//!   t = 1 actions), the k-d tree built once outside the loop;
//! - building that k-d tree, for scale.

use std::f64::consts::PI;
use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use envs::grasp::{ClosingCloud, HandParams, hand_pose};
use nalgebra::{Point3, Vector3};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

/// `n` points on a vertical cylinder of radius 30 mm and height 120 mm about the origin, with
/// 1 mm uniform noise.
fn cylinder(n: usize, seed: u64) -> Vec<Point3<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let a = rng.random_range(0.0..2.0 * PI);
            let r = 0.030 + rng.random_range(-0.001..0.001);
            Point3::new(r * a.cos(), r * a.sin(), rng.random_range(-0.06..0.06))
        })
        .collect()
}

fn bench_closing(c: &mut Criterion) {
    let hand = HandParams::default().check().unwrap();
    let pts = cylinder(5000, 7);
    let cloud = ClosingCloud::new(&pts).unwrap();
    // Palm 40 mm off the surface, approaching along −x.
    let poses: Vec<_> = (0..8)
        .map(|o| {
            hand_pose(
                &Point3::new(0.07, 0.0, 0.0),
                &Vector3::new(-1.0, 0.0, 0.0),
                o as f64 * PI / 8.0,
            )
            .unwrap()
        })
        .collect();
    let touched = poses
        .iter()
        .filter(|p| hand.close(&cloud, p, 0.0).unwrap().finger_touches[2])
        .count();
    assert!(touched > 0, "the bench must exercise contacts");
    let mut g = c.benchmark_group("grasp_hand");
    g.measurement_time(Duration::from_secs(3));
    g.bench_function("close_5k_cloud", |b| {
        let mut i = 0;
        b.iter(|| {
            i = (i + 1) % poses.len();
            black_box(hand.close(&cloud, &poses[i], 0.0).unwrap())
        })
    });
    g.bench_function("kd_tree_5k", |b| {
        b.iter(|| black_box(ClosingCloud::new(&pts).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, bench_closing);
criterion_main!(benches);
