//! A few seeded Garnet MDPs: the optimal expected return `E_{s₀~d₀} V*_0(s₀)` against that of the
//! uniformly random policy, both computed exactly by dynamic programming.
//!
//! ```text
//! cargo run -p envs --example garnet -- [n_states] [n_actions] [branching]
//! ```

use envs::{EnvError, GarnetParams, garnet};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rl_core::{StochasticPolicy, backward_induction, evaluate_policy};

fn main() -> Result<(), EnvError> {
    let mut args = std::env::args().skip(1);
    let mut next = |default: usize| args.next().and_then(|a| a.parse().ok()).unwrap_or(default);
    let (n, m, b) = (next(50), next(4), next(5));
    let params = GarnetParams::new(n, m, b).gamma(0.95).horizon(50).check()?;
    println!("Garnet({n}, {m}, {b}), γ = 0.95, H = 50, rewards U(0, 1) per state–action pair");
    println!("seed   optimal   uniform");
    for seed in 0..5 {
        let mdp = garnet(&params, &mut ChaCha8Rng::seed_from_u64(seed))?;
        let expected = |v: &[f64]| v.iter().zip(mdp.init()).map(|(v, d)| v * d).sum::<f64>();
        let optimal = backward_induction(&mdp)?;
        let uniform = evaluate_policy(&mdp, &StochasticPolicy::uniform(n, m)?)?;
        println!(
            "{seed:>4} {:>9.3} {:>9.3}",
            expected(optimal.values.v(0)),
            expected(uniform.v(0))
        );
    }
    Ok(())
}
