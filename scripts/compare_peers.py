#!/usr/bin/env python3
"""Side-by-side timings of mfp's inference engine against the C++ classics.

  * Boykov–Kolmogorov max-flow against PyMaxflow 1.3.2 (the BK C++ code),
  * alpha-expansion against gco-v3 through gco-wrapper 3.0.9,
  * optimality gaps against exact optima proved by Debian's toulbar2.

Both sides read the same instance files, written once by `mfp generate` (the generators the
criterion benches use), and both time the same span: from the built graph or model in memory
to the flow value or the final labelling (DESIGN.md §6). Parsing and construction are
excluded on both sides. Each timing is the median of --repeats runs; ratios are Rust/peer.

Usage:
    python3 scripts/compare_peers.py [--repeats 5] [--quick] [--write-doc]

--write-doc replaces the generated section of docs/benchmarks.md with the table.
"""

from __future__ import annotations

import argparse
import datetime as dt
import gzip
import importlib
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PEERS = {"maxflow": ("PyMaxflow", "1.3.2"), "gco": ("gco-wrapper", "3.0.9")}
BEGIN = "<!-- BEGIN compare_peers.py -->"
END = "<!-- END compare_peers.py -->"


def ensure_peers() -> None:
    """Installs the pinned peers from the package registry when they are missing."""
    for module, (package, version) in PEERS.items():
        try:
            importlib.import_module(module)
            continue
        except ImportError:
            pass
        print(f"installing {package}=={version}", file=sys.stderr)
        subprocess.check_call([sys.executable, "-m", "pip", "install", "-q", "numpy", f"{package}=={version}"])


def build_mfp() -> Path:
    subprocess.check_call(["cargo", "build", "--release", "-q", "-p", "mfp"], cwd=ROOT)
    return ROOT / "target" / "release" / "mfp"


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}"


def open_text(path: Path):
    with open(path, "rb") as f:
        magic = f.read(2)
    return gzip.open(path, "rt") if magic == b"\x1f\x8b" else open(path, "r")


# ---------------------------------------------------------------- readers (peer side)

def read_dimacs(path: Path):
    """Returns (n, source, sink, arcs[m, 3] as float64) with 0-based ids."""
    import numpy as np

    n = s = t = None
    rows = []
    with open_text(path) as f:
        for line in f:
            if not line or line[0] == "c":
                continue
            if line[0] == "a":
                rows.append(line[2:])
            elif line[0] == "p":
                n = int(line.split()[2])
            elif line[0] == "n":
                _, ident, kind = line.split()
                if kind == "s":
                    s = int(ident) - 1
                else:
                    t = int(ident) - 1
    arcs = np.loadtxt(rows, dtype=np.float64, ndmin=2)
    arcs[:, 0] -= 1
    arcs[:, 1] -= 1
    return n, s, t, arcs


def read_mrf(path: Path):
    """The `.mrf` v1 format of DESIGN.md §4 → dict with unary[N, L], edges[M, 3], cost."""
    import numpy as np

    lines = [ln.strip() for ln in open_text(path) if ln.strip() and not ln.startswith("c")]
    head = {}
    i = 0
    while lines[i] != "unary":
        key, *vals = lines[i].split()
        head[key] = vals
        i += 1
    n, labels, m = int(head["sites"][0]), int(head["labels"][0]), int(head["edges"][0])
    unary = np.loadtxt(lines[i + 1 : i + 1 + n], dtype=np.float64, ndmin=2)
    j = i + 1 + n
    assert lines[j] == "edges_list"
    edges = np.loadtxt(lines[j + 1 : j + 1 + m], dtype=np.float64, ndmin=2) if m else np.zeros((0, 3))
    kind, *params = head["pairwise"]
    return {"n": n, "labels": labels, "unary": unary, "edges": edges, "kind": kind,
            "params": [float(p) for p in params]}


def label_cost_matrix(model):
    import numpy as np

    a = np.arange(model["labels"])
    d = np.abs(a[:, None] - a[None, :]).astype(np.float64)
    kind, p = model["kind"], model["params"]
    if kind == "potts":
        return p[0] * (d > 0)
    if kind == "trunc_linear":
        return p[0] * np.minimum(d, p[1])
    if kind == "trunc_quadratic":
        return p[0] * np.minimum(d * d, p[1])
    raise ValueError(kind)


