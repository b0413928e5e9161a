"""Which design generalises: PPO agents trained on a distribution, compared on the suite's entries.

For every design (one config each, ``agents/configs/<Name>-v1.generalist-<design>.toml``) and
every training seed this trains exactly what ``ieds-gym train --env <id> --config <file>
--timesteps N --seed S`` trains (``agents.train.train``, the function the CLI calls), then
evaluates the exported policy through the project's one evaluator
(``ieds_gym.evaluation.evaluator.evaluate_entry``, i.e. the one rollout) on the entries of the
suite (Condition 1, Condition 2, sensor_offset, the nine held-out operating points, the
perturbed drives) **with training-time evaluation seeds (10000 and up), never the leaderboard's
20000+**, beside the classical references on the same seeds.

Printed table: per design, the Te p-p reduction [%] against no compensation on Condition 1, the
IQM over the held-out points (x evaluation seeds), perturbed, sensor_offset and Condition 2, the
normalised-score IQM over all entries (0 = none, 1 = QPMR+FFHC), the probability that the run
beats speed_resonant seed by seed (the leaderboard's P(better), ``report.improvement``), the
largest change of the mean torque against no compensation (same entry and seed) and the
training wall time; each the mean over the training seeds with a 95 % Student-t interval over
them (with 3 seeds a bootstrap interval would understate the spread). For the bearing-force id
the bearing z-force AC RMS (mean of shafts 1-3) per group replaces the torque columns, and the
paired column is the probability of a lower z-force than speed_resonant's on the perturbed
drives (on the 20 further seeds with ``--more-seeds``).

Usage (one job at a time on the 2-core machine; finished runs are reused, and evaluations go
through the leaderboard's results cache (``ieds_gym.evaluation.cache``, ``OUT/<env>/cache``),
so an interrupted comparison continues; a row is redone when the policy's files or code, its
base's code or the simulator's code changed)::

    python benchmarks/compare_generalisation.py                     # all designs, 3 seeds
    python benchmarks/compare_generalisation.py --designs plain residual_sr --timesteps 500000
    python benchmarks/compare_generalisation.py --env ieds_gym/BearingForce-v1 --designs residual_sr
    python benchmarks/compare_generalisation.py --env ieds_gym/BearingForce-v1 --seeds 0 \
        --designs residual_sr_long residual_sr_long_harm --more-seeds   # + 20 perturbed drives

``--more-seeds`` adds two columns: the perturbed entry on 20 and Condition 2 on 10 further
training-time seeds (``MORE_SEEDS``), where the margins between designs are the size of the
seed-to-seed spread of the three default evaluation seeds.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats as sps

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents.config import CONFIG_DIR, load_config  # noqa: E402
from agents.registry import export_spec  # noqa: E402
from agents.train import residual_base, train  # noqa: E402
from ieds_gym.evaluation import evaluator, registry, report, suite  # noqa: E402
from ieds_gym.evaluation.cache import ResultsCache  # noqa: E402
from ieds_gym.evaluation.stats import iqm  # noqa: E402

DESIGNS = ("plain", "features", "incremental", "residual_sr", "residual_sr_features",
           "residual_sr_fine", "residual_sr_fine_features", "residual_sr_steady",
           "residual_sr_quiet", "residual_sr_long", "residual_sr_longer",
           "residual_sr_long_wide", "residual_sr_long_rel2000", "residual_sr_long_floor",
           "residual_sr_long_sqrt", "residual_sr_long_cap", "residual_sr_long_cap03",
           "residual_sr_long_cap01", "residual_sr_long_floor_wide",
           "residual_sr_long_floor_half", "residual_sr_long_features",
           "residual_sr_long_obsbase", "residual_sr_long_harm", "residual_sr_long_harm_features",
           "residual_sr_long_short", "residual_sr_long_harm612",
           "residual_sr_long_short_floor", "residual_sr_long_short_cap03",
           "residual_sr_long_half", "residual_sr_long_scale",
           "residual_sr_long_sde", "residual_sr_long_scale_sde",
           "residual_sr_long_features_floor", "residual_sr_long_features_cap03",
           "residual_sr_long_obsbase_sde", "residual_sr_long_obsbase_short")
REFERENCES = ("qpmr_ffhc", "qpmr_ffhc_tuned", "speed_resonant")
#: Training-time evaluation seeds (suite.TRAINING_EVAL_SEED_RANGE), disjoint from the lanes'
#: seeds EVAL_SEED_OFFSET + seed used by the in-training evaluation of seeds 0-2.
DEFAULT_EVAL_SEEDS = (10_100, 10_101, 10_102)
#: ``--more-seeds``: further training-time evaluation seeds for the two entries where the
#: designs differ by the drive in front of them (the perturbed drives' margins are the size of
#: the seed-to-seed spread; Condition 2's load shock), beyond DEFAULT_EVAL_SEEDS.
MORE_SEEDS = {"perturbed": tuple(range(10_110, 10_130)), "condition2": tuple(range(10_110, 10_120))}
TORQUE_COLUMNS = ("condition1", "heldout_iqm", "perturbed", "sensor_offset", "condition2",
                  "score_iqm", "p_better", "mean_torque_error_pct", "wall_s")
BEARING_COLUMNS = ("fb_paper", "fb_heldout", "fb_perturbed", "p_better",
                   "condition1_Te_pp_red", "wall_s")
#: The policy the paired column compares with (the strongest classical reference).
PAIRED_WITH = "speed_resonant"


def config_file(env_id: str, design: str) -> Path:
    return CONFIG_DIR / f"{env_id.split('/', 1)[1]}.generalist-{design}.toml"


def check_eval_seeds(seeds: list[int]) -> None:
    lo, hi = suite.TRAINING_EVAL_SEED_RANGE
    bad = [s for s in seeds if not lo <= s <= hi]
    if bad:
        raise SystemExit(f"--eval-seeds {bad}: allowed: training-time evaluation seeds "
                         f"{lo}-{hi} (the leaderboard's {suite.EVAL_SEEDS[0]}+ are never used "
                         "for selection)")


def evaluate(cache: ResultsCache, spec: evaluator.PolicySpec, entries: list[suite.SuiteEntry],
             seeds: Sequence[int] | Mapping[str, Sequence[int]],
             env_id: str) -> dict[str, list[dict[str, Any]]]:
    """Per entry, the rows of ``spec`` on the seeds (one list for all, or one per entry),
    through the leaderboard's results cache (one file per policy, entry and seed)."""
    return {e.name: cache.rows(evaluator.evaluate_entry, spec, e,
                               list(seeds[e.name] if isinstance(seeds, Mapping) else seeds),
                               env_id) for e in entries}


