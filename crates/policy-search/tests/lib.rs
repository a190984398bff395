//! Integration tests of `policy-search`.
mod continuous;
mod mh;
mod baselines;
mod trials;

mod mrf_policy;
mod reps;
mod tabular;
