//! Integration tests of `policy-search`.