def run_metrics(rows: dict[str, dict[str, list[dict[str, Any]]]], name: str,
                entries: list[suite.SuiteEntry]) -> dict[str, float]:
    """One policy's summary over the entries (paired metrics already added)."""
    def vals(entry: str, metric: str) -> list[float]:
        return evaluator.finite([r.get(metric) for r in rows[entry][name]])

    def mean(entry: str, metric: str = "Te_pp_reduction_pct") -> float:
        v = vals(entry, metric)
        return float(np.mean(v)) if v else math.nan

    held = [e.name for e in entries if e.group == "heldout"]
    red_held = [x for e in held for x in vals(e, "Te_pp_reduction_pct")]
    scores = [x for e in entries for x in vals(e.name, "score")]
    # the mean torque against the drive's own (no compensation, same seed): Te_mean_error is
    # against the scenario's steady torque, which Condition 2's window (under the shock) is not
    none = {(e.name, r["seed"]): r for e in entries for r in rows[e.name]["none"]}
    terr = [abs(r["Te_mean"] - none[e.name, r["seed"]]["Te_mean"])
            / abs(none[e.name, r["seed"]]["Te_mean"]) * 100.0
            for e in entries for r in rows[e.name][name]
            if not r["diverged"] and not none[e.name, r["seed"]]["diverged"]]
    out = {"condition1": mean("condition1"), "perturbed": mean("perturbed"),
           "sensor_offset": mean("sensor_offset"), "condition2": mean("condition2"),
           "heldout_iqm": iqm(red_held) if red_held else math.nan,
           "score_iqm": iqm(scores) if scores else math.nan,
           "mean_torque_error_pct": float(np.max(terr)) if terr else math.nan,
           "condition1_Te_pp_red": mean("condition1"),
           "n_diverged": sum(r["diverged"] for e in entries for r in rows[e.name][name])}
    for group in report.GROUPS:
        fb = evaluator.finite([report.bearing_z(r) for e in entries if e.group == group
                               for r in rows[e.name][name]])
        out[f"fb_{group}"] = float(np.mean(fb)) if fb else math.nan
    return out


