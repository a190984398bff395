//! Integration tests of `mrf-graph`.
