//! α-β swap (Boykov, Veksler & Zabih 2001).
//!
//! A swap move for the pair `(α, β)` lets every site currently labelled α or β take either
//! of the two; all other sites keep their labels. With `x_p = 0` for α and `x_p = 1` for β,
//! an edge between two such sites contributes
//! `A = V(α, α)`, `B = V(α, β)`, `C = V(β, α)`, `D = V(β, β)`, and the move is submodular
//! iff `B + C − A − D ≥ 0`: for every pair when the cost is a semi-metric
//! (`V(a, b) = V(b, a) ≥ 0`, `V(a, a) = 0`) and the weights are non-negative. A site that
//! has fewer than `max(α, β) + 1` labels cannot take the other label and stays fixed.
//! Non-submodular edges follow the same [`NonSubmodular`] policy as expansion (see
//! [`Expansion`](super::Expansion)): an error, or truncation of the off-diagonal entry the
//! current labelling does not use, which keeps the move energy an upper bound that is exact
//! at the current labelling; a move is applied only if it strictly lowers the true energy.

use crate::error::{InferError, Result};
use crate::model::{Label, PairwiseMrf};

use super::expansion::{CapKind, EdgeScan, Engine, MoveSpec, check_size, choose_capacity};
use super::{MoveParams, MoveReport, MoveStep, NonSubmodular};

/// α-β swap: one sweep is one swap move per pair of labels, each unordered pair once, in the
/// order the driver gives (`(order[a], order[b])` for `a < b`).
#[derive(Debug, Default)]
pub struct Swap {
    params: MoveParams,
    engine: Engine,
    /// Sites by current label, kept up to date through a sweep.
    buckets: Vec<Vec<u32>>,
    spare: [Vec<u32>; 2],
}

impl Swap {
    /// A swap step with the given non-submodular policy and automatic capacities.
    pub fn new(policy: NonSubmodular) -> Self {
        Self::with_params(MoveParams::default().non_submodular(policy))
    }

    /// A swap step with explicit parameters.
    pub fn with_params(params: MoveParams) -> Self {
        Self {
            params,
            ..Self::default()
        }
    }

    /// The parameters.
    pub fn params(&self) -> &MoveParams {
        &self.params
    }

    /// Performs one α-β swap move on `labels` (a valid labelling of `mrf`).
    ///
    /// Checks the labelling and the model's capacity type first (O(model size)); a sweep does
    /// that once for all its moves.
    pub fn swap(
        &mut self,
        mrf: &PairwiseMrf,
        labels: &mut [Label],
        alpha: Label,
        beta: Label,
    ) -> Result<MoveReport> {
        mrf.check_labels(labels)?;
        for (name, l) in [("alpha", alpha), ("beta", beta)] {
            if l as usize >= mrf.max_labels() {
                return Err(InferError::InvalidParameter {
                    name,
                    reason: format!("label {l} but the model has {} labels", mrf.max_labels()),
                });
            }
        }
        check_size(mrf)?;
        if alpha == beta {
            return Ok(MoveReport::default());
        }
        let capacity = choose_capacity(mrf, self.params.capacity);
        self.fill_buckets(mrf, labels);
        self.swap_with(mrf, labels, alpha, beta, capacity)
    }

    fn fill_buckets(&mut self, mrf: &PairwiseMrf, labels: &[Label]) {
        self.buckets.resize_with(mrf.max_labels(), Vec::new);
        for b in &mut self.buckets {
            b.clear();
        }
        for (p, &x) in labels.iter().enumerate() {
            self.buckets[x as usize].push(p as u32);
        }
    }

