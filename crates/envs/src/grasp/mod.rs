//! The grasp environment (paper §5.2, DESIGN.md §5): objects with exactly known handles, a
//! simulated depth camera, cloud processing, and a Barrett hand.
//!
//! Units are metres throughout; frames are right-handed with `+z` up in object frames.

mod camera;
mod cloud;
mod hand;
mod mesh;
mod objects;

pub use mesh::{GraspObject, Mesh, PointCloud};
// camera re-exports
// cloud re-exports
// hand re-exports
// objects re-exports
