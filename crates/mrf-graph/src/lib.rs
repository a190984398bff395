//! State-similarity graphs for Markov field policies.
mod error;
pub use error::GraphError;
