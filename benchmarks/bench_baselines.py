"""Cost of the baseline controllers in the one rollout: closed loop (env + policy.predict)
against the same rollout under random actions, one lane and batched.

    python benchmarks/bench_baselines.py [--seconds 1.0] [--repeats 3]

Rows: :func:`ieds_gym.envs.rollout.rollout` with one lane under random actions, then with each
baseline policy (``predict`` on the observation every step, the env's 10 kHz rate); the same
with N = 16 and 64 lanes (the policy predicting for the whole batch in one call); and
``predict`` alone. Each figure is the best of ``--repeats`` timed rollouts after a warm-up
(numba compile excluded), the random and the policy rollouts alternating so that load from
other processes hits both alike. Speed is measured here, never asserted in tests.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable

import numpy as np

from baselines.policies import CONTROLLER_NAMES, make_policy
from ieds_gym.envs.rollout import rollout


class RandomPolicy:
    """Uniform random actions in [-1, 1] from a fixed pool (no RNG cost in the loop)."""

    def __init__(self, n_lanes: int):
        self.pool = np.random.default_rng(0).uniform(-1, 1, (64, n_lanes, 2)).astype(np.float32)
        self.k = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.k += 1
        return self.pool[self.k & 63], state


def _best(run: Callable[[], None], repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - t0)
    return best


def pair(n_lanes: int, name: str, seconds: float, repeats: int) -> tuple[float, float]:
    """Env-steps/s of the rollout with random actions and with the policy."""
    def make(policy, duration: float) -> Callable[[], None]:
        return lambda: rollout(policy, {"episode_duration": duration}, list(range(n_lanes)))

    make(RandomPolicy(n_lanes), 0.01)()  # warm-up (compile)
    t = _best(make(RandomPolicy(n_lanes), 0.05), 1)
    steps = max(500, int(round(seconds / t * 500)))
    duration = steps * 1e-4
    runs = [make(RandomPolicy(n_lanes), duration), make(make_policy(name), duration)]
    best = [float("inf"), float("inf")]
    for _ in range(repeats):
        for j, run in enumerate(runs):
            best[j] = min(best[j], _best(run, 1))
    return n_lanes * steps / best[0], n_lanes * steps / best[1]


def predict_only(name: str, n_envs: int, repeats: int) -> float:
    """Microseconds per ``predict`` call for ``n_envs`` observations."""
    pol = make_policy(name)
    obs = np.zeros((n_envs, 14), np.float32)
    obs[:, 1] = obs[:, 3] = 0.595
    obs[:, 10] = 0.2094
    _, st = pol.predict(obs)
    ep = np.zeros(n_envs, bool)
    n = 2000

    def run() -> None:
        for _ in range(n):
            pol.predict(obs, st, episode_start=ep)

    run()
    return 1e6 * _best(run, repeats) / n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--controllers", nargs="*", default=list(CONTROLLER_NAMES))
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs; "
          f"best of {args.repeats}, ~{args.seconds:g} s each")
    rows = []
    for n, names in ((1, args.controllers), (16, ("qpmr_ffhc", "speed_resonant")),
                     (64, ("qpmr_ffhc", "speed_resonant"))):
        for name in names:
            b, r = pair(n, name, args.seconds, args.repeats)
            rows.append((f"rollout N={n}, random actions", f"{b:,.0f}", "1.00"))
            rows.append((f"rollout N={n} + {name}", f"{r:,.0f}", f"{r / b:.2f}"))
    w = max(len(r[0]) for r in rows)
    print(f"{'loop':<{w}}  {'env-steps/s':>12}  {'vs random':>9}")
    for r in rows:
        print(f"{r[0]:<{w}}  {r[1]:>12}  {r[2]:>9}")
    print()
    print("predict alone (us per call):")
    for name in args.controllers:
        print(f"  {name:<16} n_envs=1: {predict_only(name, 1, args.repeats):6.2f}   "
              f"n_envs=64: {predict_only(name, 64, args.repeats):7.2f}")


if __name__ == "__main__":
    main()
