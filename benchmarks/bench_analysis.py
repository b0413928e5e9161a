"""Cost of the analysis and the figures against the simulation they analyse.

    python benchmarks/bench_analysis.py [--duration 12] [--repeats 2]

Runs ``ieds-gym simulate --scenario condition1 --duration D`` step by step: the simulation
(the simulator's stepping, ``summary["wall_s"]``), the analysis (the summary of the records,
the records-to-signals copy and the printed paper comparison with its peak-frequency search),
the figures (``plot_run``) and the saved files (``signals.npz``, ``summary.json``), in wall and
CPU seconds of this process (CPU time is what a shared machine does not inflate). Each figure
is the best of ``--repeats`` after a warm-up. Target: analysis + figures <= 20 % of the
simulation at 12 s. Imports ``ieds_gym.analysis.simulate`` (or the root-level
``ieds_gym.simulate`` of older trees), so the same script times an older checkout side by
side::

    cd OLD_TREE && python /path/to/benchmarks/bench_analysis.py
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

try:
    from ieds_gym.analysis import plots
    from ieds_gym.analysis import simulate as S
    from ieds_gym.tasks.scenarios import condition1
except ImportError:  # an older tree: the modules sat at the package root
    from ieds_gym.scenarios import condition1  # type: ignore[no-redef]

    from ieds_gym import plots  # type: ignore[no-redef]
    from ieds_gym import simulate as S  # type: ignore[no-redef]


class Clock:
    """Wall and CPU (this process) seconds; CPU time stays meaningful on a shared machine."""

    def __enter__(self) -> Clock:
        self.w0, self.c0 = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc) -> None:
        self.wall = time.perf_counter() - self.w0
        self.cpu = time.process_time() - self.c0


def _summary_work(r) -> None:
    """What run_scenario does after stepping: the records' signals and summary."""
    S.records_to_signals(r.records if getattr(r, "records", None) is not None else
                         _records(r))
    if hasattr(S, "summary_of"):
        from ieds_gym.analysis.metrics import Window

        S.summary_of(r.scenario, r.records, Window(r.scenario.settle))
    else:  # an older tree
        S.summarize(r.scenario, r.signals)


def _records(r):
    """Records of an older tree's result (which kept only the signals)."""
    import numpy as np

    from ieds_gym.physics import layout as L

    rec = np.zeros((len(r.signals["t"]), L.N_REC))
    rec[:, L.R_T] = r.signals["t"]
    return rec


def once(duration: float, out: Path) -> dict[str, tuple[float, float]]:
    """(wall, cpu) seconds of each phase of one run."""
    sc = condition1(duration=duration)
    with Clock() as run:
        r = S.run_scenario(sc)
    with Clock() as summ:
        _summary_work(r)
    with Clock() as paper:
        S.paper_comparison(r)
    with Clock() as figs:
        plots.plot_run(r, out)
    with Clock() as save:
        S.save_run(r, out, figures=False)
    return {"simulation": (run.wall - summ.wall, run.cpu - summ.cpu),
            "analysis": (summ.wall + paper.wall, summ.cpu + paper.cpu),
            "figures": (figs.wall, figs.cpu), "save": (save.wall, save.cpu)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=12.0)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        once(0.3, Path(tmp))  # warm-up: numba cache, matplotlib
        runs = [once(args.duration, Path(tmp)) for _ in range(args.repeats)]
    best = {k: tuple(min(r[k][i] for r in runs) for i in (0, 1)) for k in runs[0]}
    sim = best["simulation"]
    print(f"condition1, {args.duration:g} s at dt = 10 us, best of {args.repeats} "
          f"({S.__name__})")
    print(f"{'phase':<20} {'wall [s]':>9} {'CPU [s]':>8} {'CPU / simulation':>17}")
    for k, (w, c) in best.items():
        print(f"{k:<20} {w:9.3f} {c:8.3f} {c / sim[1]:16.1%}")
    aw = best["analysis"][0] + best["figures"][0]
    ac = best["analysis"][1] + best["figures"][1]
    print(f"{'analysis + figures':<20} {aw:9.3f} {ac:8.3f} {ac / sim[1]:16.1%}  "
          "(target <= 20 %)")


if __name__ == "__main__":
    main()
