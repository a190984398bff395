//! Cart-pole swing-up throughput (docs/design.md §5): control steps per second of the plant.
//!
//! `cartpole/rollout50/<variant>`: a rollout of 50 control steps (one episode, 10 RK4 sub-steps
//! each by default) under a fixed bang-bang policy, `u = −60 sign(x + 0.3 ẋ + 0.1 sin θ)`, that
//! keeps the cart shuttling across the central friction zone with the pendulum swinging (so the
//! stick–slip events are exercised); an episode that terminates restarts from the initial
//! state. Criterion reports elements per second: control steps per second. The target is at
//! least 500k control steps per second on one core.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use envs::{CartPoleParams, CartPoleSwingUp};

const STEPS: usize = 50;

fn bang_bang(obs: &[f64; 5]) -> f64 {
    let s = obs[0] + 0.3 * obs[1] + 0.1 * obs[3];
    if s > 0.0 { -60.0 } else { 60.0 }
}

fn rollout(plant: &CartPoleSwingUp) -> f64 {
    let mut state = plant.initial_state();
    let mut ret = 0.0;
    for _ in 0..STEPS {
        let step = plant.step(&state, bang_bang(&plant.observe(&state)));
        ret += step.reward;
        state = if step.terminated {
            plant.initial_state()
        } else {
            step.state
        };
    }
    ret + state.x
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("cartpole/rollout50");
    group.throughput(Throughput::Elements(STEPS as u64));
    for (name, params) in [
        ("non_uniform", CartPoleParams::new()),
        ("uniform", CartPoleParams::uniform()),
        ("none", CartPoleParams::frictionless()),
        ("smooth", CartPoleParams::smooth()),
    ] {
        let plant = params.check().expect("valid parameters").build();
        group.bench_function(name, |b| b.iter(|| rollout(black_box(&plant))));
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