    fn swap_with(
        &mut self,
        mrf: &PairwiseMrf,
        labels: &mut [Label],
        alpha: Label,
        beta: Label,
        capacity: CapKind,
    ) -> Result<MoveReport> {
        let (a, b) = (alpha as usize, beta as usize);
        if self.buckets[a].is_empty() && self.buckets[b].is_empty() {
            return Ok(MoveReport::default());
        }
        let engine = &mut self.engine;
        engine.begin(mrf.num_sites());
        let counts = mrf.label_counts();
        let need = alpha.max(beta);
        for bucket in [&self.buckets[a], &self.buckets[b]] {
            for &p in bucket {
                if need < counts[p as usize] {
                    engine.add_variable(p as usize, alpha, beta, mrf.unary(p as usize));
                }
            }
        }
        let report = engine.solve(
            mrf,
            labels,
            &MoveSpec {
                kind: "swap",
                label: alpha,
                policy: self.params.non_submodular,
                scan: EdgeScan::FromVariables,
                capacity,
            },
        )?;
        if report.changed > 0 {
            // The sites of the two buckets are the same set; redistribute them.
            let [to_a, to_b] = &mut self.spare;
            to_a.clear();
            to_b.clear();
            for bucket in [&self.buckets[a], &self.buckets[b]] {
                for &p in bucket {
                    if labels[p as usize] == alpha {
                        to_a.push(p);
                    } else {
                        to_b.push(p);
                    }
                }
            }
            std::mem::swap(&mut self.buckets[a], to_a);
            std::mem::swap(&mut self.buckets[b], to_b);
        }
        Ok(report)
    }
}

impl MoveStep for Swap {
    fn name(&self) -> &'static str {
        "swap"
    }

    fn sweep(&mut self, mrf: &PairwiseMrf, labels: &mut [Label], order: &[Label]) -> Result<()> {
        mrf.check_labels(labels)?;
        check_size(mrf)?;
        let capacity = choose_capacity(mrf, self.params.capacity);
        self.fill_buckets(mrf, labels);
        let max = mrf.max_labels();
        for (ia, &alpha) in order.iter().enumerate() {
            for &beta in &order[ia + 1..] {
                if (alpha as usize) < max && (beta as usize) < max && alpha != beta {
                    self.swap_with(mrf, labels, alpha, beta, capacity)?;
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Edge, PairwiseCost};

    fn assert_send_sync<T: Send + Sync>() {}

    #[test]
    fn solver_is_send_and_sync() {
        assert_send_sync::<Swap>();
    }

    #[test]
    fn three_site_swap_by_hand() {
        // A chain 0 - 1 - 2 labelled (0, 1, 1), Potts λ = 1, unit weights. Site 1 prefers 0
        // strongly enough to pull site 2 along; site 0 is pinned to 0.
        let mrf = PairwiseMrf::uniform(
            3,
            3,
            vec![0.0, 9.0, 9.0, 0.0, 3.0, 9.0, 1.0, 0.0, 9.0],
            vec![Edge::new(0, 1, 1.0), Edge::new(1, 2, 1.0)],
            PairwiseCost::Potts { lambda: 1.0 },
        )
        .unwrap();
        let mut x = vec![0, 1, 1];
        // E(0,1,1) = 0 + 3 + 0 + 1 = 4; E(0,0,0) = 0 + 0 + 1 = 1; E(0,0,1) = 0 + 0 + 0 + 1 = 1.
        let r = Swap::new(NonSubmodular::Error)
            .swap(&mrf, &mut x, 0, 1)
            .unwrap();
        assert_eq!(mrf.energy(&x).unwrap(), 1.0);
        assert_eq!(r.delta, -3.0);
        // Label 2 is nowhere: a (1, 2) swap only sees sites labelled 1.
        let before = x.clone();
        Swap::new(NonSubmodular::Error)
            .swap(&mrf, &mut x, 2, 2)
            .unwrap();
        assert_eq!(x, before);
    }

    #[test]
    fn non_metric_pair_errors() {
        // Table with V(0,1) + V(1,0) = 0 < V(0,0) + V(1,1) = 2.
        let mrf = PairwiseMrf::uniform(
            2,
            2,
            vec![0.0, 0.0, 0.0, 0.0],
            vec![Edge::new(0, 1, 1.0)],
            PairwiseCost::Table {
                labels: 2,
                values: vec![1.0, 0.0, 0.0, 1.0],
            },
        )
        .unwrap();
        let mut x = vec![0, 0];
        let err = Swap::new(NonSubmodular::Error)
            .swap(&mrf, &mut x, 0, 1)
            .unwrap_err();
        assert!(matches!(
            err,
            InferError::NotSubmodular { kind: "swap", .. }
        ));
        let r = Swap::new(NonSubmodular::Truncate)
            .swap(&mrf, &mut x, 0, 1)
            .unwrap();
        assert!(mrf.energy(&x).unwrap() <= 1.0);
        assert_eq!(r.truncated, 1);
    }
}
