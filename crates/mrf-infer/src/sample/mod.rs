//! Sampling and normalisation: Gibbs sweeps, exact log-partition and marginals, mean field.

mod gibbs;
mod meanfield;
mod partition;

pub use gibbs::*;
pub use meanfield::*;
pub use partition::*;
