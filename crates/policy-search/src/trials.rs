//! Independent trials in parallel and the learning-curve statistics of the experiments
//! (paper §5.1, Figure 1: average reward per time step against episodes, averaged over
//! independent trials, with standard errors).
//!
//! # Trials
//!
//! Trial `i` of a run seeded by `seed` is seeded by `rl_core::episode_seed(seed, i)` (the same
//! mixer that derives episode seeds from a trial seed, so neighbouring trials get unrelated
//! streams). A trial runs sequentially on one thread; trials run in parallel on the current
//! rayon pool ([`run_parallel`], [`run_trials`]); results come back in trial order. Since no
//! state is shared between trials and nothing is summed across threads, a run is
//! bit-identical whatever the number of threads (tested with pools of 1 and 2 threads).
//! When several trials fail, the error of the lowest-numbered one is returned, so errors are
//! reproducible too.
//!
//! # Statistics
//!
//! A [`LearningCurve`] is built from `n` per-trial series of equal length `E` (usually the
//! reward per step of the executed policy, episode by episode). With `y_{t,k}` the value of
//! trial `t` at episode `k`:
//!
//! ```text
//! mean_k   = (1/n) Σ_t y_{t,k}
//! stderr_k = s_k / √n,   s_k² = (1/(n−1)) Σ_t (y_{t,k} − mean_k)²      (stderr = 0 when n = 1)
//! ```
//!
//! - **Area under the curve** ([`LearningCurve::auc`]): per trial, the mean of its series over
//!   the episodes, `A_t = (1/E) Σ_k y_{t,k}` (so it is in the units of the curve, and a curve
//!   that is 0.5 everywhere has AUC 0.5); reported as the mean ± standard error of the `A_t`
//!   across trials, which accounts for the correlation of a trial's episodes (the standard
//!   errors of the curve cannot be combined into it).
//! - **Episodes to reach a level** ([`LearningCurve::episodes_to_reach`]): per trial, the first
//!   episode count `k + 1` (episodes executed) at which the trailing mean over the last
//!   `window` episodes, `(1/w) Σ_{j=k−w+1}^{k} y_{t,j}`, is `≥ level`; only full windows count
//!   (`k ≥ w − 1`), so one lucky episode does not reach a level. Trials that never reach it are
//!   counted apart, and the mean ± standard error is over the trials that do (a censored
//!   statistic: compare the counts too).
//! - **Smoothing for plots** ([`moving_average`], [`LearningCurve::smoothed`]): a trailing
//!   moving average over `window` episodes, over the available ones at the start, so the
//!   smoothed curve has the same length and never uses future episodes.

use rayon::prelude::*;
use serde::Serialize;
use std::sync::atomic::{AtomicUsize, Ordering};

use crate::error::SearchError;
use crate::observer::{EpisodeRecord, FnObserver};
use crate::task::{ContinuousSearch, ContinuousTask};

/// Runs `trials` independent trials in parallel on the current rayon pool: trial `i` is
/// `f(i, rl_core::episode_seed(seed, i))`. Returns the trials' records in trial order, or the
/// error of the lowest-numbered failing trial (module docs).
pub fn run_parallel<F>(
    trials: usize,
    seed: u64,
    f: F,
) -> Result<Vec<Vec<EpisodeRecord>>, SearchError>
where
    F: Fn(usize, u64) -> Result<Vec<EpisodeRecord>, SearchError> + Sync,
{
    let results: Vec<Result<Vec<EpisodeRecord>, SearchError>> = (0..trials)
        .into_par_iter()
        .map(|i| f(i, rl_core::episode_seed(seed, i as u64)))
        .collect();
    results.into_iter().collect()
}

