//! What every experiment driver shares to run at scale: TOML configs, trials stored as they
//! finish (so a run resumes, and a sharded run merges), and the outcome that `mfp reproduce`
//! gathers into its report.
//!
//! # Configs
//! Every experiment's options are one serde struct (its clap flags, keys in kebab-case, unknown
//! keys refused). `--config FILE` reads a TOML file of those keys; a flag given on the command
//! line overrides the file's key ([`merge_config`]). `mfp config EXPERIMENT` prints the defaults
//! with every flag's help as a comment ([`config_template`]). A run folder's `config.toml` is
//! the effective config of the run, readable back with `--config`.
//!
//! # Trials, resume, shards
//! With `--out DIR` a driver computes each *unit* (one trial of one method, one test view…)
//! through [`RunContext::unit`], which stores the unit's result in `DIR/trials/<key>.trial`
//! the moment it is finished — atomically, postcard inside an [`rl_core::persist`] envelope
//! that records the config's fingerprint. `DIR/manifest.json` records the experiment, the
//! config and the shard.
//! - `--resume` loads the units already stored (refusing a folder whose manifest has another
//!   config, naming the first line that differs) and computes only the missing ones. Without
//!   it, a run starts afresh and removes the stored units of an earlier run in `DIR`.
//! - `--shard I/N` (`0 ≤ I < N`) computes only the trials of slice `I` ([`Shard::range`]:
//!   contiguous, sizes differing by at most one) and writes them with the manifest: a *part*,
//!   with no metrics or figures.
//! - `mfp merge --out OUT PART...` ([`merge_parts`]) checks that the parts share one
//!   experiment and config, copies their units into `OUT/trials` (two copies of one unit must
//!   agree byte for byte), and runs the driver with every unit present and nothing computed
//!   ([`RunArgs::merging`]): a missing unit is an error naming it.
//!
//! Every unit is seeded from the run's seed and its own index alone, never from the shard or
//! the thread, so a merged run's `metrics.json` and figures are byte-identical to an unsharded
//! run's (tested). Timings, which differ between machines, are kept out of `metrics.json`, in
//! `timings.json` and the report.

use std::collections::BTreeMap;
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::atomic::{AtomicUsize, Ordering};

use rl_core::persist::{self, Persist};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::commands::CliError;

/// The manifest's layout version.
pub const MANIFEST_FORMAT: u32 = 1;
/// The manifest's file name in a run folder.
pub const MANIFEST: &str = "manifest.json";
/// The folder of the stored units in a run folder.
pub const TRIALS_DIR: &str = "trials";
/// The extension of a stored unit.
pub const TRIAL_EXT: &str = "trial";
/// The folder of a run's saved models and policies.
pub const MODELS_DIR: &str = "models";
/// The extension of a saved model or policy (an [`rl_core::persist`] file).
pub const MODEL_EXT: &str = "mfpm";

/// `--out DIR`'s check before anything is written: `DIR` may be missing or a folder, not a
/// file.
pub fn check_out(out: &Path) -> Result<(), CliError> {
    if out.exists() && !out.is_dir() {
        return Err(CliError::Invalid {
            name: "--out",
            reason: format!("{} exists and is not a folder", out.display()),
        });
    }
    Ok(())
}

/// Removes the folder `dir` and everything in it, if it exists.
fn remove_dir(dir: &Path) -> Result<(), CliError> {
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(|source| CliError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    Ok(())
}

/// Removes `out/models`: what an earlier run in the folder saved, so that after a run the
/// folder holds that run's models only.
pub fn clear_models(out: &Path) -> Result<(), CliError> {
    remove_dir(&out.join(MODELS_DIR))
}

/// Saves `value` to `path` ([`persist::save`]: atomic), an error naming the file otherwise.
pub fn save_model<T: Persist>(path: &Path, value: &T) -> Result<(), CliError> {
    persist::save(path, value).map_err(|e| CliError::Run {
        path: path.to_path_buf(),
        reason: format!("cannot save the model: {e}"),
    })
}

/// `--shard I/N`: slice `I` (from 0) of `N`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Shard {
    /// Which slice, `0 ≤ index < count`.
    pub index: usize,
    /// How many slices.
    pub count: usize,
}

impl Shard {
    /// The trials of this slice of `n`: `n·I/N .. n·(I+1)/N`, so the `N` slices partition
    /// `0..n` into contiguous ranges whose sizes differ by at most one.
    pub fn range(&self, n: usize) -> Range<usize> {
        let at = |i: usize| ((n as u128 * i as u128) / self.count as u128) as usize;
        at(self.index)..at(self.index + 1)
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl FromStr for Shard {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("`{s}`: expected I/N, e.g. 0/4"))?;
        let index: usize = i
            .trim()
            .parse()
            .map_err(|_| format!("`{s}`: the slice `{i}` is not a whole number"))?;
        let count: usize = n
            .trim()
            .parse()
            .map_err(|_| format!("`{s}`: the count `{n}` is not a whole number"))?;
        if count == 0 {
            return Err(format!("`{s}`: the count must be at least 1"));
        }
        if index >= count {
            return Err(format!(
                "`{s}`: slices are numbered from 0, so I must be below N = {count}"
            ));
        }
        Ok(Shard { index, count })
    }
}

