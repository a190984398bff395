//! Benches: inference.
fn main() {}