/// Runs `trials` trials of `episodes` episodes of `method` on `task` in parallel
/// ([`run_parallel`]).
///
/// `progress(n)` is called after every finished *episode* with `n` the number of episodes
/// finished so far over all trials (from 1 to `trials · episodes`). Calls come from the worker
/// threads, so two of them may arrive out of order: a progress bar should keep the largest `n`
/// it has seen (or ignore the argument and count calls).
pub fn run_trials(
    method: &dyn ContinuousSearch,
    task: &dyn ContinuousTask,
    trials: usize,
    episodes: usize,
    seed: u64,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Vec<Vec<EpisodeRecord>>, SearchError> {
    let done = AtomicUsize::new(0);
    run_parallel(trials, seed, |_, trial_seed| {
        let mut observer = FnObserver(|_: &EpisodeRecord| {
            progress(done.fetch_add(1, Ordering::Relaxed) + 1);
        });
        method.run_trial(task, episodes, trial_seed, &mut observer)
    })
}

/// The reward per step of every episode of every trial: the series of Figure 1.
pub fn reward_per_step_series(trials: &[Vec<EpisodeRecord>]) -> Vec<Vec<f64>> {
    trials
        .iter()
        .map(|t| t.iter().map(|r| r.reward_per_step).collect())
        .collect()
}

/// A mean over trials and its standard error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MeanStderr {
    /// The mean.
    pub mean: f64,
    /// Sample standard deviation over `√n` (0 when `n ≤ 1`).
    pub stderr: f64,
    /// Number of values averaged.
    pub n: usize,
}

impl MeanStderr {
    /// Mean and standard error of `values` (mean 0 and stderr 0 when empty; see `n`).
    pub fn of(values: &[f64]) -> Self {
        let n = values.len();
        if n == 0 {
            return MeanStderr {
                mean: 0.0,
                stderr: 0.0,
                n,
            };
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        let stderr = if n > 1 {
            let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            (var / n as f64).sqrt()
        } else {
            0.0
        };
        MeanStderr { mean, stderr, n }
    }
}

/// Episodes needed to reach a reward level, over trials ([`LearningCurve::episodes_to_reach`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReachSummary {
    /// The level.
    pub level: f64,
    /// The window of the trailing mean.
    pub window: usize,
    /// Per trial: the episode count at which the level was first reached, or `None`.
    pub per_trial: Vec<Option<usize>>,
    /// Mean ± standard error of the episode count over the trials that reach the level
    /// (`n` of them).
    pub reached: MeanStderr,
    /// Trials that never reach the level.
    pub never: usize,
}

/// Mean ± standard error of per-trial series, episode by episode (module docs).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LearningCurve {
    /// Episode indices `0..E`.
    pub episodes: Vec<usize>,
    /// Mean over trials at every episode.
    pub mean: Vec<f64>,
    /// Standard error of the mean at every episode.
    pub stderr: Vec<f64>,
    /// The per-trial series, kept for the per-trial statistics.
    #[serde(skip)]
    series: Vec<Vec<f64>>,
}

impl LearningCurve {
    /// The curve of per-trial series of equal length (module docs).
    ///
    /// Errors: no trial, series of different lengths, or a non-finite value.
    pub fn from_trials(series: &[Vec<f64>]) -> Result<Self, SearchError> {
        let Some(first) = series.first() else {
            return Err(SearchError::param(
                "trials",
                0,
                "a learning curve needs at least one trial",
            ));
        };
        let len = first.len();
        for (t, s) in series.iter().enumerate() {
            if s.len() != len {
                return Err(SearchError::len("episodes in every trial", len, s.len()));
            }
            if let Some(k) = s.iter().position(|v| !v.is_finite()) {
                return Err(SearchError::NonFinite {
                    what: "learning-curve value",
                    at: format!("trial {t}, episode {k}"),
                    value: s[k],
                });
            }
        }
        let mut column = vec![0.0; series.len()];
        let mut mean = Vec::with_capacity(len);
        let mut stderr = Vec::with_capacity(len);
        for k in 0..len {
            for (c, s) in column.iter_mut().zip(series) {
                *c = s[k];
            }
            let m = MeanStderr::of(&column);
            mean.push(m.mean);
            stderr.push(m.stderr);
        }
        Ok(LearningCurve {
            episodes: (0..len).collect(),
            mean,
            stderr,
            series: series.to_vec(),
        })
    }

    /// The curve of the reward per step of the executed policies ([`reward_per_step_series`]).
    pub fn from_records(trials: &[Vec<EpisodeRecord>]) -> Result<Self, SearchError> {
        Self::from_trials(&reward_per_step_series(trials))
    }

