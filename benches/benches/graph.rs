//! Benches: the graph layer (`mrf-graph`) on seeded synthetic inputs.
//!
//! - symmetric k-NN graph construction (k-d tree search + symmetrisation + CSR) for 100 000
//!   uniform points in the unit square (k = 6, 10) and the unit 6-cube (k = 6, 10), and the mutual
//!   graph in 2-D;
//! - exact k-NN search, k-d tree against brute force, on 5 000 uniform points in 3-D (k = 8);
//! - connected components of a 1 000 000-edge random graph on 500 000 nodes (threshold on half the
//!   edges' weights), from the CSR graph and from the raw edge list;
//! - the policy Gram matrix `K_π` (threshold similarity) over the 2-D 100 000-point 8-NN graph,
//!   its construction and one mat-vec `K_π w`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use mrf_graph::{
    Euclidean, Graph, KnnGraphParams, KnnMode, Points, StateActionKernel, Threshold, WeightFn,
    components, connected_components, knn_brute_force, knn_kdtree, policy_gram,
};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

/// `n` points uniform in `[0, 1)^dim`, row-major.
fn uniform_points(n: usize, dim: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n * dim).map(|_| rng.random::<f64>()).collect()
}

/// `m` distinct random edges on `n` nodes with weights uniform in `[0, 1)`.
fn random_edges(n: u32, m: usize, seed: u64) -> Vec<(u32, u32, f64)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut pairs = std::collections::HashSet::with_capacity(m);
    let mut edges = Vec::with_capacity(m);
    while edges.len() < m {
        let (i, j) = (rng.random_range(0..n), rng.random_range(0..n));
        if i != j && pairs.insert((i.min(j), i.max(j))) {
            edges.push((i, j, rng.random::<f64>()));
        }
    }
    edges
}

fn knn_graphs(c: &mut Criterion) {
    let mut group = c.benchmark_group("knn_graph");
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(8));
    for (dim, seed) in [(2usize, 1u64), (6, 2)] {
        let data = uniform_points(100_000, dim, seed);
        let points = Points::new(&data, dim).expect("finite points");
        for k in [6usize, 10] {
            let params = KnnGraphParams::new(k)
                .weight(WeightFn::Gaussian { sigma: 0.05 })
                .check()
                .expect("valid parameters");
            group.bench_function(BenchmarkId::new(format!("symmetric_{dim}d"), k), |b| {
                b.iter(|| params.build_euclidean(black_box(points)).expect("graph"))
            });
        }
    }
    let data = uniform_points(100_000, 2, 1);
    let points = Points::new(&data, 2).expect("finite points");
    let mutual = KnnGraphParams::new(8)
        .mode(KnnMode::Mutual)
        .check()
        .expect("valid parameters");
    group.bench_function(BenchmarkId::new("mutual_2d", 8), |b| {
        b.iter(|| mutual.build_euclidean(black_box(points)).expect("graph"))
    });
    group.finish();
}

fn knn_search(c: &mut Criterion) {
    let mut group = c.benchmark_group("knn_search_3d_5000");
    group.sample_size(10);
    let data = uniform_points(5_000, 3, 3);
    let points = Points::new(&data, 3).expect("finite points");
    group.bench_function("kdtree_k8", |b| {
        b.iter(|| knn_kdtree(black_box(points), 8).expect("knn"))
    });
    group.bench_function("brute_force_k8", |b| {
        b.iter(|| knn_brute_force(black_box(points), 8, &Euclidean).expect("knn"))
    });
    group.finish();
}

fn component_labelling(c: &mut Criterion) {
    let mut group = c.benchmark_group("components_1m_edges");
    group.sample_size(20);
    let n = 500_000u32;
    let edges = random_edges(n, 1_000_000, 4);
    let graph = Graph::from_edges(n as usize, &edges).expect("valid edges");
    group.bench_function("graph_threshold_0.5", |b| {
        b.iter(|| components(black_box(&graph), 0.5))
    });
    group.bench_function("raw_edge_list", |b| {
        b.iter(|| {
            connected_components(
                n as usize,
                black_box(&edges).iter().map(|&(i, j, _)| (i, j)),
            )
        })
    });
    group.bench_function("from_edges_csr", |b| {
        b.iter(|| Graph::from_edges(n as usize, black_box(&edges)).expect("valid edges"))
    });
    group.finish();
}

fn policy_gram_matrix(c: &mut Criterion) {
    let mut group = c.benchmark_group("policy_gram_100k");
    group.sample_size(20);
    let data = uniform_points(100_000, 2, 5);
    let graph = KnnGraphParams::new(8)
        .weight(WeightFn::Gaussian { sigma: 0.01 })
        .check()
        .expect("valid parameters")
        .build_euclidean(Points::new(&data, 2).expect("finite points"))
        .expect("graph");
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let actions: Vec<f64> = (0..graph.num_nodes())
        .map(|_| rng.random_range(-60.0..60.0))
        .collect();
    let w: Vec<f64> = (0..graph.num_nodes())
        .map(|_| rng.random::<f64>())
        .collect();
    let kernel = StateActionKernel::new(graph, Threshold::new(5.0).expect("valid δ"));
    group.bench_function("build", |b| {
        b.iter(|| policy_gram(black_box(&kernel), black_box(&actions)).expect("gram"))
    });
    let gram = policy_gram(&kernel, &actions).expect("gram");
    let mut out = vec![0.0; w.len()];
    group.bench_function("apply", |b| {
        b.iter(|| {
            gram.apply_into(black_box(&w), &mut out)
                .expect("lengths match");
            black_box(&out);
        })
    });
    group.finish();
}

criterion_group!(
    benches,
    knn_graphs,
    knn_search,
    component_labelling,
    policy_gram_matrix
);
criterion_main!(benches);
