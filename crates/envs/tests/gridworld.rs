//! Tests: gridworld.
