//! Shared instance generators for the benches (seeded).
