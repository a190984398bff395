//! `mfp gridworld --irl` as a run: sharded parts merged equal the unsharded run byte
//! for byte, `--resume` recomputes only what is missing, and the saved models plan again the
//! policies whose values the run reported. Tiny configs (4 × 4 grids, a few trials), so each
//! test takes seconds.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use mfp::gridworld_irl::{self, SavedIrlModel};
use rl_core::persist;
use serde_json::Value;

/// The tiny run every test uses: 3 trials (so two shards split them 1 + 2), both families,
/// one tuning trial over the default L2 grid.
const TINY: [&str; 10] = [
    "gridworld",
    "--irl",
    "--trials",
    "3",
    "--size",
    "4",
    "--demos",
    "2,1",
    "--tune-trials",
    "1",
];

mod common;
use common::{bytes, json_file as json, ok};

/// `mfp ARGS`, which must succeed.
fn mfp(args: &[&str]) -> Output {
    ok(&common::mfp(args)).clone()
}

fn tiny(out: &Path, extra: &[&str]) -> Output {
    let mut args: Vec<&str> = TINY.to_vec();
    args.extend(["--out", out.to_str().unwrap()]);
    args.extend(extra);
    mfp(&args)
}

/// The unsharded run, shared by the tests that only read it.
fn whole() -> &'static Path {
    static DIR: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    let (_, out) = DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("whole");
        tiny(&out, &[]);
        (dir, out)
    });
    out
}

/// The files of a complete run that must not depend on how it was run.
fn deterministic_files() -> Vec<String> {
    let mut files: Vec<String> = [
        "metrics.json",
        "config.toml",
        "parameters.toml",
        "irl_smooth.png",
        "irl_smooth.svg",
        "irl_nonsmooth.png",
        "irl_nonsmooth.svg",
    ]
    .map(String::from)
    .to_vec();
    for family in ["smooth", "nonsmooth"] {
        for method in gridworld_irl::METHODS {
            files.push(format!("models/{family}/{}.mfpm", method.name()));
        }
    }
    files
}

#[test]
fn shards_merged_equal_the_unsharded_run_byte_for_byte() {
    let whole = whole();
    let dir = tempfile::tempdir().unwrap();
    let (p0, p1, merged) = (
        dir.path().join("p0"),
        dir.path().join("p1"),
        dir.path().join("merged"),
    );
    for (p, shard) in [(&p0, "0/2"), (&p1, "1/2")] {
        let o = tiny(p, &["--shard", shard, "--json"]);
        let v: Value =
            serde_json::from_str(String::from_utf8_lossy(&o.stdout).lines().last().unwrap())
                .unwrap();
        assert_eq!(v["part"], true, "{shard}");
        assert_eq!(v["shard"], shard);
        // A part holds its units and the manifest, nothing else.
        for f in ["metrics.json", "report.md", "irl_smooth.png", "models"] {
            assert!(!p.join(f).exists(), "part {shard} wrote {f}");
        }
    }
    // Slice 0 of 3 trials is trial 0, slice 1 trials 1 and 2; every shard has the tuning.
    for family in ["smooth", "nonsmooth"] {
        let unit = |p: &Path, key: &str| p.join(format!("trials/{family}/{key}.trial"));
        assert!(unit(&p0, "trial/0").exists() && !unit(&p0, "trial/1").exists());
        assert!(unit(&p1, "trial/1").exists() && unit(&p1, "trial/2").exists());
        assert!(!unit(&p1, "trial/0").exists());
        assert_eq!(bytes(&unit(&p0, "tune/0")), bytes(&unit(&p1, "tune/0")));
    }
    mfp(&[
        "merge",
        "--out",
        merged.to_str().unwrap(),
        p0.to_str().unwrap(),
        p1.to_str().unwrap(),
    ]);
    for f in deterministic_files() {
        assert!(
            bytes(&whole.join(&f)) == bytes(&merged.join(&f)),
            "{f} differs between the merged and the unsharded run"
        );
    }
    assert!(merged.join("report.md").exists());
    assert!(merged.join("timings.json").exists());
    // The merge computed nothing.
    let t = json(&merged.join("timings.json"));
    assert_eq!(t["computed"], 0, "{t}");
}

