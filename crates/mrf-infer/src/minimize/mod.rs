//! Energy minimisers behind one trait ([`MoveStep`]) and one driver ([`minimize`]).
//!
//! Each minimiser implements a single *sweep* (one pass of moves over all labels, label
//! pairs or sites); the driver owns the start labelling, the label order, the sweep limit,
//! the termination reason, the observer, and the guarantee that the returned energy never
//! exceeds the start energy.

use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rand::seq::SliceRandom;

use crate::error::{InferError, Result};
use crate::model::{Label, PairwiseMrf};

mod components;
mod exact;
mod expansion;
mod icm;
mod swap;

pub use components::*;
pub use exact::*;
pub use expansion::*;
pub use icm::*;
pub use swap::*;

/// In which order a sweep visits the labels α (expansion) or label pairs (swap).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LabelOrder {
    /// `0, 1, …, L−1` every sweep (gco-v3's default).
    #[default]
    Sequential,
    /// A fresh permutation every sweep, drawn from a ChaCha8 stream seeded with `seed`.
    Random {
        /// Seed of the permutation stream.
        seed: u64,
    },
}

/// What an expansion or swap move does with pairwise terms that make it non-submodular.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NonSubmodular {
    /// Fail with [`InferError::NotSubmodular`] naming the edge and the label.
    Error,
    /// Truncate the offending terms (Rother et al. 2005) so the move's graph is
    /// representable; the move is accepted only if the true energy does not increase.
    #[default]
    Truncate,
}

/// Why the driver stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Termination {
    /// A sweep decreased the energy by no more than the tolerance.
    Converged,
    /// The sweep limit was reached while the energy was still falling.
    MaxSweeps,
}

impl Termination {
    /// A short lowercase name (`"converged"`, `"max_sweeps"`).
    pub fn as_str(self) -> &'static str {
        match self {
            Termination::Converged => "converged",
            Termination::MaxSweeps => "max_sweeps",
        }
    }
}

/// Driver parameters, unchecked; [`MinimizeParams::check`] validates them.
#[derive(Debug, Clone, PartialEq)]
pub struct MinimizeParams {
    /// Upper bound on the number of sweeps (≥ 1).
    pub max_sweeps: usize,
    /// Label visiting order.
    pub label_order: LabelOrder,
    /// A sweep that lowers the energy by `≤ tolerance · max(1, |E|)` ends the run (≥ 0).
    pub tolerance: f64,
}

impl Default for MinimizeParams {
    fn default() -> Self {
        Self {
            max_sweeps: 1000,
            label_order: LabelOrder::Sequential,
            tolerance: 1e-12,
        }
    }
}

/// Checked [`MinimizeParams`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ValidMinimizeParams(MinimizeParams);

impl ValidMinimizeParams {
    /// The checked parameters.
    pub fn get(&self) -> &MinimizeParams {
        &self.0
    }
}

impl MinimizeParams {
    /// Sets the sweep limit.
    pub fn max_sweeps(mut self, n: usize) -> Self {
        self.max_sweeps = n;
        self
    }

    /// Sets the label order.
    pub fn label_order(mut self, order: LabelOrder) -> Self {
        self.label_order = order;
        self
    }

    /// Sets the relative convergence tolerance.
    pub fn tolerance(mut self, tol: f64) -> Self {
        self.tolerance = tol;
        self
    }

    /// Validates the parameters.
    pub fn check(self) -> Result<ValidMinimizeParams> {
        if self.max_sweeps == 0 {
            return Err(InferError::InvalidParameter {
                name: "max_sweeps",
                reason: "must be at least 1".into(),
            });
        }
        if !(self.tolerance >= 0.0 && self.tolerance.is_finite()) {
            return Err(InferError::InvalidParameter {
                name: "tolerance",
                reason: format!("must be finite and ≥ 0, got {}", self.tolerance),
            });
        }
        Ok(ValidMinimizeParams(self))
    }
}

/// One sweep of a move-making (or exact) minimiser.
///
/// `sweep` must leave `labels` a valid labelling whose energy is not above the energy it
/// received; the driver checks this and restores the previous labelling if it is violated.
pub trait MoveStep {
    /// A short name (`"expansion"`, `"swap"`, `"icm"`, `"exact"`).
    fn name(&self) -> &'static str;

    /// Performs one sweep in place. `order` lists the labels `0..max_labels` in the order the
    /// sweep should visit them (minimisers that do not iterate over labels may ignore it).
    fn sweep(&mut self, mrf: &PairwiseMrf, labels: &mut [Label], order: &[Label]) -> Result<()>;
}

/// Receives the energy after the start labelling (sweep 0) and after every sweep.
pub trait Observer {
    /// Called with the sweep index (0 = start) and the energy after it.
    fn observe(&mut self, sweep: usize, energy: f64, labels: &[Label]);
}

impl Observer for () {
    fn observe(&mut self, _: usize, _: f64, _: &[Label]) {}
}

impl<F: FnMut(usize, f64, &[Label])> Observer for F {
    fn observe(&mut self, sweep: usize, energy: f64, labels: &[Label]) {
        self(sweep, energy, labels)
    }
}

/// The result of a minimisation.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// The final labelling.
    pub labels: Vec<Label>,
    /// Its energy, [`PairwiseMrf::energy`] of `labels`.
    pub energy: f64,
    /// Number of sweeps performed.
    pub sweeps: usize,
    /// Why the driver stopped.
    pub termination: Termination,
    /// Energy after the start labelling (index 0) and after each sweep.
    pub trace: Vec<f64>,
}

/// Runs `step` sweep after sweep from `init` (all zeros if `None`) until a sweep no longer
/// lowers the energy or `max_sweeps` is reached.
pub fn minimize<S: MoveStep + ?Sized>(
    mrf: &PairwiseMrf,
    step: &mut S,
    init: Option<&[Label]>,
    params: &ValidMinimizeParams,
    observer: &mut dyn Observer,
) -> Result<Solution> {
    let params = params.get();
    let mut labels = match init {
        Some(x) => {
            mrf.check_labels(x)?;
            x.to_vec()
        }
        None => vec![0; mrf.num_sites()],
    };
    let mut energy = mrf.energy_unchecked(&labels);
    let mut trace = vec![energy];
    observer.observe(0, energy, &labels);

    let mut order: Vec<Label> = (0..mrf.max_labels() as Label).collect();
    let mut rng = match params.label_order {
        LabelOrder::Random { seed } => Some(ChaCha8Rng::seed_from_u64(seed)),
        LabelOrder::Sequential => None,
    };
    let mut previous = labels.clone();
    let mut termination = Termination::MaxSweeps;
    let mut sweeps = 0;
    while sweeps < params.max_sweeps {
        if let Some(rng) = rng.as_mut() {
            order.shuffle(rng);
        }
        previous.copy_from_slice(&labels);
        step.sweep(mrf, &mut labels, &order)?;
        sweeps += 1;
        let new_energy = mrf.energy_unchecked(&labels);
        if new_energy > energy {
            // A move-maker must never raise the energy; if rounding in a flow solver ever
            // made one do so, keep the better labelling and stop.
            labels.copy_from_slice(&previous);
            trace.push(energy);
            observer.observe(sweeps, energy, &labels);
            termination = Termination::Converged;
            break;
        }
        let decrease = energy - new_energy;
        energy = new_energy;
        trace.push(energy);
        observer.observe(sweeps, energy, &labels);
        if decrease <= params.tolerance * energy.abs().max(1.0) {
            termination = Termination::Converged;
            break;
        }
    }
    Ok(Solution {
        labels,
        energy,
        sweeps,
        termination,
        trace,
    })
}
