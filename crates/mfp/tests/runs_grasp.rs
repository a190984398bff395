//! `mfp grasp` as a run: sharded runs merged byte for byte into the unsharded run,
//! `--resume` recomputing only a missing test view, and the saved models reused by `mfp plan`
//! with the grasps and verdicts the run measured. Each test runs the binary on the tiny grasp
//! config of `common::TINY_GRASP` (one procedural mug to train on, another to test on, 2 views,
//! 1 noise seed: 2 test views, of which view 0 shows the handle).

use std::path::{Path, PathBuf};

use serde_json::Value;

/// The methods of `mfp grasp`.
const METHODS: [&str; 6] = [
    "al-mrf",
    "maxent-irl",
    "amn",
    "logistic",
    "al-mrf-lambda0",
    "amn-max-margin",
];

mod common;
use common::{bytes, json_file, last_json, mfp};

/// The tiny `mfp grasp` (`common::TINY_GRASP`) into `out`, with `extra`.
fn tiny_grasp(out: &Path, extra: &[&str]) -> Value {
    let mut args = common::TINY_GRASP.to_vec();
    args.extend(["--out", out.to_str().unwrap()]);
    args.extend_from_slice(extra);
    last_json(&mfp(&args))
}

/// The files that must not depend on how the run was split or resumed.
fn deterministic_files() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = ["metrics.json", "config.toml", "figure2.png", "figure2.svg"]
        .iter()
        .map(PathBuf::from)
        .collect();
    for m in METHODS {
        files.push(format!("table2_{m}.png").into());
        files.push(format!("table2_{m}.svg").into());
        files.push(format!("models/{m}.mfpm").into());
    }
    files
}

#[test]
fn shards_merge_into_the_unsharded_run_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let (full, p0, p1, merged) = (
        dir.path().join("full"),
        dir.path().join("p0"),
        dir.path().join("p1"),
        dir.path().join("merged"),
    );
    let whole = tiny_grasp(&full, &[]);
    for (p, shard) in [(&p0, "0/2"), (&p1, "1/2")] {
        let part = tiny_grasp(p, &["--shard", shard]);
        assert_eq!(part["part"], true, "{part}");
        // Two test views over two shards: one each.
        assert_eq!(part["units"].as_u64(), Some(1), "{part}");
        assert!(!p.join("metrics.json").exists(), "a part writes no metrics");
        assert!(!p.join("figure2.png").exists(), "a part writes no figures");
        assert!(!p.join("report.md").exists(), "a part writes no report");
    }
    let out = mfp(&[
        "merge",
        "--out",
        merged.to_str().unwrap(),
        p0.to_str().unwrap(),
        p1.to_str().unwrap(),
        "--json",
    ]);
    let v = last_json(&out);
    assert_eq!(v["methods"], whole["methods"]);
    for f in deterministic_files() {
        assert!(
            bytes(&full.join(&f)) == bytes(&merged.join(&f)),
            "{} differs between the merged and the unsharded run",
            f.display()
        );
    }
    // Merging computed nothing: every unit came from the parts.
    let t = json_file(&merged.join("timings.json"));
    assert_eq!(t["units_computed"].as_u64(), Some(0), "{t}");
    assert_eq!(
        t["units_loaded"].as_u64(),
        Some(1 + METHODS.len() as u64 + 2)
    );
    // The report carries the paper's claims.
    let report = String::from_utf8(bytes(&merged.join("report.md"))).unwrap();
    assert!(report.contains("## Paper claims"));
}

#[test]
fn resume_recomputes_only_the_missing_test_view() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    tiny_grasp(&out, &[]);
    let before: Vec<Vec<u8>> = deterministic_files()
        .iter()
        .map(|f| bytes(&out.join(f)))
        .collect();
    let unit = out.join("trials/test/0/0/1.trial");
    assert!(unit.is_file(), "the unit of object 0, seed 0, view 1");
    let kept = out.join("trials/test/0/0/0.trial");
    let kept_bytes = bytes(&kept);
    std::fs::remove_file(&unit).unwrap();
    tiny_grasp(&out, &["--resume"]);
    let t = json_file(&out.join("timings.json"));
    assert_eq!(t["units_computed"].as_u64(), Some(1), "{t}");
    assert_eq!(
        t["units_loaded"].as_u64(),
        Some(1 + METHODS.len() as u64 + 1)
    );
    // Nothing was learned again.
    for m in METHODS {
        assert!(t["methods"][m]["learn_seconds"].is_null(), "{m}: {t}");
    }
    assert!(unit.is_file(), "the missing unit is stored again");
    assert_eq!(bytes(&kept), kept_bytes, "a finished unit is not rewritten");
    for (f, b) in deterministic_files().iter().zip(&before) {
        assert!(
            &bytes(&out.join(f)) == b,
            "{} differs after the resume",
            f.display()
        );
    }
    // Resuming with another config is refused, naming the difference.
    let o = mfp(&[
        "grasp",
        "--train",
        "procedural:mug:5",
        "--test",
        "procedural:mug:1",
        "--views",
        "2",
        "--seeds",
        "2",
        "--out",
        out.to_str().unwrap(),
        "--resume",
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("seeds"));
}

