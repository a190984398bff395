//! Benches: maxflow.
fn main() {}
