//! Integration tests of `apprentice`.
mod maxent;
mod grasp;
mod step;
mod almrf;
mod likelihood;
mod plan;
mod fit;
mod proposition1;
mod layered;
mod max_margin;
