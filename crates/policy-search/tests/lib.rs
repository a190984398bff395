//! Integration tests of `policy-search`.
mod mh;
mod baselines;
mod trials;

mod mrf_policy;
