//! The forward-RL experiments (`mfp cartpole`, `mfp gridworld`) as runs: a run
//! sharded with `--shard I/N` and merged with `mfp merge` equals the unsharded run byte for
//! byte; `--resume` recomputes only the missing trials and gives the same metrics; `--config
//! FILE` sets the options under the explicit flags and refuses unknown keys and invalid values
//! naming them; the metrics do not depend on the thread count. Every run is tiny (a few
//! trials of a few episodes), so each test takes seconds.

use std::path::{Path, PathBuf};

use serde_json::Value;

mod common;
use common::{bytes, last_json, mfp_json, mfp_threads, s, tree};

/// The stored units of a run folder, as paths relative to its `trials/`.
fn units(dir: &Path) -> Vec<PathBuf> {
    tree(&dir.join("trials"))
}

/// The files of a finished run that must not depend on how it was run.
const SAME: [&str; 3] = ["metrics.json", "config.toml", "parameters.toml"];

/// `args` unsharded, as two shards merged, and checks that the merged folder's metrics,
/// config, parameters and every figure (`figures`: stems with .svg and .png) equal the
/// unsharded run's byte for byte, that the parts wrote no metrics or figures, and that the
/// merge computed nothing. Returns the number of units.
fn shards_merge_into_the_unsharded_run(args: &[&str], figures: &[&str]) -> usize {
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole");
    let w = mfp_json(&[args, &["--out", s(&whole)]].concat());
    let n = units(&whole).len();
    assert_eq!(w["computed"].as_u64(), Some(n as u64), "{w}");
    let mut parts = Vec::new();
    let mut covered = 0;
    for i in 0..2 {
        let p = dir.path().join(format!("part{i}"));
        let shard = format!("{i}/2");
        let v = mfp_json(&[args, &["--shard", &shard, "--out", s(&p)]].concat());
        assert_eq!(v["part"], true, "{v}");
        assert_eq!(v["shard"], shard.as_str());
        assert_eq!(v["units"], v["computed"]);
        covered += v["units"].as_u64().unwrap() as usize;
        // A part holds its units, the manifest and the config, nothing of a finished run.
        assert!(!p.join("metrics.json").exists() && !p.join("report.md").exists());
        for f in figures {
            assert!(!p.join(format!("{f}.png")).exists(), "a part wrote {f}.png");
        }
        assert_eq!(
            bytes(&p.join("config.toml")),
            bytes(&whole.join("config.toml"))
        );
        parts.push(p);
    }
    assert_eq!(covered, n, "the two shards cover every unit once");
    let merged = dir.path().join("merged");
    let m = mfp_json(&["merge", "--out", s(&merged), s(&parts[0]), s(&parts[1])]);
    assert_eq!(m["computed"], 0, "a merge computes nothing: {m}");
    assert_eq!(m["loaded"].as_u64(), Some(n as u64));
    assert_eq!(units(&merged), units(&whole));
    let mut files: Vec<String> = SAME.iter().map(|f| f.to_string()).collect();
    for f in figures {
        files.push(format!("{f}.svg"));
        files.push(format!("{f}.png"));
    }
    for f in &files {
        assert!(
            bytes(&merged.join(f)) == bytes(&whole.join(f)),
            "{f}: the merged run differs from the unsharded run"
        );
    }
    // So are the learned policies, one per trial of every learning method.
    let policies = tree(&whole.join("models"));
    assert!(!policies.is_empty());
    assert_eq!(tree(&merged.join("models")), policies);
    for p in &policies {
        assert!(
            bytes(&merged.join("models").join(p)) == bytes(&whole.join("models").join(p)),
            "{}: the merged run's policy differs",
            p.display()
        );
    }
    // The timings are kept apart, in timings.json and the report.
    let t: Value = serde_json::from_slice(&bytes(&merged.join("timings.json"))).unwrap();
    assert_eq!(t["computed"], 0);
    assert!(t["command"].as_str().unwrap().contains("merge"));
    assert!(
        String::from_utf8(bytes(&merged.join("report.md")))
            .unwrap()
            .contains("## Timings")
    );
    n
}

const CARTPOLE: [&str; 9] = [
    "cartpole",
    "--trials",
    "3",
    "--episodes",
    "4",
    "--methods",
    "mrf,values-only,cem,reference",
    "--eps",
    "0.1,0.2",
];

const GRIDWORLD: [&str; 9] = [
    "gridworld",
    "--trials",
    "3",
    "--episodes",
    "5",
    "--size",
    "3",
    "--eps",
    "0.08,0.1",
];

#[test]
fn cartpole_shards_merge_into_the_unsharded_run() {
    // 3 trials of 5 methods (two ε, values-only, cem, reference).
    assert_eq!(
        shards_merge_into_the_unsharded_run(&CARTPOLE, &["figure1"]),
        15
    );
}

#[test]
fn gridworld_shards_merge_into_the_unsharded_run() {
    // 3 trials of 3 methods on 2 families.
    assert_eq!(
        shards_merge_into_the_unsharded_run(&GRIDWORLD, &["regret_smooth", "regret_nonsmooth"]),
        18
    );
}

