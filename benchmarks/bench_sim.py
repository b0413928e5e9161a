"""Simulator speed and memory: simulated seconds per wall-clock second on one core, JIT warm.

    python benchmarks/bench_sim.py [--duration 1.0] [--repeats 7] [--baseline /path/to/tree]

Prints a table for both integrators (``multirate``, the default, and ``rk4``) at dt = 10 us and
20 us on the full model (36 states, Condition 1), and the peak memory of a 10 s run (records at
every 100 us control period). With ``--baseline`` the same 10 us run of another checkout of
ieds-gym (for example the code before a change) is timed side by side: each configuration runs
in its own warm worker process and the workers take turns, ``--repeats`` times, so both see
the same machine load; the table reports the best of the turns and the ratio. Speed is
measured here, never asserted in tests: these machines are shared and noisy.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

# One worker: builds the simulators it is asked for (in the tree on its sys.path), then times
# one run per request line "<integrator> <dt> <duration>"; "-" as integrator means the tree's
# default (a tree without the integrator argument).
WORKER = r"""
import os, sys, time
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
from ieds_gym.physics.params import paper_preset
from ieds_gym.physics.simulator import Simulator
sims = {}
for line in sys.stdin:
    integ, dt, dur = line.split()
    dt, dur = float(dt), float(dur)
    key = (integ, dt)
    if key not in sims:
        sims[key] = (Simulator(paper_preset(), dt) if integ == "-"
                     else Simulator(paper_preset(), dt, integrator=integ))
        sims[key].reset(1000.0, 10.0)
        sims[key].run(10)  # JIT warm-up (compiled functions are cached on disk)
    sim = sims[key]
    sim.reset(1000.0, 10.0)
    n = int(round(dur / 1e-4))
    t0 = time.perf_counter()
    sim.run(n)
    print(time.perf_counter() - t0, flush=True)
"""


class Worker:
    """A warm simulator process over the ieds_gym found in ``tree`` (None: this one)."""

    def __init__(self, tree: Path | None):
        env = dict(os.environ)
        if tree is not None:
            env["PYTHONPATH"] = str(tree)
        self.proc = subprocess.Popen([sys.executable, "-c", WORKER], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, env=env,
                                     cwd=str(tree) if tree is not None else None)

    def time(self, integrator: str, dt: float, duration: float) -> float:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(f"{integrator} {dt!r} {duration!r}\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"benchmark worker failed ({integrator}, dt = {dt})")
        return float(line)

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=1.0, help="simulated s per timed run")
    ap.add_argument("--repeats", type=int, default=7, help="turns per configuration")
    ap.add_argument("--baseline", type=Path, default=None,
                    help="another ieds-gym checkout, timed side by side at 10 us")
    args = ap.parse_args()
    configs = [("this tree", None, "multirate", 10e-6), ("this tree", None, "rk4", 10e-6),
               ("this tree", None, "multirate", 20e-6), ("this tree", None, "rk4", 20e-6)]
    if args.baseline is not None:
        configs.insert(0, (f"baseline {args.baseline}", args.baseline.resolve(), "-", 10e-6))
    workers: dict[Path | None, Worker] = {}
    for _, tree, _, _ in configs:
        if tree not in workers:
            workers[tree] = Worker(tree)
    best = [float("inf")] * len(configs)
    for _ in range(args.repeats):  # round robin: every configuration sees the same load
        for i, (_, tree, integ, dt) in enumerate(configs):
            best[i] = min(best[i], workers[tree].time(integ, dt, args.duration))
    for w in workers.values():
        w.close()
    print("ieds-gym simulator, full model (Condition 1, 1000 rpm, 10 N·m), one core, JIT warm, "
          f"best of {args.repeats} interleaved runs of {args.duration:g} s")
    print(f"{'code':<40} {'integrator':>10} {'dt':>6} {'simulated s / wall s':>21} "
          f"{'vs first row':>12}")
    for (name, _, integ, dt), b in zip(configs, best, strict=True):
        label = "default" if integ == "-" else integ
        print(f"{name[:40]:<40} {label:>10} {dt * 1e6:>4.0f}us {args.duration / b:>21.1f} "
              f"{best[0] / b:>11.2f}x")
    from ieds_gym.physics.params import paper_preset
    from ieds_gym.physics.simulator import Simulator

    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    sim = Simulator(paper_preset(), 10e-6)
    sim.reset(1000.0, 10.0)
    t0 = time.perf_counter()
    res = sim.run(100_000)  # 10 s
    wall = time.perf_counter() - t0
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(f"10 s run at 10 us (multirate): records {res.records.nbytes / 2**20:.1f} MiB "
          f"({res.records.shape[0]} periods x {res.records.shape[1]} channels), "
          f"peak RSS {rss1 / 1024:.0f} MiB (grew {(rss1 - rss0) / 1024:.0f} MiB during the run, "
          f"wall {wall:.2f} s incl. compilation)")
    print(json.dumps({"best_wall_s": dict(zip([f"{c[0]}|{c[2]}|{c[3]}" for c in configs], best,
                                              strict=True))}))


if __name__ == "__main__":
    main()
