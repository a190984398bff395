//! Integration tests of `policy-search`.
mod baselines;
mod continuous;
mod executed;
mod mh;
mod trials;

mod mrf_policy;
mod reps;
mod tabular;
