//! Integration tests of `apprentice`.
mod maxent;
mod grasp;
mod almrf;
mod step;
mod likelihood;
mod plan;
mod proposition1;
mod layered;
mod fit;
