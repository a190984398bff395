//! The `mfp` program as a library: the subcommands of docs/design.md §6 as functions that return
//! their JSON result, the experiment drivers of the paper, the run infrastructure they share,
//! and the seeded instances the benches and peer comparisons share.
//!
//! - the experiments: `mfp gridworld` and `mfp gridworld --irl` ([`gridworld`],
//!   [`gridworld_irl`]), `mfp cartpole` (Figure 1, [`cartpole`]) and `mfp grasp` (Figure 2 and
//!   Table 2, [`grasp_experiment`]), each a `run(opts, args)` that returns an
//!   [`runs::Outcome`]: its JSON, its figures and the paper's claims next to its measurements;
//!   their shared statistics and reports in [`experiment`], their figures in [`plot`];
//! - [`grasp_plan`]: `mfp plan`, a saved grasp model (`models/<method>.mfpm`) reused on a new
//!   object;
//! - [`runs`]: TOML configs under the flags, every unit of work stored as it finishes,
//!   `--resume`, `--shard I/N` and `mfp merge`, byte-identical to an unsharded run;
//! - [`reproduce`]: `mfp reproduce` (every experiment into one report), `mfp config` and
//!   `mfp merge`;
//! - the engine's tools ([`commands`]: `maxflow`, `infer`, `generate`, `demo`; [`grasp`]:
//!   `grasp-scene`) and the seeded instances ([`instances`]).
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
pub mod grasp_plan;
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
