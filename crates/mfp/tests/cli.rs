//! The command-line contract of docs/design.md §6: one JSON object as the last line of stdout,
//! a non-zero exit and a one-line error on bad input.

use std::path::Path;

use mrf_infer::{Label, read_model};
use serde_json::Value;

mod common;
use common::{last_json, mfp};

/// The `energy` that `mfp infer FILE ARGS… --json` reports.
fn infer_energy(file: &Path, args: &[&str]) -> f64 {
    let mut all = vec!["infer", file.to_str().unwrap()];
    all.extend_from_slice(args);
    all.push("--json");
    last_json(&mfp(&all))["energy"].as_f64().unwrap()
}

fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.display().to_string()
}

/// A DIMACS network whose maximum flow is worked out by hand: s→1 (3), s→2 (2), 1→2 (1),
/// 1→t (2), 2→t (3). The cut {s} has capacity 5 and the flow s-1-t (2), s-1-2-t (1),
/// s-2-t (2) reaches it, so the maximum is 5.
const SMALL_DIMACS: &str = "c hand-checked network\np max 4 5\nn 1 s\nn 4 t\n\
a 1 2 3\na 1 3 2\na 2 3 1\na 2 4 2\na 3 4 3\n";

#[test]
fn maxflow_json_contract() {
    let dir = tempfile::tempdir().unwrap();
    let f = write(dir.path(), "small.max", SMALL_DIMACS);
    for cap in ["auto", "i32", "i64", "f64"] {
        let v = last_json(&mfp(&["maxflow", &f, "--capacity", cap, "--json"]));
        assert_eq!(v["flow"].as_f64(), Some(5.0), "capacity {cap}");
        assert_eq!(v["nodes"].as_u64(), Some(4));
        assert_eq!(v["arcs"].as_u64(), Some(5));
        assert!(v["solve_seconds"].as_f64().unwrap() >= 0.0);
    }
}

#[test]
fn infer_json_contract_and_labels_file() {
    let dir = tempfile::tempdir().unwrap();
    let gen_out = dir.path().join("gen");
    let index = last_json(&mfp(&[
        "generate",
        "examples",
        "--out",
        gen_out.to_str().unwrap(),
        "--json",
    ]));
    let models = index["expansion"].as_array().unwrap();
    assert!(!models.is_empty());
    for m in models {
        for key in ["file", "uai"] {
            let path = gen_out.join(m[key].as_str().unwrap());
            let labels_path = dir.path().join("labels.txt");
            let v = last_json(&mfp(&[
                "infer",
                path.to_str().unwrap(),
                "--labels-out",
                labels_path.to_str().unwrap(),
                "--json",
            ]));
            for k in ["energy", "solve_seconds", "sweeps", "labels_file"] {
                assert!(v.get(k).is_some(), "missing {k} in {v}");
            }
            // The reported energy is the model's energy of the written labelling.
            let labels: Vec<Label> = std::fs::read_to_string(&labels_path)
                .unwrap()
                .lines()
                .map(|l| l.parse().unwrap())
                .collect();
            let mrf = read_model(&path).unwrap();
            let e = mrf.energy(&labels).unwrap();
            assert!((e - v["energy"].as_f64().unwrap()).abs() <= 1e-9 * e.abs().max(1.0));
        }
    }
}

#[test]
fn mrf_and_uai_give_the_same_result() {
    let dir = tempfile::tempdir().unwrap();
    let gen_out = dir.path().join("gen");
    let index = last_json(&mfp(&[
        "generate",
        "examples",
        "--out",
        gen_out.to_str().unwrap(),
        "--json",
    ]));
    for m in index["expansion"].as_array().unwrap() {
        let a = gen_out.join(m["file"].as_str().unwrap());
        let b = gen_out.join(m["uai"].as_str().unwrap());
        for algo in ["expansion", "swap", "icm"] {
            let ea = infer_energy(&a, &["--algo", algo]);
            let eb = infer_energy(&b, &["--algo", algo]);
            // UAI stores exp(−cost): the energies agree up to the rounding of ln ∘ exp.
            assert!(
                (ea - eb).abs() <= 1e-6 * ea.abs().max(1.0),
                "{algo}: {ea} vs {eb}"
            );
        }
    }
}

