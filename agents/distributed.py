"""Several training seeds, one after another or as Ray tasks (``ieds-gym train --seeds``).

``ieds-gym train --env ID [--config FILE] --seeds 0 1 2 3 4 [--ray [ADDRESS]]`` trains one run
per seed with :func:`agents.train.train`, each producing the run directory a single
``ieds-gym train --seed S --out DIR/<Name>_seed<S>`` produces (``DIR`` is ``--out``, default
``runs``), then prints and writes ``DIR/<Name>_seeds.json``: per seed the final training-time
evaluation (the evaluation env seeded ``10000 + seed``, never a leaderboard seed), the best
one and the budget, and over seeds the mean final evaluation with its 95 % bootstrap interval.

With ``--ray`` each seed is a Ray task of ``torch_threads`` CPUs (1 in the shipped configs;
numba on one thread): the task trains into a temporary directory of its worker, packs the run
directory and returns it through Ray's object store, and the driver unpacks it under ``DIR``,
so no disk is shared. A task whose worker dies is retried (same seed, same result); a seed
that fails is reported with its error and the others are kept; on Ctrl-C the finished seeds
stay on disk and are summarised.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ieds_gym.evaluation.distributed import (
    RayTaskFailed,
    add_ray_argument,
    print_failures,
    ray_map,
    ray_session,
    single_thread,
)
from ieds_gym.evaluation.stats import mean_ci

from .config import AgentConfig, ConfigError, load_config
from .train import EVAL_SEED_OFFSET, add_train_arguments, cli_command, train

__all__ = ["pack_dir", "run_seeds", "run_seeds_command", "seed_summary", "unpack_dir"]


def pack_dir(path: Path) -> bytes:
    """A directory as gzipped tar bytes (how a run directory travels back from a worker)."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        tar.add(path, arcname=".")
    return buf.getvalue()


def unpack_dir(data: bytes, path: Path) -> None:
    """Unpack :func:`pack_dir` bytes into ``path`` (created; files already there are
    overwritten, as a training run into an existing directory does)."""
    path.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
        tar.extractall(path, filter="data")


def seed_summary(run_dir: Path) -> dict[str, Any]:
    """One run's line of the seeds summary, from its manifest and ``eval/evaluations.npz``."""
    m = json.loads((run_dir / "manifest.json").read_text())
    row: dict[str, Any] = {"seed": m["seed"], "run_dir": str(run_dir), "eval_seed": m["eval_seed"],
                           "timesteps": m["timesteps_done"], "wall_time_s": m["wall_time_s"],
                           "best_eval": m["best_eval"], "final_eval_reward": None,
                           "final_eval_timesteps": None}
    ev = run_dir / "eval" / "evaluations.npz"
    if ev.is_file():
        with np.load(ev) as z:
            if len(z["timesteps"]):
                row["final_eval_reward"] = float(np.mean(z["results"][-1]))
                row["final_eval_timesteps"] = int(z["timesteps"][-1])
    return row


def _train_one(cfg: AgentConfig, seed: int, run_dir: Path, overrides: dict[str, Any],
               make_base: Callable[[str], Any] | None, command: str,
               progress_bar: bool) -> None:
    if make_base is None:
        from .registry import _base as make_base  # the registry's policy of that name
    base = make_base(cfg.residual["base"]) if cfg.residual["enabled"] else None
    train(cfg, run_dir, seed=seed, base_policy=base, command=command,
          progress_bar=progress_bar, **overrides)


def _seed_task(cfg: AgentConfig, seed: int, name: str, overrides: dict[str, Any],
               make_base: Callable[[str], Any] | None, command: str) -> bytes:
    """Ray task: train one seed in a temporary directory of the worker; return it packed."""
    single_thread(torch_threads=True)
    with tempfile.TemporaryDirectory(prefix="ieds-gym-seed-") as tmp:
        run_dir = Path(tmp) / name
        _train_one(cfg, seed, run_dir, overrides, make_base, command, progress_bar=False)
        return pack_dir(run_dir)


def run_seeds(cfg: AgentConfig, seeds: Sequence[int], out_dir: str | Path = "runs", *,
              timesteps: int | None = None, n_envs: int | None = None,
              ray_address: str | None = None, make_base: Callable[[str], Any] | None = None,
              commands: Sequence[str] | None = None, progress_bar: bool = True
              ) -> dict[str, Any]:
    """Train ``cfg`` once per seed; write the run directories and the seeds summary.

    :param cfg: the loaded config.
    :param seeds: training seeds (distinct).
    :param out_dir: parent of the run directories ``<Name>_seed<S>`` and of
        ``<Name>_seeds.json``.
    :param timesteps, n_envs: overrides of the config's budget and batch.
    :param ray_address: None: one after another in this process; ``"local"``, ``"auto"`` or
        an address: Ray tasks (:func:`ieds_gym.evaluation.distributed.ray_session`).
    :param make_base: ``make_base(name)`` builds a residual config's base policy (the CLI
        passes ``baselines.policies.make_policy``; it is called in the task).
    :param commands: per seed, the command line recorded in its manifest.
    :param progress_bar: the serial runs' tqdm bars.
    :returns: the summary (also written to ``out_dir/<Name>_seeds.json``); its ``failed``
        maps ``"seed S"`` to the error of each seed that failed for good, ``interrupted`` is
        true after Ctrl-C.
    """
    seeds = [int(s) for s in seeds]
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds {seeds}: has duplicates; allowed: distinct integers")
    short = cfg.env_id.split("/", 1)[1]
    out = Path(out_dir)
    names = [f"{short}_seed{s}" for s in seeds]
    commands = list(commands or [f"ieds-gym train --env {cfg.env_id} --seed {s}"
                                 for s in seeds])
    overrides = {"timesteps": timesteps, "n_envs": n_envs}
    done: dict[int, dict[str, Any]] = {}
    failed: dict[str, str] = {}
    interrupted = False
    t0 = time.perf_counter()
    try:
        if ray_address is None:
            for s, name, cmd in zip(seeds, names, commands, strict=True):
                try:
                    _train_one(cfg, s, out / name, overrides, make_base, cmd, progress_bar)
                except Exception as e:  # reported by name like a failed Ray task
                    failed[f"seed {s}"] = f"{type(e).__name__}: {e}"
                    continue
                done[s] = seed_summary(out / name)
        else:
            def unpack(i: int, data: bytes) -> None:
                unpack_dir(data, out / names[i])
                done[seeds[i]] = seed_summary(out / names[i])

            args = [(cfg, s, name, overrides, make_base, cmd)
                    for s, name, cmd in zip(seeds, names, commands, strict=True)]
            with ray_session(ray_address):
                ray_map(_seed_task, args, [f"seed {s}" for s in seeds], done=unpack,
                        num_cpus=cfg.train["torch_threads"])
    except RayTaskFailed as e:
        failed = e.failed
    except KeyboardInterrupt:
        interrupted = True
    summary = _summarise(cfg, seeds, [done[s] for s in seeds if s in done], failed,
                         interrupted, ray_address, time.perf_counter() - t0)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{short}_seeds.json"
    path.write_text(json.dumps(summary, indent=2) + "\n")
    summary["path"] = str(path)
    return summary


