//! Integration tests of envs.

mod cartpole;
mod garnet;
mod grasp_camera;
mod grasp_hand;
mod grasp_mdp;
mod grasp_objects;
mod grasp_protocol;
mod grasp_render;
mod grasp_shapes;
mod grasp_success;
mod gridworld;
mod mesh_checks;
mod smoothness;
