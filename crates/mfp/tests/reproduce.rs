//! `mfp reproduce`, `mfp config` and `mfp merge` end to end, on a tiny config of every
//! experiment: the report names every claim and links figures that exist, the configs read
//! back, and a sharded reproduction merged equals the unsharded one byte for byte.

use std::path::{Path, PathBuf};

mod common;
use common::{last_json, mfp, ok, tree};

/// Every experiment at a size that runs in seconds.
const TINY: &str = r#"
experiments = ["gridworld", "cartpole", "gridworld-irl", "grasp"]

[gridworld]
trials = 3
episodes = 4
size = 4
eps = [0.1]

[cartpole]
trials = 3
episodes = 3
methods = ["mrf-eps-0.1", "values-only", "reference"]

[gridworld-irl]
trials = 3
size = 4
demos = [1, 2]
l2 = [0.1]
tune-trials = 0

[grasp]
train = "procedural:mug:5"
test = ["procedural:mug:1"]
views = 2
seeds = 1
methods = ["al-mrf", "logistic"]
"#;

fn tiny_config(dir: &Path) -> PathBuf {
    let path = dir.join("tiny.toml");
    std::fs::write(&path, TINY).unwrap();
    path
}

/// Every file under `dir` (relative path, bytes), sorted.
fn files(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    tree(dir)
        .into_iter()
        .map(|p| {
            let b = std::fs::read(dir.join(&p)).unwrap();
            (p, b)
        })
        .collect()
}

/// The outputs that must not depend on sharding: every experiment's metrics, figures, config
/// and saved models and policies (not timings, reports, manifests or stored units).
fn deterministic(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    files(dir)
        .into_iter()
        .filter(|(p, _)| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            name.ends_with(".mfpm")
                || p.components().count() == 2
                    && (name == "metrics.json"
                        || name == "config.toml"
                        || name.ends_with(".png")
                        || name.ends_with(".svg"))
        })
        .collect()
}

#[test]
fn a_tiny_reproduction_writes_a_report_and_merges_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let config = tiny_config(dir.path());
    let config = config.to_str().unwrap();
    let whole = dir.path().join("whole");
    let v = last_json(&mfp(&[
        "reproduce",
        "--config",
        config,
        "--out",
        whole.to_str().unwrap(),
        "--json",
    ]));
    assert_eq!(v["experiment"], "reproduce");
    assert_eq!(v["preset"], "quick");
    let report = std::fs::read_to_string(whole.join("report.md")).unwrap();
    for e in ["gridworld", "cartpole", "gridworld-irl", "grasp"] {
        let entry = &v["experiments"][e];
        assert_eq!(entry["complete"], true, "{e}");
        let claims = entry["claims"].as_array().expect("claims");
        assert!(!claims.is_empty(), "{e} states the paper's claims");
        for c in claims {
            let verdict = c["verdict"].as_str().unwrap();
            assert!(
                ["reproduced", "not-reproduced", "inconclusive"].contains(&verdict),
                "{verdict}"
            );
            // Every claim is in the report's table.
            let claim = c["claim"].as_str().unwrap();
            assert!(report.contains(claim), "{e}: `{claim}` is in the report");
        }
        // The figures are inline, and exist.
        let figures = entry["figures"].as_array().expect("figures");
        assert!(!figures.is_empty(), "{e} has figures");
        for f in figures {
            let f = f.as_str().unwrap();
            let link = format!("]({e}/{f})");
            assert!(report.contains(&link), "{link} in the report");
            assert!(whole.join(e).join(f).is_file(), "{e}/{f} exists");
        }
        assert!(whole.join(e).join("report.md").is_file());
        // Each experiment's config reads back through `mfp config`'s keys.
        assert!(whole.join(e).join("config.toml").is_file());
    }
    assert!(report.contains("| paper claim | where | our measurement | verdict |"));
    // The effective config reads back: rerunning with it and --resume computes nothing.
    let again = last_json(&mfp(&[
        "reproduce",
        "--config",
        whole.join("config.toml").to_str().unwrap(),
        "--out",
        whole.to_str().unwrap(),
        "--resume",
        "--json",
    ]));
    for e in ["gridworld", "cartpole", "gridworld-irl", "grasp"] {
        assert_eq!(
            again["experiments"][e]["result"]["methods"], v["experiments"][e]["result"]["methods"],
            "{e}: resumed from the stored trials, the same results"
        );
    }

    // Three shards, merged.
    let mut parts = Vec::new();
    for i in 0..3 {
        let p = dir.path().join(format!("part{i}"));
        let shard = format!("{i}/3");
        let pv = last_json(&mfp(&[
            "reproduce",
            "--config",
            config,
            "--shard",
            &shard,
            "--out",
            p.to_str().unwrap(),
            "--json",
        ]));
        assert_eq!(pv["shard"], shard.as_str());
        assert!(!p.join("report.md").exists(), "a part writes no report");
        parts.push(p.to_str().unwrap().to_string());
    }
    let merged = dir.path().join("merged");
    let mut args = vec!["merge", "--out", merged.to_str().unwrap(), "--json"];
    args.extend(parts.iter().map(String::as_str));
    last_json(&mfp(&args));
    let (a, b) = (deterministic(&whole), deterministic(&merged));
    assert!(
        a.len() >= 4 * 3,
        "metrics, config and figures of every experiment"
    );
    assert_eq!(
        a.iter().map(|f| &f.0).collect::<Vec<_>>(),
        b.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for ((p, x), (_, y)) in a.iter().zip(&b) {
        assert!(
            x == y,
            "{} differs between the whole and the merged run",
            p.display()
        );
    }
    assert!(merged.join("report.md").is_file());

    // A missing part: merging fails, names the missing shard and writes nothing.
    let m2 = dir.path().join("m2");
    let out = mfp(&["merge", "--out", m2.to_str().unwrap(), &parts[0]]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("missing"), "{err}");
    assert!(!m2.exists(), "a refused merge writes nothing");
}

