//! The AL-MRF learning loop at the grasp experiment's scale (issue 6: ~2,000 points × 8
//! orientations, learned in ≤ 30 s on 2 cores): two synthetic step MRFs shaped like one grasp
//! step — 2,000 nodes × 9 labels with 7,000 edges and 16,000 nodes × 2 labels with 40,000
//! edges, d = 70 Q-features against one θ block, two terms per edge (a `λ K`-like and a
//! `μ`-like table) — under pseudo-likelihood, the default for components beyond the exact
//! limit.
//!
//! - `apprentice_fit/objective`: one `J(w)` and `∇J(w)` through `apprentice::objective`
//!   (its component decomposition and pseudo-likelihood gathering included, which `fit`
//!   does once);
//! - `apprentice_fit/prepared`: the same through `PreparedObjective::evaluate` (the
//!   preparation done once): what every L-BFGS evaluation costs;
//! - `apprentice_fit/fit`: a whole L-BFGS fit from `w = 0` at the default tolerances.

use std::hint::black_box;

use apprentice::{
    FitParams, FitProblem, LikelihoodParams, PreparedObjective, StepMrf, StepMrfBuilder, fit,
    objective,
};
use criterion::{Criterion, criterion_group, criterion_main};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

const D: usize = 70;

/// `nodes × labels` with `edges` random local edges (offsets below 40, as a k-NN graph over
/// a point cloud gives), uniform Q-features, and labels drawn from a logistic model so that
/// the optimum is finite.
fn synthetic(nodes: usize, labels: u32, edges: usize, seed: u64) -> (StepMrf, Vec<u32>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut b = StepMrfBuilder::new(D + 2, D);
    let theta: Vec<f64> = (0..D).map(|_| rng.random_range(-0.3..0.3)).collect();
    let l = labels as usize;
    let mut f = vec![0.0; l * D];
    let mut x = Vec::with_capacity(nodes);
    for _ in 0..nodes {
        f.iter_mut().for_each(|v| *v = rng.random_range(-1.0..1.0));
        b.add_node(labels, &f, 0);
        let mut best = (f64::NEG_INFINITY, 0u32);
        for a in 0..l {
            let q: f64 = (0..D).map(|k| f[a * D + k] * theta[k]).sum();
            let gumbel = -(-rng.random_range(1e-12f64..1.0).ln()).ln();
            if q + gumbel > best.0 {
                best = (q + gumbel, a as u32);
            }
        }
        x.push(best.1);
    }
    let mut seen = std::collections::HashSet::new();
    while seen.len() < edges {
        let i = rng.random_range(0..nodes);
        let j = (i + rng.random_range(1..40usize)) % nodes;
        if !seen.insert((i.min(j), i.max(j))) {
            continue;
        }
        let k: f64 = rng.random_range(0.0..1.0);
        let kernel = (0..l * l)
            .map(|ab| if ab / l == ab % l { k } else { 0.1 * k })
            .collect();
        let mu = (0..l * l).map(|_| rng.random_range(0.0..0.2)).collect();
        b.add_edge(
            i as u32,
            j as u32,
            vec![(D as u32, kernel), (D as u32 + 1, mu)],
        );
    }
    (b.build().expect("a valid synthetic model"), x)
}

fn bench(c: &mut Criterion) {
    let (a, xa) = synthetic(2000, 9, 7000, 1);
    let (b, xb) = synthetic(16000, 2, 40000, 2);
    let problems = [
        FitProblem {
            mrf: &a,
            labels: &xa,
            weight: 1.0,
        },
        FitProblem {
            mrf: &b,
            labels: &xb,
            weight: 1.0,
        },
    ];
    let lik = LikelihoodParams::new().check().unwrap();
    let fp = FitParams::new().check().unwrap();
    let l2 = vec![1e-3; D + 2];
    let w = vec![0.01; D + 2];
    let mut g = c.benchmark_group("apprentice_fit");
    g.sample_size(20);
    g.bench_function("objective", |bch| {
        bch.iter(|| black_box(objective(&problems, &w, &l2, &lik).unwrap()))
    });
    let prepared = PreparedObjective::new(&problems, &l2, &lik).unwrap();
    g.bench_function("prepared", |bch| {
        bch.iter(|| black_box(prepared.evaluate(&w).unwrap()))
    });
    g.bench_function("fit", |bch| {
        bch.iter(|| black_box(fit(&problems, &vec![0.0; D + 2], &l2, &lik, &fp).unwrap()))
    });
    g.finish();
    let r = fit(&problems, &vec![0.0; D + 2], &l2, &lik, &fp).unwrap();
    println!(
        "fit: {} iterations, {} evaluations, {:.3} s, ‖∇J‖ = {:.2e} at J = {:.6e}, converged {} ({}); {:?}",
        r.iterations,
        r.evaluations,
        r.seconds,
        r.gradient_norm,
        r.objective,
        r.converged,
        r.termination,
        r.report
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
