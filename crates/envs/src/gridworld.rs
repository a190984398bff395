//! Gridworlds.