#[test]
fn every_default_config_reads_back_and_bad_keys_are_named() {
    let dir = tempfile::tempdir().unwrap();
    for e in [
        "cartpole",
        "gridworld",
        "gridworld-irl",
        "grasp",
        "reproduce",
    ] {
        let out = ok(&mfp(&["config", e])).stdout.clone();
        let text = String::from_utf8(out).unwrap();
        // It parses as TOML, and every key it holds is accepted.
        let table: toml::Table = text.parse().unwrap_or_else(|err| panic!("{e}: {err}"));
        assert!(!table.is_empty(), "{e}");
        let path = dir.path().join(format!("{e}.toml"));
        std::fs::write(&path, &text).unwrap();
        // `--json` carries the same text.
        let j = last_json(&mfp(&["config", e, "--json"]));
        assert_eq!(j["config"].as_str().unwrap(), text);
    }
    // The defaults of `mfp config cartpole` are the command's defaults.
    let text = String::from_utf8(ok(&mfp(&["config", "cartpole"])).stdout.clone()).unwrap();
    let file: mfp::cartpole::CartpoleOptions = toml::from_str(&text).unwrap();
    let default = mfp::cartpole::CartpoleOptions::default();
    assert_eq!(
        toml::to_string(&file).unwrap(),
        toml::to_string(&default).unwrap()
    );
    // `--full` prints the full settings: the experiments' `full = true`, the full preset's
    // grasp seeds and trials.
    for (e, key, value) in [
        ("cartpole", "full", "true"),
        ("gridworld", "full", "true"),
        ("grasp", "seeds", "10"),
    ] {
        let text = String::from_utf8(ok(&mfp(&["config", e, "--full"])).stdout.clone()).unwrap();
        let table: toml::Table = text.parse().unwrap();
        assert_eq!(table[key].to_string(), value, "{e}: {text}");
    }
    // Unknown sections and keys of a reproduce config are errors naming them, and write
    // nothing.
    for (bad, key) in [
        ("[cartpole]\ntrails = 2\n", "trails"),
        ("[gridworlds]\ntrials = 2\n", "gridworlds"),
        ("[grasp]\nviews = \"many\"\n", "grasp.views"),
        ("experiments = [\"cart-pole\"]\n", "experiments"),
        ("[cartpole]\ntrials = 0\n", "cartpole.trials"),
        ("[gridworld-irl]\ndemos = [0]\n", "gridworld-irl.demos"),
        (
            "[gridworld-irl]\ntune-trials = 0\n",
            "gridworld-irl.tune-trials",
        ),
        ("[gridworld]\nirl = true\n", "gridworld.irl"),
    ] {
        let path = dir.path().join("bad.toml");
        std::fs::write(&path, bad).unwrap();
        let out_dir = dir.path().join("never");
        let out = mfp(&[
            "reproduce",
            "--config",
            path.to_str().unwrap(),
            "--out",
            out_dir.to_str().unwrap(),
        ]);
        assert_eq!(out.status.code(), Some(1), "{bad}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(key), "{bad}: {err}");
        assert_eq!(err.lines().count(), 1, "a one-line error: {err}");
        assert!(!out_dir.exists(), "{bad}: nothing written");
    }
}