#[test]
fn resume_recomputes_only_the_missing_trial() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    tiny(&out, &[]);
    let before = bytes(&out.join("metrics.json"));
    let first = json(&out.join("timings.json"));
    // 2 families × (1 tuning + 3 measured trials).
    assert_eq!(
        (first["computed"].as_u64(), first["loaded"].as_u64()),
        (Some(8), Some(0))
    );
    let gone = out.join("trials/smooth/trial/1.trial");
    let kept = out.join("trials/nonsmooth/trial/2.trial");
    let kept_bytes = bytes(&kept);
    std::fs::remove_file(&gone).unwrap();
    // Resumed from the run's own config.toml (it reads back to the same options).
    let config = out.join("config.toml");
    mfp(&[
        "gridworld",
        "--irl",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--resume",
    ]);
    let t = json(&out.join("timings.json"));
    assert_eq!(
        (t["computed"].as_u64(), t["loaded"].as_u64()),
        (Some(1), Some(7)),
        "{t}"
    );
    assert!(gone.exists(), "the missing trial is stored again");
    assert_eq!(
        bytes(&kept),
        kept_bytes,
        "a finished trial is not rewritten"
    );
    assert!(
        bytes(&out.join("metrics.json")) == before,
        "the resumed run's metrics.json differs"
    );
    // Resuming with another config is refused, naming the difference.
    let o = Command::new(env!("CARGO_BIN_EXE_mfp"))
        .args([
            "gridworld",
            "--irl",
            "--trials",
            "4",
            "--size",
            "4",
            "--out",
            out.to_str().unwrap(),
            "--resume",
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("another config"));
}

#[test]
fn saved_models_plan_the_reported_values() {
    let whole = whole();
    let metrics = json(&whole.join("metrics.json"));
    let demos: Vec<u64> = metrics["demos"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_u64().unwrap())
        .collect();
    assert_eq!(demos, vec![1, 2]);
    for family in ["smooth", "nonsmooth"] {
        for method in gridworld_irl::METHODS {
            let name = method.name();
            let path = gridworld_irl::model_path(whole, family, name);
            let saved: SavedIrlModel = persist::load(&path).unwrap();
            assert_eq!(
                (saved.family.as_str(), saved.method.as_str()),
                (family, name)
            );
            assert_eq!((saved.trial, saved.size), (0, 4));
            let d = &metrics["details"][format!("{family}/{name}")];
            assert_eq!(d["l2"].as_f64(), Some(saved.l2), "{family}/{name}");
            // The grid rebuilt from the file alone; the model planned on it again.
            let p = saved.problem().unwrap();
            assert_eq!(saved.fits.len(), demos.len());
            for (k, fit) in saved.fits.iter().enumerate() {
                assert_eq!(fit.demos as u64, demos[k]);
                let policy = fit.model.plan(&p.mdp).unwrap();
                assert_eq!(policy, fit.policy, "{family}/{name} n = {}", fit.demos);
                let value = p.value(&policy).unwrap();
                let reported = d["per_trial_raw_value"][k][0].as_f64().unwrap();
                assert!(
                    (value - reported).abs() <= 1e-12 * reported.abs().max(1.0),
                    "{family}/{name} n = {}: planned {value}, reported {reported}",
                    fit.demos
                );
                let norm = d["per_trial_value"][k][0].as_f64().unwrap();
                assert!((p.normalised(value).unwrap() - norm).abs() < 1e-12);
            }
        }
    }
    // A model file read as another kind is an error naming both kinds.
    let path = gridworld_irl::model_path(whole, "smooth", "al-mrf");
    let e = persist::load::<Vec<f64>>(&path).unwrap_err().to_string();
    assert!(e.contains("SavedIrlModel"), "{e}");
}
