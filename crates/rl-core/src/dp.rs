//! Exact and soft dynamic programming on finite MDPs.
