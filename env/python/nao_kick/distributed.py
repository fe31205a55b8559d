"""Kick evaluations spread over Ray actors, each holding a Rust env.

``RayEvaluator`` plugs into the same ask/tell loop as :func:`nao_kick.evaluate_batch`: it takes
an [N, D] array and a seed and returns the rewards, with episode ``i`` seeded from ``(seed, i)``
exactly as the in-process evaluator does, so both give the same numbers. It runs unchanged on a
laptop (``ray.init()``) and on a cluster (``ray.init(address="auto")``). An actor that dies
mid-generation is replaced and its episode re-run, so the generation completes.

Ray is an optional extra: ``pip install nao_kick[ray]``.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ._core import evaluation_seed

try:
    import ray
    from ray.exceptions import RayActorError
except ImportError as e:  # pragma: no cover - exercised only without Ray
    raise ImportError("nao_kick.distributed needs Ray: pip install 'nao_kick[ray]'") from e


@ray.remote(num_cpus=1, max_restarts=0)
class KickActor:
    """One Rust env in a Ray worker process."""

    def __init__(self, options: dict[str, Any]) -> None:
        from ._core import RustKickEnv

        self.env = RustKickEnv(**options)

    def action_dim(self) -> int:
        return self.env.action_dim

    def run(self, index: int, action: np.ndarray, episode_seed: int, crash: bool = False) -> tuple[int, float, float, bool]:
        if crash:  # fault injection for tests: the worker process dies mid-generation
            os._exit(1)
        self.env.reset(episode_seed)
        reward, info = self.env.step(np.ascontiguousarray(action, dtype=np.float64))
        return index, float(reward), float(info.get("distance_m", 0.0)), bool(info.get("fell", True))


class RayEvaluator:
    """A pool of ``num_workers`` Ray actors, each with its own Rust env.

    ``evaluate(actions, seed)`` returns ``(rewards[N], infos)`` where each info has
    ``distance_m`` and ``fell``. ``replaced`` counts actors replaced after dying.
    """

    def __init__(self, num_workers: int = 2, **options: Any) -> None:
        if not ray.is_initialized():
            raise RuntimeError("call ray.init(...) first (ray.init(num_cpus=2) on a laptop, ray.init(address='auto') on a cluster)")
        if num_workers < 1:
            raise ValueError(f"num_workers must be ≥ 1, got {num_workers}")
        self.options = dict(options)
        self.actors = [KickActor.remote(self.options) for _ in range(num_workers)]
        self.action_dim = ray.get(self.actors[0].action_dim.remote())
        self.replaced = 0
        self._crash_at: int | None = None  # fault injection (tests): kill the actor running this row once

    def inject_crash_at(self, row: int) -> None:
        """Make the actor that gets row ``row`` of the next generation die (testing aid)."""
        self._crash_at = row

    def evaluate(self, actions: Any, seed: int) -> tuple[np.ndarray, list[dict[str, Any]]]:
        a = np.asarray(actions, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != self.action_dim:
            raise ValueError(f"actions must have shape [N, {self.action_dim}], got {a.shape}")
        if not np.all(np.isfinite(a)):
            i, j = np.argwhere(~np.isfinite(a))[0]
            raise ValueError(f"actions[{i}, {j}] is {a[i, j]}: actions must be finite")
        n = a.shape[0]
        rewards = np.empty(n)
        infos: list[dict[str, Any]] = [{} for _ in range(n)]
        todo = list(range(n))
        free = list(range(len(self.actors)))
        running: dict[Any, tuple[int, int]] = {}  # future -> (row, actor slot)
        while todo or running:
            while todo and free:
                row, slot = todo.pop(0), free.pop(0)
                crash = self._crash_at == row
                if crash:
                    self._crash_at = None
                seed_i = evaluation_seed(int(seed), 0, row)
                fut = self.actors[slot].run.remote(row, a[row], seed_i, crash)
                running[fut] = (row, slot)
            done, _ = ray.wait(list(running), num_returns=1)
            row, slot = running.pop(done[0])
            try:
                i, r, dist, fell = ray.get(done[0])
                rewards[i] = r
                infos[i] = {"distance_m": dist, "fell": fell, "seed": evaluation_seed(int(seed), 0, i)}
            except RayActorError:
                # the worker died: replace it and run the row again
                self.actors[slot] = KickActor.remote(self.options)
                self.replaced += 1
                todo.insert(0, row)
            free.append(slot)
        return rewards, infos

    def shutdown(self) -> None:
        for actor in self.actors:
            ray.kill(actor)
        self.actors = []
