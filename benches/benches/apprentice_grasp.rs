//! Benches: the grasp experiment's learning and planning (`apprentice::grasp`, `mfp grasp`) at
//! its defaults. Learning: every method on the default training set — the real pybullet mug's
//! two views with the most expert grasp points (about 2,000 points × 8 orientations, every
//! state labelled by the expert) and six demonstrations, seed 0 (the target: ≤ 30 s on
//! 2 cores). Planning: every learned method on one built test view, view 0 of the metaworld
//! mug with noise seed 1 (target: ≤ 1 s). The training set and the test view are prepared
//! once, untimed; their sizes are printed.

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use apprentice::{GraspMethod, GraspModel};
use criterion::{Criterion, criterion_group, criterion_main};
use envs::grasp::{GraspMdp, GraspParams, GraspView, SuccessParams};
use mfp::grasp::resolve_object;
use mfp::grasp_experiment::{GraspOptions, training_set};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;

fn data(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../data/objects")
        .join(name)
        .to_string_lossy()
        .into_owned()
}

fn bench(c: &mut Criterion) {
    let params = GraspParams::new().check().expect("default parameters");
    let success = SuccessParams::default()
        .check()
        .expect("default parameters");
    let train = resolve_object(&data("pybullet_mug.obj")).expect("the pybullet mug");
    let (views, training) =
        training_set(&train, &params, success, &GraspOptions::default()).expect("training set");
    for v in &views {
        println!(
            "training view {}: {} points, {} pairs, {} expert grasp points, {} demonstrations",
            v.view,
            v.points,
            v.pairs,
            v.grasp_points,
            v.demos.len()
        );
    }
    let mut group = c.benchmark_group("apprentice_grasp_learn");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(20));
    let mut models = Vec::new();
    for m in GraspMethod::ALL {
        models.push(GraspModel::learn(m, &training).expect("learns"));
        group.bench_function(m.name(), |b| {
            b.iter(|| GraspModel::learn(m, black_box(&training)).expect("learns"))
        });
    }
    group.finish();

    let test = resolve_object(&data("metaworld_mug.obj")).expect("the metaworld mug");
    let view = GraspView::capture(&test, 0, &params, &mut ChaCha8Rng::seed_from_u64(1))
        .expect("a capture");
    let mdp = GraspMdp::build(&view, &params).expect("an MDP");
    println!("test view: {} points", mdp.num_points());
    let radius = params.cloud().descriptor_radius();
    let mut group = c.benchmark_group("apprentice_grasp_plan");
    group.sample_size(10);
    for model in &models {
        group.bench_function(model.method().name(), |b| {
            b.iter(|| model.plan(black_box(&mdp), &view, radius).expect("plans"))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
