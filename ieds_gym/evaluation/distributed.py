"""Ray: a session helper, a fault-aware task map, and the leaderboard's cells as Ray tasks.

``ray`` is imported inside the functions only, so that ``import ieds_gym`` and every serial
command run without it (install the ``ray`` extra for ``--ray``).

Where things run: the driver (the ``ieds-gym`` process) builds the policies, submits one task
per (policy, suite entry) cell with 1 CPU, and writes every output file itself; a task gets
its policy object and entry through Ray's object store and returns its per-seed metrics and
trace the same way, so workers on other nodes need the same ``ieds-gym`` install (the
package, its shipped agents and Ray) but no shared disk.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from .evaluator import PolicySpec
from .report import ENV_ID, CellResult, evaluate_cell, run_leaderboard
from .suite import SuiteEntry

__all__ = ["LOCAL", "RAY_EXTRA", "RayTaskFailed", "add_ray_argument", "print_failures", "ray_cells",
           "ray_leaderboard", "ray_map", "ray_session", "single_thread"]

#: ``--ray`` given without an address: start a local Ray with this machine's cores.
LOCAL = "local"
RAY_EXTRA = 'pip install "ieds-gym[ray]"'
#: Retries of a task whose worker process died (killed, out of memory, node lost); a task
#: that raises is not retried (the same inputs raise again).
MAX_RETRIES = 3


class RayTaskFailed(RuntimeError):
    """Tasks that failed for good; ``failed`` maps each task's name to its error, and
    ``results`` holds the results of the tasks that finished (``None`` for the others).
    """

    def __init__(self, failed: dict[str, str], results: list[Any]):
        self.failed = failed
        self.results = results
        lines = "\n".join(f"  {name}: {err}" for name, err in failed.items())
        super().__init__(f"{len(failed)} of {len(results)} Ray task(s) failed:\n{lines}")


def add_ray_argument(parser: argparse.ArgumentParser) -> None:
    """``--ray [ADDRESS]``: run the work as Ray tasks (README, "On a cluster")."""
    parser.add_argument("--ray", nargs="?", const=LOCAL, default=None, metavar="ADDRESS",
                        help="run as Ray tasks: alone, on a local Ray with this machine's "
                             "cores; 'auto' or an address joins a running cluster (needs the "
                             "ray extra)")


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ImportError(f"--ray needs Ray: {RAY_EXTRA}") from None
    return ray


@contextlib.contextmanager
def ray_session(address: str | None = LOCAL, num_cpus: int | None = None) -> Iterator[Any]:
    """Connect to Ray for the duration of the block; yields the ``ray`` module.

    :param address: :data:`LOCAL` (or None): start a local Ray with ``num_cpus`` CPUs (default
        ``os.cpu_count()``), shut down at the end; ``"auto"``, ``"host:port"`` or
        ``"ray://host:10001"``: join that cluster (started with ``ray start``), disconnect at
        the end. An already initialised Ray (a test fixture, a notebook) is used as it is and
        left running.
    :param num_cpus: CPUs of a local Ray.
    """
    ray = _import_ray()
    if ray.is_initialized():
        yield ray
        return
    if address in (None, LOCAL):
        ray.init(address="local", num_cpus=num_cpus or os.cpu_count(), include_dashboard=False,
                 log_to_driver=True)
    else:
        ray.init(address=address, log_to_driver=True)
    try:
        yield ray
    finally:
        ray.shutdown()


def single_thread(torch_threads: bool = False) -> None:
    """Inside a 1-CPU task: numba (and torch) on one thread, so that the tasks sharing a node
    do not oversubscribe its cores.
    """
    import numba

    numba.set_num_threads(1)
    if torch_threads:
        import torch

        torch.set_num_threads(1)


def ray_map(fn: Callable[..., Any], args: Sequence[tuple[Any, ...]], names: Sequence[str], *,
            done: Callable[[int, Any], None] | None = None, num_cpus: float = 1,
            max_retries: int = MAX_RETRIES) -> list[Any]:
    """``[fn(*a) for a in args]`` as Ray tasks of ``num_cpus`` CPUs each, in the order given.

    A task whose worker dies is retried up to ``max_retries`` times. ``done(i, result)`` runs
    on the driver as task ``i`` finishes (write results there: they survive a later failure or
    Ctrl-C). A task that raises, or dies more often than allowed, is reported under its name
    after every other task has finished: :class:`RayTaskFailed`. On KeyboardInterrupt the
    unfinished tasks are cancelled and the interrupt propagates.

    Must run inside :func:`ray_session`.
    """
    ray = _import_ray()
    remote = ray.remote(num_cpus=num_cpus, max_retries=max_retries,
                        retry_exceptions=False)(fn)
    refs = [remote.options(name=name).remote(*a) for a, name in zip(args, names, strict=True)]
    index = {ref: i for i, ref in enumerate(refs)}
    results: list[Any] = [None] * len(refs)
    failed: dict[str, str] = {}
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            i = index[ready[0]]
            try:
                results[i] = ray.get(ready[0])
            except (ray.exceptions.RayTaskError, ray.exceptions.WorkerCrashedError,
                    ray.exceptions.TaskCancelledError) as e:
                failed[names[i]] = _short_error(e)
                continue
            if done is not None:
                done(i, results[i])
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    if failed:
        raise RayTaskFailed(failed, results)
    return results


def _short_error(e: BaseException) -> str:
    """The root error of a Ray task failure as ``Type: message`` (the remote traceback is in
    the driver's log).
    """
    cause = getattr(e, "cause", None)
    if isinstance(cause, BaseException):
        return f"{type(cause).__name__}: {cause}"
    return f"{type(e).__name__}: {str(e).strip().splitlines()[-1] if str(e).strip() else ''}"


# ---------------------------------------------------------------- the leaderboard ---
@dataclass
class _Built:
    """A policy object built on the driver; each task unpickles its own copy."""

    policy: Any

    def __call__(self) -> Any:
        return self.policy


def _cell_task(spec: PolicySpec, entry: SuiteEntry, seeds: Sequence[int],
               env_id: str) -> CellResult:
    single_thread()
    return evaluate_cell(spec, entry, seeds, env_id)


def ray_cells(cells: Sequence[tuple[PolicySpec, SuiteEntry]], seeds: Sequence[int],
              env_id: str, done: Callable[[int], None],
              finished_log: str | Path | None = None) -> list[CellResult]:
    """The leaderboard's :data:`~ieds_gym.evaluation.report.CellRunner` on Ray: one 1-CPU task
    per cell (must run inside :func:`ray_session`).

    Each policy is built once here (``spec.make()``) and travels as an object, so a worker
    needs no file the driver reads (shipped agents, user model paths). Results equal
    :func:`~ieds_gym.evaluation.report.serial_cells`' (the lanes are independent of threads).
    ``finished_log``: a JSON-lines file that gets each cell's per-seed rows as it finishes.
    """
    ray = _import_ray()
    specs: dict[str, Any] = {}
    for spec, _ in cells:
        if spec.name not in specs:
            specs[spec.name] = ray.put(replace(spec, make=_Built(spec.make())))
    log = None if finished_log is None else open(finished_log, "a")  # noqa: SIM115

    def on_done(i: int, result: CellResult) -> None:
        if log is not None:
            log.write(json.dumps({"policy": cells[i][0].name, "entry": cells[i][1].name,
                                  "rows": result[0]}, sort_keys=True) + "\n")
            log.flush()
        done(i)

    try:
        return ray_map(_cell_task, [(specs[s.name], e, list(seeds), env_id) for s, e in cells],
                       [f"{s.name} @ {e.name}" for s, e in cells], done=on_done)
    finally:
        if log is not None:
            log.close()


#: Cells finished by an interrupted or failed ``leaderboard --ray``, one JSON object a line.
PARTIAL_FILE = "cells_finished.jsonl"


def ray_leaderboard(policies: Sequence[PolicySpec], entries: Sequence[SuiteEntry],
                    seeds: Sequence[int], out_dir: str | Path, *, address: str | None = LOCAL,
                    progress: bool = True, env_id: str = ENV_ID,
                    fixed: dict[str, dict[str, list[dict[str, Any]]]] | None = None
                    ) -> dict[str, Any]:
    """:func:`~ieds_gym.evaluation.report.run_leaderboard` with the cells as Ray tasks; the
    outputs are the serial run's, byte for byte (``meta.wall_s`` aside, which differs between
    any two runs).

    While it runs, ``out_dir/cells_finished.jsonl`` collects the finished cells; it stays
    there when a cell fails for good (:class:`RayTaskFailed`, raised after the other cells
    finish) or on Ctrl-C, and is removed when the leaderboard is written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    partial_path = out / PARTIAL_FILE
    partial_path.unlink(missing_ok=True)
    with ray_session(address):
        res = run_leaderboard(policies, entries, seeds, out, env_id=env_id, progress=progress,
                              fixed=fixed,
                              run_cells=functools.partial(ray_cells,
                                                          finished_log=partial_path))
    partial_path.unlink(missing_ok=True)
    return res


def print_failures(err: RayTaskFailed, what: str) -> None:
    """Report failed tasks on stderr, one line each, by name."""
    print(f"ieds-gym: {what}: {len(err.failed)} task(s) failed for good:", file=sys.stderr)
    for name, msg in err.failed.items():
        print(f"  {name}: {msg}", file=sys.stderr)