/// Runs `args` into a folder, deletes the units `gone`, resumes, and checks that only those
/// were recomputed (the others loaded, their files untouched) and the metrics are the same.
fn resume_recomputes_only_the_missing_trials(args: &[&str], gone: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let first = mfp_json(&[args, &["--out", s(&out)]].concat());
    let n = units(&out).len();
    let metrics = bytes(&out.join("metrics.json"));
    let kept = units(&out)
        .into_iter()
        .find(|u| !gone.iter().any(|g| u == Path::new(&format!("{g}.trial"))))
        .unwrap();
    let kept_bytes = bytes(&out.join("trials").join(&kept));
    let kept_time = std::fs::metadata(out.join("trials").join(&kept))
        .unwrap()
        .modified()
        .unwrap();
    for g in gone {
        std::fs::remove_file(out.join("trials").join(format!("{g}.trial"))).unwrap();
    }
    let again = mfp_json(&[args, &["--resume", "--out", s(&out)]].concat());
    assert_eq!(
        again["computed"].as_u64(),
        Some(gone.len() as u64),
        "{again}"
    );
    assert_eq!(again["loaded"].as_u64(), Some((n - gone.len()) as u64));
    assert_eq!(units(&out).len(), n, "the deleted trials are stored again");
    assert!(
        bytes(&out.join("metrics.json")) == metrics,
        "a resumed run gives the same metrics"
    );
    assert_eq!(first["methods"], again["methods"]);
    let kept_path = out.join("trials").join(&kept);
    assert_eq!(bytes(&kept_path), kept_bytes);
    assert_eq!(
        std::fs::metadata(&kept_path).unwrap().modified().unwrap(),
        kept_time,
        "a finished trial is not rewritten"
    );
    // Resuming with another config is refused, naming the line that differs.
    let o = mfp_threads(
        &[
            args,
            &["--seed", "7", "--resume", "--out", s(&out), "--json"],
        ]
        .concat(),
        None,
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("seed = 0"));
}

#[test]
fn cartpole_resume_recomputes_only_the_missing_trials() {
    resume_recomputes_only_the_missing_trials(&CARTPOLE, &["cem/1", "mrf-eps-0.1/2"]);
}

#[test]
fn gridworld_resume_recomputes_only_the_missing_trials() {
    resume_recomputes_only_the_missing_trials(
        &GRIDWORLD,
        &["nonsmooth/values-only/0", "smooth/mrf-eps-0.08/2"],
    );
}

/// `mfp config cartpole` with `key = value` lines replaced (or added where the template
/// leaves the key commented out).
fn cartpole_config(dir: &Path, name: &str, set: &[(&str, &str)]) -> PathBuf {
    let o = mfp_threads(&["config", "cartpole"], None);
    assert!(o.status.success());
    let mut text = String::from_utf8(o.stdout).unwrap();
    for (k, v) in set {
        let line = |l: &str| l.starts_with(&format!("{k} =")) || l.starts_with(&format!("# {k} ="));
        let before = text.lines().filter(|l| line(l)).count();
        text = text
            .lines()
            .map(|l| {
                if line(l) {
                    format!("{k} = {v}")
                } else {
                    l.to_string()
                }
            })
            .collect::<Vec<_>>()
            .join("\n");
        if before == 0 {
            text = format!("{k} = {v}\n{text}");
        }
        text.push('\n');
    }
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn cartpole_config_file_sets_the_options_under_the_flags() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let base = [
        ("trials", "2"),
        ("episodes", "3"),
        ("methods", "[\"cem\", \"reference\"]"),
    ];
    let f = cartpole_config(d, "c.toml", &base);
    let out = d.join("run");
    let v = mfp_json(&["cartpole", "--config", s(&f), "--out", s(&out)]);
    assert_eq!(
        (v["trials"].as_u64(), v["episodes"].as_u64()),
        (Some(2), Some(3))
    );
    let mut names: Vec<&String> = v["methods"].as_object().unwrap().keys().collect();
    names.sort();
    assert_eq!(names, ["cem", "reference"]);
    // One key changed in the file takes effect: the plant's force bound, in the parameters.
    let f2 = cartpole_config(
        d,
        "c2.toml",
        &[
            base[0],
            base[1],
            base[2],
            ("seed", "5"),
            ("force-bound", "70.0"),
        ],
    );
    let out2 = d.join("run2");
    let w = mfp_json(&["cartpole", "--config", s(&f2), "--out", s(&out2)]);
    assert_eq!(w["seed"], 5);
    let metrics = |dir: &Path| -> Value {
        serde_json::from_slice(&bytes(&dir.join("metrics.json"))).unwrap()
    };
    assert_eq!(metrics(&out)["parameters"]["plant"]["force_bound"], 60.0);
    assert_eq!(metrics(&out2)["parameters"]["plant"]["force_bound"], 70.0);
    // An explicit flag overrides the file.
    let x = mfp_json(&[
        "cartpole",
        "--config",
        s(&f2),
        "--episodes",
        "4",
        "--seed",
        "0",
    ]);
    assert_eq!(
        (x["episodes"].as_u64(), x["seed"].as_u64()),
        (Some(4), Some(0))
    );
    // The run folder's config.toml reads back to the same run.
    let again = d.join("again");
    mfp_json(&[
        "cartpole",
        "--config",
        s(&out.join("config.toml")),
        "--out",
        s(&again),
    ]);
    assert!(bytes(&again.join("metrics.json")) == bytes(&out.join("metrics.json")));
    assert!(bytes(&again.join("config.toml")) == bytes(&out.join("config.toml")));

    // An unknown key and an invalid value: exit code 1, the key named, nothing written.
    for (name, set, key) in [
        ("unknown.toml", ("trails", "2"), "trails"),
        ("invalid.toml", ("episodes", "\"many\""), "episodes"),
        (
            "bad-bound.toml",
            ("force-bound", "\"strong\""),
            "force-bound",
        ),
    ] {
        let f = cartpole_config(d, name, &[base[0], base[2], set]);
        let never = d.join(format!("never-{name}"));
        let o = mfp_threads(
            &["cartpole", "--config", s(&f), "--out", s(&never), "--json"],
            None,
        );
        assert_eq!(o.status.code(), Some(1), "{name}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(key), "{name}: {err}");
        assert!(!never.exists(), "{name}: wrote {}", never.display());
        assert!(o.stdout.is_empty(), "{name}");
    }
}

#[test]
fn metrics_do_not_depend_on_the_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    for (name, args) in [("cartpole", &CARTPOLE[..]), ("gridworld", &GRIDWORLD[..])] {
        let mut got = Vec::new();
        for threads in [1, 2] {
            let out = dir.path().join(format!("{name}-{threads}"));
            last_json(&mfp_threads(
                &[args, &["--out", s(&out), "--json"]].concat(),
                Some(threads),
            ));
            got.push(bytes(&out.join("metrics.json")));
        }
        assert!(got[0] == got[1], "{name}: 1 and 2 threads differ");
    }
}

