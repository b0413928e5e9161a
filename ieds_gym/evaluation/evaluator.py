"""One evaluator for every policy: baselines, agents and user submissions.

A policy is any object with stable-baselines3's batched
``predict(observation, state=None, episode_start=None, deterministic=True) -> (action, state)``.
The evaluator runs it on a suite entry with one lane per seed (``IEDSVectorEnv``, the lanes
are bit-identical to single envs), records every control period, and computes the leaderboard
metrics from physical signals (true torque, forces, currents), never from the reward.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..analysis import metrics
from ..envs.rollout import (
    PREDICT_SIGNATURE,
    PolicyError,
    Rollout,
    ZeroPolicy,
    bind_env,
    check_predict,
    rollout,
)
from ..physics import layout as L
from .stats import normalized_score
from .suite import SuiteEntry

__all__ = ["METRICS", "PREDICT_SIGNATURE", "PolicyError", "PolicySpec", "ZeroPolicy",
           "add_paired_metrics", "bind_env", "check_predict", "evaluate_entry", "lane_metrics",
           "leaderboard_row", "run_entry"]

#: Metrics per (policy, entry, seed); lower is better for all but ``Te_pp_reduction_pct``.
METRICS: dict[str, str] = {
    "Te_pp": "N·m", "Te_pp_reduction_pct": "%", "Te_ac_rms": "N·m",
    "Te_line_f_s": "N·m", "Te_line_6f_s": "N·m", "Te_line_12f_s": "N·m",
    "Fb1z_ac_rms": "N", "Fb2z_ac_rms": "N", "Fb3z_ac_rms": "N",
    "F_mesh1_ac_rms": "N", "F_mesh2_ac_rms": "N",
    "Te_mean_error": "N·m", "comp_rms": "V", "score": "-",
}


@dataclass
class PolicySpec:
    """A policy for the leaderboard.

    Attributes:
        name: table name.
        make: returns a fresh policy object (called once per entry).
        env_kwargs: env arguments the policy needs (e.g. ``action_period``, ``action_mode``,
            ``max_voltage``); the suite sets scenario, duration, randomisation and records.
        kind: "reference", "classical", "agent" or "user".
        source: where it comes from (module, path, command).
        spec: what was run, as a user types it (``module:object``, ``file.py:Object``, a
            model path; :mod:`ieds_gym.evaluation.specs`); default: ``source``.
        hash: SHA-256 of the file that defines the policy, or of its weights.
        trained_on: for a trained policy, what it was trained on (env id, scenario).
        uses: names of registered policies that run inside this one (a residual agent's
            base); their fingerprints are part of its cache key, so a change to the base's
            code re-evaluates it.
    """

    name: str
    make: Callable[[], Any]
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    kind: str = "classical"
    source: str = ""
    spec: str = ""
    hash: str = ""
    trained_on: str = ""
    uses: tuple[str, ...] = ()


def run_entry(spec: PolicySpec, entry: SuiteEntry, seeds: Sequence[int],
              env_id: str = "ieds_gym/TorqueRipple-v1") -> Rollout:
    """Run ``spec`` on ``entry`` for every seed (one lane each): :func:`rollout` with the
    entry's env arguments and the policy's own.
    """
    from .. import ENV_IDS

    if env_id not in ENV_IDS:
        raise ValueError(f"env_id = {env_id!r} is unknown; allowed: {sorted(ENV_IDS)}")
    if not hasattr(spec, "make"):
        raise PolicyError(f"{spec!r} is not a PolicySpec")
    kwargs = {"reward_mode": ENV_IDS[env_id], "scenario": entry.scenario,
              "episode_duration": entry.episode_duration,
              "domain_randomization": entry.randomization, **spec.env_kwargs}
    try:
        policy = spec.make()
    except Exception as e:  # a submission's factory
        raise PolicyError(f"policy {spec.name!r}: making it raised {type(e).__name__}: {e}") \
            from e
    return rollout(policy, kwargs, seeds, name=spec.name)


def leaderboard_row(summary: dict[str, Any]) -> dict[str, float]:
    """The leaderboard's per-lane metrics, read from a :func:`metrics.summarise` summary (the
    one every other table reads too).
    """
    s = summary
    row = {"Te_pp": s["Te_pp"], "Te_ac_rms": s["Te_ac_rms"], "Te_mean": s["Te_mean"],
           "Te_mean_error": s["Te_mean_error"], "comp_rms": s["comp_rms_V"],
           "F_mesh1_ac_rms": s["F_mesh1_ac_rms"], "F_mesh2_ac_rms": s["F_mesh2_ac_rms"]}
    for k in ("f_s", "6f_s", "12f_s"):
        row[f"Te_line_{k}"] = s["lines"][k]["amplitude"]
    for j in (1, 2, 3):
        row[f"Fb{j}z_ac_rms"] = s["F_bearing"][f"shaft{j}_z"]["ac_rms"]
    return {k: float(v) for k, v in row.items()}


def lane_metrics(rec: np.ndarray, entry: SuiteEntry) -> dict[str, float]:
    """Physical metrics of one lane over whole electrical periods of the entry's window."""
    return leaderboard_row(metrics.summarise(rec, entry.scenario, entry.window))


