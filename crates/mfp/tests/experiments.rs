//! The experiment drivers' contract (docs/design.md §6): `mfp cartpole` and
//! `mfp gridworld` print one JSON object of the documented shape as the last line of stdout,
//! write their figures, metrics, configuration and report with `--out`, are reproducible from
//! the seed, and refuse bad input with a one-line error before writing anything.

use std::path::Path;

use serde_json::Value;

mod common;
use common::{last_json, mfp};

/// `mfp` with rayon's pool at `threads` threads.
fn mfp_threads(args: &[&str], threads: usize) -> std::process::Output {
    common::mfp_threads(args, Some(threads))
}

const CARTPOLE_METHODS: [&str; 7] = [
    "mrf-eps-0.05",
    "mrf-eps-0.1",
    "mrf-eps-0.2",
    "values-only",
    "power",
    "cem",
    "reference",
];

/// Checks `{"experiment", "trials", "episodes", "methods": {NAME: {"episodes", key,
/// "stderr"}}}` with every method of `names`, `episodes` entries numbered 1.., finite values
/// in `range` and non-negative standard errors.
fn check_contract(
    v: &Value,
    experiment: &str,
    trials: u64,
    episodes: usize,
    key: &str,
    names: &[String],
    range: (f64, f64),
) {
    assert_eq!(v["experiment"], experiment);
    assert_eq!(v["trials"].as_u64(), Some(trials));
    assert_eq!(v["episodes"].as_u64(), Some(episodes as u64));
    let methods = v["methods"].as_object().expect("a methods object");
    let mut got: Vec<&String> = methods.keys().collect();
    let mut want: Vec<&String> = names.iter().collect();
    got.sort();
    want.sort();
    assert_eq!(got, want, "the methods");
    for (name, m) in methods {
        let ep: Vec<u64> = m["episodes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| e.as_u64().unwrap())
            .collect();
        assert_eq!(ep, (1..=episodes as u64).collect::<Vec<_>>(), "{name}");
        let mean = m[key]
            .as_array()
            .unwrap_or_else(|| panic!("{name}: no {key}"));
        let se = m["stderr"].as_array().unwrap();
        assert_eq!((mean.len(), se.len()), (episodes, episodes), "{name}");
        for (y, s) in mean.iter().zip(se) {
            let (y, s) = (y.as_f64().unwrap(), s.as_f64().unwrap());
            assert!(
                y >= range.0 && y <= range.1,
                "{name}: {key} {y} outside {range:?}"
            );
            assert!(s >= 0.0 && s.is_finite(), "{name}: stderr {s}");
        }
    }
}

fn cartpole_names() -> Vec<String> {
    CARTPOLE_METHODS.iter().map(|s| s.to_string()).collect()
}

#[test]
fn cartpole_json_contract_and_reproducibility() {
    let args = ["cartpole", "--trials", "2", "--episodes", "6", "--json"];
    let first = last_json(&mfp(&args));
    // Reward per step lies in [0, 1]: one per step at most, never negative.
    check_contract(
        &first,
        "cartpole",
        2,
        6,
        "mean_reward_per_step",
        &cartpole_names(),
        (0.0, 1.0),
    );
    // The reference controller does not learn: a flat line.
    let r = first["methods"]["reference"]["mean_reward_per_step"]
        .as_array()
        .unwrap();
    assert!(r.iter().all(|y| y == &r[0]));
    // Trials run in parallel: one thread or three, the same numbers.
    let again = last_json(&mfp_threads(&args, 1));
    assert_eq!(
        first, again,
        "the same seed gives the same JSON on one thread"
    );
    assert_eq!(first, last_json(&mfp_threads(&args, 3)), "and on three");
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Decodes a PNG and returns its size.
fn png_size(path: &Path) -> (u32, u32) {
    let file = std::fs::File::open(path).unwrap();
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    (info.width, info.height)
}

#[test]
fn cartpole_out_writes_figures_metrics_config_and_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = out.to_str().unwrap();
    let args = [
        "cartpole",
        "--trials",
        "2",
        "--episodes",
        "6",
        "--methods",
        "mrf,values-only,cem,reference",
        "--eps",
        "0.1,0.05",
        "--seed",
        "3",
        "--out",
        o,
        "--json",
    ];
    let v = last_json(&mfp(&args));
    let names: Vec<String> = [
        "mrf-eps-0.05",
        "mrf-eps-0.1",
        "values-only",
        "cem",
        "reference",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    check_contract(
        &v,
        "cartpole",
        2,
        6,
        "mean_reward_per_step",
        &names,
        (0.0, 1.0),
    );

    let metrics: Value = serde_json::from_str(&read(&out.join("metrics.json"))).unwrap();
    assert_eq!(
        metrics["methods"], v["methods"],
        "metrics.json holds the curves"
    );
    for n in &names {
        let s = &metrics["summaries"][n];
        assert!(s["final"]["mean"].is_f64(), "{n}: {s}");
        assert!(s["auc"]["stderr"].is_f64(), "{n}");
        let reach = s["episodes_to_reach"].as_array().unwrap();
        let levels: Vec<f64> = reach.iter().map(|r| r["level"].as_f64().unwrap()).collect();
        assert_eq!(levels, [0.3, 0.5]);
        // Timings live in timings.json, never in metrics.json.
        assert!(
            s.get("wall_seconds").is_none(),
            "{n}: a timing in metrics.json"
        );
    }
    assert_eq!(metrics["parameters"]["run"]["seed"], 3);
    assert_eq!(metrics["parameters"]["plant"]["force_bound"], 60.0);
    assert!(metrics.get("command").is_none() && metrics["parameters"].get("command").is_none());
    assert!(metrics["versions"]["mfp"].is_string());
    // Four claims of §5.1, each with a verdict.
    let claims = metrics["claims"].as_array().unwrap();
    assert_eq!(claims.len(), 4);
    for c in claims {
        assert!(
            ["reproduced", "not-reproduced", "inconclusive"]
                .contains(&c["verdict"].as_str().unwrap()),
            "{c}"
        );
    }
    let timings: Value = serde_json::from_str(&read(&out.join("timings.json"))).unwrap();
    assert!(timings["wall_seconds"].as_f64().unwrap() >= 0.0);
    assert!(timings["command"].as_str().unwrap().contains("--seed 3"));
    for n in &names {
        let t = timings["methods"][n]["trial_seconds"].as_array().unwrap();
        assert_eq!(t.len(), 2, "{n}: one timing per trial");
    }

    let svg = read(&out.join("figure1.svg"));
    assert!(svg.starts_with("<?xml") && svg.trim_end().ends_with("</svg>"));
    assert_eq!(
        svg.matches("<path ").count(),
        names.len(),
        "one line per method"
    );
    assert_eq!(png_size(&out.join("figure1.png")), mfp::plot::PNG_SIZE);

    // config.toml is the run's options, readable back with --config.
    let config: toml::Table = toml::from_str(&read(&out.join("config.toml"))).unwrap();
    assert_eq!(config["trials"].as_integer(), Some(2));
    assert_eq!(config["seed"].as_integer(), Some(3));
    let eps: Vec<f64> = config["eps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e.as_float().unwrap())
        .collect();
    assert_eq!(eps, [0.1, 0.05]);
    // parameters.toml lists the plant, the task and each method's hyper-parameters.
    let params: toml::Table = toml::from_str(&read(&out.join("parameters.toml"))).unwrap();
    assert_eq!(params["run"]["trials"].as_integer(), Some(2));
    assert_eq!(params["plant"]["force_bound"].as_float(), Some(60.0));
    assert!(params["methods"].get("mrf-eps-0.05").is_some());

    let report = read(&out.join("report.md"));
    for n in &names {
        assert!(report.contains(n.as_str()), "report.md names {n}");
    }
    assert!(
        report.contains("--seed 3"),
        "report.md gives the command line"
    );
    assert!(report.contains("Did the MRF prior help?"));
    assert!(report.contains("the smaller ε, the faster"));
    assert!(report.contains("## Paper claims") && report.contains("## Timings"));
    assert!(report.contains("![Figure 1](figure1.png)"));
    // No temporary file is left behind by the atomic writes.
    let leftovers: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(leftovers.is_empty());
}

/// Runs a bad command line: it must fail with exactly one line on stderr and create no
/// output folder.
fn assert_refused(args: &[&str], what: &str) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never");
    let mut all: Vec<&str> = args.to_vec();
    all.extend(["--out", out.to_str().unwrap(), "--json"]);
    let o = mfp(&all);
    assert!(!o.status.success(), "{what}: accepted");
    let stderr = String::from_utf8_lossy(&o.stderr);
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{what}: stderr is not one line: {stderr}");
    assert!(lines[0].starts_with("mfp: error:"), "{what}: {}", lines[0]);
    assert!(!out.exists(), "{what}: wrote {}", out.display());
}

#[test]
fn cartpole_refuses_bad_input() {
    assert_refused(&["cartpole", "--trials", "0"], "zero trials");
    assert_refused(&["cartpole", "--episodes", "0"], "zero episodes");
    assert_refused(&["cartpole", "--methods", "cem,sarsa"], "unknown method");
    assert_refused(&["cartpole", "--eps", "-0.1"], "negative ε");
    assert_refused(&["cartpole", "--eps", "0.1,0.1"], "repeated ε");
    assert_refused(
        &["cartpole", "--force-bound", "20"],
        "bound below the friction",
    );
}

/// The gridworld methods at the default ε values.
const GRID_METHODS: [&str; 4] = ["mrf-eps-0.06", "mrf-eps-0.08", "mrf-eps-0.1", "values-only"];

#[test]
fn gridworld_json_contract_out_and_reproducibility() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("grid");
    let args = [
        "gridworld",
        "--trials",
        "2",
        "--episodes",
        "6",
        "--size",
        "4",
        "--json",
    ];
    let v = last_json(&mfp(&args));
    let mut names = Vec::new();
    for f in ["smooth", "nonsmooth"] {
        for m in GRID_METHODS {
            names.push(format!("{f}/{m}"));
        }
    }
    // Regret is ≥ 0 (up to rounding) and below the largest return of these grids (γ-discounted
    // rewards: a value of at most 2 on these grids).
    check_contract(&v, "gridworld", 2, 6, "mean_regret", &names, (-1e-9, 10.0));
    assert_eq!(
        v,
        last_json(&mfp_threads(&args, 1)),
        "the same seed gives the same JSON, whatever the thread count"
    );

    let mut with_out: Vec<&str> = args.to_vec();
    with_out.extend(["--family", "nonsmooth", "--out", out.to_str().unwrap()]);
    let w = last_json(&mfp(&with_out));
    let nonsmooth: Vec<String> = names
        .iter()
        .filter(|n| n.starts_with("nonsmooth/"))
        .cloned()
        .collect();
    check_contract(
        &w,
        "gridworld",
        2,
        6,
        "mean_regret",
        &nonsmooth,
        (-1e-9, 10.0),
    );
    // One family alone gives that family's numbers of the two-family run.
    for n in &nonsmooth {
        assert_eq!(w["methods"][n], v["methods"][n], "{n}");
    }
    let metrics: Value = serde_json::from_str(&read(&out.join("metrics.json"))).unwrap();
    for n in &nonsmooth {
        assert!(metrics["summaries"][n]["final"]["mean"].is_f64(), "{n}");
    }
    let svg = read(&out.join("regret_nonsmooth.svg"));
    assert_eq!(svg.matches("<path ").count(), 4);
    assert_eq!(
        png_size(&out.join("regret_nonsmooth.png")),
        mfp::plot::PNG_SIZE
    );
    assert!(!out.join("regret_smooth.svg").exists());
    let config: toml::Table = toml::from_str(&read(&out.join("config.toml"))).unwrap();
    assert_eq!(config["size"].as_integer(), Some(4));
    assert_eq!(config["family"].as_str(), Some("nonsmooth"));
    let params: toml::Table = toml::from_str(&read(&out.join("parameters.toml"))).unwrap();
    assert_eq!(params["run"]["size"].as_integer(), Some(4));
    assert!(params.get("family_nonsmooth").is_some() && params.get("family_smooth").is_none());
    assert_eq!(metrics["parameters"]["run"]["size"], 4);
    // Two claims (one per family); the smooth family was not run, so its claim cannot be
    // decided.
    let claims = metrics["claims"].as_array().unwrap();
    assert_eq!(claims.len(), 2);
    assert!(claims[0]["measured"].as_str().unwrap().contains("not run"));
    assert_eq!(claims[0]["verdict"], "inconclusive");
    let report = read(&out.join("report.md"));
    for m in GRID_METHODS {
        assert!(report.contains(m), "report.md names {m}");
    }
    assert!(report.contains("final regret"));
    assert!(report.contains("## Paper claims"));
}

#[test]
fn gridworld_refuses_bad_input() {
    assert_refused(&["gridworld", "--trials", "0"], "zero trials");
    assert_refused(&["gridworld", "--eps", "-0.1"], "negative ε");
    assert_refused(&["gridworld", "--size", "1"], "a 1 × 1 grid");
}

/// The grasp methods, in the order of `mfp grasp`'s reports.
const GRASP_METHODS: [&str; 6] = [
    "al-mrf",
    "maxent-irl",
    "amn",
    "logistic",
    "al-mrf-lambda0",
    "amn-max-margin",
];

/// The tiny `mfp grasp` of `common::TINY_GRASP`, into `out` where given.
fn tiny_grasp_args(out: Option<&str>) -> Vec<String> {
    let mut args: Vec<String> = common::TINY_GRASP.iter().map(|s| s.to_string()).collect();
    if let Some(out) = out {
        args.extend(["--out".to_string(), out.to_string()]);
    }
    args
}

#[test]
fn grasp_json_contract_files_and_thread_independence() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("grasp");
    let args = tiny_grasp_args(Some(out.to_str().unwrap()));
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let v = last_json(&mfp_threads(&refs, 2));
    assert_eq!(v["experiment"], "grasp");
    assert_eq!(v["train"], "procedural_mug_5");
    let methods = v["methods"].as_object().expect("a methods object");
    let mut got: Vec<&str> = methods.keys().map(String::as_str).collect();
    got.sort_unstable();
    let mut want = GRASP_METHODS.to_vec();
    want.sort_unstable();
    assert_eq!(got, want);
    // View 0 faces the handle, view 1 the other side: one counted view, so every rate is 0
    // or 1 and the mean (of one object) equals it.
    assert_eq!(v["counted_views"]["procedural_mug_1"].as_u64(), Some(1));
    for (name, m) in methods {
        let per = m["per_object"].as_object().unwrap();
        assert_eq!(per.len(), 1, "{name}");
        let r = per["procedural_mug_1"].as_f64().unwrap();
        assert!(r == 0.0 || r == 1.0, "{name}: {r}");
        assert_eq!(m["mean"].as_f64(), Some(r), "{name}");
    }
    // One thread gives the same numbers (no --out this time).
    let plain = tiny_grasp_args(None);
    let refs: Vec<&str> = plain.iter().map(String::as_str).collect();
    assert_eq!(
        v,
        last_json(&mfp_threads(&refs, 1)),
        "thread-count independent"
    );

    let metrics_text = read(&out.join("metrics.json"));
    let metrics: Value = serde_json::from_str(&metrics_text).unwrap();
    assert_eq!(metrics["methods"], v["methods"]);
    assert_eq!(metrics["training"]["demonstrations"].as_u64(), Some(6));
    // Timings and the command line live in timings.json, never in metrics.json.
    assert!(
        !metrics_text.contains("seconds"),
        "metrics.json holds a timing"
    );
    assert!(
        !metrics_text.contains("--out"),
        "metrics.json holds the command line"
    );
    let timings: Value = serde_json::from_str(&read(&out.join("timings.json"))).unwrap();
    assert!(timings["wall_seconds"].as_f64().unwrap() > 0.0);
    assert!(timings["command"].as_str().unwrap().contains("grasp"));
    let views = metrics["test_views"].as_array().unwrap();
    assert_eq!(views.len(), 2);
    // The per-view outcomes add up to the rates.
    for name in GRASP_METHODS {
        let successes = views
            .iter()
            .filter(|w| w["methods"][name]["success"] == true)
            .count() as f64;
        assert_eq!(
            Some(successes),
            v["methods"][name]["mean"].as_f64(),
            "{name}"
        );
        assert!(timings["methods"][name]["learn_seconds"].as_f64().unwrap() >= 0.0);
        assert!(out.join(format!("models/{name}.mfpm")).is_file(), "{name}");
        // A success is a closing grasp at a point where the expert, judging on the same true
        // mesh, has a successful orientation too.
        for w in views.iter().filter(|w| w["counted"] == true) {
            let m = &w["methods"][name];
            if m["success"] == true {
                assert_eq!(m["closes"], true, "{name}");
                assert_eq!(m["graspable_point"], true, "{name}");
                assert_eq!(w["expert_can_grasp"], true, "{name}");
            }
        }
    }
    assert!(
        metrics["method_details"]["al-mrf"]["likelihood_methods"]["nodes_per_layer"].is_array()
    );
    let svg = read(&out.join("figure2.svg"));
    // One bar per method and object with a rate.
    assert_eq!(svg.matches("class=\"bar\"").count(), GRASP_METHODS.len());
    assert_eq!(png_size(&out.join("figure2.png")), mfp::plot::PNG_SIZE);
    for m in GRASP_METHODS {
        assert!(out.join(format!("table2_{m}.png")).exists(), "table2 {m}");
        assert!(out.join(format!("table2_{m}.svg")).exists(), "table2 {m}");
    }
    // config.toml is the canonical config (the options, readable back with --config);
    // parameters.toml lists every parameter.
    let config: toml::Table = toml::from_str(&read(&out.join("config.toml"))).unwrap();
    assert_eq!(config["views"].as_integer(), Some(2));
    assert_eq!(config["train"].as_str(), Some("procedural:mug:5"));
    let params: toml::Table = toml::from_str(&read(&out.join("parameters.toml"))).unwrap();
    assert_eq!(params["run"]["views"].as_integer(), Some(2));
    let report = read(&out.join("report.md"));
    for m in GRASP_METHODS {
        assert!(report.contains(m), "report.md names {m}");
    }
    assert!(report.contains("target of 0.7"));
    assert!(report.contains("## Paper claims"));
    // One counted view: too few for any verdict but "inconclusive".
    let claims = metrics["claims"].as_array().unwrap();
    assert_eq!(claims.len(), 5);
    for c in claims {
        assert_eq!(c["verdict"], "inconclusive", "{c}");
    }
}