/// The run-control flags every experiment shares.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct RunArgs {
    /// Read the experiment's parameters from this TOML file (`mfp config EXPERIMENT` prints
    /// the defaults); flags given on the command line override the file's keys.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Run only slice I of N of the trials (0 ≤ I < N) and write that part to --out;
    /// `mfp merge` combines the parts.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<Shard>,
    /// Keep the finished trials stored in --out and run only the missing ones.
    #[arg(long)]
    pub resume: bool,
    /// Set by `mfp merge`: every unit must be stored; none is computed.
    #[arg(skip)]
    pub merging: bool,
    /// Set by `mfp reproduce` before it runs anything: check every experiment's arguments and
    /// stop. [`RunContext::open`], which each driver calls once its arguments are checked,
    /// then returns [`CliError::Checked`] instead of opening anything.
    #[arg(skip)]
    pub check_only: bool,
}

/// One claim of the paper next to our measurement, for `report.md` and `mfp reproduce`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Claim {
    /// Where the paper makes it ("§5.1, Figure 1").
    pub source: String,
    /// The claim, in a sentence.
    pub claim: String,
    /// What this run measured, with its numbers.
    pub measured: String,
    /// Whether the measurement supports it.
    pub verdict: Verdict,
}

/// Whether a measurement supports a claim.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// The measurement agrees, beyond noise.
    Reproduced,
    /// The measurement contradicts it, or misses the claimed level.
    NotReproduced,
    /// Within noise, or the run is too small to tell.
    Inconclusive,
}

impl fmt::Display for Verdict {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Verdict::Reproduced => "reproduced",
            Verdict::NotReproduced => "not reproduced",
            Verdict::Inconclusive => "inconclusive",
        })
    }
}

/// What an experiment driver returns.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The experiment's name (`cartpole`, `gridworld`, `gridworld-irl`, `grasp`).
    pub experiment: &'static str,
    /// The `--json` object (docs/design.md §6).
    pub json: Value,
    /// A compact summary for the terminal.
    pub summary: Value,
    /// The paper's claims next to this run's measurements (empty for a part).
    pub claims: Vec<Claim>,
    /// The figures written to `--out`, as file names (PNG first where both are written).
    pub figures: Vec<String>,
    /// False for a part of a sharded run (no metrics, figures or report).
    pub complete: bool,
}

impl Outcome {
    /// The outcome of a complete run: `summary` gets the claims as `verdict: claim` lines,
    /// for the terminal.
    pub fn complete(
        experiment: &'static str,
        json: Value,
        mut summary: Value,
        claims: Vec<Claim>,
        figures: Vec<String>,
    ) -> Outcome {
        summary["claims"] = json!(
            claims
                .iter()
                .map(|c| format!("{}: {}", c.verdict, c.claim))
                .collect::<Vec<_>>()
        );
        Outcome {
            experiment,
            json,
            summary,
            claims,
            figures,
            complete: true,
        }
    }
}

/// `DIR/manifest.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// [`MANIFEST_FORMAT`].
    pub format: u32,
    /// The experiment.
    pub experiment: String,
    /// The effective config, as TOML.
    pub config: String,
    /// [`fingerprint`] of the config.
    pub fingerprint: String,
    /// The shard, `I/N`, or `None` for a whole run.
    pub shard: Option<String>,
    /// The version of mfp that wrote it.
    pub mfp: String,
    /// The git commit of the build that wrote it (`unknown` outside a git checkout): parts of
    /// one run written by different builds may not merge into what one build computes, and
    /// `mfp merge` warns about them.
    #[serde(default)]
    pub commit: String,
}

impl Manifest {
    /// Reads `DIR/manifest.json`.
    pub fn read(dir: &Path) -> Result<Manifest, CliError> {
        let path = dir.join(MANIFEST);
        let bytes = persist::read_bounded(&path).map_err(|e| CliError::Run {
            path: path.clone(),
            reason: match e {
                persist::PersistError::Io { source, .. }
                    if source.kind() == std::io::ErrorKind::NotFound =>
                {
                    "no run manifest here: not a run folder (one that --out of an experiment or \
                     `mfp reproduce` wrote)"
                        .into()
                }
                persist::PersistError::Io { source, .. } => source.to_string(),
                other => other.to_string(),
            },
        })?;
        let m: Manifest = serde_json::from_slice(&bytes).map_err(|e| CliError::Run {
            path: path.clone(),
            reason: format!("not a run manifest: {e}"),
        })?;
        if m.format != MANIFEST_FORMAT {
            return Err(CliError::Run {
                path,
                reason: format!(
                    "manifest format {} (written by mfp {}); this build reads format \
                     {MANIFEST_FORMAT}",
                    m.format, m.mfp
                ),
            });
        }
        Ok(m)
    }
}

