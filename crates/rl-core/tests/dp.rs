//! Tests: dp.
