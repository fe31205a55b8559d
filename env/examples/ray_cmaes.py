"""Optimise the kick with the Rust CMA-ES, evaluating each generation over Ray actors.

Runs unchanged on a laptop and on a cluster:

    python env/examples/ray_cmaes.py                 # ray.init(num_cpus=2) on this machine
    python env/examples/ray_cmaes.py --address auto  # an existing cluster (ray start --head ...)

``optimise`` takes any ``evaluate(actions, seed) -> (rewards, infos)``: the Ray evaluator or
``nao_kick.evaluate_batch`` in-process give the same best result for the same seed.
"""

from __future__ import annotations

import argparse

import numpy as np

import nao_kick


def optimise(evaluate, generations: int = 10, seed: int = 1, sigma0: float = 0.3) -> float:
    """CMA-ES on the kick's DMP weight offsets; returns the best reward found."""
    es = nao_kick.CMAES(np.zeros(90), sigma0, seed=seed)
    for g in range(generations):
        x = es.ask()
        rewards, _ = evaluate(x, seed * 100003 + g)
        es.tell(-np.asarray(rewards))
        print(f"generation {g + 1}: best reward so far {-es.best()[1]:.3f}", flush=True)
    return float(-es.best()[1])


def main() -> None:
    import ray

    from nao_kick.distributed import RayEvaluator

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--address", default=None, help="Ray cluster address (default: start Ray here)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--generations", type=int, default=10)
    p.add_argument("--seed", type=int, default=1)
    a = p.parse_args()
    if a.address:
        ray.init(address=a.address)
    else:
        ray.init(num_cpus=a.workers, include_dashboard=False)
    ev = RayEvaluator(num_workers=a.workers, ball_noise_m=0.01)
    print(f"best reward: {optimise(ev.evaluate, a.generations, a.seed):.3f}")
    ray.shutdown()


if __name__ == "__main__":
    main()
