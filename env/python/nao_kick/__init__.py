"""nao_kick: the NAO kick simulation of nao-kick as a Gymnasium environment.

One episode is one kick. The action is the kick DMP's weight vector as an offset from the
imitated hand-crafted kick, in [-1, 1] (``action="raw"`` takes the weights themselves); the reward
is the ball's distance along the kick direction, with penalties for a fall and for the ZMP leaving
the support polygon.

- :class:`KickEnv` — a ``gymnasium.Env`` (``gymnasium.make("nao_kick/Kick-v0", **options)``).
- :class:`KickVectorEnv` — a native vector env whose ``step`` runs the batch in Rust in parallel
  (``gymnasium.make_vec("nao_kick/Kick-v0", num_envs=N)``).
- :func:`evaluate_batch` — many kicks at once, the GIL released, for pycma / nevergrad loops.
- :class:`CMAES`, :class:`PIBB` — the Rust optimisers with ask/tell.
- :mod:`nao_kick.distributed` — the same evaluations spread over Ray actors (optional extra).

Options (keyword arguments everywhere): ``leg`` ("right"/"left"), ``ball_noise_m``,
``motor_spread``, ``turf_spread``, ``ball_offset_m`` (x, y), ``speed``, ``action``
("offset"/"raw"), ``action_scale``, ``world`` (a world TOML, as ``nao-kick --world``), ``kick``
(a kick file as ``nao-kick kick --kick`` takes: a Bézier kick, imitated, or a DMP kick file such
as a run folder's ``best_kick.toml``, which then centres the action space), ``max_roll_s``,
``n_weights``.
"""

from __future__ import annotations

import gymnasium as _gym

from ._core import CMAES, PIBB, RustBatchEvaluator, RustKickEnv, evaluation_seed, __version__
from .batch import evaluate_batch
from .env import KickEnv
from .vector import KickVectorEnv

__all__ = [
    "CMAES",
    "PIBB",
    "KickEnv",
    "KickVectorEnv",
    "RustBatchEvaluator",
    "RustKickEnv",
    "evaluate_batch",
    "evaluation_seed",
    "__version__",
]

if "nao_kick/Kick-v0" not in _gym.registry:
    _gym.register(
        id="nao_kick/Kick-v0",
        entry_point="nao_kick.env:KickEnv",
        vector_entry_point="nao_kick.vector:KickVectorEnv",
    )
