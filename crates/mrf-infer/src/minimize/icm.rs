//! Iterated conditional modes (Besag 1986).

use crate::error::Result;
use crate::minimize::{MoveStep, conditional_energies};
use crate::model::{Label, PairwiseMrf};

/// Iterated conditional modes: one sweep visits the sites in index order and gives each the
/// label minimising its local energy `U_p(a) + Σ_{q∈N(p)} V_pq(a, x_q)` with its neighbours'
/// current labels (updated in place, so later sites see earlier changes).
///
/// Ties keep the current label, so a sweep changes a site only for a strict decrease and the
/// energy never increases. Run by [`crate::minimize()`], it stops in a state where no single-site
/// change lowers the energy (a local minimum with respect to single-site moves); each sweep
/// costs `O(Σ_p L_p · (1 + deg p))`.
#[derive(Debug, Clone, Default)]
pub struct Icm {
    /// The local energies of one site, one entry per label (reused across sites and sweeps).
    energies: Vec<f64>,
}

impl Icm {
    /// The ICM step.
    pub fn new() -> Self {
        Self::default()
    }
}

impl MoveStep for Icm {
    fn name(&self) -> &'static str {
        "icm"
    }

    fn sweep(&mut self, mrf: &PairwiseMrf, labels: &mut [Label], _order: &[Label]) -> Result<()> {
        mrf.check_labels(labels)?;
        self.energies.resize(mrf.max_labels(), 0.0);
        for p in 0..mrf.num_sites() {
            let e = &mut self.energies[..mrf.num_labels(p)];
            conditional_energies(mrf, p, labels, e);
            let current = labels[p] as usize;
            let mut best = current;
            for (a, &ea) in e.iter().enumerate() {
                if ea < e[best] {
                    best = a;
                }
            }
            labels[p] = best as Label;
        }
        Ok(())
    }
}

const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<Icm>();
};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Edge, PairwiseCost};

    #[test]
    fn one_sweep_reaches_the_conditional_modes_in_order() {
        // Chain 0–1–2 with Potts coupling 2: site 0 prefers label 1 strongly, site 2 weakly
        // prefers 0. In index order, site 0 flips first (5 → 2), which makes label 1 best
        // for site 1 (2.5 → 2), which in turn pulls site 2 along (2 → 0.5).
        let mrf = PairwiseMrf::uniform(
            3,
            2,
            vec![5.0, 0.0, 0.5, 0.0, 0.0, 0.5],
            vec![Edge::new(0, 1, 1.0), Edge::new(1, 2, 1.0)],
            PairwiseCost::Potts { lambda: 2.0 },
        )
        .unwrap();
        let mut x = vec![0, 0, 0];
        Icm::new().sweep(&mrf, &mut x, &[0, 1]).unwrap();
        assert_eq!(x, vec![1, 1, 1]);
        assert_eq!(mrf.energy(&x).unwrap(), 0.5);
    }

    #[test]
    fn ties_keep_the_current_label() {
        let mrf = PairwiseMrf::uniform(
            2,
            3,
            vec![0.0; 6],
            vec![],
            PairwiseCost::Potts { lambda: 1.0 },
        )
        .unwrap();
        let mut x = vec![2, 1];
        Icm::new().sweep(&mrf, &mut x, &[0, 1, 2]).unwrap();
        assert_eq!(x, vec![2, 1]);
    }

    #[test]
    fn bad_labels_are_an_error() {
        let mrf = PairwiseMrf::uniform(
            2,
            2,
            vec![0.0; 4],
            vec![],
            PairwiseCost::Potts { lambda: 1.0 },
        )
        .unwrap();
        assert!(Icm::new().sweep(&mrf, &mut [0, 2], &[0, 1]).is_err());
    }
}