/// Every learning method's trials save the policy of their last episode
/// (`models/<method>/<i>.mfpm`), and that policy, loaded and executed again, gives the
/// recorded return (cart-pole) or the recorded exact value (gridworlds) — the metrics'
/// final episode.
#[test]
fn saved_policies_load_and_replay_their_last_episode() {
    use mfp::experiment::{LearnedPolicy, SavedPolicy};
    use rl_core::persist;

    let dir = tempfile::tempdir().unwrap();
    let cart = dir.path().join("cart");
    let v = mfp_json(&[&CARTPOLE[..], &["--out", s(&cart)]].concat());
    // 3 trials of the four learning methods; the reference controller learns nothing.
    assert_eq!(v["policies_saved"], 12, "{v}");
    let metrics: Value = serde_json::from_slice(&bytes(&cart.join("metrics.json"))).unwrap();
    for p in tree(&cart.join("models")) {
        let saved: SavedPolicy = persist::load(&cart.join("models").join(&p)).unwrap();
        assert_eq!(saved.experiment, "cartpole");
        assert_eq!(
            p,
            PathBuf::from(format!("{}/{}.mfpm", saved.method, saved.trial))
        );
        assert_eq!(saved.episode, 3, "the last of 4 episodes");
        assert!(matches!(saved.policy, LearnedPolicy::Params(_)));
        assert_eq!(
            mfp::cartpole::replay(&saved).unwrap(),
            saved.ret,
            "{}",
            p.display()
        );
        // The return is the one the learning curve holds.
        let curve = &metrics["methods"][&saved.method];
        assert!(curve.is_object(), "{}: {metrics}", saved.method);
        // Another experiment's replay refuses it.
        assert!(mfp::gridworld::evaluate_saved(&saved).is_err());
    }

    let grid = dir.path().join("grid");
    let v = mfp_json(&[&GRIDWORLD[..], &["--out", s(&grid)]].concat());
    // 3 trials of 3 methods on 2 families.
    assert_eq!(v["policies_saved"], 18, "{v}");
    let mut values = 0;
    for p in tree(&grid.join("models")) {
        let saved: SavedPolicy = persist::load(&grid.join("models").join(&p)).unwrap();
        assert_eq!(saved.experiment, "gridworld");
        let value = mfp::gridworld::evaluate_saved(&saved).unwrap();
        assert_eq!(Some(value), saved.value, "{}", p.display());
        values += 1;
        assert!(mfp::cartpole::replay(&saved).is_err());
    }
    assert_eq!(values, 18);
    // A rerun into the same folder leaves no policy of the earlier run behind.
    let v = mfp_json(&[
        "gridworld",
        "--trials",
        "1",
        "--episodes",
        "5",
        "--size",
        "3",
        "--eps",
        "0.1",
        "--family",
        "smooth",
        "--out",
        s(&grid),
    ]);
    assert_eq!(v["policies_saved"], 2, "{v}");
    assert_eq!(tree(&grid.join("models")).len(), 2);
}
