#!/usr/bin/env python3
"""Reproduces the optimality note of docs/benchmarks.md: on the truncated-linear 20×20 grids
of `mfp generate peers`, mfp's α-expansion ends exactly where gco-v3's fixed-count loop
`expansion(50)` ends, and only gco-v3's run-to-convergence mode `expansion(-1)` differs.

Usage: python3 scripts/gco_schedules.py   (needs gco-wrapper 3.0.9; builds mfp in release)
"""

import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import compare_peers as cp  # noqa: E402


def main() -> int:
    cp.ensure_peers()
    mfp = cp.build_mfp()
    import gco
    import numpy as np

    work = Path(tempfile.mkdtemp(prefix="mfp-gco-"))
    index = cp.mfp_json(mfp, "generate", "peers", "--quick", "--out", work)
    print("| instance | mfp | gco expansion(50) | gco expansion(-1) |")
    print("|---|---:|---:|---:|")
    for inst in index["optimality"]:
        if "trunclin" not in inst["name"]:
            continue
        path = work / inst["file"]
        ours = cp.mfp_json(mfp, "infer", path)["energy"]
        m = cp.read_mrf(path)
        v = cp.label_cost_matrix(m)
        e = m["edges"]
        res = []
        for iters in (50, -1):
            g = gco.GCO()
            g.create_general_graph(m["n"], m["labels"])
            g.set_data_cost(m["unary"].astype(np.int32))
            g.set_all_neighbors(e[:, 0].astype(np.int32), e[:, 1].astype(np.int32), e[:, 2].astype(np.int32))
            g.set_smooth_cost(v.astype(np.int32))
            g.expansion(iters)
            res.append(cp.energy(m, g.get_labels()))
            g.destroy_graph()
        print(f"| {inst['name']} | {ours:.0f} | {res[0]:.0f} | {res[1]:.0f} |")
    subprocess.run(["rm", "-rf", str(work)], check=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
