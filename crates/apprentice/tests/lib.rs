//! Integration tests of `apprentice`.
mod maxent;
mod grasp;
mod almrf;
mod step;
mod likelihood;