def energy(model, labels) -> float:
    import numpy as np

    v = label_cost_matrix(model)
    e = model["edges"]
    i, j, w = e[:, 0].astype(int), e[:, 1].astype(int), e[:, 2]
    return float(model["unary"][np.arange(model["n"]), labels].sum() + (w * v[labels[i], labels[j]]).sum())


# ---------------------------------------------------------------- peers

def pymaxflow_time(path: Path, repeats: int):
    """Median seconds of `g.maxflow()` and the flow value. The graph is built as mfp's DIMACS
    reader builds it: s→v and v→t arcs become terminal weights (summed), s→t arcs a constant
    flow, arcs into s or out of t are dropped, and the arcs between two nodes (either
    direction, parallel ones summed) become one edge with a forward and a reverse capacity."""
    import maxflow
    import numpy as np

    n, s, t, arcs = read_dimacs(path)
    integral = bool(np.all(arcs[:, 2] == np.round(arcs[:, 2])))
    u, v, c = arcs[:, 0].astype(np.int64), arcs[:, 1].astype(np.int64), arcs[:, 2]
    src = (u == s) & (v != t) & (v != s)
    snk = (v == t) & (u != s) & (u != t)
    direct = float(c[(u == s) & (v == t)].sum())
    inner = (u != s) & (u != t) & (v != s) & (v != t) & (u != v)
    keep = np.ones(n, dtype=bool)
    keep[[s, t]] = False
    m = int(keep.sum())
    remap = -np.ones(n, dtype=np.int64)
    remap[keep] = np.arange(m)
    cap_s = np.zeros(m)
    cap_t = np.zeros(m)
    np.add.at(cap_s, remap[v[src]], c[src])
    np.add.at(cap_t, remap[u[snk]], c[snk])
    iu, iv, ic = remap[u[inner]], remap[v[inner]], c[inner]
    lo, hi = np.minimum(iu, iv), np.maximum(iu, iv)
    keys, first, inv = np.unique(lo * m + hi, return_index=True, return_inverse=True)
    fwd = np.zeros(len(keys))
    rev = np.zeros(len(keys))
    np.add.at(fwd, inv[iu < iv], ic[iu < iv])
    np.add.at(rev, inv[iu > iv], ic[iu > iv])
    # Keep the edges in the order of their first arc, as the Rust reader does.
    order = np.argsort(first, kind="stable")
    ei, ej, fwd, rev = (keys[order] // m), (keys[order] % m), fwd[order], rev[order]
    dtype = np.int32 if integral else np.float64
    times, flow = [], None
    for _ in range(repeats):
        g = (maxflow.GraphInt if integral else maxflow.GraphFloat)(m, len(ei))
        nodes = g.add_nodes(m)
        g.add_grid_tedges(nodes, cap_s.astype(dtype), cap_t.astype(dtype))
        g.add_edges(ei.astype(np.int32), ej.astype(np.int32), fwd.astype(dtype), rev.astype(dtype))
        t0 = time.perf_counter()
        f = g.maxflow()
        times.append(time.perf_counter() - t0)
        flow = f + direct
    return statistics.median(times), flow


def gco_run(path: Path, repeats: int, algorithm: str = "expansion"):
    """Median seconds of gco-v3's `expansion()` from all labels 0 (its default start, the
    same as mfp's), sequential label order, until convergence; and the final energy."""
    import gco
    import numpy as np

    model = read_mrf(path)
    v = label_cost_matrix(model)
    e = model["edges"]
    times, en = [], None
    for _ in range(repeats):
        g = gco.GCO()
        g.create_general_graph(model["n"], model["labels"], energy_is_float=False)
        g.set_data_cost(model["unary"].astype(np.int32))
        g.set_all_neighbors(e[:, 0].astype(np.int32), e[:, 1].astype(np.int32), e[:, 2].astype(np.int32))
        g.set_smooth_cost(v.astype(np.int32))
        t0 = time.perf_counter()
        if algorithm == "expansion":
            g.expansion(-1)
        else:
            g.swap(-1)
        times.append(time.perf_counter() - t0)
        labels = g.get_labels()
        en = energy(model, labels)
        g.destroy_graph()
    return statistics.median(times), en


def gco_isolated(path: Path, repeats: int):
    """Runs gco in a child process: gco-v3 aborts the whole process on non-submodular moves."""
    code = (
        "import sys, json; sys.path.insert(0, %r); import compare_peers as c; "
        "t, e = c.gco_run(__import__('pathlib').Path(%r), %d); print(json.dumps([t, e]))"
        % (str(Path(__file__).parent), str(path), repeats)
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if r.returncode != 0:
        tail = (r.stderr.strip().splitlines() or ["exit %d" % r.returncode])[-1]
        return None, None, f"aborted ({tail[:60]})"
    t, e = json.loads(r.stdout.strip().splitlines()[-1])
    return t, e, ""


def mfp_json(mfp: Path, *args) -> dict:
    r = subprocess.run([str(mfp), *map(str, args), "--json"], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"mfp {' '.join(map(str, args))} failed: {r.stderr.strip()}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def toulbar2_version() -> str:
    exe = shutil.which("toulbar2")
    if exe is None:
        return "missing"
    text = subprocess.run([exe, "--version"], capture_output=True, text=True).stdout
    for word in text.replace(",", " ").split():
        if word[:1].isdigit() and "." in word:
            return word
    return "unknown version"


def toulbar2_optimum(model, workdir: Path, name: str, timeout: int):
    """Writes the model as WCSP (integer costs) and returns the proven optimum energy, or
    None if toulbar2 did not prove optimality within the timeout."""
    import numpy as np

    exe = shutil.which("toulbar2")
    if exe is None:
        return None, "toulbar2 missing (apt-get install toulbar2)"
    n, labels = model["n"], model["labels"]
    unary = model["unary"]
    v = label_cost_matrix(model)
    e = model["edges"]
    if not (np.all(unary == np.round(unary)) and np.all(v == np.round(v)) and np.all(e[:, 2] == np.round(e[:, 2]))):
        return None, "non-integer costs"
    offset = int(-min(0.0, unary.min()))
    top = int(unary.sum() + offset * n + (np.abs(e[:, 2]).sum() * np.abs(v).max()) + 1)
    path = workdir / f"{name}.wcsp"
    with open(path, "w") as f:
        f.write(f"{name} {n} {labels} {n + len(e)} {top}\n")
        f.write(" ".join([str(labels)] * n) + "\n")
        for p in range(n):
            f.write(f"1 {p} 0 {labels}\n")
            f.write("\n".join(f"{a} {int(unary[p, a]) + offset}" for a in range(labels)) + "\n")
        for i, j, w in e:
            f.write(f"2 {int(i)} {int(j)} 0 {labels * labels}\n")
            f.write("\n".join(f"{a} {b} {int(w * v[a, b])}" for a in range(labels) for b in range(labels)) + "\n")
    sol = workdir / f"{name}.sol"
    try:
        r = subprocess.run([exe, str(path), f"-w={sol}"], capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None, f"no proof in {timeout} s"
    if "Optimum:" not in r.stdout:
        return None, "no proof"
    labels_opt = np.array([int(x) for x in sol.read_text().split()], dtype=np.int64)
    return energy(model, labels_opt), ""


# ---------------------------------------------------------------- driver

def fmt_t(s):
    return "—" if s is None else (f"{s * 1e3:.1f} ms" if s < 10 else f"{s:.1f} s")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="skip the 1024² graphs and the 64-label instances")
    ap.add_argument("--write-doc", action="store_true", help="write the table into docs/benchmarks.md")
    ap.add_argument("--toulbar2-timeout", type=int, default=120)
    args = ap.parse_args()

    ensure_peers()
    mfp = build_mfp()
    work = Path(tempfile.mkdtemp(prefix="mfp-peers-"))
    index = mfp_json(mfp, "generate", "peers", "--out", work, *(["--quick"] if args.quick else []))
    rows_bk, rows_ex, rows_opt = [], [], []

    for inst in index["maxflow"]:
        path = work / inst["file"]
        rust = mfp_json(mfp, "maxflow", path, "--repeat", args.repeats)
        t_peer, flow_peer = pymaxflow_time(path, args.repeats)
        agree = abs(rust["flow"] - flow_peer) <= 1e-6 * max(1.0, abs(flow_peer))
        rows_bk.append((inst["name"], rust["nodes"], rust["arcs"], rust["solve_seconds"], t_peer,
                        rust["solve_seconds"] / t_peer, "yes" if agree else f"NO ({rust['flow']} vs {flow_peer})"))
        print(rows_bk[-1], file=sys.stderr)

    for inst in index["expansion"]:
        path = work / inst["file"]
        rust = mfp_json(mfp, "infer", path, "--algo", "expansion", "--repeat", args.repeats)
        t_peer, e_peer, note = gco_isolated(path, args.repeats)
        gap = None if e_peer is None else 100.0 * (rust["energy"] - e_peer) / abs(e_peer)
        rows_ex.append((inst["name"], rust["energy"], e_peer, gap, rust["solve_seconds"], t_peer,
                        None if t_peer is None else rust["solve_seconds"] / t_peer, note))
        print(rows_ex[-1], file=sys.stderr)

    for inst in index["optimality"]:
        model = read_mrf(work / inst["file"])
        opt, note = toulbar2_optimum(model, work, inst["name"], args.toulbar2_timeout)
        ours_mrf = mfp_json(mfp, "infer", work / inst["file"], "--algo", "expansion")["energy"]
        ours_uai = mfp_json(mfp, "infer", work / inst["uai"], "--algo", "expansion")["energy"]
        _, e_gco, gco_note = gco_isolated(work / inst["file"], 1)
        gap = lambda e: None if (e is None or opt is None) else 100.0 * (e - opt) / abs(opt)
        rows_opt.append((inst["name"], opt, ours_mrf, gap(ours_mrf), ours_uai, gap(ours_uai), e_gco, gap(e_gco),
                         "; ".join(x for x in (note, gco_note) if x)))
        print(rows_opt[-1], file=sys.stderr)

    pct = lambda g: "—" if g is None else f"{g:+.3f} %"
    num = lambda x: "—" if x is None else (f"{x:.0f}" if float(x).is_integer() else f"{x:.10g}")
    out = []
    out.append(f"Command: `python3 scripts/compare_peers.py --repeats {args.repeats}{' --quick' if args.quick else ''}`  ")
    out.append(f"Date: {dt.date.today().isoformat()}  ")
    out.append(f"Machine: {machine()}  ")
    out.append(f"Peers: PyMaxflow {importlib.import_module('maxflow').__version__}, gco-wrapper 3.0.9 (gco-v3), "
               f"toulbar2 {toulbar2_version()}  ")
    out.append(f"Medians of {args.repeats} solves each; ratio = mfp / peer (below 1 is faster).\n")
    out.append("### Boykov–Kolmogorov max-flow vs PyMaxflow\n")
    out.append("| instance | nodes | arcs | mfp | PyMaxflow | ratio | same flow |")
    out.append("|---|---:|---:|---:|---:|---:|---|")
    for r in rows_bk:
        out.append(f"| {r[0]} | {r[1]} | {r[2]} | {fmt_t(r[3])} | {fmt_t(r[4])} | **{r[5]:.2f}×** | {r[6]} |")
    out.append("\n### α-expansion vs gco-v3\n")
    out.append("| instance | mfp energy | gco-v3 energy | energy vs gco | mfp | gco-v3 | ratio | note |")
    out.append("|---|---:|---:|---:|---:|---:|---:|---|")
    for r in rows_ex:
        ratio = "—" if r[6] is None else f"**{r[6]:.2f}×**"
        out.append(f"| {r[0]} | {num(r[1])} | {num(r[2])} | {pct(r[3])} | {fmt_t(r[4])} | {fmt_t(r[5])} | {ratio} | {r[7]} |")
    out.append("\n### Optimality gap against toulbar2's proven optimum\n")
    out.append("| instance | optimum | mfp (.mrf) | gap | mfp (.uai) | gap | gco-v3 | gap | note |")
    out.append("|---|---:|---:|---:|---:|---:|---:|---:|---|")
    for r in rows_opt:
        out.append(f"| {r[0]} | {num(r[1])} | {num(r[2])} | {pct(r[3])} | {num(r[4])} | {pct(r[5])} | {num(r[6])} | {pct(r[7])} | {r[8]} |")
    table = "\n".join(out)
    raw = {"bk": rows_bk, "expansion": rows_ex, "optimality": rows_opt}
    (ROOT / "docs" / "benchmarks-peers.json").write_text(json.dumps(raw, indent=1) + "\n")
    print(table)
    if args.write_doc:
        doc = ROOT / "docs" / "benchmarks.md"
        text = doc.read_text()
        a, b = text.index(BEGIN), text.index(END)
        doc.write_text(text[: a + len(BEGIN)] + "\n" + table + "\n" + text[b:])
        print(f"wrote {doc}", file=sys.stderr)
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
