//! The scale-out scripts of `scripts/`: `parallel.sh` and `slurm_array.sh` parse,
//! issue one command per shard `0..N` and a merge of the parts in shard order, refuse a bad
//! shard count or an array that is not `0-(N-1)`, and — run for real on a tiny gridworld with
//! the test's `mfp` binary — merge into the same `metrics.json` as the unsharded run.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../scripts")
        .join(name)
}

/// Runs `bash SCRIPT ARGS` with the environment `env` (and nothing from a SLURM job).
fn bash(name: &str, args: &[&str], env: &[(&str, &str)], cwd: &Path) -> Output {
    let mut c = Command::new("bash");
    c.arg(script(name)).args(args).current_dir(cwd);
    for var in [
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_COUNT",
        "SLURM_ARRAY_TASK_MIN",
        "SLURM_ARRAY_TASK_MAX",
        "SLURM_SUBMIT_DIR",
        "MFP_SHARDS",
        "MFP_JOBS",
        "MFP_BIN",
        "MFP_COMMAND",
        "MFP_PARTS",
        "MFP_OUT",
        "MFP_DRY_RUN",
    ] {
        c.env_remove(var);
    }
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("bash runs")
}

fn stdout_lines(out: &Output) -> Vec<String> {
    assert!(
        out.status.success(),
        "script failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout.clone())
        .expect("utf-8")
        .lines()
        .map(str::to_string)
        .collect()
}

#[test]
fn both_scripts_parse() {
    for name in ["parallel.sh", "slurm_array.sh"] {
        let out = Command::new("bash")
            .arg("-n")
            .arg(script(name))
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

#[test]
fn parallel_issues_every_shard_once_then_merges_in_order() {
    let tmp = std::env::temp_dir();
    let env = [
        ("MFP_DRY_RUN", "1"),
        ("MFP_BIN", "/opt/mfp"),
        ("MFP_COMMAND", "cartpole --full"),
        ("MFP_PARTS", "p"),
        ("MFP_OUT", "whole"),
    ];
    let lines = stdout_lines(&bash("parallel.sh", &["5", "2"], &env, &tmp));
    assert_eq!(lines.len(), 6, "{lines:?}");
    // The shards may finish in any order; each of 0..5 appears exactly once.
    let mut shards: Vec<&String> = lines[..5].iter().collect();
    shards.sort();
    for (i, line) in shards.iter().enumerate() {
        assert_eq!(
            **line,
            format!("/opt/mfp cartpole --full --shard {i}/5 --out p/{i} --resume")
        );
    }
    // The merge runs last, over the parts in shard order.
    assert_eq!(lines[5], "/opt/mfp merge --out whole p/0 p/1 p/2 p/3 p/4");

    for bad in ["0", "-1", "two"] {
        let out = bash("parallel.sh", &[bad], &env, &tmp);
        assert!(!out.status.success(), "N = {bad} was accepted");
        assert!(String::from_utf8_lossy(&out.stderr).contains("N must be"));
    }
}

#[test]
fn slurm_tasks_run_their_shard_and_submission_chains_the_merge() {
    let tmp = std::env::temp_dir();
    let base = [
        ("MFP_DRY_RUN", "1"),
        ("MFP_BIN", "/opt/mfp"),
        ("MFP_PARTS", "p"),
        ("MFP_OUT", "whole"),
    ];
    // Task I of an array 0-3 runs shard I/4 of the default command.
    for i in 0..4 {
        let id = i.to_string();
        let env: Vec<(&str, &str)> = base
            .iter()
            .copied()
            .chain([
                ("SLURM_ARRAY_TASK_ID", id.as_str()),
                ("SLURM_ARRAY_TASK_COUNT", "4"),
                ("SLURM_ARRAY_TASK_MIN", "0"),
                ("SLURM_ARRAY_TASK_MAX", "3"),
            ])
            .collect();
        let lines = stdout_lines(&bash("slurm_array.sh", &[], &env, &tmp));
        assert_eq!(
            lines,
            [format!(
                "/opt/mfp reproduce --full --shard {i}/4 --out p/{i} --resume"
            )]
        );
    }
    // An array that does not start at 0 would leave a shard out: refused.
    let env: Vec<(&str, &str)> = base
        .iter()
        .copied()
        .chain([
            ("SLURM_ARRAY_TASK_ID", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_MAX", "4"),
        ])
        .collect();
    let out = bash("slurm_array.sh", &[], &env, &tmp);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("must be 0-3"));

    // Submission: the array 0-(N-1), then a merge that depends on it.
    let env: Vec<(&str, &str)> = base.iter().copied().chain([("MFP_SHARDS", "3")]).collect();
    let lines = stdout_lines(&bash("slurm_array.sh", &[], &env, &tmp));
    assert_eq!(lines.len(), 2, "{lines:?}");
    assert!(lines[0].starts_with("sbatch --parsable --array=0-2 "));
    assert!(lines[1].contains("--dependency=afterok:"));
    assert!(lines[1].contains("slurm_array.sh\\ merge"));
    // The merge job's own command: every part, in order.
    let lines = stdout_lines(&bash("slurm_array.sh", &["merge"], &env, &tmp));
    assert_eq!(lines, ["/opt/mfp merge --out whole p/0 p/1 p/2"]);
}

/// A tiny gridworld run: three trials, so two shards split them unevenly (1 + 2).
const GRIDWORLD: &str = "gridworld --trials 3 --episodes 4 --size 3 --eps 0.1 --family smooth";

#[test]
fn parallel_shards_merge_into_the_unsharded_run() {
    let dir = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_mfp");
    let env = [
        ("MFP_BIN", bin),
        ("MFP_COMMAND", GRIDWORLD),
        ("MFP_PARTS", "parts"),
        ("MFP_OUT", "merged"),
    ];
    let out = bash("parallel.sh", &["2", "2"], &env, dir.path());
    assert!(
        out.status.success(),
        "parallel.sh failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let whole = dir.path().join("whole");
    let status = Command::new(bin)
        .args(GRIDWORLD.split(' '))
        .arg("--out")
        .arg(&whole)
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let read = |p: PathBuf| std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    for file in ["metrics.json", "config.toml"] {
        assert_eq!(
            read(dir.path().join("merged").join(file)),
            read(whole.join(file)),
            "{file} of the merged run differs from the unsharded run's"
        );
    }
    // The parts are parts: no metrics of their own.
    for i in 0..2 {
        assert!(!dir.path().join(format!("parts/{i}/metrics.json")).exists());
    }
}
