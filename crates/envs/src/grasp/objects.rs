//! Grasp: objects.
