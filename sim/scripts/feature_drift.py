#!/usr/bin/env python3
"""Checks that the wheel build and the test build compile their shared dependencies alike.

`cargo test --release --workspace` and maturin's build of the wheel (the nao-kick-env package
alone, with its `python` feature) resolve features separately. Where a shared crate gets other
features in one of them, cargo compiles it, and everything above it (serde, nalgebra, parry,
rapier, ...), a second time: about 4.5 of CI's minutes on a slow host. The root Cargo.toml and
env/Cargo.toml list the features that make the two agree; this script says which crates differ
after a dependency change, and exits 1 if any does.

    python3 sim/scripts/feature_drift.py

Standard library and cargo only (`cargo tree`, offline once the dependencies are fetched).
"""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
LINE = re.compile(r"^(\S+) (v\S+)(?: \([^)]*\))* \[([^\]]*)\]")


def features(*args):
    """{(crate, version): set of features} of one build's dependency graph."""
    out = subprocess.run(
        ["cargo", "tree", "--prefix", "none", "-f", "{p} [{f}]", *args],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    graph = {}
    for line in out.splitlines():
        m = LINE.match(line.strip())
        if m:
            key = (m[1], m[2])
            graph.setdefault(key, set()).update(f for f in m[3].split(",") if f)
    return graph


def main():
    test = features("--workspace", "-e", "normal,build,dev")
    wheel = features("-p", "nao-kick-env", "--features", "python", "-e", "normal,build")
    drift = []
    for key in sorted(wheel.keys() & test.keys()):
        if key[0] == "nao-kick-env":
            continue  # differs by its own `python` feature, as it must
        only_test, only_wheel = test[key] - wheel[key], wheel[key] - test[key]
        if only_test or only_wheel:
            drift.append((key, sorted(only_test), sorted(only_wheel)))
    for (name, version), t, w in drift:
        print(f"{name} {version}: test build only {t}, wheel only {w}")
    if drift:
        print(
            f"{len(drift)} shared crate(s) compiled twice: add the test-only features to "
            "env/Cargo.toml's `python` dependencies and the wheel-only ones to the root "
            "Cargo.toml",
            file=sys.stderr,
        )
        return 1
    print(f"{len(wheel.keys() & test.keys())} shared crates, same features in both builds")
    return 0


if __name__ == "__main__":
    sys.exit(main())
