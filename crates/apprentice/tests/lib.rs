//! Integration tests of `apprentice`.