    /// Number of trials.
    pub fn trials(&self) -> usize {
        self.series.len()
    }

    /// Number of episodes.
    pub fn len(&self) -> usize {
        self.episodes.len()
    }

    /// Whether the curve has no episode.
    pub fn is_empty(&self) -> bool {
        self.episodes.is_empty()
    }

    /// The per-trial series.
    pub fn series(&self) -> &[Vec<f64>] {
        &self.series
    }

    /// Area under the curve: mean ± standard error over trials of each trial's mean over the
    /// episodes (module docs). Errors on a curve without episodes.
    pub fn auc(&self) -> Result<MeanStderr, SearchError> {
        self.window_mean(0, self.len())
    }

    /// Mean ± standard error over trials of each trial's mean over the last `last` episodes
    /// (the end-of-budget level). Errors when `last` is 0 or exceeds the episodes.
    pub fn final_mean(&self, last: usize) -> Result<MeanStderr, SearchError> {
        if last == 0 || last > self.len() {
            return Err(SearchError::param(
                "last",
                last,
                "must be between 1 and the number of episodes",
            ));
        }
        self.window_mean(self.len() - last, self.len())
    }

    fn window_mean(&self, from: usize, to: usize) -> Result<MeanStderr, SearchError> {
        if from >= to {
            return Err(SearchError::param(
                "episodes",
                to - from,
                "an average over episodes needs at least one",
            ));
        }
        let per_trial: Vec<f64> = self
            .series
            .iter()
            .map(|s| s[from..to].iter().sum::<f64>() / (to - from) as f64)
            .collect();
        Ok(MeanStderr::of(&per_trial))
    }

    /// Episodes needed by each trial for its trailing mean over `window` episodes to reach
    /// `level` (module docs). Errors when `window` is 0 or `level` is not finite.
    pub fn episodes_to_reach(
        &self,
        level: f64,
        window: usize,
    ) -> Result<ReachSummary, SearchError> {
        if window == 0 {
            return Err(SearchError::param("window", window, "must be at least 1"));
        }
        if !level.is_finite() {
            return Err(SearchError::NonFinite {
                what: "reward level",
                at: "episodes_to_reach".to_string(),
                value: level,
            });
        }
        let per_trial: Vec<Option<usize>> = self
            .series
            .iter()
            .map(|s| first_reach(s, level, window))
            .collect();
        let counts: Vec<f64> = per_trial.iter().flatten().map(|&k| k as f64).collect();
        Ok(ReachSummary {
            level,
            window,
            never: per_trial.len() - counts.len(),
            reached: MeanStderr::of(&counts),
            per_trial,
        })
    }

    /// The curve with its mean and standard error smoothed by [`moving_average`] (for plots
    /// only: the statistics above use the raw series). Errors when `window` is 0.
    pub fn smoothed(&self, window: usize) -> Result<LearningCurve, SearchError> {
        Ok(LearningCurve {
            episodes: self.episodes.clone(),
            mean: moving_average(&self.mean, window)?,
            stderr: moving_average(&self.stderr, window)?,
            series: self.series.clone(),
        })
    }
}

/// First episode count `k + 1` whose trailing mean over `window` episodes is `≥ level`.
fn first_reach(series: &[f64], level: f64, window: usize) -> Option<usize> {
    if series.len() < window {
        return None;
    }
    // Sums over a sliding window drift; recomputing each window keeps the comparison exact
    // for the short series of the experiments.
    (window - 1..series.len())
        .find(|&k| series[k + 1 - window..=k].iter().sum::<f64>() / window as f64 >= level)
        .map(|k| k + 1)
}

/// Trailing moving average: entry `k` is the mean of `values[k+1−w ..= k]`, over the available
/// entries when `k < w − 1` (module docs). Errors when `window` is 0.
pub fn moving_average(values: &[f64], window: usize) -> Result<Vec<f64>, SearchError> {
    if window == 0 {
        return Err(SearchError::param("window", window, "must be at least 1"));
    }
    Ok((0..values.len())
        .map(|k| {
            let from = (k + 1).saturating_sub(window);
            values[from..=k].iter().sum::<f64>() / (k + 1 - from) as f64
        })
        .collect())
}