def t_interval(x: list[float]) -> tuple[float, float, float]:
    """Mean and 95 % Student-t interval over training seeds."""
    a = np.asarray([v for v in x if math.isfinite(v)], float)
    if a.size == 0:
        return math.nan, math.nan, math.nan
    m = float(a.mean())
    if a.size < 2:
        return m, m, m
    h = float(sps.t.ppf(0.975, a.size - 1) * a.std(ddof=1) / math.sqrt(a.size))
    return m, m - h, m + h


def fmt(m: float, lo: float, hi: float, digits: int = 1) -> str:
    if not math.isfinite(m):
        return "-"
    if lo == hi:
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="ieds_gym/TorqueRipple-v1")
    ap.add_argument("--designs", nargs="+", default=list(DESIGNS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2],
                    help="training seeds (default: 0 1 2)")
    ap.add_argument("--timesteps", type=int, default=None,
                    help="agent steps per run (default: each config's total_timesteps)")
    ap.add_argument("--eval-seeds", nargs="+", type=int, default=list(DEFAULT_EVAL_SEEDS),
                    help="training-time evaluation seeds of the suite entries "
                         "(default: %(default)s)")
    ap.add_argument("--quick", action="store_true", help="the quick suite's entries")
    ap.add_argument("--out", default="runs/compare_generalisation")
    ap.add_argument("--eval-only", action="store_true", help="evaluate existing runs only")
    ap.add_argument("--json", default=None, help="write the table's numbers to this file")
    ap.add_argument("--more-seeds", action="store_true",
                    help="two more columns: the perturbed entry on 20 and Condition 2 on 10 "
                         "further training-time seeds (MORE_SEEDS), the bearing z-force (or "
                         "the Te p-p reduction) mean")
    args = ap.parse_args(argv)
    check_eval_seeds(args.eval_seeds)
    for seeds in MORE_SEEDS.values():
        check_eval_seeds(list(seeds))
    bearing = args.env.endswith("BearingForce-v1")
    entries = suite.default_suite(quick=args.quick)
    out = Path(args.out) / args.env.split("/", 1)[1]
    refs = [registry.NONE] + [registry.get_policy(n) for n in REFERENCES]
    # a row is keyed on the policy's code, files and base and on the simulator's code
    # (ieds_gym.evaluation.cache): an edited gain or kernel re-evaluates, a finished row is reused
    cache = ResultsCache(out / "cache")
    t0 = time.perf_counter()
    rows: dict[str, dict[str, list[dict[str, Any]]]] = {e.name: {} for e in entries}
    more = [e for e in suite.default_suite() if e.name in MORE_SEEDS] if args.more_seeds else []
    more_rows: dict[str, dict[str, list[dict[str, Any]]]] = {e.name: {} for e in more}

    for spec in refs:
        got = evaluate(cache, spec, entries, args.eval_seeds, args.env)
        for e in entries:
            rows[e.name][spec.name] = got[e.name]
        if more:
            got = evaluate(cache, spec, more, MORE_SEEDS, args.env)
            for e in more:
                more_rows[e.name][spec.name] = got[e.name]
    print(f"references evaluated ({time.perf_counter() - t0:.0f} s)", flush=True)
    runs: dict[str, list[str]] = {}
    walls: dict[str, float] = {}
    for design in args.designs:
        path = config_file(args.env, design)
        if not path.is_file():
            print(f"{design}: no config {path.name}; skipped", flush=True)
            continue
        cfg = load_config(path, env_id=args.env)
        steps = args.timesteps or cfg.train["total_timesteps"]
        for seed in args.seeds:
            name = f"{design}_s{seed}"
            # the config's hash in the name: an edited config trains afresh
            run = out / f"{design}_seed{seed}_{steps}_{cfg.sha256[:8]}"
            man = run / "manifest.json"
            done = man.is_file() and json.loads(man.read_text()).get("status") == "finished"
            if not done and args.eval_only:
                print(f"{name}: not trained ({run}); skipped", flush=True)
                continue
            if not done:
                t1 = time.perf_counter()
                base = residual_base(cfg) if cfg.residual["enabled"] else None
                cmd = (f"ieds-gym train --env {args.env} --config "
                       f"{path.relative_to(ROOT)} --timesteps {steps} --seed {seed} --out {run}")
                train(cfg, run, timesteps=steps, seed=seed, progress_bar=False,
                      base_policy=base, tensorboard=False, name=name, command=cmd,
                      final_eval=False)
                print(f"{name}: trained {steps} steps in {time.perf_counter() - t1:.0f} s",
                      flush=True)
            walls[name] = float(json.loads(man.read_text())["wall_time_s"])
            spec = export_spec(run / "policy", name)  # as the leaderboard runs it
            got = evaluate(cache, spec, entries, args.eval_seeds, args.env)
            for e in entries:
                rows[e.name][name] = got[e.name]
            if more:
                got = evaluate(cache, spec, more, MORE_SEEDS, args.env)
                for e in more:
                    more_rows[e.name][name] = got[e.name]
            runs.setdefault(design, []).append(name)
            print(f"{name}: evaluated ({time.perf_counter() - t0:.0f} s so far)", flush=True)
    for e in entries:
        evaluator.add_paired_metrics(rows[e.name])
    metrics = {n: run_metrics(rows, n, entries)
               for n in [s.name for s in refs] + [r for rs in runs.values() for r in rs]}
    for n, w in walls.items():
        metrics[n]["wall_s"] = w
    for e in more:
        evaluator.add_paired_metrics(more_rows[e.name])
        for n, rs in more_rows[e.name].items():
            v = evaluator.finite([report.bearing_z(r) if bearing else r.get("Te_pp_reduction_pct")
                                  for r in rs])
            metrics[n][f"more_{e.name}"] = float(np.mean(v)) if v else math.nan
    # paired seed by seed against the strongest reference, as the leaderboard's P(better):
    # the score over every entry, or the perturbed drives' bearing force (on the more seeds
    # when given)
    what = "bearing_z_perturbed" if bearing else "score"
    p_rows, p_entries = (more_rows, more) if bearing and more else (rows, entries)
    for n, m in metrics.items():
        m["p_better"] = math.nan if n == PAIRED_WITH else \
            report.improvement(p_rows, p_entries, n, PAIRED_WITH, what)[0]
    cols = (BEARING_COLUMNS if bearing else TORQUE_COLUMNS) \
        + tuple(f"more_{e.name}" for e in more)
    heads = {"condition1": "Condition 1 [%]", "heldout_iqm": "held-out IQM [%]",
             "perturbed": "perturbed [%]", "sensor_offset": "sensor_offset [%]",
             "condition2": "Condition 2 [%]", "score_iqm": "score IQM",
             "p_better": (f"P(lower than {PAIRED_WITH}), perturbed" if bearing else
                          f"P(better than {PAIRED_WITH})"),
             "mean_torque_error_pct": "max mean-torque change [%]",
             "wall_s": "training wall [s]",
             "fb_paper": "bearing z AC RMS, paper [N]", "fb_heldout": "held-out [N]",
             "fb_perturbed": "perturbed [N]", "condition1_Te_pp_red": "Condition 1 Te p-p [%]",
             **{f"more_{k}": f"{k}, {len(v)} more seeds [{'N' if bearing else '%'}]"
                for k, v in MORE_SEEDS.items()}}
    print()
    print(f"{args.env}, entries of suite {suite.SUITE_VERSION} with training-time evaluation "
          f"seeds {args.eval_seeds}; per design the mean over training seeds "
          f"{args.seeds} [95 % t interval]; Te p-p reduction vs no compensation on the same "
          "seed")
    print("| design | runs | " + " | ".join(heads[c] for c in cols) + " |")
    print("|---" * (len(cols) + 2) + "|")
    table: dict[str, Any] = {}
    for ref in [s.name for s in refs]:
        m = metrics[ref]
        cells = ["-" if c == "wall_s" else fmt(m[c], m[c], m[c],
                                               2 if c == "p_better" else
                                               3 if c == "score_iqm" or bearing else 1)
                 for c in cols]
        kind = "reference" if ref == "none" else "classical"
        print(f"| {ref} ({kind}) | - | " + " | ".join(cells) + " |")
        table[ref] = m
    for design, names in runs.items():
        cells = []
        table[design] = {"runs": {n: metrics[n] for n in names}}
        for c in cols:
            m, lo, hi = t_interval([metrics[n].get(c, math.nan) for n in names])
            table[design][c] = [m, lo, hi]
            digits = 0 if c == "wall_s" else (
                2 if c == "p_better" else
                3 if bearing and c.startswith("more_") else
                2 if c == "score_iqm" or bearing else 1)
            cells.append(fmt(m, lo, hi, digits))
        div = sum(metrics[n]["n_diverged"] for n in names)
        print(f"| {design} | {len(names)}{f' ({div} div.)' if div else ''} | "
              + " | ".join(cells) + " |")
    print(f"\n{time.perf_counter() - t0:.0f} s in all; runs in {out}/")
    if args.json:
        Path(args.json).write_text(json.dumps(table, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
