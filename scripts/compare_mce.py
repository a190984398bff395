#!/usr/bin/env python3
"""Side-by-side timing of soft backward induction + occupancies: rl-core vs imitation 1.0.1.

For each branch factor (5: sparse; 200: every successor possible, about half the tensor
stored) the script builds imitation's random MDP (`RandomMDP`, which imitation 1.0.1 ships
as `seals.diagnostics.random_trans.RandomTransitionEnv`) with 200 states, 4 actions and
horizon 100 from a fixed seed, dumps it to JSON, and times in the same run:

- imitation: `mce_partition_fh` + `mce_occupancy_measures` (the soft backward pass and the
  forward occupancy pass), and one iteration of its MCE IRL training loop
  (`MCEIRL.train(max_iter=1)` with a `BasicRewardNet` of default hidden sizes on the state
  observations, demonstrations = the expert's occupancy measure);
- rl-core: `cargo run --release -p rl-core --example soft_dp_timing` on the same JSON, which
  times the prepared path (`Dynamics` built once, `soft_backward_induction_with` +
  `state_occupancy_with`) and the one-shot `&FiniteMdp` path.

Medians over `--repeats` runs. Both sides' V_0 must agree to 1e-9 (absolute).
With `--write-doc` the table goes between the `compare_mce.py` markers of docs/benchmarks.md.

    python3 scripts/compare_mce.py --python /tmp/imit-venv/bin/python --repeats 30 --write-doc

Without `--python` a virtual environment is created (once) at target/peer-venvs/imitation and
`imitation==1.0.1` installed into it.
"""

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOC = os.path.join(ROOT, "docs", "benchmarks.md")
BEGIN, END = "<!-- BEGIN compare_mce.py -->", "<!-- END compare_mce.py -->"
N_STATES, N_ACTIONS, HORIZON, OBS_DIM = 200, 4, 100, 16
BRANCH_FACTORS = (5, 200)
V0_TOL = 1e-9


def worker(out_dir, repeats, seed):
    """Runs under the interpreter that has imitation: builds, dumps and times imitation."""
    import time

    import numpy as np
    import torch as th
    import imitation
    from imitation.algorithms import mce_irl
    from imitation.rewards import reward_nets

    try:  # imitation < 1.0 kept its own copy
        from imitation.envs.examples.model_envs import RandomMDP as make_env
    except ImportError:
        from seals.diagnostics.random_trans import RandomTransitionEnv as make_env

    def median_ms(f):
        f()  # warm-up
        samples = []
        for _ in range(repeats):
            start = time.perf_counter()
            f()
            samples.append((time.perf_counter() - start) * 1e3)
        return float(np.median(samples))

    results = {
        "imitation": imitation.__version__,
        "numpy": np.__version__,
        "torch": th.__version__,
        "torch_threads": th.get_num_threads(),
        "python": platform.python_version(),
        "cases": [],
    }
    for branch in BRANCH_FACTORS:
        env = make_env(
            n_states=N_STATES,
            n_actions=N_ACTIONS,
            branch_factor=branch,
            horizon=HORIZON,
            random_obs=True,
            obs_dim=OBS_DIM,
            generator_seed=seed + branch,
        )
        path = os.path.join(out_dir, f"random_mdp_b{branch}.json")
        with open(path, "w") as f:
            json.dump(
                {
                    "note": f"imitation {imitation.__version__} random MDP, branch factor "
                    f"{branch}, seed {seed + branch}; T as float32 values widened to f64",
                    "horizon": HORIZON,
                    "gamma": 1.0,
                    "transition": env.transition_matrix.astype(np.float64).tolist(),
                    "reward": np.asarray(env.reward_matrix, dtype=np.float64).tolist(),
                    "init": np.asarray(env.initial_state_dist, dtype=np.float64).tolist(),
                },
                f,
            )

        def soft_dp():
            _, _, pi = mce_irl.mce_partition_fh(env)
            return mce_irl.mce_occupancy_measures(env, pi=pi)

        v, _, pi = mce_irl.mce_partition_fh(env)
        _, dcum = mce_irl.mce_occupancy_measures(env, pi=pi)
        soft_ms = median_ms(soft_dp)

        # One iteration of the MCE IRL loop, the expert's occupancy as demonstrations.
        net = reward_nets.BasicRewardNet(
            env.observation_space,
            env.action_space,
            use_action=False,
            use_next_state=False,
            use_done=False,
        )
        trainer = mce_irl.MCEIRL(
            dcum,
            env,
            net,
            rng=np.random.default_rng(seed),
            log_interval=None,
        )
        irl_ms = median_ms(lambda: trainer.train(max_iter=1))
        results["cases"].append(
            {
                "branch": branch,
                "json": path,
                "nnz": int(np.count_nonzero(env.transition_matrix)),
                "soft_ms": soft_ms,
                "irl_step_ms": irl_ms,
                "v0": v[0].tolist(),
                "dcum": dcum.tolist(),
            }
        )
    with open(os.path.join(out_dir, "imitation.json"), "w") as f:
        json.dump(results, f)