#[test]
fn saved_models_plan_the_grasps_the_run_measured() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    tiny_grasp(&out, &[]);
    let metrics = json_file(&out.join("metrics.json"));
    let views = metrics["test_views"].as_array().unwrap();
    let counted: Vec<&Value> = views.iter().filter(|w| w["counted"] == true).collect();
    assert!(!counted.is_empty());
    let mut grasps = 0;
    for w in &counted {
        let view = w["view"].as_u64().unwrap().to_string();
        let seed = w["capture_seed"].as_u64().unwrap().to_string();
        for m in METHODS {
            let model = out.join(format!("models/{m}.mfpm"));
            let pics = dir.path().join(format!("plan-{m}"));
            let p = last_json(&mfp(&[
                "plan",
                "--model",
                model.to_str().unwrap(),
                "--object",
                "procedural:mug:1",
                "--views",
                "2",
                "--view",
                &view,
                "--seed",
                &seed,
                "--out",
                pics.to_str().unwrap(),
                "--json",
            ]));
            assert_eq!(p["method"], m);
            let results = p["results"].as_array().unwrap();
            assert_eq!(results.len(), 1);
            let r = &results[0];
            let want = &w["methods"][m];
            assert_eq!(r["points"], w["points"], "{m}: the same cloud");
            assert_eq!(r["handle_points"], w["handle_points"], "{m}");
            assert_eq!(r["grasp"]["point"], want["point"], "{m}");
            assert_eq!(r["grasp"]["orientation"], want["orientation"], "{m}");
            assert_eq!(r["executed"], want["closes"], "{m}");
            assert_eq!(r["success"], want["success"], "{m}");
            assert_eq!(r["margin"], want["margin"], "{m}");
            if !r["grasp"].is_null() {
                grasps += 1;
                assert_eq!(r["grasp"]["position"].as_array().map(Vec::len), Some(3));
            }
            let png = pics.join(format!("plan_{m}_view{view}.png"));
            assert!(png.is_file(), "{}", png.display());
        }
    }
    assert!(
        grasps > 0,
        "some method grasps on the tiny run's counted view"
    );
}

/// `mfp plan` on `model` fails with one line on stderr, exit code 1, naming the file.
fn refused(model: &Path, what: &str) -> String {
    let o = mfp(&[
        "plan",
        "--model",
        model.to_str().unwrap(),
        "--object",
        "procedural:mug:1",
        "--views",
        "2",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(1), "{what}");
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{what}: {stderr}");
    assert!(lines[0].starts_with("mfp: error:"), "{what}: {stderr}");
    assert!(
        lines[0].contains(model.file_name().unwrap().to_str().unwrap()),
        "{what}: {stderr}"
    );
    assert!(o.stdout.is_empty(), "{what}");
    stderr
}

#[test]
fn bad_model_files_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    tiny_grasp(&out, &["--methods", "logistic"]);
    let good = bytes(&out.join("models/logistic.mfpm"));
    let truncated = dir.path().join("truncated.mfpm");
    std::fs::write(&truncated, &good[..good.len() / 2]).unwrap();
    let e = refused(&truncated, "a truncated model");
    assert!(e.contains("corrupt"), "{e}");
    let garbage = dir.path().join("garbage.mfpm");
    std::fs::write(&garbage, b"this is not a model file at all").unwrap();
    let e = refused(&garbage, "garbage");
    assert!(e.contains("not an mfp model file"), "{e}");
    // A stored unit is a model file of another kind.
    let e = refused(&out.join("trials/training.trial"), "another kind");
    assert!(e.contains("apprentice::GraspModel"), "{e}");
    // Another version of the grasp model: the version field follows the kind's name.
    let kind = b"apprentice::GraspModel";
    let at = good
        .windows(kind.len())
        .position(|w| w == kind)
        .expect("the header names the kind")
        + kind.len();
    let mut newer = good.clone();
    newer[at] = 2;
    let other = dir.path().join("version2.mfpm");
    std::fs::write(&other, &newer).unwrap();
    let e = refused(&other, "another version");
    assert!(e.contains("version 2"), "{e}");
    refused(&dir.path().join("missing.mfpm"), "a missing file");
}
