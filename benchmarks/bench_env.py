"""Speed of the environments: env steps per second at action_period=1 with random actions.

Measures, in one run:

* the single env through ``gymnasium.make`` (TimeLimit, OrderEnforcing, PassiveEnvChecker) and
  raw (``env.unwrapped``), with the default multirate integrator and with ``integrator="rk4"``;
* the batched ``IEDSVectorEnv`` for N = 1, 16, 64 (env-steps/s = N x steps/s), and its SB3
  adapter;
* the opt-in options, raw single env and batched N = 64: ``observation="features"`` (the 18
  demodulated error features kept in the kernel), ``action_mode="harmonic_incremental"``
  (12 increments, held coefficients in the observation) and both together, beside the default
  ``action_mode="harmonic"`` they compare with;
* gym-electric-motor's ``Cont-CC-PMSM-v0`` (same 100 us step, 4-state motor model only) when
  ``gym_electric_motor`` is importable (it is not a project dependency:
  ``pip install gym-electric-motor`` to include it).

Actions are drawn uniformly in [-1, 1] beforehand (so the env, not the sampler, is timed);
episodes reset when they end (the default 0.5 s episode, cached start). Each figure is the best
of ``--repeats`` timed runs after a warm-up (numba compile excluded).

Usage: ``python benchmarks/bench_env.py [--seconds 1.0] [--repeats 3]``.
Targets on the 2-core dev machine: single env >= 20 000 steps/s, batched >= 100 000 env-steps/s.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
import warnings
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

import ieds_gym
from ieds_gym.envs import IEDSVectorEnv

ENV_ID = "ieds_gym/TorqueRipple-v1"
#: The opt-in options timed (raw single env and batched N = 64), after the default rows.
OPTIONS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("action_mode='harmonic'", {"action_mode": "harmonic"}),
    ("observation='features'", {"observation": "features"}),
    ("action_mode='harmonic_incremental'", {"action_mode": "harmonic_incremental"}),
    ("features + harmonic_incremental", {"observation": "features",
                                         "action_mode": "harmonic_incremental"}),
)


def _time_loop(step: Callable[[int], None], n: int, repeats: int) -> float:
    """Best wall time of ``repeats`` runs of n calls of step(i)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(n):
            step(i)
        best = min(best, time.perf_counter() - t0)
    return best


def _rate(step: Callable[[int], None], probe: int, seconds: float, repeats: int) -> float:
    """Calls of step(i) per second: a warm-up and a timing of ``probe`` calls size the run to
    about ``seconds``, then the best of ``repeats`` runs."""
    _time_loop(step, probe, 1)  # warm-up
    t = _time_loop(step, probe, 1)
    n = max(probe, int(seconds * probe / t))
    return n / _time_loop(step, n, repeats)


def bench_single(env: gym.Env, seconds: float, repeats: int) -> float:
    """Steps/s of a single env (resetting at episode end)."""
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    pool = rng.uniform(-1.0, 1.0, (4096, *env.action_space.shape)).astype(np.float32)

    def step(i: int) -> None:
        _, _, term, trunc, _ = env.step(pool[i & 4095])
        if term or trunc:
            env.reset()

    return _rate(step, 2000, seconds, repeats)


def bench_vector(num_envs: int, seconds: float, repeats: int, **env_kwargs: Any) -> float:
    """Env-steps/s of the batched env with N lanes (NEXT_STEP autoreset)."""
    venv = IEDSVectorEnv(num_envs, **env_kwargs)
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    pool = rng.uniform(-1.0, 1.0, (64, *venv.action_space.shape))

    def step(i: int) -> None:
        venv.step(pool[i & 63])

    return num_envs * _rate(step, 200, seconds, repeats)


def bench_sb3(num_envs: int, full_info: bool, seconds: float, repeats: int) -> float:
    """Env-steps/s of the SB3 adapter (SAME_STEP autoreset, per-lane info dicts)."""
    from agents.sb3_vec_env import make_sb3_vec_env

    venv = make_sb3_vec_env(ENV_ID, num_envs=num_envs, full_info=full_info)
    venv.seed(0)
    venv.reset()
    rng = np.random.default_rng(0)
    pool = rng.uniform(-1.0, 1.0, (64, num_envs, 2)).astype(np.float32)

    def step(i: int) -> None:
        venv.step(pool[i & 63])

    return num_envs * _rate(step, 200, seconds, repeats)


def bench_gem(seconds: float, repeats: int) -> float | None:
    """Steps/s of gym-electric-motor's Cont-CC-PMSM-v0, or None when not installed."""
    try:
        import gym_electric_motor as gem
    except ImportError:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = gem.make("Cont-CC-PMSM-v0")
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        shape = env.action_space.shape
        pool = rng.uniform(-1.0, 1.0, (4096, *shape))

        def step(i: int) -> None:
            out = env.step(pool[i & 4095])
            if out[2] or out[3]:
                env.reset()

        return _rate(step, 500, seconds, repeats)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=1.0, help="timed seconds per figure")
    ap.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    args = ap.parse_args()
    s, r = args.seconds, args.repeats

    rows: list[tuple[str, int, float | None]] = []
    rows.append(("IEDSEnv via gymnasium.make (wrapped)", 1, bench_single(gym.make(ENV_ID), s, r)))
    rows.append(("IEDSEnv raw (env.unwrapped)", 1, bench_single(gym.make(ENV_ID).unwrapped, s, r)))
    rows.append(("IEDSEnv raw, integrator='rk4'", 1,
                 bench_single(gym.make(ENV_ID, integrator="rk4").unwrapped, s, r)))
    for n in (1, 16, 64):
        rows.append(("IEDSVectorEnv (one prange call per step)", n, bench_vector(n, s, r)))
    for n in (16, 64):
        rows.append(("SB3 adapter, full info", n, bench_sb3(n, True, s, r)))
        rows.append(("SB3 adapter, minimal info", n, bench_sb3(n, False, s, r)))
    for name, kw in OPTIONS:
        rows.append((f"IEDSEnv raw, {name}", 1, bench_single(gym.make(ENV_ID, **kw).unwrapped,
                                                              s, r)))
        rows.append((f"IEDSVectorEnv, {name}", 64, bench_vector(64, s, r, **kw)))
    rows.append(("gym-electric-motor Cont-CC-PMSM-v0", 1, bench_gem(s, r)))

    print(f"ieds-gym {ieds_gym.__version__}, {ENV_ID}, action_period=1 (100 us per step), "
          f"random actions")
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"numba threads {__import__('numba').get_num_threads()}")
    print()
    wd = max(42, *(len(name) for name, _, _ in rows))
    print(f"| {'environment':<{wd}} | {'N':>3} | {'env-steps/s':>12} | {'us / env-step':>13} |")
    print(f"|{'-' * (wd + 2)}|{'-' * 5}|{'-' * 14}|{'-' * 15}|")
    for name, n, v in rows:
        if v is None:
            print(f"| {name:<{wd}} | {n:>3} | {'not installed':>12} | {'':>13} |")
        else:
            print(f"| {name:<{wd}} | {n:>3} | {v:>12,.0f} | {1e6 / v:>13.2f} |")
    print()
    print("targets: single env >= 20,000 steps/s; batched >= 100,000 env-steps/s")


if __name__ == "__main__":
    main()
