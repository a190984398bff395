//! Inference in pairwise Markov random fields.
//!
//! (crate docs and runnable example: to be written when the modules land)

mod error;
mod io;
mod maxflow;
mod minimize;
mod model;
mod sample;

pub use error::{InferError, ParseError, Result};
pub use io::*;
pub use maxflow::*;
pub use minimize::{
    LabelOrder, MinimizeParams, MoveStep, NonSubmodular, Observer, Solution, Termination,
    ValidMinimizeParams, minimize,
};
pub use minimize::*;
pub use model::{Edge, Label, Neighbor, PairwiseCost, PairwiseMrf};
pub use sample::*;
