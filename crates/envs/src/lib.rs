//! Environments for Markov field policies (Boularias, Kroemer & Peters, "Algorithms for
//! Learning Markov Field Policies", §5; docs/design.md §2).
//!
//! The tabular testbeds, on which exact answers are known:
//!
//! - gridworlds ([`GridworldParams`] → [`Gridworld`]): walls, slip, absorbing goal and hazard
//!   cells, reward maps, a horizon, the environment, and the 4-neighbour state graph for the
//!   kernels of Markov field policies; two seeded families ([`GridFamilyParams`]), one whose
//!   optimal policy is smooth over the grid (large uniform regions) and one whose optimal policy
//!   is not, to measure both the benefit and the cost of a smoothness prior ([`smoothness`]);
//! - Garnet random MDPs (n states, m actions, branching b; [`GarnetParams`] → [`garnet`]),
//!   seeded.
//!
//! ```
//! use envs::{GarnetParams, GridworldParams, Start, garnet};
//! use rand::SeedableRng;
//! use rand::rngs::ChaCha8Rng;
//! use rl_core::backward_induction;
//!
//! // A 4 × 3 grid with a wall, a goal and a hazard; moves slip with probability 0.1.
//! let grid = GridworldParams::new(4, 3)
//!     .wall(1, 1)
//!     .goal(3, 0, 1.0)
//!     .hazard(3, 1, -1.0)
//!     .slip(0.1)
//!     .gamma(0.95)
//!     .horizon(10)
//!     .start(Start::Cell(0, 2))
//!     .check()?
//!     .build()?;
//! assert_eq!(grid.num_states(), 11);
//! assert_eq!(grid.graph().num_edges(), 13);
//!
//! // The optimal first move of each cell, drawn as arrows: the shortest ways to the goal, except
//! // that the cell below the hazard steps away from it rather than risk a slip into it.
//! let optimum = backward_induction(grid.mdp())?;
//! assert_eq!(
//!     grid.render_policy(optimum.policy.step(0))?,
//!     "→ → → G\n↑ # ↑ X\n↑ → ↑ ←\n",
//! );
//!
//! // A Garnet MDP: 10 states, 2 actions, 3 successors per pair, seeded.
//! let params = GarnetParams::new(10, 2, 3).check()?;
//! let mdp = garnet(&params, &mut ChaCha8Rng::seed_from_u64(7))?;
//! assert_eq!(mdp.nnz(), 10 * 2 * 3);
//! # Ok::<(), envs::EnvError>(())
//! ```

mod cartpole;
mod error;
mod garnet;
pub mod grasp;
mod gridworld;

pub use error::EnvError;
// cartpole re-exports
pub use cartpole::{
    CartPoleEnv, CartPoleEpisode, CartPoleKernel, CartPoleParams, CartPoleState, CartPoleStep,
    CartPoleSwingUp, DEFAULT_SUBSTEPS, DEFAULT_VELOCITY_SCALE, FEATURE_SIGMA, FrictionLayout,
    FrictionModel, MAX_EVENTS, NUM_SEGMENTS, OBS_DIM, Observation, PolicyFeatures,
    ReferenceController, ReferenceGains, ValidCartPoleParams, wrapped_angle,
};
// garnet re-exports
pub use garnet::{
    GarnetInit, GarnetParams, GarnetReward, RewardDistribution, ValidGarnetParams, garnet,
};
// gridworld re-exports
pub use gridworld::{
    CellKind, GridFamily, GridFamilyParams, Gridworld, GridworldEnv, GridworldParams, Move,
    NUM_MOVES, Start, ValidGridFamilyParams, ValidGridworldParams, smoothness,
};
