//! Benches: graph.
fn main() {}