def default_python():
    venv = os.path.join(ROOT, "target", "peer-venvs", "imitation")
    python = os.path.join(venv, "bin", "python")
    if not os.path.exists(python):
        subprocess.run([sys.executable, "-m", "venv", venv], check=True)
        subprocess.run([python, "-m", "pip", "install", "imitation==1.0.1"], check=True)
    return python


def machine():
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    busy = " (busy: other work shared the cores, so the timings are noisy)" \
        if load > 0.5 * (os.cpu_count() or 1) else ""
    return f"{cpu}, {os.cpu_count()} logical cores, load average {load:.2f} at start{busy}"


def write_doc(text):
    with open(DOC) as f:
        doc = f.read()
    start, end = doc.index(BEGIN) + len(BEGIN), doc.index(END)
    with open(DOC, "w") as f:
        f.write(doc[:start] + "\n" + text + doc[end:])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--python", help="an interpreter with imitation 1.0.1 installed")
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--seed", type=int, default=20240)
    ap.add_argument("--write-doc", action="store_true")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(args.worker, args.repeats, args.seed)
        return 0
    if args.repeats < 1:
        ap.error("--repeats must be ≥ 1")

    host = machine()
    python = args.python or default_python()
    subprocess.run(
        ["cargo", "build", "--release", "-q", "-p", "rl-core", "--example", "soft_dp_timing"],
        cwd=ROOT,
        check=True,
    )
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run(
            [python, os.path.abspath(__file__), "--worker", tmp,
             "--repeats", str(args.repeats), "--seed", str(args.seed)],
            check=True,
        )
        with open(os.path.join(tmp, "imitation.json")) as f:
            peer = json.load(f)
        rows, ok = [], True
        for case in peer["cases"]:
            out = subprocess.run(
                ["cargo", "run", "--release", "-q", "-p", "rl-core", "--example",
                 "soft_dp_timing", "--", case["json"], "--repeats", str(args.repeats)],
                cwd=ROOT, check=True, capture_output=True, text=True,
            ).stdout
            ours = json.loads(out.strip().splitlines()[-1])
            dv = max(abs(a - b) for a, b in zip(ours["v0"], case["v0"]))
            dd = max(abs(a - b) for a, b in zip(ours["dcum"], case["dcum"]))
            agree = dv <= V0_TOL
            ok &= agree
            rows.append((case, ours, dv, dd, agree))

    cmd = "python3 scripts/compare_mce.py" + (f" --python {args.python}" if args.python else "") \
        + f" --repeats {args.repeats} --seed {args.seed}" + (" --write-doc" if args.write_doc else "")
    lines = [
        f"Measured {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC on {host}; "
        f"imitation {peer['imitation']} (numpy {peer['numpy']}, torch {peer['torch']} with "
        f"{peer['torch_threads']} threads, Python {peer['python']}). Command: `{cmd}`. "
        f"Random MDP: {N_STATES} states × {N_ACTIONS} actions, H = {HORIZON}, γ = 1, τ = 1, "
        f"state rewards from {OBS_DIM}-dimensional observations; medians of {args.repeats} runs.",
        "",
        "| branch factor (stored T entries) | rl-core layout | imitation `mce_partition_fh` + "
        "`mce_occupancy_measures` | imitation `MCEIRL` iteration | rl-core prepared "
        "(`Dynamics` + `_with`) | rl-core one-shot (`&FiniteMdp`) | speed-up vs MCEIRL iteration "
        "| speed-up vs partition + occupancy | max abs ΔV_0 / ΔDcum |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for case, ours, dv, dd, agree in rows:
        lines.append(
            f"| {case['branch']} ({case['nnz']}) | {ours['representation']} "
            f"| {case['soft_ms']:.2f} ms | {case['irl_step_ms']:.2f} ms "
            f"| {ours['prepared_ms']:.3f} ms | {ours['oneshot_ms']:.3f} ms "
            f"| {case['irl_step_ms'] / ours['prepared_ms']:.0f}× "
            f"| {case['soft_ms'] / ours['prepared_ms']:.0f}× "
            f"| {dv:.1e} / {dd:.1e}{'' if agree else ' (DISAGREE)'} |"
        )
    table = "\n".join(lines) + "\n"
    print(table)
    if args.write_doc:
        write_doc(table)
        print(f"wrote {os.path.relpath(DOC, ROOT)}")
    if not ok:
        print(f"V_0 differs by more than {V0_TOL}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
