//! Integration tests of `mrf-infer`, one module per area.

mod exact_sampling;
mod io;
mod maxflow;
mod moves;
