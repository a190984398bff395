//! Criterion benches for every crate of the workspace live in `benches/`; their inputs come
//! from the seeded generators of `mfp::instances`, the same ones `mfp generate peers` writes
//! for the peer comparison.
