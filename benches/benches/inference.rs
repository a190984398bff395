//! Benches: α-expansion and α-β swap on seeded synthetic instances.
//!
//! - image restoration on a 256 × 256 4-connected grid: a piecewise-constant image (random
//!   rectangles and discs at evenly spaced grey levels) plus Gaussian noise (σ = 30), unary
//!   `min(|I_p − level(a)|, 100)` rounded to integers, with 16 labels under Potts (λ = 40) and
//!   truncated linear (λ = 10, T = L/4), and 64 labels under truncated linear;
//! - a 10 000-node random geometric graph (symmetric 8-NN of uniform points in the unit
//!   square) with 16 labels: a smooth label field `⌊L (x + y) / 2⌋` observed with 30 % of
//!   labels replaced at random, unary `10·min(|a − a_obs|, 4)`, Potts λ = 15; and the same
//!   points on their mutual 3-NN graph, which falls apart into many components, solved whole
//!   and component by component in parallel (`minimize_components`);
//! - α-β swap on the 16-label Potts image.
//!
//! Each iteration runs the whole minimisation from all-zero labels to convergence.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use mrf_graph::{KnnGraphParams, KnnMode, Points, WeightFn};
use mrf_infer::{
    Edge, Expansion, MinimizeParams, NonSubmodular, PairwiseCost, PairwiseMrf, Swap, minimize,
    minimize_components,
};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

/// A standard normal draw (Box–Muller).
fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u: f64 = 1.0 - rng.random::<f64>();
    let v: f64 = rng.random();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// A `side × side` image of random rectangles and discs over a background, each at one of
/// `levels`, plus N(0, σ²) noise, clamped to [0, 255].
fn synthetic_image(side: usize, levels: &[f64], sigma: f64, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut img = vec![levels[0]; side * side];
    for _ in 0..12 + side * side / 8192 {
        let level = levels[rng.random_range(0..levels.len())];
        let (cx, cy) = (
            rng.random_range(0..side) as f64,
            rng.random_range(0..side) as f64,
        );
        let r = (rng.random::<f64>() * 0.25 + 0.05) * side as f64;
        let disc = rng.random_bool(0.5);
        for y in 0..side {
            for x in 0..side {
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                let inside = if disc {
                    dx * dx + dy * dy <= r * r
                } else {
                    dx.abs() <= r && dy.abs() <= 0.6 * r
                };
                if inside {
                    img[y * side + x] = level;
                }
            }
        }
    }
    for v in &mut img {
        *v = (*v + sigma * gaussian(&mut rng)).clamp(0.0, 255.0);
    }
    img
}

fn denoise(side: usize, labels: u32, cost: PairwiseCost, seed: u64) -> PairwiseMrf {
    let step = 255.0 / (labels - 1) as f64;
    let levels: Vec<f64> = (0..labels).map(|a| a as f64 * step).collect();
    let scene: Vec<f64> = levels
        .iter()
        .step_by((labels as usize / 6).max(1))
        .copied()
        .collect();
    let image = synthetic_image(side, &scene, 30.0, seed);
    let unary = image
        .iter()
        .flat_map(|&v| {
            levels
                .iter()
                .map(move |&l| (v - l).abs().min(100.0).round())
        })
        .collect();
    let mut edges = Vec::with_capacity(2 * side * side);
    for y in 0..side {
        for x in 0..side {
            let p = (y * side + x) as u32;
            if x + 1 < side {
                edges.push(Edge::new(p, p + 1, 1.0));
            }
            if y + 1 < side {
                edges.push(Edge::new(p, p + side as u32, 1.0));
            }
        }
    }
    PairwiseMrf::uniform(side * side, labels, unary, edges, cost).expect("valid denoising model")
}

fn knn_labels(n: usize, labels: u32, k: usize, mode: KnnMode, seed: u64) -> PairwiseMrf {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let points: Vec<f64> = (0..2 * n).map(|_| rng.random::<f64>()).collect();
    let mut unary = Vec::with_capacity(n * labels as usize);
    for i in 0..n {
        let truth =
            (((points[2 * i] + points[2 * i + 1]) / 2.0 * labels as f64) as u32).min(labels - 1);
        let obs = if rng.random_bool(0.3) {
            rng.random_range(0..labels)
        } else {
            truth
        };
        unary.extend((0..labels).map(|a| (a.abs_diff(obs).min(4) * 10) as f64));
    }
    let graph = KnnGraphParams::new(k)
        .mode(mode)
        .weight(WeightFn::Unit)
        .check()
        .and_then(|p| p.build_euclidean(Points::new(&points, 2)?))
        .expect("valid k-NN graph");
    let edges = graph.edges().map(|(i, j, w)| Edge::new(i, j, w)).collect();
    PairwiseMrf::uniform(
        n,
        labels,
        unary,
        edges,
        PairwiseCost::Potts { lambda: 15.0 },
    )
    .expect("valid k-NN model")
}

fn bench_expansion(c: &mut Criterion) {
    let params = MinimizeParams::default().check().expect("valid parameters");
    let mut group = c.benchmark_group("expansion");
    group.sample_size(10);
    let cases = [
        (
            "denoise_256_L16_potts",
            denoise(256, 16, PairwiseCost::Potts { lambda: 40.0 }, 1),
        ),
        (
            "denoise_256_L16_trunc_linear",
            denoise(
                256,
                16,
                PairwiseCost::TruncatedLinear {
                    lambda: 10.0,
                    truncation: 4.0,
                },
                1,
            ),
        ),
        (
            "denoise_256_L64_trunc_linear",
            denoise(
                256,
                64,
                PairwiseCost::TruncatedLinear {
                    lambda: 10.0,
                    truncation: 16.0,
                },
                1,
            ),
        ),
        (
            "knn_10k_L16_potts",
            knn_labels(10_000, 16, 8, KnnMode::Symmetric, 3),
        ),
    ];
    for (name, mrf) in &cases {
        group.bench_function(*name, |b| {
            b.iter(|| {
                let mut step = Expansion::new(NonSubmodular::Error);
                black_box(minimize(mrf, &mut step, None, &params, &mut ()).expect("metric"))
            })
        });
    }
    // Mutual 3-NN splits the points into many components: the whole model sequentially
    // against its components in parallel.
    let split = knn_labels(10_000, 16, 3, KnnMode::Mutual, 3);
    group.bench_function("knn_10k_L16_mutual3_whole", |b| {
        b.iter(|| {
            let mut step = Expansion::new(NonSubmodular::Error);
            black_box(minimize(&split, &mut step, None, &params, &mut ()).expect("metric"))
        })
    });
    group.bench_function("knn_10k_L16_mutual3_components", |b| {
        b.iter(|| {
            black_box(
                minimize_components(
                    &split,
                    || Expansion::new(NonSubmodular::Error),
                    None,
                    &params,
                )
                .expect("metric"),
            )
        })
    });
    group.finish();

    let mut group = c.benchmark_group("swap");
    group.sample_size(10);
    let (_, potts) = &cases[0];
    group.bench_function("denoise_256_L16_potts", |b| {
        b.iter(|| {
            let mut step = Swap::new(NonSubmodular::Error);
            black_box(minimize(potts, &mut step, None, &params, &mut ()).expect("metric"))
        })
    });
    group.finish();
}

criterion_group!(benches, bench_expansion);
criterion_main!(benches);