def _summarise(cfg: AgentConfig, seeds: list[int], runs: list[dict[str, Any]],
               failed: dict[str, str], interrupted: bool, ray_address: str | None,
               wall: float) -> dict[str, Any]:
    finals = [r["final_eval_reward"] for r in runs if r["final_eval_reward"] is not None]
    agg = None
    if finals:
        m, lo, hi = mean_ci(finals)
        agg = {"mean": m, "ci95_low": lo, "ci95_high": hi, "n_seeds": len(finals)}
    return {"env_id": cfg.env_id, "config": cfg.source, "config_sha256": cfg.sha256,
            "seeds": seeds, "eval_seed_offset": EVAL_SEED_OFFSET, "ray": ray_address,
            "runs": runs, "final_eval_reward": agg, "failed": failed,
            "interrupted": interrupted, "wall_s": round(wall, 1)}


def format_summary(summary: dict[str, Any]) -> str:
    """The seeds summary as a table."""
    lines = [f"{summary['env_id']}: {len(summary['runs'])} of {len(summary['seeds'])} seed(s) "
             f"in {summary['wall_s']:.0f} s"
             + (" on Ray" if summary["ray"] else ""),
             f"{'seed':>6} {'final eval':>12} {'at step':>9} {'best eval':>12} {'steps':>9} "
             f"{'wall [s]':>9}  run"]
    for r in summary["runs"]:
        fe = "-" if r["final_eval_reward"] is None else f"{r['final_eval_reward']:.4g}"
        ft = "-" if r["final_eval_timesteps"] is None else str(r["final_eval_timesteps"])
        be = "-" if not r["best_eval"] else f"{r['best_eval']['mean_reward']:.4g}"
        lines.append(f"{r['seed']:>6} {fe:>12} {ft:>9} {be:>12} {r['timesteps']:>9} "
                     f"{r['wall_time_s']:>9.1f}  {r['run_dir']}")
    agg = summary["final_eval_reward"]
    if agg:
        lines.append(f"final evaluation reward over {agg['n_seeds']} seed(s): {agg['mean']:.4g} "
                     f"[95 % CI {agg['ci95_low']:.4g}, {agg['ci95_high']:.4g}] (evaluation env "
                     f"seeds {summary['eval_seed_offset']} + seed)")
    return "\n".join(lines)


def run_seeds_command(argv: list[str], make_base: Callable[[str], Any] | None = None) -> int:
    """``ieds-gym train ... --seeds S1 S2 ... [--ray [ADDRESS]]``; returns the exit status
    (0 all seeds trained, 1 some failed, 2 bad arguments, 130 interrupted)."""
    ap = argparse.ArgumentParser(prog="ieds-gym train",
                                 description="Train PPO once per seed, optionally on Ray.")
    add_train_arguments(ap)
    ap.add_argument("--seeds", type=int, nargs="+", default=None,
                    help="training seeds, one run each (default: the config's seeds)")
    add_ray_argument(ap)
    args = ap.parse_args(argv)
    try:
        if args.seed is not None and args.seeds is not None:
            raise ConfigError("--seed and --seeds exclude each other; pass the seeds to --seeds")
        cfg = load_config(args.config, env_id=args.env)
        seeds = args.seeds or cfg.train["seeds"]
        parent = Path(args.out or "runs")
        short = cfg.env_id.split("/", 1)[1]
        commands = [cli_command(argparse.Namespace(**{**vars(args), "seed": s,
                                                      "out": str(parent / f"{short}_seed{s}")}))
                    for s in seeds]
        summary = run_seeds(cfg, seeds, parent, timesteps=args.timesteps, n_envs=args.n_envs,
                            ray_address=args.ray, make_base=make_base, commands=commands,
                            progress_bar=not args.no_progress)
    except ConfigError as e:
        print(f"ieds-gym train: error: {e}", file=sys.stderr)
        return 2
    print(format_summary(summary))
    print(f"seeds summary: {summary['path']}")
    if summary["failed"]:
        print_failures(RayTaskFailed(summary["failed"], summary["seeds"]), "train")
        return 1
    if summary["interrupted"]:
        print("ieds-gym train: interrupted; the finished seeds are on disk and summarised",
              file=sys.stderr)
        return 130
    return 0
