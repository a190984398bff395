//! The `mfp` command line.
fn main() {}
