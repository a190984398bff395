//! Integration tests of envs.

mod garnet;
mod grasp_hand;
mod grasp_camera;
mod gridworld;
mod grasp_objects;
mod smoothness;
