//! Tests: smoothness.
