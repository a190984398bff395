//! Kernel Bellman errors (paper §2, §3.1).
