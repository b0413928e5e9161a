"""Simulator speed and memory: simulated seconds per wall-clock second on one core, JIT warm.

    python benchmarks/bench_sim.py [--duration 2.0] [--repeats 3]

Prints a table for dt = 10 us and 20 us on the full model (36 states, Condition 1), and the
peak memory of a 10 s run (records at every 100 us control period). Speed is measured here,
never asserted in tests: these machines are shared and noisy.
"""

from __future__ import annotations

import argparse
import os
import resource
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from ieds_gym.physics.params import paper_preset  # noqa: E402
from ieds_gym.physics.simulator import Simulator  # noqa: E402


def speed(dt: float, duration: float, repeats: int) -> tuple[float, float]:
    sim = Simulator(paper_preset(), dt)
    sim.reset(1000.0, 10.0)
    sim.run(10)  # JIT warm-up (compiled functions are cached on disk)
    n = int(round(duration / 1e-4))
    best = np.inf
    for _ in range(repeats):
        sim.reset(1000.0, 10.0)
        t0 = time.perf_counter()
        sim.run(n)
        best = min(best, time.perf_counter() - t0)
    steps = n * int(round(1e-4 / dt))
    return duration / best, steps / best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    rows = []
    for dt in (10e-6, 20e-6):
        sps, steps = speed(dt, args.duration, args.repeats)
        rows.append((f"{dt * 1e6:.0f} us", f"{sps:.1f}", f"{steps / 1e6:.2f}"))
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    sim = Simulator(paper_preset(), 10e-6)
    sim.reset(1000.0, 10.0)
    res = sim.run(100_000)  # 10 s
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print("ieds-gym simulator, full model (Condition 1), one core, JIT warm, best of "
          f"{args.repeats} runs of {args.duration:g} s")
    print(f"{'dt':>6}  {'simulated s / wall s':>21}  {'RK4 steps / s [1e6]':>20}")
    for r in rows:
        print(f"{r[0]:>6}  {r[1]:>21}  {r[2]:>20}")
    print(f"10 s run at 10 us: records {res.records.nbytes / 2**20:.1f} MiB "
          f"({res.records.shape[0]} periods x {res.records.shape[1]} channels), "
          f"peak RSS {rss1 / 1024:.0f} MiB (grew {(rss1 - rss0) / 1024:.0f} MiB during the run)")


if __name__ == "__main__":
    main()