#[test]
fn exact_is_never_worse_than_the_move_makers() {
    let dir = tempfile::tempdir().unwrap();
    // Two 3-site chains (two components) with a frustrated truncated-quadratic cost.
    let f = write(
        dir.path(),
        "tiny.mrf",
        "c tiny\nmrf 1\nsites 6\nlabels 4\nedges 4\npairwise trunc_quadratic 1.5 4\nunary\n\
         0 3 1 4\n2 0 2 1\n3 3 0 1\n1 0 4 2\n0 2 2 0\n4 1 0 3\nedges_list\n0 1 1\n1 2 2\n3 4 1\n4 5 0.5\nend\n",
    );
    let exact = infer_energy(Path::new(&f), &["--algo", "exact"]);
    // Brute force over all 4^6 labellings, through the library's energy.
    let mrf = read_model(&f).unwrap();
    let mut best = f64::INFINITY;
    for code in 0..4u32.pow(6) {
        let x: Vec<Label> = (0..6).map(|p| (code / 4u32.pow(p)) % 4).collect();
        best = best.min(mrf.energy(&x).unwrap());
    }
    assert_eq!(exact, best);
    for algo in ["expansion", "swap", "icm", "gibbs"] {
        let e = infer_energy(Path::new(&f), &["--algo", algo]);
        assert!(e >= best - 1e-12, "{algo} below the optimum");
    }
    // A negative Potts weight makes the first expansion move from all zeros non-submodular
    // (A = D = 0, B = C = −λ, so B + C − A − D < 0): `error` must refuse in one line naming
    // the edge, `truncate` must still answer.
    let g = write(
        dir.path(),
        "negative.mrf",
        "mrf 1\nsites 2\nlabels 2\nedges 1\npairwise potts 1\nunary\n0 1\n0 1\nedges_list\n0 1 -3\nend\n",
    );
    let out = mfp(&["infer", &g, "--nonsubmodular", "error", "--json"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("not submodular") && err.contains("edge 0"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1);
    // Truncation keeps the energy from rising: all zeros cost 0; (0, 1) and (1, 0) cost
    // 1 − 3 = −2, the optimum; (1, 1) costs 2.
    let e = infer_energy(Path::new(&g), &[]);
    assert!(e <= 0.0, "{e}");
}

#[test]
fn bad_input_is_one_line_and_non_zero() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("bad.max", "p max 3 1\nn 1 s\nn 3 t\na 1 9 4\n", "maxflow"),
        ("neg.max", "p max 2 1\nn 1 s\nn 2 t\na 1 2 -4\n", "maxflow"),
        (
            "trunc.mrf",
            "mrf 1\nsites 2\nlabels 2\nedges 1\npairwise potts 1\nunary\n0 1\n",
            "infer",
        ),
        (
            "nan.mrf",
            "mrf 1\nsites 1\nlabels 2\nedges 0\npairwise potts 1\nunary\nnan 1\nedges_list\nend\n",
            "infer",
        ),
        ("huge.uai", "MARKOV\n99999999999999\n", "infer"),
    ];
    for (name, text, cmd) in cases {
        let f = write(dir.path(), name, text);
        let out = mfp(&[cmd, &f, "--json"]);
        assert!(!out.status.success(), "{name} accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim().lines().count(), 1, "{name}: {err}");
        assert!(
            err.contains(name),
            "{name}: the error names the file: {err}"
        );
        assert!(out.stdout.is_empty());
    }
    let out = mfp(&["infer", "/nonexistent/model.mrf"]);
    assert!(!out.status.success());
}

#[test]
fn demo_writes_its_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let v = last_json(&mfp(&[
        "demo",
        "--out",
        out.to_str().unwrap(),
        "--side",
        "24",
        "--labels",
        "6",
        "--json",
    ]));
    let results = v["results"].as_array().unwrap();
    assert_eq!(results.len(), 3);
    let observed = v["energy_of_observation"].as_f64().unwrap();
    // α-expansion's local optimum is within a factor 2c of the optimum; on a noisy image the
    // per-pixel observation pays the whole smoothness term and must lose to it.
    let expansion = results.iter().find(|r| r["algo"] == "expansion").unwrap();
    assert!(
        expansion["energy"].as_f64().unwrap() < observed,
        "{expansion}"
    );
    for f in [
        "observed.pgm",
        "expansion.pgm",
        "swap.pgm",
        "icm.pgm",
        "metrics.json",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
}

/// Checks the files of one `grasp-scene` view: PNGs of `width` × ¾ `width` pixels (the IHDR
/// chunk's big-endian size), SVG documents.
fn check_scene_files(dir: &Path, report: &Value, width: u32) {
    for f in report["files"].as_array().unwrap() {
        let name = f.as_str().unwrap();
        let bytes = std::fs::read(dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        if name.ends_with(".png") {
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{name}");
            let size = |at: usize| u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap());
            assert_eq!((size(16), size(20)), (width, width * 3 / 4), "{name}");
        } else {
            let text = String::from_utf8(bytes).unwrap();
            assert!(
                text.contains("<svg") && text.trim_end().ends_with("</svg>"),
                "{name}"
            );
        }
    }
}

#[test]
fn grasp_scene_of_a_procedural_mug() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("scene");
    let v = last_json(&mfp(&[
        "grasp-scene",
        "procedural:mug:3",
        "--out",
        out.to_str().unwrap(),
        "--views",
        "2",
        "--orientations",
        "4",
        "--width",
        "160",
        "--json",
    ]));
    assert_eq!(v["object"], "procedural_mug_3");
    let views = v["views"].as_array().unwrap();
    assert_eq!(views.len(), 2);
    for r in views {
        check_scene_files(&out, r, 160);
        assert!(r["points"].as_u64().unwrap() > 100);
        assert_eq!(
            r["handle_visible"],
            r["handle_points"].as_u64().unwrap() > 0
        );
        // Six demonstrations (fewer where fewer points can be grasped), at distinct points.
        let demos = r["demonstrations"].as_array().unwrap();
        assert_eq!(
            demos.len() as u64,
            r["grasp_points"].as_u64().unwrap().min(6)
        );
        let mut points: Vec<u64> = demos.iter().map(|d| d[0].as_u64().unwrap()).collect();
        points.sort_unstable();
        points.dedup();
        assert_eq!(points.len(), demos.len());
        assert!(r["grasp_points"].as_u64() <= r["successful_grasps"].as_u64());
    }
    // Views at 0° and 180° around the mug: the handle faces one of them, and the expert
    // grasps it there.
    assert!(
        views
            .iter()
            .any(|r| r["handle_visible"] == true && r["grasp_points"].as_u64().unwrap() > 0)
    );
    let saved: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("scene.json")).unwrap()).unwrap();
    assert_eq!(saved, v);
}

