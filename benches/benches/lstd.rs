//! LSTD on 100k transitions (docs/design.md §2): the solver against the faer products it needs.
//!
//! `lstd/faer_products_100k_100` is the honest minimum of dense ridge LSTD: the products
//! `Φᵀ(Φ − γDΦ′)` and `Φᵀr` by plain faer `matmul` on precomputed matrices. The target is
//! `lstd/dense_100k_100` within 2× of it. Everything runs with `Par::Seq` on both sides.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use faer::linalg::matmul::matmul;
use faer::sparse::{SparseRowMat, Triplet};
use faer::{Accum, Col, ColRef, Mat, Par};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rl_core::{LstdParams, lstd, lstd_sparse};

const N: usize = 100_000;
const D: usize = 100;
const GAMMA: f64 = 0.95;

struct Dense {
    phi: Mat<f64>,
    phi_next: Mat<f64>,
    rewards: Vec<f64>,
    terminated: Vec<bool>,
}

fn dense(seed: u64) -> Dense {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let phi = Mat::from_fn(N, D, |_, _| rng.random_range(-1.0..1.0));
    let phi_next = Mat::from_fn(N, D, |_, _| rng.random_range(-1.0..1.0));
    let rewards = (0..N).map(|_| rng.random_range(-1.0..1.0)).collect();
    let terminated = (0..N).map(|_| rng.random_bool(0.05)).collect();
    Dense {
        phi,
        phi_next,
        rewards,
        terminated,
    }
}

/// `n × d` CSR features with `k` distinct random columns per row.
fn sparse(rng: &mut ChaCha8Rng, n: usize, d: usize, k: usize) -> SparseRowMat<usize, f64> {
    let mut trip = Vec::with_capacity(n * k);
    let mut cols = Vec::with_capacity(k);
    for i in 0..n {
        cols.clear();
        while cols.len() < k {
            let j = rng.random_range(0..d);
            if !cols.contains(&j) {
                cols.push(j);
            }
        }
        trip.extend(
            cols.iter()
                .map(|&j| Triplet::new(i, j, rng.random_range(0.0..1.0))),
        );
    }
    SparseRowMat::try_new_from_triplets(n, d, &trip).expect("valid triplets")
}

fn bench_lstd(c: &mut Criterion) {
    let data = dense(42);
    let mut group = c.benchmark_group("lstd");
    group.sample_size(10);

    let ridge = LstdParams::new(GAMMA)
        .ridge(1e-6)
        .par(Par::Seq)
        .check()
        .unwrap();
    group.bench_function("dense_100k_100", |b| {
        b.iter(|| {
            lstd(
                data.phi.as_ref(),
                data.phi_next.as_ref(),
                &data.rewards,
                &data.terminated,
                &ridge,
            )
            .unwrap()
        })
    });

    // The baseline: Φ − γDΦ′ precomputed outside the timed span.
    let diff = Mat::from_fn(N, D, |i, j| {
        let boot = if data.terminated[i] {
            0.0
        } else {
            data.phi_next[(i, j)]
        };
        data.phi[(i, j)] - GAMMA * boot
    });
    let r = ColRef::from_slice(&data.rewards);
    group.bench_function("faer_products_100k_100", |b| {
        let mut a = Mat::<f64>::zeros(D, D);
        let mut rhs = Col::<f64>::zeros(D);
        b.iter(|| {
            matmul(
                a.as_mut(),
                Accum::Replace,
                data.phi.transpose(),
                diff.as_ref(),
                1.0,
                Par::Seq,
            );
            matmul(
                rhs.as_mat_mut(),
                Accum::Replace,
                data.phi.transpose(),
                r.as_mat(),
                1.0,
                Par::Seq,
            );
            black_box((&a, &rhs));
        })
    });
    drop(diff);

    let nested = LstdParams::new(GAMMA)
        .nested(1e-6, 1e-8)
        .par(Par::Seq)
        .check()
        .unwrap();
    group.bench_function("nested_100k_100", |b| {
        b.iter(|| {
            lstd(
                data.phi.as_ref(),
                data.phi_next.as_ref(),
                &data.rewards,
                &data.terminated,
                &nested,
            )
            .unwrap()
        })
    });
    drop(data);

    // Sparse: 100k × 1000 features, 10 nonzeros per row.
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let phi = sparse(&mut rng, N, 1000, 10);
    let phi_next = sparse(&mut rng, N, 1000, 10);
    let rewards: Vec<f64> = (0..N).map(|_| rng.random_range(-1.0..1.0)).collect();
    let terminated: Vec<bool> = (0..N).map(|_| rng.random_bool(0.05)).collect();
    let sparse_ridge = LstdParams::new(GAMMA)
        .ridge(1e-3)
        .par(Par::Seq)
        .check()
        .unwrap();
    group.bench_function("sparse_100k_1000_nnz10", |b| {
        b.iter(|| {
            lstd_sparse(
                phi.as_ref(),
                phi_next.as_ref(),
                &rewards,
                &terminated,
                &sparse_ridge,
            )
            .unwrap()
        })
    });
    group.finish();
}

criterion_group!(benches, bench_lstd);
criterion_main!(benches);
