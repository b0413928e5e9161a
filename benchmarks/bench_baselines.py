"""Cost of the baseline controllers: closed loop (env + policy.predict) against the env under
random actions, single env and batched.

    python benchmarks/bench_baselines.py [--seconds 1.0] [--repeats 3]

Rows: the single env through ``gymnasium.make`` with random actions, then with each baseline
policy in the loop (``predict`` on the observation every step, the env's 10 kHz rate); the
batched ``IEDSVectorEnv`` (N = 16 and 64) with random actions and with the policy predicting for
the whole batch in one call; and ``predict`` alone. Each figure is the best of ``--repeats``
timed runs after a warm-up (numba compile excluded). Target: the closed loop at least half as
fast as the env under random actions. Speed is measured here, never asserted in tests.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import ieds_gym  # noqa: F401  (registers the ids)
from baselines.policies import CONTROLLER_NAMES, make_policy
from ieds_gym.envs import IEDSVectorEnv

ENV_ID = "ieds_gym/TorqueRipple-v0"


def _best(step: Callable[[int], None], n: int, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(n):
            step(i)
        best = min(best, time.perf_counter() - t0)
    return best


def _rate(step: Callable[[int], None], seconds: float, repeats: int, probe: int = 2000) -> float:
    _best(step, probe, 1)  # warm-up
    t = _best(step, probe, 1)
    n = max(probe, int(seconds * probe / t))
    return n / _best(step, n, repeats)


def single(policy_name: str | None, seconds: float, repeats: int) -> float:
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=0)
    pool = np.random.default_rng(0).uniform(-1, 1, (4096, 2)).astype(np.float32)
    pol = make_policy(policy_name) if policy_name else None
    box = {"obs": obs, "state": None, "ep": np.array([True])}

    def step(i: int) -> None:
        if pol is None:
            a = pool[i & 4095]
        else:
            a, box["state"] = pol.predict(box["obs"], box["state"], episode_start=box["ep"])
            box["ep"] = np.array([False])
        box["obs"], _, term, trunc, _ = env.step(a)
        if term or trunc:
            box["obs"], _ = env.reset()
            box["ep"] = np.array([True])

    return _rate(step, seconds, repeats)


def batched_pair(n_envs: int, policy_name: str, seconds: float, repeats: int
                 ) -> tuple[float, float]:
    """Env-steps/s of the batched env with random actions and with the policy, measured in
    alternating rounds (best of each), so that load from other processes hits both alike."""
    loops = []
    for name in (None, policy_name):
        venv = IEDSVectorEnv(n_envs)
        obs, _ = venv.reset(seed=0)
        pool = np.random.default_rng(0).uniform(-1, 1, (64, n_envs, 2)).astype(np.float32)
        pol = make_policy(name) if name else None
        box = {"obs": obs, "state": None, "ep": np.ones(n_envs, bool), "venv": venv,
               "pool": pool, "pol": pol}

        def step(i: int, box=box) -> None:
            if box["pol"] is None:
                a = box["pool"][i & 63]
            else:
                a, box["state"] = box["pol"].predict(box["obs"], box["state"],
                                                     episode_start=box["ep"])
            box["obs"], _, term, trunc, _ = box["venv"].step(a)
            box["ep"] = term | trunc  # NEXT_STEP autoreset: the reset obs comes next step

        _best(step, 200, 1)  # warm-up
        loops.append(step)
    t = _best(loops[0], 200, 1)
    n = max(200, int(seconds * 200 / t))
    best = [float("inf"), float("inf")]
    for _ in range(repeats):
        for j, step in enumerate(loops):
            best[j] = min(best[j], _best(step, n, 1))
    return n_envs * n / best[0], n_envs * n / best[1]


def predict_only(name: str, n_envs: int, repeats: int) -> float:
    pol = make_policy(name)
    obs = np.zeros((n_envs, 14), np.float32)
    obs[:, 1] = obs[:, 3] = 0.595
    obs[:, 10] = 0.2094
    _, st = pol.predict(obs)
    ep = np.zeros(n_envs, bool)

    def step(i: int) -> None:
        pol.predict(obs, st, episode_start=ep)

    return 1e6 / _rate(step, 0.3, repeats, probe=2000)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--controllers", nargs="*", default=list(CONTROLLER_NAMES))
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs; "
          f"best of {args.repeats}, ~{args.seconds:g} s each")
    rows = []
    base = single(None, args.seconds, args.repeats)
    rows.append(("single env, random actions", f"{base:,.0f}", "1.00"))
    for name in args.controllers:
        r = single(name, args.seconds, args.repeats)
        rows.append((f"single env + {name}", f"{r:,.0f}", f"{r / base:.2f}"))
    for n in (16, 64):
        for name in ("qpmr_ffhc", "speed_resonant"):
            b, r = batched_pair(n, name, args.seconds, args.repeats)
            rows.append((f"IEDSVectorEnv N={n}, random actions", f"{b:,.0f}", "1.00"))
            rows.append((f"IEDSVectorEnv N={n} + {name} (one predict per batch)", f"{r:,.0f}",
                         f"{r / b:.2f}"))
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
