//! Integration tests of rl-core: golden values from peers, brute force on small cases,
//! properties.

mod bellman;
mod dp;
mod golden;
mod lstd;
