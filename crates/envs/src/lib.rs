//! Environments for Markov field policies (Boularias, Kroemer & Peters, "Algorithms for
//! Learning Markov Field Policies", §5; DESIGN.md §2).
//!
//! The tabular testbeds, on which exact answers are known:
//!
//! - gridworlds: walls, slip, goal and hazard cells, reward maps, a horizon, and the
//!   4-neighbour state graph for the kernels of Markov field policies; two families, one whose
//!   optimal policy is smooth over the grid (large uniform regions) and one whose optimal policy
//!   is not, to measure both the benefit and the cost of a smoothness prior;
//! - Garnet random MDPs (n states, m actions, branching b), seeded.

mod error;
mod garnet;
mod gridworld;

pub use error::EnvError;
// garnet re-exports
pub use garnet::{
    GarnetInit, GarnetParams, GarnetReward, RewardDistribution, ValidGarnetParams, garnet,
};
// gridworld re-exports
pub use gridworld::{
    CellKind, GridFamily, GridFamilyParams, Gridworld, GridworldEnv, GridworldParams, Move,
    NUM_MOVES, Start, ValidGridFamilyParams, ValidGridworldParams, smoothness,
};
