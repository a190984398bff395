//! Tests: bellman.
