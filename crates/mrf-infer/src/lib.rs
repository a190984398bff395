//! Inference in pairwise Markov random fields.
//!
//! The policies of *Algorithms for Learning Markov Field Policies* (Boularias, Kroemer &
//! Peters) are pairwise MRFs over a state-similarity graph: Algorithm 1 samples them (Gibbs
//! sweeps of the Eq. 2 distribution at a temperature), Algorithm 2 maximises them (one
//! α-expansion MAP problem per step), and the likelihood of Eq. 3 needs their normaliser.
//! This crate answers those three questions for any pairwise MRF, and stands on its own as a
//! discrete energy minimiser:
//!
//! - the model, [`PairwiseMrf`]: per-site label counts, dense unaries, weighted edges with a
//!   [`PairwiseCost`] (Potts, truncated linear / quadratic, shared or per-edge tables), and
//!   the one definition of the objective, [`PairwiseMrf::energy`];
//! - Boykov–Kolmogorov max-flow, [`MaxFlow`], over `i32`, `i64` or `f64` capacities, with
//!   search-tree reuse after capacity changes (Kohli & Torr);
//! - minimisers behind one trait ([`MoveStep`]) and one driver ([`minimize`],
//!   [`minimize_components`] for components in parallel): [`Expansion`], [`Swap`], [`Icm`],
//!   and the exact [`Enumerate`], [`VariableElimination`], [`Exact`]; non-submodular moves
//!   follow an explicit [`NonSubmodular`] policy and never raise the energy;
//! - sampling and normalisation: [`GibbsSampler`] (sequential and chromatic sweeps,
//!   bit-identical for any thread count), [`log_partition`] and [`marginals`] (exact, per
//!   component), [`mean_field`] with its lower bound on log Z;
//! - files: DIMACS max-flow, UAI `MARKOV`, and the `.mrf` text format, plain or gzip
//!   ([`read_dimacs`], [`read_uai`], [`read_mrf`], [`read_model`] and the writers).
//!
//! ```
//! use mrf_infer::{
//!     Edge, Exact, ExactParams, Expansion, MinimizeParams, NonSubmodular, PairwiseCost,
//!     PairwiseMrf, minimize,
//! };
//!
//! // A 3 × 3 grid, 3 labels, truncated-linear smoothness; the unaries favour label 2 on
//! // the right column and label 0 elsewhere.
//! let mut unary = Vec::new();
//! for p in 0..9 {
//!     unary.extend(if p % 3 == 2 { [6.0, 3.0, 0.0] } else { [0.0, 2.0, 5.0] });
//! }
//! let mut edges = Vec::new();
//! for p in 0..9u32 {
//!     if p % 3 != 2 { edges.push(Edge::new(p, p + 1, 1.0)); }
//!     if p < 6 { edges.push(Edge::new(p, p + 3, 1.0)); }
//! }
//! let cost = PairwiseCost::TruncatedLinear { lambda: 1.0, truncation: 2.0 };
//! let mrf = PairwiseMrf::uniform(9, 3, unary, edges, cost)?;
//!
//! let params = MinimizeParams::default().check()?;
//! let moves = minimize(&mrf, &mut Expansion::new(NonSubmodular::Truncate), None, &params, &mut ())?;
//! let exact = Exact::new(&ExactParams::default().check()?).solve(&mrf)?;
//! assert_eq!(moves.labels, [0, 0, 2, 0, 0, 2, 0, 0, 2]);
//! assert_eq!(moves.energy, mrf.energy(&exact)?);
//! # Ok::<(), mrf_infer::InferError>(())
//! ```

mod error;
mod io;
mod maxflow;
mod minimize;
mod model;
mod sample;

pub use error::{InferError, ParseError, Result};
pub use io::*;
pub use maxflow::*;
pub use minimize::*;
pub use model::{Edge, Label, Neighbor, PairwiseCost, PairwiseMrf};
pub use sample::*;

/// Compile-time check that the public model and solver types can cross threads.
const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<PairwiseMrf>();
    send_sync::<InferError>();
    send_sync::<Expansion>();
    send_sync::<Swap>();
    send_sync::<Icm>();
    send_sync::<Exact>();
    send_sync::<Solution>();
    send_sync::<DimacsProblem>();
};
