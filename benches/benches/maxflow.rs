//! Benches of `MaxFlow` (Boykov–Kolmogorov): the `maxflow()` call on graphs built beforehand,
//! on exactly the instances of the peer comparison (`mfp generate peers`, same generators
//! and seeds, `mfp::instances`):
//!
//! - 4-connected grid segmentation, 512² (and 1024² with `MFP_BENCH_LARGE=1`): a seeded
//!   synthetic image, terminal weights from Gaussian foreground / background intensity
//!   models, Potts or contrast-sensitive weights; integer instances on `i32`, float ones on
//!   `f64`;
//! - symmetric 6-NN graphs of 100k points in 2-D and 6-D with contrast weights (`f64`);
//! - re-solving with [`MaxFlow::maxflow_reuse`] after changing 1 % of the terminal weights,
//!   against a fresh solve of the changed graph.
//!
//! Each routine returns its graph so that freeing it falls outside the timed span, which
//! covers the `maxflow()` call alone, as the peer's does.

use std::hint::black_box;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use mfp::instances::{FlowInstance, GridWeights, grid_segmentation, knn_segmentation};
use mrf_infer::{Capacity, MaxFlow};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

fn bench_solve<C: Capacity>(c: &mut Criterion, group: &str, name: &str, inst: &FlowInstance) {
    let mut g = c.benchmark_group(group);
    g.sample_size(10);
    g.bench_function(name, |b| {
        b.iter_batched(
            || inst.to_maxflow::<C>(),
            |mut graph| {
                black_box(graph.maxflow());
                graph
            },
            BatchSize::LargeInput,
        )
    });
    g.finish();
}

/// New terminal weights for a seeded 1 % of the nodes (each weight scaled by a factor in
/// [0.5, 1.5), rounded on integer instances).
fn terminal_changes(inst: &FlowInstance, seed: u64) -> Vec<(u32, f64, f64)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let round = |v: f64| if inst.integral { v.round() } else { v };
    (0..inst.nodes / 100)
        .map(|_| {
            let p = rng.random_range(0..inst.nodes);
            let (s, t) = inst.terminals[p];
            let f = 0.5 + rng.random::<f64>();
            (p as u32, round(s * f), round(t * f))
        })
        .collect()
}

fn bench_reuse<C: Capacity>(c: &mut Criterion, group: &str, name: &str, inst: &FlowInstance) {
    let mut solved = inst.to_maxflow::<C>();
    solved.maxflow();
    let changes = terminal_changes(inst, 7);
    let apply = |g: &mut MaxFlow<C>| {
        for &(p, s, t) in &changes {
            g.set_tweights(p, C::from_f64(s), C::from_f64(t));
        }
    };
    let mut g = c.benchmark_group(group);
    g.sample_size(10);
    g.bench_function(format!("{name}/reuse_1pct"), |b| {
        b.iter_batched(
            || {
                let mut graph = solved.clone();
                apply(&mut graph);
                graph
            },
            |mut graph| {
                black_box(graph.maxflow_reuse());
                graph
            },
            BatchSize::LargeInput,
        )
    });
    g.bench_function(format!("{name}/fresh_after_1pct"), |b| {
        b.iter_batched(
            || {
                let mut graph = inst.to_maxflow::<C>();
                apply(&mut graph);
                graph
            },
            |mut graph| {
                black_box(graph.maxflow());
                graph
            },
            BatchSize::LargeInput,
        )
    });
    g.finish();
}

fn print_memory() {
    eprintln!(
        "MaxFlow memory: i32 {} B/arc, {} B/node; i64 {} B/arc, {} B/node; f64 {} B/arc, {} B/node",
        MaxFlow::<i32>::bytes_per_arc(),
        MaxFlow::<i32>::bytes_per_node(),
        MaxFlow::<i64>::bytes_per_arc(),
        MaxFlow::<i64>::bytes_per_node(),
        MaxFlow::<f64>::bytes_per_arc(),
        MaxFlow::<f64>::bytes_per_node(),
    );
}

fn grids(c: &mut Criterion) {
    print_memory();
    let mut sides = vec![512];
    if std::env::var_os("MFP_BENCH_LARGE").is_some() {
        sides.push(1024);
    }
    for side in sides {
        let group = format!("maxflow/grid{side}");
        let potts = grid_segmentation(side, GridWeights::Potts, true, 1);
        bench_solve::<i32>(c, &group, "potts_int", &potts);
        let contrast = grid_segmentation(side, GridWeights::Contrast, true, 1);
        bench_solve::<i32>(c, &group, "contrast_int", &contrast);
        let float = grid_segmentation(side, GridWeights::Contrast, false, 1);
        bench_solve::<f64>(c, &group, "contrast_float", &float);
        if side == 512 {
            bench_reuse::<i32>(c, &group, "contrast_int", &contrast);
        }
    }
}

fn knn(c: &mut Criterion) {
    for (dim, seed) in [(2, 2), (6, 3)] {
        let inst = knn_segmentation(100_000, dim, 6, false, seed).expect("valid k-NN instance");
        bench_solve::<f64>(c, "maxflow/knn100k", &format!("{dim}d_float"), &inst);
        if dim == 2 {
            bench_reuse::<f64>(c, "maxflow/knn100k", "2d_float", &inst);
        }
    }
}

criterion_group!(benches, grids, knn);
criterion_main!(benches);
