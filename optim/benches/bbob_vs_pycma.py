#!/usr/bin/env python3
"""Side-by-side table: nao-kick's CMA-ES against pycma on BBOB f1, f8, f10 in 10-D and 20-D.

Median evaluations to reach f - f_opt <= 1e-8 from the origin with sigma0 = 2. The nao-kick
column runs `nao-kick bbob` (build it first: cargo build --release). The pycma column runs
`cma` live when it is installed (pip install cma), on instances drawn the same way (x_opt
uniform in [-4, 4]^n, [-3, 3]^n for f8, a random rotation for f10), and always prints the
reference medians measured with COCO (shared/reference/values.md).

Usage: python3 optim/benches/bbob_vs_pycma.py [--runs 9] [--seed 1]
"""
import argparse
import json
import math
import statistics
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
REFERENCE = {("sphere", 10): 1393, ("sphere", 20): 2645, ("rosenbrock", 10): 5366,
             ("rosenbrock", 20): 17919, ("ellipsoid", 10): 4015, ("ellipsoid", 20): 13421}


def ours(function, dim, runs, seed):
    out = subprocess.run([str(ROOT / "target/release/nao-kick"), "bbob", "--function", function, "--dim", str(dim),
                          "--runs", str(runs), "--seed", str(seed), "--restarts", "4"],
                         check=True, capture_output=True, text=True).stdout
    v = json.loads(out)
    return v["median_evals"], v["solved"], v["runs_restarted"]


def pycma_live(function, dim, runs, seed):
    try:
        import cma
        import numpy as np
    except ImportError:
        return None
    rng = np.random.default_rng(seed)
    evals = []
    for _ in range(runs):
        span = 3.0 if function == "rosenbrock" else 4.0
        xopt = rng.uniform(-span, span, dim)
        q, _ = np.linalg.qr(rng.standard_normal((dim, dim)))

        def tosz(x):
            xh = np.where(x != 0, np.log(np.abs(x) + 1e-300), 0.0)
            c1 = np.where(x > 0, 10.0, 5.5)
            c2 = np.where(x > 0, 7.9, 3.1)
            return np.sign(x) * np.exp(xh + 0.049 * (np.sin(c1 * xh) + np.sin(c2 * xh)))

        def f(x):
            x = np.asarray(x)
            if function == "sphere":
                return float(np.sum((x - xopt) ** 2))
            if function == "rosenbrock":
                z = max(1.0, math.sqrt(dim) / 8) * (x - xopt) + 1
                return float(np.sum(100 * (z[:-1] ** 2 - z[1:]) ** 2 + (z[:-1] - 1) ** 2))
            z = tosz(q @ (x - xopt))
            return float(np.sum(10 ** (6 * np.arange(dim) / (dim - 1)) * z ** 2))

        es = cma.CMAEvolutionStrategy(np.zeros(dim), 2.0, {"ftarget": 1e-8, "verbose": -9,
                                                            "seed": int(rng.integers(1, 2**31))})
        es.optimize(f)
        evals.append(es.result.evaluations if es.result.fbest <= 1e-8 else math.inf)
    return statistics.median(evals)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=9)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    print("| function | n | nao-kick median (solved, restarted) | pycma live | pycma 4.6 reference | nao-kick / reference |")
    print("|---|---|---|---|---|---|")
    for (function, dim), ref in REFERENCE.items():
        m, solved, restarted = ours(function, dim, a.runs, a.seed)
        live = pycma_live(function, dim, a.runs, a.seed)
        live_s = "not installed" if live is None else f"{live:.0f}"
        print(f"| {function} | {dim} | {m:.0f} ({solved}/{a.runs}, {restarted}) | {live_s} | {ref} | {m / ref:.3f} |")


if __name__ == "__main__":
    main()
