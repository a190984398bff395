//! Grasp: camera.