#[test]
fn grasp_refuses_bad_input() {
    assert_refused(
        &["grasp", "--test", "procedural:nosuchkind:1"],
        "an unknown kind",
    );
    assert_refused(
        &["grasp", "--test", "procedural:mug:x"],
        "a non-integer seed",
    );
    assert_refused(&["grasp", "--train", "/no/such/mesh.obj"], "a missing mesh");
    assert_refused(&["grasp", "--methods", "al-mrf,nope"], "an unknown method");
    assert_refused(&["grasp", "--methods", "amn,amn"], "a repeated method");
    assert_refused(&["grasp", "--seeds", "0"], "zero seeds");
    assert_refused(&["grasp", "--views", "0"], "zero views");
    assert_refused(
        &["grasp", "--train", "procedural:cup:1", "--views", "2"],
        "a training object without a handle",
    );
}

/// The methods of `mfp gridworld --irl`.
const IRL_METHODS: [&str; 4] = [
    "al-mrf",
    "maxent-irl",
    "al-mrf-lambda0",
    "al-mrf-stationary",
];

#[test]
fn gridworld_irl_json_contract_out_and_reproducibility() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("irl");
    let args = [
        "gridworld",
        "--irl",
        "--trials",
        "2",
        "--size",
        "4",
        "--demos",
        "2,1",
        "--tune-trials",
        "1",
        "--json",
    ];
    let v = last_json(&mfp(&args));
    assert_eq!(v["experiment"], "gridworld-irl");
    assert_eq!(v["trials"], 2);
    assert_eq!(v["demos"], serde_json::json!([1, 2]), "sorted counts");
    let methods = v["methods"].as_object().expect("a methods object");
    assert_eq!(methods.len(), 2 * IRL_METHODS.len());
    for f in ["smooth", "nonsmooth"] {
        for m in IRL_METHODS {
            let e = &v["methods"][format!("{f}/{m}")];
            assert_eq!(e["demos"], serde_json::json!([1, 2]), "{f}/{m}");
            let mean = e["mean_value"].as_array().expect("mean_value");
            let se = e["stderr"].as_array().expect("stderr");
            assert_eq!((mean.len(), se.len()), (2, 2), "{f}/{m}");
            for (x, s) in mean.iter().zip(se) {
                let (x, s) = (x.as_f64().unwrap(), s.as_f64().unwrap());
                // Normalised: nothing beats the optimal policy; well below 0 would be a policy
                // far worse than the uniform one.
                assert!(x <= 1.0 + 1e-9 && x > -5.0, "{f}/{m}: {x}");
                assert!(s >= 0.0 && s.is_finite(), "{f}/{m}: {s}");
            }
        }
    }
    assert_eq!(
        v,
        last_json(&mfp_threads(&args, 1)),
        "the same seed gives the same JSON, whatever the thread count"
    );

    let mut with_out: Vec<&str> = args.to_vec();
    with_out.extend(["--family", "smooth", "--out", out.to_str().unwrap()]);
    let w = last_json(&mfp(&with_out));
    for m in IRL_METHODS {
        let key = format!("smooth/{m}");
        assert_eq!(w["methods"][&key], v["methods"][&key], "{key}");
    }
    let metrics: Value = serde_json::from_str(&read(&out.join("metrics.json"))).unwrap();
    for m in IRL_METHODS {
        let d = &metrics["details"][format!("smooth/{m}")];
        assert_eq!(d["per_trial_value"].as_array().unwrap().len(), 2, "{m}");
        assert!(d["l2"].is_f64(), "{m}");
        assert_eq!(d["tuning_mean_value"].as_array().unwrap().len(), 3, "{m}");
    }
    let svg = read(&out.join("irl_smooth.svg"));
    assert_eq!(
        svg.matches("<path ").count(),
        IRL_METHODS.len(),
        "one line per method"
    );
    assert_eq!(png_size(&out.join("irl_smooth.png")), mfp::plot::PNG_SIZE);
    assert!(!out.join("irl_nonsmooth.svg").exists());
    // config.toml is the run's config, in the keys of `--config`; the parameter listing is
    // in metrics.json and parameters.toml.
    let config: toml::Table = toml::from_str(&read(&out.join("config.toml"))).unwrap();
    assert_eq!(config["size"].as_integer(), Some(4));
    assert_eq!(config["irl"].as_bool(), Some(true));
    assert_eq!(config["family"].as_str(), Some("smooth"));
    assert_eq!(metrics["parameters"]["run"]["size"], 4);
    let params: toml::Table = toml::from_str(&read(&out.join("parameters.toml"))).unwrap();
    assert_eq!(params["run"]["trials"].as_integer(), Some(2));
    for m in IRL_METHODS {
        assert!(
            params["family_smooth"][m].is_str(),
            "parameters.toml lists {m}"
        );
    }
    // Nothing of the machine or the command line in metrics.json: they are in timings.json.
    assert!(
        metrics.get("command").is_none() && !read(&out.join("metrics.json")).contains("seconds")
    );
    let timings: Value = serde_json::from_str(&read(&out.join("timings.json"))).unwrap();
    assert!(timings["command"].as_str().unwrap().contains("--irl"));
    assert!(
        timings["methods"]["smooth/al-mrf"]["seconds"]
            .as_f64()
            .unwrap()
            >= 0.0
    );
    for m in IRL_METHODS {
        assert!(
            out.join(format!("models/smooth/{m}.mfpm")).exists(),
            "the model of {m}"
        );
    }
    // The claims: the smooth family's two (the non-smooth one needs both families), each with
    // a computed verdict, in metrics.json and in the report's table.
    let claims = metrics["claims"].as_array().expect("claims");
    assert_eq!(claims.len(), 2, "{claims:?}");
    for c in claims {
        let v = c["verdict"].as_str().unwrap();
        assert!(
            ["reproduced", "not-reproduced", "inconclusive"].contains(&v),
            "{v}"
        );
    }
    let report = read(&out.join("report.md"));
    for m in IRL_METHODS {
        assert!(report.contains(m), "report.md names {m}");
    }
    assert!(report.contains("## Paper claims"));
    assert!(report.contains("| paper claim | our measurement | verdict |"));
    assert!(report.contains("**The target**"));
}

#[test]
fn gridworld_irl_refuses_bad_input() {
    assert_refused(&["gridworld", "--irl", "--trials", "0"], "zero trials");
    assert_refused(
        &["gridworld", "--irl", "--demos", "0"],
        "zero demonstrations",
    );
    assert_refused(&["gridworld", "--irl", "--demos", "2,2"], "repeated count");
    assert_refused(&["gridworld", "--irl", "--l2", "-1"], "negative L2 weight");
    assert_refused(
        &["gridworld", "--irl", "--l2", "0.1,0.1"],
        "repeated L2 weight",
    );
    assert_refused(
        &["gridworld", "--irl", "--tune-trials", "0"],
        "tuning without trials",
    );
    assert_refused(&["gridworld", "--irl", "--size", "1"], "a 1 × 1 grid");
}
