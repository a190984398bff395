//! Tests: lstd.
