//! The `mfp` program as a library: the subcommands of DESIGN.md §6 as functions that return
//! their JSON result, and the seeded instances the benches and peer comparisons share.
//!
//! ```
//! let mrf = mfp::instances::denoise(8, 4, mfp::instances::LabelCost::Potts, 1).unwrap();
//! assert_eq!(mrf.num_sites(), 64);
//! ```

pub mod cartpole;
pub mod commands;
pub mod experiment;
pub mod grasp;
pub mod grasp_experiment;
pub mod gridworld;
pub mod gridworld_irl;
pub mod instances;
pub mod plot;
pub mod reproduce;
pub mod runs;

/// The README's code blocks run as doctests, so its library example cannot rot.
#[doc = include_str!("../../../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;
