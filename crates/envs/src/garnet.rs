//! Garnet random MDPs.
