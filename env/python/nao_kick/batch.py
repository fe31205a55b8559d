"""``evaluate_batch``: the fast path for black-box loops."""

from __future__ import annotations

from typing import Any

import numpy as np

from ._core import RustBatchEvaluator

_CACHE: dict[tuple, RustBatchEvaluator] = {}


def _key(threads: int, options: dict[str, Any]) -> tuple:
    return (threads, tuple(sorted((k, repr(v)) for k, v in options.items())))


def evaluate_batch(actions: Any, seed: int, threads: int = 2, **options: Any) -> tuple[np.ndarray, list[dict]]:
    """Kicks once per row of ``actions`` [N, D] in Rust on ``threads`` threads (GIL released).

    Episode ``i`` is seeded from ``(seed, i)``, so the result does not depend on ``threads``.
    Returns ``(rewards[N], infos)``. The evaluator for a (threads, options) pair is built once
    and kept.
    """
    a = np.ascontiguousarray(np.asarray(actions, dtype=np.float64))
    if a.ndim != 2:
        raise ValueError(f"actions must be a 2-D array [N, D], got shape {a.shape}")
    key = _key(threads, options)
    ev = _CACHE.get(key)
    if ev is None:
        ev = RustBatchEvaluator(threads, **options)
        _CACHE[key] = ev
    if a.shape[1] != ev.action_dim:
        raise ValueError(f"actions must have {ev.action_dim} columns, got {a.shape[1]}")
    return ev.evaluate(a, int(seed))
