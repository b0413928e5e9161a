"""Scale-out on Ray: the quick leaderboard and short training seeds, serial vs Ray tasks.

Measures, side by side in one run:

* the quick leaderboard (``ieds-gym leaderboard --quick``: every registered policy x 5 entries
  x 3 seeds), and ``--seeds`` short training runs of the shipped TorqueRipple-v1 config;
* serial with 1 numba thread (torch 1 thread), serial with numba's default threads (the
  command without ``--ray``), and Ray with 1, 2, ... single-CPU workers up to the machine's
  cores (each worker 1 numba thread, 1 torch thread; ``--ray`` on the whole machine is the
  last);
* Ray's overhead: starting a local Ray, the first task (a worker process importing
  ``ieds_gym``), and the per-task cost of no-op tasks through the same task map.

Ray timings include each fresh Ray's worker start-up (processes, imports, numba cache loads);
``ray.init`` itself is reported apart. Every run's ``leaderboard.md`` is compared byte for
byte with the serial one's, every seed's exported weights with the serial run's.

Usage: ``python benchmarks/bench_scale.py [--timesteps 16384] [--seeds 4] [--skip-leaderboard]
[--skip-train]``. Targets: 2 workers >= 1.7x one; ``--ray`` on the whole machine no slower than
serial (within 10 %). On a shared machine other processes take cores too: the ratios are only
meaningful when the machine is otherwise idle (the load average is printed).
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numba
import numpy as np

DEFAULT_THREADS = numba.get_num_threads()


def _load() -> str:
    try:
        return "load average " + ", ".join(f"{x:.1f}" for x in os.getloadavg())
    except OSError:
        return "load average n/a"


def _noop(x: int) -> int:
    return x


def ray_overhead(n: int = 200) -> dict[str, float]:
    """ray.init, first task (worker start + imports), and per-task cost of no-op tasks."""
    import ray

    from ieds_gym.evaluation.distributed import ray_map

    t0 = time.perf_counter()
    ray.init(address="local", num_cpus=2, include_dashboard=False)
    init = time.perf_counter() - t0
    t0 = time.perf_counter()
    ray_map(_first_import, [()], ["first"])
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    ray_map(_noop, [(i,) for i in range(n)], [f"noop {i}" for i in range(n)])
    per_task = (time.perf_counter() - t0) / n
    ray.shutdown()
    return {"init_s": init, "first_task_s": first, "per_task_ms": 1e3 * per_task}


def _first_import() -> int:
    import ieds_gym.evaluation.report  # noqa: F401  (what a leaderboard task imports)

    return os.getpid()


class Table:
    """Rows printed as they finish (a slow row on a loaded machine shows the others first)."""

    def __init__(self, title: str):
        self.rows: list[tuple[str, float]] = []
        print(title)
        print(f"{'run':34s} {'wall [s]':>9} {'vs serial 1 thr':>16} {'vs Ray 1':>9} "
              f"{'outputs vs serial 1':>20}", flush=True)

    def add(self, name: str, wall: float, same: str) -> None:
        self.rows.append((name, wall))
        base = self.rows[0][1]
        one = next((w for n, w in self.rows if n.startswith("Ray, 1 ")), None)
        r1 = f"{one / wall:.2f}x" if one and name.startswith("Ray") else "-"
        print(f"{name:34s} {wall:9.1f} {base / wall:15.2f}x {r1:>9} {same:>20}   ({_load()})",
              flush=True)

    def close(self) -> None:
        walls = dict(self.rows)
        serial = walls.get(f"serial, {DEFAULT_THREADS} numba thread(s)")
        whole = [w for n, w in self.rows if n.startswith("Ray")][-1]
        if serial:
            print(f"--ray on the whole machine vs serial ({DEFAULT_THREADS} numba threads): "
                  f"{serial / whole:.2f}x (target >= 0.9x)", flush=True)


def _runs(workers: list[int], serial: Callable[[str], None], on_ray: Callable[[str], None],
          same: Callable[[str], str], table: Table) -> None:
    """serial with 1 numba thread, Ray with each worker count, serial with the default."""
    import ray

    plan = [("serial1", 1, None), *((f"ray{k}", None, k) for k in workers),
            (f"serial{DEFAULT_THREADS}", DEFAULT_THREADS, None)]
    for tag, threads, k in plan:
        if threads is not None:
            numba.set_num_threads(threads)
            t0 = time.perf_counter()
            serial(tag)
            wall = time.perf_counter() - t0
            name = f"serial, {threads} numba thread(s)"
        else:
            numba.set_num_threads(DEFAULT_THREADS)
            ray.init(address="local", num_cpus=k, include_dashboard=False)
            t0 = time.perf_counter()
            on_ray(tag)
            wall = time.perf_counter() - t0
            ray.shutdown()
            name = f"Ray, {k} worker(s) x 1 CPU"
        table.add(name, wall, "-" if tag == "serial1" else same(tag))
    numba.set_num_threads(DEFAULT_THREADS)
    table.close()


def leaderboard_runs(workers: list[int], out: Path) -> None:
    from ieds_gym.evaluation import registry
    from ieds_gym.evaluation.distributed import ray_leaderboard
    from ieds_gym.evaluation.report import run_leaderboard
    from ieds_gym.evaluation.suite import QUICK_SEEDS, get_entries

    specs = registry.select()
    entries = get_entries(None, quick=True)
    run_leaderboard(specs[:1], entries[:1], QUICK_SEEDS[:1], None, progress=False)  # warm-up
    table = Table(f"quick leaderboard ({len(specs)} policies x {len(entries)} entries x "
                  f"{len(QUICK_SEEDS)} seeds = {len(specs) * len(entries)} tasks)")

    def same(tag: str) -> str:
        return "same bytes" if ((out / tag / "leaderboard.md").read_bytes()
                                == (out / "serial1" / "leaderboard.md").read_bytes()) \
            else "DIFFERENT"

    _runs(workers,
          lambda tag: run_leaderboard(specs, entries, QUICK_SEEDS, out / tag, progress=False),
          lambda tag: ray_leaderboard(specs, entries, QUICK_SEEDS, out / tag, progress=False),
          same, table)


def train_runs(workers: list[int], n_seeds: int, timesteps: int, out: Path) -> None:
    from agents.config import load_config
    from agents.distributed import run_seeds

    cfg = load_config(None, env_id="ieds_gym/TorqueRipple-v1")
    seeds = list(range(n_seeds))
    run_seeds(cfg, [100], out / "warmup", timesteps=64, progress_bar=False)  # imports, caches
    table = Table(f"{n_seeds} training seeds x {timesteps} steps (TorqueRipple-v1 config, "
                  f"{cfg.train['n_envs']} lanes)")

    def on_ray(tag: str) -> None:
        s = run_seeds(cfg, seeds, out / tag, timesteps=timesteps, ray_address="local")
        assert not s["failed"], s["failed"]

    def same(tag: str) -> str:
        for seed in seeds:
            a, b = (np.load(out / x / f"TorqueRipple-v1_seed{seed}" / "policy" / "policy.npz")
                    for x in ("serial1", tag))
            if sorted(a) != sorted(b) or any(not np.array_equal(a[k], b[k]) for k in a):
                return "DIFFERENT"
        return "same weights"

    _runs(workers,
          lambda tag: run_seeds(cfg, seeds, out / tag, timesteps=timesteps, progress_bar=False),
          on_ray, same, table)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timesteps", type=int, default=16384, help="per training seed")
    ap.add_argument("--seeds", type=int, default=4, help="training seeds")
    ap.add_argument("--skip-leaderboard", action="store_true")
    ap.add_argument("--skip-train", action="store_true")
    args = ap.parse_args()
    cores = os.cpu_count() or 1
    workers = sorted({1, 2, cores})
    print(f"machine: {platform.platform()}, {cores} cores, numba default threads "
          f"{DEFAULT_THREADS}; {_load()} at start", flush=True)
    with tempfile.TemporaryDirectory(prefix="bench_scale_") as tmp:
        out = Path(tmp)
        if not args.skip_leaderboard:
            leaderboard_runs(workers, out / "lb")
        if not args.skip_train:
            train_runs(workers, args.seeds, args.timesteps, out / "train")
    o = ray_overhead()
    print(f"Ray overhead: ray.init {o['init_s']:.1f} s, first task (worker start, imports) "
          f"{o['first_task_s']:.2f} s, then {o['per_task_ms']:.1f} ms per no-op task")
    print(f"{_load()} at the end (a shared machine's other processes slow every row)")


if __name__ == "__main__":
    main()
