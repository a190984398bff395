//! Gibbs sampling of `P(x) ∝ exp(−E(x)/τ)`.
//!
//! A site update draws `x_p` from its conditional
//! `P(x_p = a | x_{N(p)}) ∝ exp(−(U_p(a) + Σ_{q∈N(p)} V_pq(a, x_q))/τ)`. A sweep updates every
//! site once, either in index order ([`GibbsSchedule::Sequential`]) or colour class by colour
//! class of a greedy graph colouring ([`GibbsSchedule::Chromatic`]): sites of one colour share
//! no edge, so given the other colours they are independent and are drawn in parallel (rayon).
//! Both leave `P` invariant.
//!
//! # Determinism
//!
//! Results are bit-identical whatever the number of threads. Each sweep draws one `u64`
//! *sweep seed* from the caller's rng; site `p` then uses the uniform
//! `u = SplitMix64(seed + (p + 1)·φ)` (`φ = 0x9E3779B97F4A7C15`, the SplitMix64 output
//! function, 53 bits). No shared rng is touched inside the parallel loop, and both schedules
//! use the same scheme. Measured on this project's hardware, the hash costs about 1.3 ns per
//! site against about 85 ns for seeding a `ChaCha8Rng` per site with `set_stream(p)`
//! (a ChaCha block per site), which would dominate a sweep of a sparse model.

use rayon::prelude::*;

use crate::error::{InferError, Result};
use crate::minimize::conditional_energies;
use crate::model::{Label, PairwiseMrf};
use crate::sample::partition::{Marginals, check_temperature};

/// The order in which a sweep visits the sites.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GibbsSchedule {
    /// Sites `0, 1, …, N−1`, one after the other.
    #[default]
    Sequential,
    /// Colour class after colour class of a greedy colouring; within a class in parallel.
    Chromatic,
}

/// Gibbs-sampler parameters, unchecked; [`GibbsParams::check`] validates them.
#[derive(Debug, Clone, PartialEq)]
pub struct GibbsParams {
    /// Temperature τ (finite, > 0; for τ = 0 use a minimiser).
    pub tau: f64,
    /// Sweeps after burn-in (≥ `thinning`, so that at least one sample is kept).
    pub sweeps: usize,
    /// Sweeps discarded before the first sample.
    pub burn_in: usize,
    /// Keep every `thinning`-th sweep after burn-in (≥ 1).
    pub thinning: usize,
    /// Site order.
    pub schedule: GibbsSchedule,
    /// Whether [`GibbsSampler::sample`] returns the kept labellings (marginal estimates and
    /// energies are returned either way).
    pub store_samples: bool,
}

impl Default for GibbsParams {
    fn default() -> Self {
        Self {
            tau: 1.0,
            sweeps: 1000,
            burn_in: 100,
            thinning: 1,
            schedule: GibbsSchedule::Sequential,
            store_samples: true,
        }
    }
}

impl GibbsParams {
    /// Sets the temperature.
    pub fn tau(mut self, tau: f64) -> Self {
        self.tau = tau;
        self
    }

    /// Sets the number of sweeps after burn-in.
    pub fn sweeps(mut self, n: usize) -> Self {
        self.sweeps = n;
        self
    }

    /// Sets the burn-in.
    pub fn burn_in(mut self, n: usize) -> Self {
        self.burn_in = n;
        self
    }

    /// Sets the thinning interval.
    pub fn thinning(mut self, n: usize) -> Self {
        self.thinning = n;
        self
    }

    /// Sets the schedule.
    pub fn schedule(mut self, schedule: GibbsSchedule) -> Self {
        self.schedule = schedule;
        self
    }

    /// Sets whether the kept labellings are returned.
    pub fn store_samples(mut self, store: bool) -> Self {
        self.store_samples = store;
        self
    }

