//! Integration tests of `apprentice`.
mod maxent;