/// The FNV-1a 64-bit hash of the config text, in hex: stable across builds and machines.
pub fn fingerprint(config: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in config.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The first line at which two configs differ, for the error messages.
fn first_difference(a: &str, b: &str) -> String {
    let (la, lb): (Vec<&str>, Vec<&str>) = (a.lines().collect(), b.lines().collect());
    for i in 0..la.len().max(lb.len()) {
        let (x, y) = (la.get(i).copied(), lb.get(i).copied());
        if x != y {
            return format!(
                "line {}: `{}` against `{}`",
                i + 1,
                x.unwrap_or("(none)"),
                y.unwrap_or("(none)")
            );
        }
    }
    "no line differs".into()
}

/// A stored unit.
#[derive(Serialize, Deserialize)]
struct TrialFile {
    fingerprint: String,
    key: String,
    payload: Vec<u8>,
}

/// Version 2: the forward experiments' units (`crate::experiment::TrialUnit`) hold the trial's
/// last policy. The payloads are opaque to the envelope, so the version counts the layouts of
/// every driver's units: a folder stored by a build with other layouts is refused on
/// `--resume` or `mfp merge` with the envelope's version error, not a decoding error.
impl Persist for TrialFile {
    const KIND: &'static str = "mfp::TrialFile";
    const VERSION: u32 = 2;
}

/// Where a driver's units go, and which it computes (module docs).
#[derive(Debug)]
pub struct RunContext {
    dir: Option<PathBuf>,
    fingerprint: String,
    shard: Option<Shard>,
    resume: bool,
    merging: bool,
    computed: AtomicUsize,
    loaded: AtomicUsize,
}

impl RunContext {
    /// A context without storage: every unit is computed, nothing is written.
    pub fn ephemeral() -> RunContext {
        RunContext {
            dir: None,
            fingerprint: String::new(),
            shard: None,
            resume: false,
            merging: false,
            computed: AtomicUsize::new(0),
            loaded: AtomicUsize::new(0),
        }
    }

    /// Opens the run folder `out` for `experiment` with the effective `config` (TOML): checks
    /// the flags (a shard, `--resume` and merging need `--out`), refuses a manifest of another
    /// experiment or config when resuming or merging, removes stale units otherwise, and writes
    /// the manifest. Call it after every argument is checked, so bad input writes nothing.
    pub fn open(
        experiment: &str,
        config: &str,
        out: Option<&Path>,
        args: &RunArgs,
    ) -> Result<RunContext, CliError> {
        if args.check_only {
            return Err(CliError::Checked);
        }
        let Some(dir) = out else {
            for (set, name) in [
                (args.shard.is_some(), "--shard"),
                (args.resume, "--resume"),
                (args.merging, "merge"),
            ] {
                if set {
                    return Err(CliError::Invalid {
                        name,
                        reason: "needs --out DIR, the folder that holds the trials".into(),
                    });
                }
            }
            return Ok(RunContext::ephemeral());
        };
        check_out(dir)?;
        let fp = fingerprint(config);
        let manifest_path = dir.join(MANIFEST);
        if (args.resume || args.merging) && manifest_path.exists() {
            let m = Manifest::read(dir)?;
            if m.experiment != experiment || m.fingerprint != fp {
                return Err(CliError::Run {
                    path: dir.to_path_buf(),
                    reason: format!(
                        "holds a run of `{}` with another config ({}); resume with the same \
                         config, or choose another --out",
                        m.experiment,
                        first_difference(&m.config, config)
                    ),
                });
            }
        } else if !args.resume && !args.merging {
            remove_dir(&dir.join(TRIALS_DIR))?;
        }
        let manifest = Manifest {
            format: MANIFEST_FORMAT,
            experiment: experiment.to_string(),
            config: config.to_string(),
            fingerprint: fp.clone(),
            shard: if args.merging {
                None
            } else {
                args.shard.map(|s| s.to_string())
            },
            mfp: env!("CARGO_PKG_VERSION").to_string(),
            commit: env!("MFP_GIT_COMMIT").to_string(),
        };
        let text = serde_json::to_string_pretty(&manifest).unwrap_or_default();
        crate::commands::write_atomic(&manifest_path, format!("{text}\n").as_bytes())?;
        Ok(RunContext {
            dir: Some(dir.to_path_buf()),
            fingerprint: fp,
            shard: if args.merging { None } else { args.shard },
            resume: args.resume,
            merging: args.merging,
            computed: AtomicUsize::new(0),
            loaded: AtomicUsize::new(0),
        })
    }

    /// The trials of `0..n` this invocation covers: the shard's slice, or all.
    pub fn trials(&self, n: usize) -> Range<usize> {
        self.shard.map_or(0..n, |s| s.range(n))
    }

    /// Whether this invocation writes only a part (a shard): no metrics, figures or report.
    pub fn is_part(&self) -> bool {
        self.shard.is_some()
    }

    /// The shard, if any.
    pub fn shard(&self) -> Option<Shard> {
        self.shard
    }

    /// Units computed so far by this invocation.
    pub fn computed(&self) -> usize {
        self.computed.load(Ordering::Relaxed)
    }

    /// Units loaded from the run folder so far.
    pub fn loaded(&self) -> usize {
        self.loaded.load(Ordering::Relaxed)
    }

    fn unit_path(&self, dir: &Path, key: &str) -> Result<PathBuf, CliError> {
        let ok = !key.is_empty()
            && key.split('/').all(|part| {
                !part.is_empty()
                    && part != "."
                    && part != ".."
                    && part
                        .chars()
                        .all(|c| c.is_ascii_alphanumeric() || "-_.=+".contains(c))
            });
        if !ok {
            return Err(CliError::Invalid {
                name: "unit",
                reason: format!(
                    "`{key}` is not a unit key (letters, digits, `-_.=+`, parts separated by `/`)"
                ),
            });
        }
        Ok(dir.join(TRIALS_DIR).join(format!("{key}.{TRIAL_EXT}")))
    }

    /// The result of unit `key`: loaded from the run folder when resuming or merging and it is
    /// stored there, computed by `run` otherwise (and then stored atomically). Merging computes
    /// nothing: a missing unit is an error. Safe to call from many threads with distinct keys.
    pub fn unit<T, F>(&self, key: &str, run: F) -> Result<T, CliError>
    where
        T: Serialize + DeserializeOwned,
        F: FnOnce() -> Result<T, CliError>,
    {
        let Some(dir) = &self.dir else {
            self.computed.fetch_add(1, Ordering::Relaxed);
            return run();
        };
        let path = self.unit_path(dir, key)?;
        if (self.resume || self.merging) && path.exists() {
            let bad = |reason: String| CliError::Run {
                path: path.clone(),
                reason,
            };
            let file: TrialFile = persist::load(&path).map_err(|e| bad(e.to_string()))?;
            if file.fingerprint != self.fingerprint || file.key != key {
                return Err(bad(format!(
                    "holds unit `{}` of config {}, not unit `{key}` of config {}",
                    file.key, file.fingerprint, self.fingerprint
                )));
            }
            let value: T = postcard::from_bytes(&file.payload)
                .map_err(|e| bad(format!("corrupt unit: {e}")))?;
            self.loaded.fetch_add(1, Ordering::Relaxed);
            return Ok(value);
        }
        if self.merging {
            return Err(CliError::Run {
                path: dir.clone(),
                reason: format!("unit `{key}` is missing: no part holds it"),
            });
        }
        let value = run()?;
        let payload = postcard::to_stdvec(&value).map_err(|e| CliError::Run {
            path: path.clone(),
            reason: format!("cannot encode unit `{key}`: {e}"),
        })?;
        let file = TrialFile {
            fingerprint: self.fingerprint.clone(),
            key: key.to_string(),
            payload,
        };
        persist::save(&path, &file).map_err(|e| CliError::Run {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        self.computed.fetch_add(1, Ordering::Relaxed);
        Ok(value)
    }

    /// The outcome of a part: what was run, for `--json`, and how to merge it.
    pub fn part_outcome(&self, experiment: &'static str, units: usize) -> Outcome {
        let json = json!({
            "experiment": experiment,
            "part": true,
            "shard": self.shard.map(|s| s.to_string()),
            "units": units,
            "computed": self.computed(),
            "loaded": self.loaded(),
            "out": self.dir.as_ref().map(|d| d.display().to_string()),
            "merge": "mfp merge --out DIR PART...",
        });
        Outcome {
            experiment,
            summary: json.clone(),
            json,
            claims: Vec::new(),
            figures: Vec::new(),
            complete: false,
        }
    }
}

/// A config file's or a merged config's error, naming the file and, through the TOML
/// decoder's message, the key and its line.
fn config_error(path: &Path, e: impl fmt::Display) -> CliError {
    CliError::Config {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// An invalid-argument error of a run with `--config FILE`, restated as the file's key: the
/// drivers name the flag (`--trials`), which may have come from the file (`trials`). With a
/// `section` (`mfp reproduce`'s `[cartpole]`), the key is `section.key` and came from the
/// file: that command takes no experiment flags, and its presets' values are valid.
pub fn name_config_key(e: CliError, config: Option<&Path>, section: Option<&str>) -> CliError {
    match (e, config) {
        (CliError::Invalid { name, reason }, Some(path)) if name.starts_with("--") => {
            let key = &name[2..];
            let message = match section {
                Some(section) => format!("key `{section}.{key}`: {reason}"),
                None => format!(
                    "key `{key}` (flag {name}, from the file or the command line): {reason}"
                ),
            };
            CliError::Config {
                path: path.to_path_buf(),
                message,
            }
        }
        (e, _) => e,
    }
}

/// Reads a TOML file as a table (the size checked before reading).
pub fn read_toml(path: &Path) -> Result<toml::Table, CliError> {
    let bytes = persist::read_bounded(path).map_err(|e| config_error(path, e))?;
    let text = String::from_utf8(bytes).map_err(|e| config_error(path, e))?;
    text.parse::<toml::Table>()
        .map_err(|e| config_error(path, e))
}

/// `base` with the keys of `table` laid over it (tables merged key by key, other values
/// replaced), decoded back: unknown keys and invalid values are errors naming the key, from
/// the file `path`.
pub fn overlay<T: Serialize + DeserializeOwned>(
    base: &T,
    table: &toml::Table,
    path: &Path,
) -> Result<T, CliError> {
    let base = toml::Table::try_from(base).map_err(|e| config_error(path, e))?;
    let mut merged = base.clone();
    merge_tables(&mut merged, table);
    T::deserialize(merged).map_err(|e| {
        // The decoder of a table has no spans: find the key by trying the file's keys one
        // by one over the base.
        let key = locate::<T>(&base, table, &[]).unwrap_or_default();
        if key.is_empty() {
            config_error(path, e)
        } else {
            config_error(path, format!("key `{key}`: {e}"))
        }
    })
}

/// The dotted path of the first key of `table` (nested under `prefix`) that alone makes the
/// decoding of `base` with it fail.
fn locate<T: DeserializeOwned>(
    base: &toml::Table,
    table: &toml::Table,
    prefix: &[&str],
) -> Option<String> {
    for (k, v) in table {
        let mut path: Vec<&str> = prefix.to_vec();
        path.push(k);
        // `{prefix: {k: v}}` over the base.
        let mut single = toml::Table::new();
        single.insert(k.clone(), v.clone());
        for p in prefix.iter().rev() {
            let mut outer = toml::Table::new();
            outer.insert((*p).to_string(), toml::Value::Table(single));
            single = outer;
        }
        let mut merged = base.clone();
        merge_tables(&mut merged, &single);
        if T::deserialize(merged).is_err() {
            if let toml::Value::Table(t) = v
                && let Some(inner) = locate::<T>(base, t, &path)
            {
                return Some(inner);
            }
            return Some(path.join("."));
        }
    }
    None
}

fn merge_tables(into: &mut toml::Table, from: &toml::Table) {
    for (k, v) in from {
        match (into.get_mut(k), v) {
            (Some(toml::Value::Table(a)), toml::Value::Table(b)) => merge_tables(a, b),
            _ => {
                into.insert(k.clone(), v.clone());
            }
        }
    }
}

/// The options of a command run with `--config FILE`: the file's keys over the defaults, then
/// the flags given on the command line (`explicit`, clap ids in snake_case) over the file.
/// `cli` is the options as clap parsed them (defaults where no flag was given).
pub fn merge_config<T: Serialize + DeserializeOwned>(
    cli: &T,
    file: &Path,
    explicit: &[String],
) -> Result<T, CliError> {
    let mut table = read_toml(file)?;
    let explicit: Vec<String> = explicit.iter().map(|id| id.replace('_', "-")).collect();
    table.retain(|k, _| !explicit.iter().any(|e| e == k));
    overlay(cli, &table, file)
}

/// The effective config of a run as TOML (the keys of `value`, readable back with
/// `--config`), under a comment header.
pub fn config_text<T: Serialize>(header: &str, value: &T) -> String {
    let body = toml::to_string(value).unwrap_or_default();
    let mut out = String::new();
    for line in header.lines() {
        out.push_str("# ");
        out.push_str(line);
        out.push('\n');
    }
    out.push('\n');
    out.push_str(&body);
    out
}

/// The canonical config text of a run of `experiment` with options `value`: what the run
/// folder's `config.toml` holds, what the manifest records and what the fingerprint hashes.
/// It depends on the options alone (no command line, no shard, no date), so every shard of a
/// run and the unsharded run share it.
pub fn canonical_config<T: Serialize>(experiment: &str, value: &T) -> String {
    config_text(
        &format!(
            "mfp {experiment}: the effective config of this run.\nRead it back with \
             `--config FILE`; `mfp config {experiment}` lists every key with its help."
        ),
        value,
    )
}

/// `mfp config EXPERIMENT`: the defaults `value` as TOML, each key under its flag's help
/// (from `command`, the experiment's clap subcommand); keys without a value (an optional flag
/// with a computed default) are written commented out with their help.
pub fn config_template<T: Serialize>(header: &str, value: &T, command: &clap::Command) -> String {
    let table = toml::Table::try_from(value).unwrap_or_default();
    let mut help: BTreeMap<String, String> = BTreeMap::new();
    let mut order: Vec<String> = Vec::new();
    for arg in command.get_arguments() {
        let key = arg.get_id().as_str().replace('_', "-");
        let text = arg
            .get_help()
            .map(|h| h.to_string())
            .unwrap_or_default()
            .replace('\n', " ");
        help.insert(key.clone(), text);
        order.push(key);
    }
    let mut out = String::new();
    for line in header.lines() {
        out.push_str("# ");
        out.push_str(line);
        out.push('\n');
    }
    let mut written: Vec<&str> = Vec::new();
    let mut scalars = String::new();
    let mut tables = String::new();
    let mut emit = |key: &str, v: Option<&toml::Value>, help: Option<&String>| match v {
        Some(toml::Value::Table(t)) => {
            let mut one = toml::Table::new();
            one.insert(key.to_string(), toml::Value::Table(t.clone()));
            tables.push('\n');
            if let Some(h) = help {
                tables.push_str(&format!("# {h}\n"));
            }
            tables.push_str(&toml::to_string(&one).unwrap_or_default());
        }
        Some(v) => {
            scalars.push('\n');
            if let Some(h) = help {
                scalars.push_str(&format!("# {h}\n"));
            }
            scalars.push_str(&format!("{} = {v}\n", toml_key(key)));
        }
        None => {
            scalars.push('\n');
            if let Some(h) = help {
                scalars.push_str(&format!("# {h}\n"));
            }
            scalars.push_str(&format!("# {} = ...\n", toml_key(key)));
        }
    };
    // Flags of the command that are not options of the experiment.
    const NOT_CONFIG: [&str; 7] = [
        "out", "json", "config", "shard", "resume", "help", "version",
    ];
    for key in &order {
        if let Some(v) = table.get(key) {
            emit(key, Some(v), help.get(key));
            written.push(key);
        } else if !NOT_CONFIG.contains(&key.as_str()) {
            emit(key, None, help.get(key));
            written.push(key);
        }
    }
    for (k, v) in &table {
        if !written.contains(&k.as_str()) {
            emit(k, Some(v), help.get(k));
        }
    }
    out.push_str(&scalars);
    out.push_str(&tables);
    out
}

fn toml_key(k: &str) -> String {
    if !k.is_empty()
        && k.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        k.to_string()
    } else {
        format!("{k:?}")
    }
}

/// The shards of the parts of a merge (`shards`: those that name one) are slices of one
/// count `N` and cover `0..N`, checked before anything is written: a missing slice would
/// otherwise surface as a missing unit after the merge folder was filled. Parts without a
/// shard (a whole run, perhaps interrupted) are allowed beside them.
fn check_coverage(parts: &[PathBuf], shards: &[(PathBuf, String)]) -> Result<(), CliError> {
    let mut parsed: Vec<Shard> = Vec::with_capacity(shards.len());
    for (p, s) in shards {
        parsed.push(s.parse().map_err(|reason: String| CliError::Run {
            path: p.join(MANIFEST),
            reason: format!("its shard {reason}"),
        })?);
    }
    let Some(first) = parsed.first() else {
        return Ok(());
    };
    if let Some(other) = parsed.iter().find(|s| s.count != first.count) {
        return Err(CliError::Invalid {
            name: "PART",
            reason: format!(
                "the parts are slices of different counts: {first} and {other}; merge the \
                 parts of one sharding"
            ),
        });
    }
    if parsed.len() == parts.len() && parsed.len() < first.count {
        let missing: Vec<String> = (0..first.count)
            .filter(|i| !parsed.iter().any(|s| s.index == *i))
            .map(|i| format!("{i}/{}", first.count))
            .collect();
        return Err(CliError::Invalid {
            name: "PART",
            reason: format!(
                "{} missing: give every part of the run",
                if missing.len() == 1 {
                    format!("shard {} is", missing[0])
                } else {
                    format!("shards {} are", missing.join(", "))
                }
            ),
        });
    }
    Ok(())
}

/// `mfp merge --out OUT PART...` (module docs): returns the parts' shared manifest after
/// checking that they are parts of one experiment and config and copying their units into
/// `out/trials`. The caller then runs the experiment from the manifest's config with
/// [`RunArgs::merging`] set.
pub fn merge_parts(out: &Path, parts: &[PathBuf]) -> Result<Manifest, CliError> {
    let Some(first) = parts.first() else {
        return Err(CliError::Invalid {
            name: "PART",
            reason: "give at least one part folder".into(),
        });
    };
    let head = Manifest::read(first)?;
    let mut shards: Vec<(PathBuf, String)> = Vec::new();
    for p in parts {
        let m = Manifest::read(p)?;
        if m.experiment != head.experiment || m.fingerprint != head.fingerprint {
            return Err(CliError::Run {
                path: p.clone(),
                reason: format!(
                    "is a part of `{}` with another config than {} ({})",
                    m.experiment,
                    first.display(),
                    first_difference(&head.config, &m.config)
                ),
            });
        }
        if m.commit != head.commit || m.mfp != head.mfp {
            tracing::warn!(
                part = %p.display(),
                "written by mfp {} at commit {}, {} by mfp {} at commit {}: a merge of parts \
                 from different builds may differ from an unsharded run",
                m.mfp,
                m.commit,
                first.display(),
                head.mfp,
                head.commit
            );
        }
        if let Some(s) = &m.shard {
            if shards.iter().any(|(_, t)| t == s) {
                return Err(CliError::Run {
                    path: p.clone(),
                    reason: format!("shard {s} is given twice"),
                });
            }
            shards.push((p.clone(), s.clone()));
        }
    }
    check_coverage(parts, &shards)?;
    check_out(out)?;
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| CliError::Io { path, source }
    };
    for p in parts {
        let root = p.join(TRIALS_DIR);
        if !root.exists() {
            continue;
        }
        let mut stack = vec![root.clone()];
        while let Some(d) = stack.pop() {
            for entry in std::fs::read_dir(&d).map_err(io(&d))? {
                let entry = entry.map_err(io(&d))?;
                let path = entry.path();
                if path.is_dir() {
                    stack.push(path);
                    continue;
                }
                if path.extension().and_then(|e| e.to_str()) != Some(TRIAL_EXT) {
                    continue;
                }
                let rel = path.strip_prefix(&root).unwrap_or(&path);
                let target = out.join(TRIALS_DIR).join(rel);
                let bytes = persist::read_bounded(&path).map_err(|e| CliError::Run {
                    path: path.clone(),
                    reason: e.to_string(),
                })?;
                if target.exists() {
                    let have = persist::read_bounded(&target).map_err(|e| CliError::Run {
                        path: target.clone(),
                        reason: e.to_string(),
                    })?;
                    if have != bytes {
                        return Err(CliError::Run {
                            path: path.clone(),
                            reason: format!(
                                "disagrees with {} (two parts computed the unit differently)",
                                target.display()
                            ),
                        });
                    }
                    continue;
                }
                crate::commands::write_atomic(&target, &bytes)?;
            }
        }
    }
    Ok(head)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_trials() {
        for n in 0..40 {
            for count in 1..9 {
                let mut covered = Vec::new();
                for index in 0..count {
                    let r = Shard { index, count }.range(n);
                    assert!(
                        r.len() <= n / count + 1 && r.len() >= n / count,
                        "{n} {count}"
                    );
                    covered.extend(r);
                }
                assert_eq!(covered, (0..n).collect::<Vec<_>>());
            }
        }
        assert_eq!("2/5".parse::<Shard>(), Ok(Shard { index: 2, count: 5 }));
        for bad in ["5/5", "1", "a/2", "0/0", "-1/3", "1/b"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields, default, rename_all = "kebab-case")]
    struct Opts {
        trials: Option<usize>,
        eps: Vec<f64>,
        force_bound: f64,
        name: String,
    }
    impl Default for Opts {
        fn default() -> Self {
            Opts {
                trials: None,
                eps: vec![0.1],
                force_bound: 60.0,
                name: "x".into(),
            }
        }
    }

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("mfp-runs-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn configs_overlay_and_name_bad_keys() {
        let d = tmp("config");
        let f = d.join("c.toml");
        std::fs::write(&f, "trials = 3\nforce-bound = 50.0\n").unwrap();
        let cli = Opts {
            name: "cli".into(),
            force_bound: 70.0,
            ..Opts::default()
        };
        // force_bound was given on the command line: it wins over the file.
        let m = merge_config(&cli, &f, &["force_bound".into(), "name".into()]).unwrap();
        assert_eq!(m.trials, Some(3));
        assert_eq!(m.force_bound, 70.0);
        assert_eq!(m.name, "cli");
        let m = merge_config(&Opts::default(), &f, &[]).unwrap();
        assert_eq!(m.force_bound, 50.0);
        std::fs::write(&f, "trails = 3\n").unwrap();
        let e = merge_config(&Opts::default(), &f, &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("trails"), "{e}");
        std::fs::write(&f, "eps = \"big\"\n").unwrap();
        let e = merge_config(&Opts::default(), &f, &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("eps"), "{e}");
        // The effective config reads back to the same options.
        let text = config_text("header", &m);
        std::fs::write(&f, &text).unwrap();
        assert_eq!(merge_config(&Opts::default(), &f, &[]).unwrap(), m);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn units_are_stored_resumed_and_refused_across_configs() {
        let d = tmp("units");
        let args = RunArgs::default();
        let ctx = RunContext::open("toy", "a = 1\n", Some(&d), &args).unwrap();
        let v: Vec<f64> = ctx.unit("m/0", || Ok(vec![0.1, 0.2])).unwrap();
        assert_eq!(v, vec![0.1, 0.2]);
        assert_eq!((ctx.computed(), ctx.loaded()), (1, 0));
        // Resumed: loaded, not computed.
        let resume = RunArgs {
            resume: true,
            ..RunArgs::default()
        };
        let ctx = RunContext::open("toy", "a = 1\n", Some(&d), &resume).unwrap();
        let v: Vec<f64> = ctx
            .unit("m/0", || panic!("a stored unit is not recomputed"))
            .unwrap();
        assert_eq!(v, vec![0.1, 0.2]);
        assert_eq!((ctx.computed(), ctx.loaded()), (0, 1));
        // Another config: refused, naming the line.
        let e = RunContext::open("toy", "a = 2\n", Some(&d), &resume).unwrap_err();
        assert!(e.to_string().contains("a = 1"), "{e}");
        // Merging computes nothing.
        let merging = RunArgs {
            merging: true,
            ..RunArgs::default()
        };
        let ctx = RunContext::open("toy", "a = 1\n", Some(&d), &merging).unwrap();
        assert!(ctx.unit::<Vec<f64>, _>("m/1", || Ok(vec![])).is_err());
        // A fresh run removes the stored units.
        let ctx = RunContext::open("toy", "a = 1\n", Some(&d), &args).unwrap();
        assert!(!d.join(TRIALS_DIR).exists());
        assert!(ctx.unit::<u8, _>("../x", || Ok(1)).is_err());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn parts_merge_into_one_folder() {
        let d = tmp("merge");
        let (p0, p1, out) = (d.join("p0"), d.join("p1"), d.join("out"));
        for (i, p) in [&p0, &p1].into_iter().enumerate() {
            let args = RunArgs {
                shard: Some(Shard { index: i, count: 2 }),
                ..RunArgs::default()
            };
            let ctx = RunContext::open("toy", "a = 1\n", Some(p), &args).unwrap();
            for t in ctx.trials(5) {
                ctx.unit(&format!("m/{t}"), || Ok(t as u64 * 10)).unwrap();
            }
        }
        let m = merge_parts(&out, &[p0.clone(), p1.clone()]).unwrap();
        assert_eq!(m.experiment, "toy");
        let ctx = RunContext::open(
            "toy",
            &m.config,
            Some(&out),
            &RunArgs {
                merging: true,
                ..RunArgs::default()
            },
        )
        .unwrap();
        let all: Vec<u64> = (0..5)
            .map(|t| ctx.unit(&format!("m/{t}"), || Ok(0)).unwrap())
            .collect();
        assert_eq!(all, vec![0, 10, 20, 30, 40]);
        // A missing slice is refused before anything is written.
        let lone = d.join("lone");
        let err = merge_parts(&lone, std::slice::from_ref(&p1)).unwrap_err();
        assert!(err.to_string().contains("0/2 is missing"), "{err}");
        assert!(!lone.exists());
        // So are slices of different counts.
        let third = d.join("third");
        RunContext::open(
            "toy",
            "a = 1\n",
            Some(&third),
            &RunArgs {
                shard: Some(Shard { index: 1, count: 3 }),
                ..RunArgs::default()
            },
        )
        .unwrap();
        let err = merge_parts(&lone, &[p0.clone(), third]).unwrap_err();
        assert!(err.to_string().contains("different counts"), "{err}");
        assert!(!lone.exists());
        // A part of another config is refused.
        let other = d.join("other");
        RunContext::open(
            "toy",
            "a = 2\n",
            Some(&other),
            &RunArgs {
                shard: Some(Shard { index: 0, count: 2 }),
                ..RunArgs::default()
            },
        )
        .unwrap();
        assert!(merge_parts(&d.join("out2"), &[p0, other]).is_err());
        std::fs::remove_dir_all(&d).unwrap();
    }
}
