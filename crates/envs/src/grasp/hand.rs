//! Grasp: hand.
