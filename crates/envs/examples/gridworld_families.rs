//! The two seeded gridworld families side by side: one drawn grid of each with its optimal
//! policy at `t = 0` drawn as arrows, then the smoothness of the optimum (the fraction of graph
//! edges whose two states share the optimal action) over a number of seeds.
//!
//! ```text
//! cargo run -p envs --example gridworld_families -- [size] [seeds]
//! ```

use envs::{EnvError, GridFamilyParams, ValidGridFamilyParams};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rl_core::backward_induction;

fn main() -> Result<(), EnvError> {
    let mut args = std::env::args().skip(1);
    let size: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(12);
    let seeds: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(20);
    let families = [
        ("smooth", GridFamilyParams::smooth(size, size).check()?),
        ("rough", GridFamilyParams::rough(size, size).check()?),
    ];
    for (name, family) in &families {
        let grid = family.sample(&mut ChaCha8Rng::seed_from_u64(0))?;
        let optimum = backward_induction(grid.mdp())?;
        println!("{name} family, seed 0, optimal policy at t = 0:");
        println!("{}", grid.render_policy(optimum.policy.step(0))?);
    }
    println!("smoothness of the optimal policy over {seeds} seeds ({size} × {size}):");
    println!("family   t = 0: min    mean   max    | mean over t");
    for (name, family) in &families {
        let (min, mean, max, over_t) = summary(family, seeds)?;
        println!("{name:<8} {min:>13.3} {mean:>6.3} {max:>6.3} | {over_t:.3}");
    }
    Ok(())
}

/// Min, mean and max of the smoothness at t = 0, and the mean of the smoothness averaged over t.
fn summary(family: &ValidGridFamilyParams, seeds: u64) -> Result<(f64, f64, f64, f64), EnvError> {
    let (mut min, mut max, mut sum, mut sum_t) = (f64::INFINITY, f64::NEG_INFINITY, 0.0, 0.0);
    for seed in 0..seeds {
        let grid = family.sample(&mut ChaCha8Rng::seed_from_u64(seed))?;
        let optimum = backward_induction(grid.mdp())?;
        let s0 = grid.smoothness(optimum.policy.step(0))?;
        min = min.min(s0);
        max = max.max(s0);
        sum += s0;
        sum_t += grid.mean_smoothness(&optimum.policy)?;
    }
    let n = seeds as f64;
    Ok((min, sum / n, max, sum_t / n))
}