    /// Validates the parameters.
    pub fn check(self) -> Result<ValidGibbsParams> {
        check_temperature(self.tau)?;
        if self.thinning == 0 {
            return Err(InferError::InvalidParameter {
                name: "thinning",
                reason: "must be at least 1".into(),
            });
        }
        if self.sweeps < self.thinning {
            return Err(InferError::InvalidParameter {
                name: "sweeps",
                reason: format!(
                    "{} sweeps keep no sample at thinning {}; need sweeps ≥ thinning",
                    self.sweeps, self.thinning
                ),
            });
        }
        Ok(ValidGibbsParams(self))
    }
}

/// Checked [`GibbsParams`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidGibbsParams(GibbsParams);

impl ValidGibbsParams {
    /// The checked parameters.
    pub fn get(&self) -> &GibbsParams {
        &self.0
    }
}

/// What [`GibbsSampler::sample`] returns.
#[derive(Debug, Clone, PartialEq)]
pub struct GibbsSamples {
    /// The kept labellings, one after the other (`num_samples × N`; empty unless
    /// [`GibbsParams::store_samples`]).
    pub samples: Vec<Label>,
    /// Energy of each kept labelling.
    pub energies: Vec<f64>,
    /// Marginal estimates: the fraction of kept labellings in which site `p` has label `a`.
    pub marginals: Marginals,
    /// The chain's state after the last sweep (to continue sampling from).
    pub last: Vec<Label>,
    /// Number of kept labellings, `sweeps / thinning`.
    pub num_samples: usize,
}

impl GibbsSamples {
    /// The `k`-th kept labelling, if samples were stored.
    pub fn sample(&self, k: usize) -> Option<&[Label]> {
        let n = self.last.len();
        self.samples.get(k * n..(k + 1) * n)
    }
}

