//! Soft (maximum causal entropy) backward induction + the forward occupancy pass, the inner
//! loop of MaxEnt IRL (paper §4.1), on seeded random MDPs with 200 states × 4 actions and
//! H = 100: branching 5 (sparse, CSR), 100 (half the tensor) and fully dense (200 successors,
//! faer mat-vecs).
//!
//! - `soft_dp/<mdp>/prepared`: `Dynamics` built once, `soft_backward_induction_with` +
//!   `state_occupancy_with` (what an IRL iteration pays);
//! - `soft_dp/<mdp>/prepared_csr`, `prepared_dense`: the same with each layout forced;
//! - `soft_dp/<mdp>/oneshot`: the `&FiniteMdp` wrappers (they also prepare the dynamics);
//! - `soft_dp/<mdp>/products_only`: the honest minimum on the dense layout, the 2H faer
//!   mat-vecs `T v` and `Tᵀ w` alone;
//! - `soft_dp/<mdp>/backward_induction`, `soft_dp/<mdp>/evaluate_policy`: the hard recursions.
//!
//! `scripts/compare_mce.py` runs the same work side by side with imitation 1.0.1.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rl_core::{
    Dynamics, FiniteMdp, Representation, Reward, StochasticPolicy, backward_induction,
    evaluate_policy, soft_backward_induction, soft_backward_induction_with, state_occupancy,
    state_occupancy_with,
};

const S: usize = 200;
const A: usize = 4;
const H: usize = 100;

/// A random MDP: every `(s, a)` has `branching` distinct successors drawn uniformly, with
/// weights uniform on (0, 1] normalised; state rewards uniform in [−1, 1]; a random
/// initial distribution over all states.
fn random_mdp(seed: u64, branching: usize) -> FiniteMdp {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut b = FiniteMdp::builder(S, A);
    let mut succ: Vec<usize> = Vec::with_capacity(branching);
    let mut w = Vec::with_capacity(branching);
    for s in 0..S {
        for a in 0..A {
            succ.clear();
            if branching == S {
                succ.extend(0..S);
            } else {
                while succ.len() < branching {
                    let x = rng.random_range(0..S);
                    if !succ.contains(&x) {
                        succ.push(x);
                    }
                }
            }
            w.clear();
            w.extend(succ.iter().map(|_| 1.0 - rng.random_range(0.0..1.0)));
            let z: f64 = w.iter().sum();
            for (&s2, &p) in succ.iter().zip(&w) {
                b = b.transition(s, a, s2, p / z);
            }
        }
    }
    let reward = (0..S).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut init: Vec<f64> = (0..S).map(|_| rng.random_range(0.0..1.0)).collect();
    let z: f64 = init.iter().sum();
    init.iter_mut().for_each(|x| *x /= z);
    b.reward(Reward::State(reward))
        .init(init)
        .horizon(H)
        .build()
        .expect("a valid random MDP")
}

fn soft_dp(c: &mut Criterion) {
    let mut group = c.benchmark_group("soft_dp");
    group.sample_size(30);
    for (name, branching) in [("b5", 5), ("b100", 100), ("dense200", S)] {
        let mdp = random_mdp(7 + branching as u64, branching);
        let dynamics = Dynamics::new(&mdp);
        let reward = mdp.reward_table();
        group.bench_function(format!("{name}/prepared"), |bench| {
            bench.iter(|| {
                let sol = soft_backward_induction_with(&dynamics, black_box(&reward), 1.0)
                    .expect("valid input");
                black_box(state_occupancy_with(&dynamics, &sol).expect("valid input"))
            })
        });
        // Both layouts, whatever `Dynamics::new` picks: the measurement behind
        // `DENSE_FILL_RATIO`.
        for (layout, repr) in [
            ("csr", Representation::Sparse),
            ("dense", Representation::Dense),
        ] {
            let forced = Dynamics::with_representation(&mdp, repr);
            group.bench_function(format!("{name}/prepared_{layout}"), |bench| {
                bench.iter(|| {
                    let sol = soft_backward_induction_with(&forced, black_box(&reward), 1.0)
                        .expect("valid input");
                    black_box(state_occupancy_with(&forced, &sol).expect("valid input"))
                })
            });
        }
        group.bench_function(format!("{name}/oneshot"), |bench| {
            bench.iter(|| {
                let sol = soft_backward_induction(black_box(&mdp), 1.0).expect("valid input");
                black_box(state_occupancy(&mdp, &sol).expect("valid input"))
            })
        });
        let sol = soft_backward_induction_with(&dynamics, &reward, 1.0).expect("valid input");
        group.bench_function(format!("{name}/backward_only"), |bench| {
            bench.iter(|| {
                black_box(
                    soft_backward_induction_with(&dynamics, black_box(&reward), 1.0)
                        .expect("valid input"),
                )
            })
        });
        group.bench_function(format!("{name}/occupancy_only"), |bench| {
            bench.iter(|| black_box(state_occupancy_with(&dynamics, black_box(&sol))))
        });
        let t = Mat::from_fn(S * A, S, |r, s2| mdp.transition_prob(r / A, r % A, s2));
        let (mut v, mut q) = (vec![1.0; S], vec![0.0; S * A]);
        group.bench_function(format!("{name}/products_only"), |bench| {
            bench.iter(|| {
                for _ in 0..H {
                    matmul(
                        MatMut::from_column_major_slice_mut(&mut q, S * A, 1),
                        Accum::Replace,
                        t.as_ref(),
                        MatRef::from_column_major_slice(&v, S, 1),
                        1.0,
                        Par::Seq,
                    );
                    matmul(
                        MatMut::from_column_major_slice_mut(&mut v, S, 1),
                        Accum::Replace,
                        t.transpose(),
                        MatRef::from_column_major_slice(&q, S * A, 1),
                        0.25,
                        Par::Seq,
                    );
                }
                black_box(&v);
            })
        });
        group.bench_function(format!("{name}/backward_induction"), |bench| {
            bench.iter(|| black_box(backward_induction(black_box(&mdp)).expect("valid input")))
        });
        let uniform = StochasticPolicy::uniform(S, A).expect("valid shape");
        group.bench_function(format!("{name}/evaluate_policy"), |bench| {
            bench.iter(|| {
                black_box(evaluate_policy(black_box(&mdp), &uniform).expect("valid input"))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, soft_dp);
criterion_main!(benches);
