"""Throughput of the Python paths: a Python loop over ``KickEnv.step`` against
``nao_kick.evaluate_batch`` on 2 threads, and the Rust batch evaluator without Python.

    python env/examples/bench_batch.py [--kicks 16] [--repeats 3] [--rust-bin target/release/nao-kick]

Prints one JSON object (medians over the repeats, kicks per second).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import time

import numpy as np

import nao_kick


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--kicks", type=int, default=48)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--rust-bin", default=None, help="nao-kick binary, to add the Rust-side figure (nao-kick bench --json)")
    a = p.parse_args()
    env = nao_kick.KickEnv()
    actions = np.zeros((a.kicks, 90))
    nao_kick.evaluate_batch(actions[:2], seed=0, threads=2)  # build the evaluator outside the clock
    loop, batch2, batch1 = [], [], []
    for r in range(a.repeats):
        t = time.perf_counter()
        for i in range(a.kicks):
            env.reset(seed=i)
            env.step(actions[i])
        loop.append(a.kicks / (time.perf_counter() - t))
        t = time.perf_counter()
        nao_kick.evaluate_batch(actions, seed=r, threads=2)
        batch2.append(a.kicks / (time.perf_counter() - t))
        nao_kick.evaluate_batch(actions[:1], seed=0, threads=1)
        t = time.perf_counter()
        nao_kick.evaluate_batch(actions, seed=r, threads=1)
        batch1.append(a.kicks / (time.perf_counter() - t))
    out = {
        "kicks": a.kicks,
        "repeats": a.repeats,
        "python_loop_kicks_per_s": statistics.median(loop),
        "evaluate_batch_1thread_kicks_per_s": statistics.median(batch1),
        "evaluate_batch_2threads_kicks_per_s": statistics.median(batch2),
    }
    out["speedup_batch2_vs_loop"] = out["evaluate_batch_2threads_kicks_per_s"] / out["python_loop_kicks_per_s"]
    if a.rust_bin:
        rust = json.loads(subprocess.run([a.rust_bin, "bench", "--json"], capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1])
        out["rust_2threads_kicks_per_s"] = rust["kick_evals_per_s_2threads"]
        out["batch2_vs_rust"] = out["evaluate_batch_2threads_kicks_per_s"] / rust["kick_evals_per_s_2threads"]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
