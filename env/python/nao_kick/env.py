"""The single kick as a ``gymnasium.Env``."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ._core import RustKickEnv

_RESET_OPTIONS = ("ball_offset_m", "speed")


def check_action(action: Any, dim: int) -> np.ndarray:
    """The action as a float64 vector of length ``dim``; ``ValueError`` otherwise."""
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (dim,):
        raise ValueError(f"action must have shape ({dim},), got {a.shape}")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise ValueError(f"action[{bad[0]}] is {a[bad[0]]}: actions must be finite")
    return np.ascontiguousarray(a)


def observation_space(dim: int) -> spaces.Box:
    """Ball x, y relative to the kick sole (±1 m), kick speed (0..2), direction (±π), then the
    joint angles (±π rad)."""
    low = np.full(dim, -np.pi, dtype=np.float32)
    high = np.full(dim, np.pi, dtype=np.float32)
    low[:2], high[:2] = -1.0, 1.0
    low[2], high[2] = 0.0, 2.0
    return spaces.Box(low, high, (dim,), np.float32)


class KickEnv(gym.Env):
    """One kick per episode on the simulated NAO (Rapier), balanced by the ZMP preview controller.

    Observation (float32): ball position relative to the kick sole (x, y, m), requested kick speed,
    kick direction (rad), then the 24 measured joint angles. ``reset(options=...)`` can set the
    context for one episode: ``ball_offset_m`` (x, y) and ``speed``.
    """

    metadata = {"render_modes": []}

    def __init__(self, render_mode: str | None = None, **options: Any) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r} is not available (no renderer); use None")
        self.render_mode = None
        self._options = dict(options)
        self._rust = RustKickEnv(**options)
        d, o = self._rust.action_dim, self._rust.observation_dim
        if self._options.get("action", "offset") == "raw":
            self.action_space = spaces.Box(-np.inf, np.inf, (d,), np.float32)
        else:
            self.action_space = spaces.Box(-1.0, 1.0, (d,), np.float32)
        self.observation_space = observation_space(o)
        self._obs: np.ndarray | None = None
        self._closed = False

    @property
    def rust(self) -> RustKickEnv:
        """The Rust env underneath."""
        return self._rust

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        opts = dict(options or {})
        unknown = sorted(set(opts) - set(_RESET_OPTIONS))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; known: {list(_RESET_OPTIONS)}")
        episode_seed = int(self.np_random.integers(0, 2**63 - 1))
        offset = opts.get("ball_offset_m")
        obs = self._rust.reset(
            episode_seed,
            ball_offset_m=None if offset is None else (float(offset[0]), float(offset[1])),
            speed=None if opts.get("speed") is None else float(opts["speed"]),
        )
        self._obs = obs.astype(np.float32)
        return self._obs.copy(), {"episode_seed": episode_seed}

    def step(self, action: Any):
        if self._obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        a = check_action(action, self.action_space.shape[0])
        reward, info = self._rust.step(a)
        obs = self._obs.copy()
        self._obs = None  # one kick per episode
        return obs, float(reward), True, False, info

    def kick_file(self, action: Any, name: str = "python_kick") -> str:
        """The kick file (TOML) that ``nao-kick kick --kick FILE`` replays, for an action."""
        return self._rust.kick_file(check_action(action, self.action_space.shape[0]), name)

    def close(self) -> None:
        self._closed = True

    # pickling (Ray, deepcopy, subprocess vector envs): rebuilt from the options
    def __getstate__(self) -> dict[str, Any]:
        return {"options": dict(self._options), "np_random_state": self._np_random.bit_generator.state if self._np_random is not None else None}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(**state["options"])
        if state.get("np_random_state") is not None:
            self._np_random = np.random.Generator(np.random.PCG64())
            self._np_random.bit_generator.state = state["np_random_state"]
