//! Grasp: cloud.
