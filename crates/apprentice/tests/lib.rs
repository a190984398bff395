//! Integration tests of `apprentice`.
mod almrf;
mod fit;
mod grasp;
mod layered;
mod likelihood;
mod max_margin;
mod maxent;
mod plan;
mod proposition1;
mod step;
