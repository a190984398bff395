//! Tests: garnet.