def evaluate_entry(spec: PolicySpec, entry: SuiteEntry, seeds: Sequence[int],
                   env_id: str = "ieds_gym/TorqueRipple-v1",
                   traces: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
                   trace_name: str | None = None) -> list[dict[str, Any]]:
    """Per-seed metric dicts of ``spec`` on ``entry`` (a diverged lane has ``diverged``, its
    reason and no metrics).

    With ``traces``, the first lane's (t, Te) over the metric window is stored under
    ``trace_name`` (for the spectra figure).
    """
    run = run_entry(spec, entry, seeds, env_id)
    if traces is not None and run.records and not run.diverged[0]:
        rec = run.records[0]
        t = rec[:, L.R_T]
        f_e = metrics.scenario_lines(entry.scenario)["f_s"]
        sl = metrics.whole_period_window(t, f_e, t_start=entry.window.start)
        traces[trace_name or spec.name] = (t[sl], rec[sl, L.R_TE])
    out = []
    for seed, rec, dv, why in zip(seeds, run.records, run.diverged, run.reasons, strict=True):
        row: dict[str, Any] = {"seed": int(seed), "diverged": bool(dv), "reason": why}
        if not dv:
            row.update(lane_metrics(rec, entry))
        out.append(row)
    return out


def add_paired_metrics(rows: dict[str, list[dict[str, Any]]], none: str = "none",
                       reference: str = "qpmr_ffhc") -> None:
    """Add ``Te_pp_reduction_pct`` and ``score`` to every row, in place.

    ``Te_pp_reduction_pct`` is against no compensation on the same seed; ``score`` is
    :func:`~ieds_gym.evaluation.stats.normalized_score` on Te p-p (0 = none, 1 = QPMR+FFHC,
    higher is better on every entry).
    """
    base = {r["seed"]: r for r in rows.get(none, [])}
    ref = {r["seed"]: r for r in rows.get(reference, [])}
    for rs in rows.values():
        for r in rs:
            b = base.get(r["seed"])
            if r["diverged"] or r.get("failed") or b is None or b["diverged"] or b.get("failed"):
                continue
            r["Te_pp_reduction_pct"] = metrics.reduction_pct(b["Te_pp"], r["Te_pp"])
            f = ref.get(r["seed"])
            if f is not None and not f["diverged"]:
                try:
                    r["score"] = normalized_score(r["Te_pp"], b["Te_pp"], f["Te_pp"])
                except ValueError:  # the reference equals no compensation: no score
                    pass


def finite(values: Sequence[float | None]) -> list[float]:
    """The values that are neither None nor NaN/inf, as floats."""
    return [float(v) for v in values if v is not None and math.isfinite(v)]
