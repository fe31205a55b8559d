"""A native vector env: ``step`` runs the whole batch of kicks in Rust, in parallel."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ._core import RustBatchEvaluator, RustKickEnv
from .env import observation_space


class KickVectorEnv(VectorEnv):
    """``num_envs`` one-kick episodes per ``step``, run by the Rust batch evaluator.

    Every episode ends after its step, so the env resets in the same step
    (``AutoresetMode.SAME_STEP``): ``step`` returns the next episodes' first observations and the
    finished ones' in ``info["final_obs"]``.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 2, threads: int = 2, render_mode: str | None = None, **options: Any) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r} is not available (no renderer); use None")
        if num_envs < 1:
            raise ValueError(f"num_envs must be ≥ 1, got {num_envs}")
        self.num_envs = int(num_envs)
        self.render_mode = None
        self._options = dict(options)
        self._batch = RustBatchEvaluator(threads, **options)
        self._probe = RustKickEnv(**options)
        d, o = self._probe.action_dim, self._probe.observation_dim
        if self._options.get("action", "offset") == "raw":
            self.single_action_space = spaces.Box(-np.inf, np.inf, (d,), np.float32)
        else:
            self.single_action_space = spaces.Box(-1.0, 1.0, (d,), np.float32)
        self.single_observation_space = observation_space(o)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._rng = np.random.default_rng()
        self._batch_seed: int | None = None
        self._obs: np.ndarray | None = None

    def _first_obs(self, batch_seed: int) -> np.ndarray:
        from ._core import evaluation_seed

        return np.stack([self._probe.reset(evaluation_seed(batch_seed, 0, i)) for i in range(self.num_envs)]).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if options:
            raise ValueError("KickVectorEnv.reset takes no options; set the context when making the env")
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._batch_seed = int(self._rng.integers(0, 2**63 - 1))
        self._obs = self._first_obs(self._batch_seed)
        return self._obs.copy(), {"batch_seed": np.full(self.num_envs, self._batch_seed, dtype=np.uint64)}

    def step(self, actions: Any):
        if self._batch_seed is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, self.single_action_space.shape[0]):
            raise ValueError(f"actions must have shape ({self.num_envs}, {self.single_action_space.shape[0]}), got {a.shape}")
        bad = np.argwhere(~np.isfinite(a))
        if bad.size:
            i, j = bad[0]
            raise ValueError(f"actions[{i}, {j}] is {a[i, j]}: actions must be finite")
        rewards, infos = self._batch.evaluate(np.ascontiguousarray(a), self._batch_seed)
        final = self._obs
        # the next episodes (same-step autoreset)
        self._batch_seed = int(self._rng.integers(0, 2**63 - 1))
        self._obs = self._first_obs(self._batch_seed)
        info: dict[str, Any] = {
            "final_obs": final,
            "distance_m": np.array([i.get("distance_m", 0.0) for i in infos]),
            "fell": np.array([bool(i.get("fell", True)) for i in infos]),
            "final_info": infos,
        }
        terminated = np.ones(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        return self._obs.copy(), np.asarray(rewards, dtype=np.float64), terminated, truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        pass
