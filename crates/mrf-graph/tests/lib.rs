//! Integration tests of `mrf-graph`, one module per area.

mod components;
mod geodesic;
mod graph;
mod kernel;
mod knn;
