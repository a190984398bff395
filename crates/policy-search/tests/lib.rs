//! Integration tests of `policy-search`.
mod mh;
