//! Readers and writers: DIMACS max-flow, UAI `MARKOV`, and the `.mrf` v1 text format
//! (each plain or gzip).

mod dimacs;
mod mrf_text;
mod uai;

pub use dimacs::*;
pub use mrf_text::*;
pub use uai::*;