/// The uniform in `[0, 1)` of site `p` in the sweep with seed `seed`: the SplitMix64 output
/// function applied to the `(p + 1)`-th element of the Weyl sequence started at `seed`.
#[inline]
pub(crate) fn site_uniform(seed: u64, site: u64) -> f64 {
    let mut z = seed.wrapping_add(site.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Sites with at most this many labels keep their conditional energies on the stack.
const STACK_LABELS: usize = 64;

/// Draws site `p`'s label from its conditional given `labels`, with uniform `u`, by inverting
/// the CDF of `exp(−(e_a − min e)/τ)` (label order, so the draw is a pure function of `u`).
#[inline]
fn draw_site(mrf: &PairwiseMrf, p: usize, labels: &[Label], inv_tau: f64, u: f64) -> Label {
    let lp = mrf.num_labels(p);
    if lp == 1 {
        return 0;
    }
    if lp <= STACK_LABELS {
        let mut w = [0.0f64; STACK_LABELS];
        let w = &mut w[..lp];
        conditional_energies(mrf, p, labels, w);
        let min = w.iter().copied().fold(f64::INFINITY, f64::min);
        let mut total = 0.0;
        for e in w.iter_mut() {
            *e = (-(*e - min) * inv_tau).exp();
            total += *e;
        }
        let target = u * total;
        let mut cum = 0.0;
        for (a, &wa) in w.iter().enumerate() {
            cum += wa;
            if target < cum {
                return a as Label;
            }
        }
        // Only rounding in `cum` can get here: the last label with positive weight.
        return w.iter().rposition(|&wa| wa > 0.0).unwrap_or(lp - 1) as Label;
    }
    // Many labels: recompute the local energies instead of buffering them.
    let energy = |a: usize| mrf.local_energy(p, a as Label, labels);
    let min = (0..lp).map(energy).fold(f64::INFINITY, f64::min);
    let total: f64 = (0..lp).map(|a| (-(energy(a) - min) * inv_tau).exp()).sum();
    let target = u * total;
    let mut cum = 0.0;
    let mut last_positive = lp - 1;
    for a in 0..lp {
        let wa = (-(energy(a) - min) * inv_tau).exp();
        cum += wa;
        if wa > 0.0 {
            last_positive = a;
        }
        if target < cum {
            return a as Label;
        }
    }
    last_positive as Label
}

/// One sequential Gibbs sweep at temperature `tau` (sites in index order), with one `u64`
/// drawn from `rng`. The building block for callers that rebuild their model every step
/// (e.g. policy search sampling Eq. 2 at a cooling temperature).
///
/// Errors: an invalid temperature or labelling.
pub fn gibbs_sweep<R: rand::Rng + ?Sized>(
    mrf: &PairwiseMrf,
    labels: &mut [Label],
    tau: f64,
    rng: &mut R,
) -> Result<()> {
    let tau = check_temperature(tau)?;
    mrf.check_labels(labels)?;
    sequential_sweep(mrf, labels, 1.0 / tau, rng.next_u64());
    Ok(())
}

fn sequential_sweep(mrf: &PairwiseMrf, labels: &mut [Label], inv_tau: f64, seed: u64) {
    for p in 0..mrf.num_sites() {
        labels[p] = draw_site(mrf, p, labels, inv_tau, site_uniform(seed, p as u64));
    }
}

/// Greedy colouring in site order: each site takes the smallest colour none of its earlier
/// neighbours has (at most `max degree + 1` colours). Returns the classes in CSR form
/// `(offsets, sites)`, sites ascending within each class.
fn greedy_colouring(mrf: &PairwiseMrf) -> (Vec<usize>, Vec<u32>) {
    let n = mrf.num_sites();
    let mut colour = vec![u32::MAX; n];
    // `seen[c] == p` marks colour c as taken by a neighbour of p.
    let mut seen: Vec<usize> = Vec::new();
    let mut classes = 0usize;
    for p in 0..n {
        for nb in mrf.neighbors(p) {
            let c = colour[nb.site as usize];
            if c != u32::MAX {
                let c = c as usize;
                if c >= seen.len() {
                    seen.resize(c + 1, usize::MAX);
                }
                seen[c] = p;
            }
        }
        let c = (0..).find(|&c| seen.get(c) != Some(&p)).unwrap_or(0);
        colour[p] = c as u32;
        classes = classes.max(c + 1);
    }
    let mut offsets = vec![0usize; classes + 1];
    for &c in &colour {
        offsets[c as usize + 1] += 1;
    }
    for c in 0..classes {
        offsets[c + 1] += offsets[c];
    }
    let mut cursor = offsets.clone();
    let mut sites = vec![0u32; n];
    for (p, &c) in colour.iter().enumerate() {
        sites[cursor[c as usize]] = p as u32;
        cursor[c as usize] += 1;
    }
    (offsets, sites)
}

/// Below this many sites per rayon task a colour class is not split further.
const PAR_MIN_SITES: usize = 256;

/// A Gibbs sampler for one model: the parameters, the colouring (chromatic schedule) and the
/// buffers a sweep needs, so that sweeping allocates nothing.
#[derive(Debug, Clone)]
pub struct GibbsSampler<'a> {
    mrf: &'a PairwiseMrf,
    params: GibbsParams,
    inv_tau: f64,
    class_offsets: Vec<usize>,
    class_sites: Vec<u32>,
    drawn: Vec<Label>,
}

impl<'a> GibbsSampler<'a> {
    /// A sampler for `mrf` (the colouring is computed here for the chromatic schedule).
    pub fn new(mrf: &'a PairwiseMrf, params: ValidGibbsParams) -> Self {
        let params = params.0;
        let (class_offsets, class_sites) = match params.schedule {
            GibbsSchedule::Chromatic => greedy_colouring(mrf),
            GibbsSchedule::Sequential => (vec![0], Vec::new()),
        };
        Self {
            mrf,
            inv_tau: 1.0 / params.tau,
            params,
            class_offsets,
            class_sites,
            drawn: Vec::new(),
        }
    }

    /// The parameters.
    pub fn params(&self) -> &GibbsParams {
        &self.params
    }

    /// Number of colour classes of the chromatic schedule (0 for the sequential one).
    pub fn num_colours(&self) -> usize {
        self.class_offsets.len() - 1
    }

    /// Changes the temperature (for annealing schedules); `tau` must be finite and > 0.
    pub fn set_temperature(&mut self, tau: f64) -> Result<()> {
        self.params.tau = check_temperature(tau)?;
        self.inv_tau = 1.0 / tau;
        Ok(())
    }

    /// One sweep of the configured schedule over `labels`, with one `u64` drawn from `rng`.
    pub fn sweep<R: rand::Rng + ?Sized>(
        &mut self,
        labels: &mut [Label],
        rng: &mut R,
    ) -> Result<()> {
        self.mrf.check_labels(labels)?;
        self.sweep_unchecked(labels, rng.next_u64());
        Ok(())
    }

    fn sweep_unchecked(&mut self, labels: &mut [Label], seed: u64) {
        let (mrf, inv_tau) = (self.mrf, self.inv_tau);
        match self.params.schedule {
            GibbsSchedule::Sequential => sequential_sweep(mrf, labels, inv_tau, seed),
            GibbsSchedule::Chromatic => {
                for c in 0..self.num_colours() {
                    let class = &self.class_sites[self.class_offsets[c]..self.class_offsets[c + 1]];
                    // Draws read only other colours' labels, so drawing into a buffer and then
                    // writing back equals updating the class's sites one by one.
                    let frozen: &[Label] = labels;
                    class
                        .par_iter()
                        .with_min_len(PAR_MIN_SITES)
                        .map(|&p| {
                            let p = p as usize;
                            draw_site(mrf, p, frozen, inv_tau, site_uniform(seed, p as u64))
                        })
                        .collect_into_vec(&mut self.drawn);
                    for (&p, &a) in class.iter().zip(&self.drawn) {
                        labels[p as usize] = a;
                    }
                }
            }
        }
    }

    /// Runs the chain from `init` (all zeros if `None`): `burn_in` sweeps, then `sweeps` more,
    /// keeping every `thinning`-th. Errors: an invalid `init`.
    pub fn sample<R: rand::Rng + ?Sized>(
        &mut self,
        init: Option<&[Label]>,
        rng: &mut R,
    ) -> Result<GibbsSamples> {
        let mrf = self.mrf;
        let mut labels = match init {
            Some(x) => {
                mrf.check_labels(x)?;
                x.to_vec()
            }
            None => vec![0; mrf.num_sites()],
        };
        for _ in 0..self.params.burn_in {
            self.sweep_unchecked(&mut labels, rng.next_u64());
        }
        let num_samples = self.params.sweeps / self.params.thinning;
        let mut counts = vec![0u64; mrf.unary_all().len()];
        let offsets = mrf.unary_offsets();
        let mut samples = Vec::new();
        if self.params.store_samples {
            samples.reserve(num_samples * mrf.num_sites());
        }
        let mut energies = Vec::with_capacity(num_samples);
        for s in 1..=num_samples * self.params.thinning {
            self.sweep_unchecked(&mut labels, rng.next_u64());
            if s % self.params.thinning == 0 {
                for (p, &a) in labels.iter().enumerate() {
                    counts[offsets[p] + a as usize] += 1;
                }
                energies.push(mrf.energy_unchecked(&labels));
                if self.params.store_samples {
                    samples.extend_from_slice(&labels);
                }
            }
        }
        let mut marginals = Marginals::zeros(mrf);
        for p in 0..mrf.num_sites() {
            for (m, &c) in marginals
                .site_mut(p)
                .iter_mut()
                .zip(&counts[offsets[p]..offsets[p + 1]])
            {
                *m = c as f64 / num_samples as f64;
            }
        }
        Ok(GibbsSamples {
            samples,
            energies,
            marginals,
            last: labels,
            num_samples,
        })
    }
}

const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<GibbsParams>();
    send_sync::<ValidGibbsParams>();
    send_sync::<GibbsSamples>();
    send_sync::<GibbsSampler<'static>>();
};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Edge, PairwiseCost};
    use rand::SeedableRng;
    use rand::rngs::ChaCha8Rng;

    fn ring(n: u32) -> PairwiseMrf {
        PairwiseMrf::uniform(
            n as usize,
            3,
            (0..3 * n).map(|k| (k % 5) as f64 * 0.2).collect(),
            (0..n).map(|i| Edge::new(i, (i + 1) % n, 1.0)).collect(),
            PairwiseCost::Potts { lambda: 0.5 },
        )
        .unwrap()
    }

    #[test]
    fn colouring_is_proper() {
        let mrf = ring(7);
        let (offsets, sites) = greedy_colouring(&mrf);
        assert_eq!(offsets.len() - 1, 3, "an odd ring needs three colours");
        let mut colour = [0; 7];
        for c in 0..offsets.len() - 1 {
            for &p in &sites[offsets[c]..offsets[c + 1]] {
                colour[p as usize] = c;
            }
        }
        for e in mrf.edges() {
            assert_ne!(colour[e.i as usize], colour[e.j as usize]);
        }
    }

    #[test]
    fn site_uniforms_look_uniform() {
        // Mean and variance of 10^5 draws within 5 standard errors of 1/2 and 1/12.
        let n = 100_000;
        let u: Vec<f64> = (0..n).map(|p| site_uniform(0xDEAD_BEEF, p)).collect();
        assert!(u.iter().all(|&x| (0.0..1.0).contains(&x)));
        let mean = u.iter().sum::<f64>() / n as f64;
        let var = u.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n as f64;
        assert!((mean - 0.5).abs() < 5.0 * (1.0f64 / 12.0 / n as f64).sqrt());
        assert!((var - 1.0 / 12.0).abs() < 5.0 * (1.0f64 / 180.0 / n as f64).sqrt());
    }

    #[test]
    fn high_label_counts_use_the_unbuffered_path_consistently() {
        // Same conditional, same uniform: the buffered and recomputing paths agree.
        let l = STACK_LABELS as u32 + 6;
        let unary: Vec<f64> = (0..2 * l).map(|k| ((k * 37) % 11) as f64 * 0.1).collect();
        let big = PairwiseMrf::uniform(
            2,
            l,
            unary,
            vec![Edge::new(0, 1, 0.3)],
            PairwiseCost::TruncatedLinear {
                lambda: 1.0,
                truncation: 4.0,
            },
        )
        .unwrap();
        let labels = [5, 9];
        for k in 0..200 {
            let u = site_uniform(42, k);
            let a = draw_site(&big, 0, &labels, 2.0, u);
            // The label whose CDF interval contains u, computed here directly.
            let w: Vec<f64> = (0..l)
                .map(|a| (-big.local_energy(0, a, &labels) * 2.0).exp())
                .collect();
            let total: f64 = w.iter().sum();
            let mut cum = 0.0;
            let want = w
                .iter()
                .position(|&wa| {
                    cum += wa / total;
                    u < cum
                })
                .unwrap() as Label;
            assert_eq!(a, want);
        }
    }

    #[test]
    fn params_are_checked() {
        assert!(GibbsParams::default().tau(0.0).check().is_err());
        assert!(GibbsParams::default().tau(f64::NAN).check().is_err());
        assert!(GibbsParams::default().thinning(0).check().is_err());
        assert!(
            GibbsParams::default()
                .sweeps(3)
                .thinning(4)
                .check()
                .is_err()
        );
        let mrf = ring(4);
        assert!(
            gibbs_sweep(
                &mrf,
                &mut [0, 0, 0, 0],
                -1.0,
                &mut ChaCha8Rng::seed_from_u64(0)
            )
            .is_err()
        );
    }

    #[test]
    fn a_seed_reproduces_the_chain() {
        let mrf = ring(9);
        let p = GibbsParams::default()
            .sweeps(50)
            .burn_in(5)
            .schedule(GibbsSchedule::Chromatic)
            .check()
            .unwrap();
        let a = GibbsSampler::new(&mrf, p.clone())
            .sample(None, &mut ChaCha8Rng::seed_from_u64(7))
            .unwrap();
        let b = GibbsSampler::new(&mrf, p)
            .sample(None, &mut ChaCha8Rng::seed_from_u64(7))
            .unwrap();
        assert_eq!(a, b);
        assert_eq!(a.num_samples, 50);
        assert_eq!(a.sample(49).unwrap(), &a.last[..]);
    }
}
