//! Benches: the grasp MDP of one view (`envs::grasp`), at the default parameters: a 640×480
//! capture of a procedural mug from view 0 of the protocol (30° elevation, 0.8 m, the handle
//! side), its processing (5 mm voxels, normals, 15 mm descriptors), and the MDP (approach and
//! closing at every point × 8 orientations, R1/R2 features, the point, orientation and product
//! graphs); then the same with 3 mm voxels, which leaves about 2 000 surface points (the
//! issue's target: the whole MDP in ≤ 3 s on 2 cores).
//!
//! Before the timed groups, one untimed pass prints the split of `GraspMdp::build` measured
//! with the public pieces: the 6-NN point graph, the 8 closings of every point at the stored
//! poses, and the rest (approaches, features, the orientation and product graphs).

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use envs::grasp::{
    ClosingCloud, CloudParams, GraspMdp, GraspObject, GraspParams, GraspView, MugShape, ScanTarget,
    ValidGraspParams,
};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;

fn mug() -> GraspObject {
    MugShape::random(&mut ChaCha8Rng::seed_from_u64(1))
        .build()
        .expect("a valid mug")
}

fn params(voxel: f64) -> ValidGraspParams {
    GraspParams::new()
        .cloud(CloudParams::new().voxel(voxel))
        .check()
        .expect("valid parameters")
}

/// Wall time of `f`, best of 3.
fn best_of_3<T>(mut f: impl FnMut() -> T) -> (Duration, T) {
    let mut best = None;
    let mut out = None;
    for _ in 0..3 {
        let t = Instant::now();
        let v = f();
        let e = t.elapsed();
        best = Some(best.map_or(e, |b: Duration| b.min(e)));
        out = Some(v);
    }
    (best.expect("ran"), out.expect("ran"))
}

fn split(object: &GraspObject, params: &ValidGraspParams) {
    let target = ScanTarget::from_object(object).expect("valid mesh");
    let camera = &params.cameras(object).expect("valid ring")[0];
    let (t_capture, raw) = best_of_3(|| camera.capture(&target, &mut ChaCha8Rng::seed_from_u64(2)));
    let (t_process, view) =
        best_of_3(|| GraspView::from_cloud(&raw, camera.position(), params).expect("processable"));
    let (t_build, mdp) = best_of_3(|| GraspMdp::build(&view, params).expect("buildable"));
    let (t_graph, _) = best_of_3(|| params.cloud().knn_graph(view.points()).expect("graph"));
    let cloud = ClosingCloud::new(view.points()).expect("finite");
    let (t_close, _) = best_of_3(|| {
        let mut touches = 0;
        for p in 0..mdp.num_points() {
            for o in 0..mdp.num_orientations() {
                if let Some(pose) = mdp.pose(p, o) {
                    let c = params
                        .hand()
                        .close(&cloud, pose, params.spread())
                        .expect("valid");
                    touches += c.finger_touches.iter().filter(|&&t| t).count();
                }
            }
        }
        touches
    });
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    // The closings are timed on this thread alone, the build and the graph on the pool: the
    // difference is the rest of the build only when the pool has one thread.
    let rest = if rayon::current_num_threads() == 1 {
        format!(
            "; the rest of the build (approaches, features, other graphs) {:.1} ms",
            ms(t_build.saturating_sub(t_graph + t_close))
        )
    } else {
        String::from("; run with RAYON_NUM_THREADS=1 for the rest of the build")
    };
    eprintln!(
        "voxel {:.0} mm: {} raw points, {} surface points × {} orientations; capture {:.1} ms, \
         processing {:.1} ms, MDP build {:.1} ms; of which: point graph {:.1} ms, closings \
         {:.1} ms (one thread){rest}",
        params.cloud().voxel() * 1e3,
        raw.len(),
        view.len(),
        mdp.num_orientations(),
        ms(t_capture),
        ms(t_process),
        ms(t_build),
        ms(t_graph),
        ms(t_close),
    );
}

fn bench_mdp(c: &mut Criterion) {
    let object = mug();
    for voxel in [0.005, 0.003] {
        let params = params(voxel);
        split(&object, &params);
        let mut group = c.benchmark_group(format!("grasp_mdp_voxel_{:.0}mm", voxel * 1e3));
        group.sample_size(10);
        group.measurement_time(Duration::from_secs(8));
        group.bench_function("whole_view", |b| {
            b.iter(|| {
                let view =
                    GraspView::capture(&object, 0, &params, &mut ChaCha8Rng::seed_from_u64(2))
                        .expect("capturable");
                black_box(GraspMdp::build(&view, &params).expect("buildable"))
            })
        });
        let view = GraspView::capture(&object, 0, &params, &mut ChaCha8Rng::seed_from_u64(2))
            .expect("capturable");
        group.bench_function("mdp_build", |b| {
            b.iter(|| black_box(GraspMdp::build(&view, &params).expect("buildable")))
        });
        group.finish();
    }
}

criterion_group!(benches, bench_mdp);
criterion_main!(benches);
