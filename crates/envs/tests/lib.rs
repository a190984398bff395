//! Integration tests of envs.

mod garnet;
mod gridworld;
mod smoothness;