/// An object the project has never seen: a mesh written here, in another format's layout (a
/// box body with a bar handle as separate OBJ groups), with its sidecar beside it.
#[test]
fn grasp_scene_of_an_unseen_mesh_file() {
    let dir = tempfile::tempdir().unwrap();
    // Two closed boxes (8 vertices, 12 triangles each): a 60 mm body and a bar 40 mm out.
    let mut obj = String::from("# an unseen object\n");
    let boxes = [
        ([-0.03, -0.03, 0.0], [0.03, 0.03, 0.1]),
        ([0.03, -0.006, 0.02], [0.07, 0.006, 0.08]),
    ];
    for (k, (lo, hi)) in boxes.iter().enumerate() {
        for i in 0..8 {
            let c = |b: usize, d: usize| if i >> b & 1 == 1 { hi[d] } else { lo[d] };
            obj.push_str(&format!("v {} {} {}\n", c(0, 0), c(1, 1), c(2, 2)));
        }
        obj.push_str(if k == 0 { "g body\n" } else { "g handle\n" });
        let o = 8 * k + 1;
        for f in [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ] {
            obj.push_str(&format!(
                "f {} {} {} {}\n",
                f[0] + o,
                f[1] + o,
                f[2] + o,
                f[3] + o
            ));
        }
    }
    let mesh = write(dir.path(), "crate_box.obj", &obj);
    write(
        dir.path(),
        "crate_box.object.toml",
        "name = \"crate_box\"\nmesh = \"crate_box.obj\"\nunits = \"m\"\nup = \"z\"\n\
         handle_groups = [\"handle\"]\n\n[[grip]]\npoints = [[0.07, 0.0, 0.02], [0.07, 0.0, 0.08]]\n",
    );
    let out = dir.path().join("scene");
    let v = last_json(&mfp(&[
        "grasp-scene",
        &mesh,
        "--out",
        out.to_str().unwrap(),
        "--views",
        "1",
        "--orientations",
        "4",
        "--width",
        "160",
        "--json",
    ]));
    assert_eq!(v["object"], "crate_box");
    assert_eq!(v["triangles"], 24);
    check_scene_files(&out, &v["views"][0], 160);
}

#[test]
fn grasp_scene_rejects_bad_objects_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("scene");
    for (spec, needle) in [
        ("procedural:spoon:1", "mug"),
        ("procedural:mug:x", "seed"),
        ("procedural:mug", "procedural:<kind>:<seed>"),
        ("/nonexistent/thing.obj", "thing.object.toml"),
    ] {
        let o = mfp(&["grasp-scene", spec, "--out", out.to_str().unwrap()]);
        assert!(!o.status.success(), "{spec}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(err.trim_end().lines().count(), 1, "{spec}: {err}");
        assert!(err.contains(needle), "{spec}: {err}");
    }
    assert!(!out.exists(), "nothing is written for a bad object");
}
