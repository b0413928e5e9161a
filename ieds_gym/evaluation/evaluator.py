"""One evaluator for every policy: baselines, agents and user submissions.

A policy is any object with stable-baselines3's batched
``predict(observation, state=None, episode_start=None, deterministic=True) -> (action, state)``.
The evaluator runs it on a suite entry with one lane per seed (``IEDSVectorEnv``, the lanes
are bit-identical to single envs), records every control period, and computes the leaderboard
metrics from physical signals (true torque, forces, currents), never from the reward.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..analysis import metrics
from ..physics import layout as L
from .suite import SuiteEntry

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
    """

    name: str
    make: Callable[[], Any]
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    kind: str = "classical"
    source: str = ""
    spec: str = ""
    hash: str = ""
    trained_on: str = ""


class ZeroPolicy:
    """No compensation: the plain drive (the leaderboard's zero)."""

    def __init__(self, action_dim: int = 2):
        self.action_dim = action_dim

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Zero actions of the observation's batch shape; the state passes through."""
        obs = np.asarray(observation)
        n = obs.shape[0] if obs.ndim == 2 else 1
        a = np.zeros((n, self.action_dim), np.float32)
        return (a if obs.ndim == 2 else a[0]), state


class PolicyError(ValueError):
    """A policy broke the interface (wrong action shape, non-finite actions, no predict)."""


#: The call the evaluator makes (stable-baselines3's ``predict``).
PREDICT_SIGNATURE = ("predict(self, observation, state=None, episode_start=None, "
                     "deterministic=True) -> (action, state)")


def check_predict(policy: Any, name: str) -> None:
    """Refuse, with the expected signature, a ``predict`` that cannot take SB3's call.

    Raises:
        PolicyError: no ``predict``, or one whose parameters do not accept
            ``predict(observation, state=..., episode_start=..., deterministic=...)``.
    """
    predict = getattr(policy, "predict", None)
    if not callable(predict):
        raise PolicyError(f"policy {name!r} ({type(policy).__name__}) has no predict method; "
                          f"expected {PREDICT_SIGNATURE}")
    try:
        sig = inspect.signature(predict)
    except (TypeError, ValueError):  # a builtin without a signature: let the call decide
        return
    try:
        sig.bind(None, state=None, episode_start=None, deterministic=True)
    except TypeError as e:
        raise PolicyError(f"policy {name!r}: {type(policy).__name__}.predict{sig} cannot take "
                          f"the evaluator's call ({e}); expected {PREDICT_SIGNATURE}, as in "
                          "stable-baselines3") from None


def bind_env(policy: Any, name: str, config: Any) -> None:
    """Check ``predict`` (:func:`check_predict`) and hand the policy the env configuration.

    A policy that defines ``set_env_config(config)`` receives the env's
    :class:`~ieds_gym.envs.config.EnvConfig` (``max_voltage``, ``action_mode``,
    ``action_period``, ``control_period``, ``scenario``, ``params``, ...) once, before its
    first ``predict``; it may raise ``ValueError`` to refuse a configuration it was not written
    for (a controller tuned for 10 V under a 2 V env), rather than run wrong quietly.

    Raises:
        PolicyError: a bad ``predict``, or ``set_env_config`` refused the configuration.
    """
    check_predict(policy, name)
    hook = getattr(policy, "set_env_config", None)
    if callable(hook):
        try:
            hook(config)
        except (ValueError, TypeError, KeyError) as e:
            raise PolicyError(f"policy {name!r} refuses this env configuration "
                              f"(max_voltage = {config.max_voltage} V, action_mode = "
                              f"{config.action_mode!r}, action_period = "
                              f"{config.action_period}): {e}") from e


def _check_action(spec: PolicySpec, act: Any, n: int, dim: int) -> np.ndarray:
    a = np.asarray(act, dtype=np.float32)
    if a.shape != (n, dim):
        raise PolicyError(f"policy {spec.name!r} returned an action of shape {a.shape}; the "
                          f"env expects ({n}, {dim}) for {n} lanes (action space "
                          f"Box(-1, 1, ({dim},)))")
    if not np.all(np.isfinite(a)):
        raise PolicyError(f"policy {spec.name!r} returned non-finite actions")
    return a


def run_entry(spec: PolicySpec, entry: SuiteEntry, seeds: Sequence[int],
              env_id: str = "ieds_gym/TorqueRipple-v0") -> dict[str, Any]:
    """Run ``spec`` on ``entry`` for every seed (one lane each).

    Returns:
        ``{"records": [per-lane (n, N_REC) arrays], "diverged": [bool], "reason": [str|None]}``
    """
    from .. import ENV_IDS
    from ..envs.vector import IEDSVectorEnv  # the env layer sits below the benchmark

    if env_id not in ENV_IDS:
        raise ValueError(f"env_id = {env_id!r} is unknown; allowed: {sorted(ENV_IDS)}")
    if not hasattr(spec, "make"):
        raise PolicyError(f"{spec!r} is not a PolicySpec")
    kwargs = {"reward_mode": ENV_IDS[env_id], "scenario": entry.scenario,
              "episode_duration": entry.episode_duration,
              "domain_randomization": entry.randomization, "record_periods": True,
              **spec.env_kwargs}
    n = len(seeds)
    venv = IEDSVectorEnv(num_envs=n, autoreset_mode="Disabled", **kwargs)
    policy = spec.make()
    bind_env(policy, spec.name, venv.config)  # predict's signature; set_env_config(config)
    dim = venv.config.n_action
    obs, _ = venv.reset(seed=[int(s) for s in seeds])
    state = None
    start = np.ones(n, bool)
    recs: list[np.ndarray] = []
    alive = np.ones(n, bool)
    reasons: list[str | None] = [None] * n
    steps = venv.max_episode_steps
    lengths = np.zeros(n, np.int64)
    for _ in range(steps):
        act, state = policy.predict(obs, state=state, episode_start=start, deterministic=True)
        a = _check_action(spec, act, n, dim)
        obs, _, term, trunc, info = venv.step(a)
        start = np.zeros(n, bool)
        r = np.array(info["records"], copy=True)  # (n, action_period, N_REC)
        recs.append(r)
        lengths[alive] += r.shape[1]
        for i in np.flatnonzero(term & alive):
            reasons[i] = str(info["termination_reason"][i])
            alive[i] = False
        if not alive.any() or np.all(trunc | ~alive):
            break
    venv.close()
    rec = np.concatenate(recs, axis=1)
    out = []
    for i in range(n):
        ri = rec[i, :lengths[i]]
        out.append(ri[np.all(np.isfinite(ri), axis=1)])
    return {"records": out, "diverged": [r is not None for r in reasons], "reason": reasons}


def lane_metrics(rec: np.ndarray, entry: SuiteEntry, pole_pairs: int = 4,
                 max_voltage: float = 10.0) -> dict[str, float]:
    """Physical metrics of one lane over whole electrical periods of the metric window."""
    sc = entry.scenario
    f_e = pole_pairs * sc.speed_rpm / 60.0
    t = rec[:, L.R_T]
    t0 = t[0] + entry.metric_start
    t_end = None if entry.metric_end is None else t[0] + entry.metric_end
    sl = metrics.whole_period_window(t, f_e, t_start=t0, t_end=t_end)
    if entry.highpass:
        te_mean_raw = float(np.mean(rec[sl, L.R_TE]))
        rec = highpass(rec, f_e / 2.0, 1.0 / (t[1] - t[0]))
    tw = t[sl]
    te = rec[sl, L.R_TE]
    mean, pp, ac = metrics.mean_pp_acrms(te)
    if entry.highpass:
        mean = te_mean_raw
    lines = metrics.line_amplitudes(tw, te, {"f_s": f_e, "6f_s": 6 * f_e, "12f_s": 12 * f_e})
    fb = rec[sl, L.R_FB0:L.R_FB0 + 9].reshape(-1, 3, 3)
    out = {"Te_pp": pp, "Te_ac_rms": ac, "Te_mean": mean,
           "Te_line_f_s": lines["f_s"]["amplitude"],
           "Te_line_6f_s": lines["6f_s"]["amplitude"],
           "Te_line_12f_s": lines["12f_s"]["amplitude"],
           "Te_mean_error": mean - sc.torque_nm,
           "comp_rms": float(np.sqrt(np.mean(rec[sl, L.R_COMP_D] ** 2
                                             + rec[sl, L.R_COMP_Q] ** 2)))}
    for s in range(3):
        out[f"Fb{s + 1}z_ac_rms"] = float(np.std(fb[:, s, 2]))
    out["F_mesh1_ac_rms"] = float(np.std(rec[sl, L.R_FM1]))
    out["F_mesh2_ac_rms"] = float(np.std(rec[sl, L.R_FM2]))
    return {k: float(v) for k, v in out.items()}


HIGHPASS_COLUMNS = (L.R_TE, L.R_FM1, L.R_FM2, *range(L.R_FB0, L.R_FB0 + 9))


def highpass(rec: np.ndarray, f_cut: float, fs: float) -> np.ndarray:
    """Zero-phase 2nd-order Butterworth high-pass (scipy) of the torque and force columns."""
    from scipy.signal import butter, sosfiltfilt

    sos = butter(2, f_cut, btype="highpass", fs=fs, output="sos")
    out = rec.copy()
    cols = list(HIGHPASS_COLUMNS)
    out[:, cols] = sosfiltfilt(sos, rec[:, cols], axis=0)
    return out


def evaluate(spec: PolicySpec, entry: SuiteEntry, seeds: Sequence[int],
             env_id: str = "ieds_gym/TorqueRipple-v0",
             traces: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
             trace_name: str | None = None) -> list[dict[str, Any]]:
    """Per-seed metric dicts (a diverged lane has ``diverged``, its reason and no metrics).

    With ``traces``, the first lane's (t, Te) over the metric window is stored under
    ``trace_name`` (for the spectra figure).
    """
    run = run_entry(spec, entry, seeds, env_id)
    p = entry.scenario.params()
    if traces is not None and run["records"] and not run["diverged"][0]:
        rec = run["records"][0]
        t = rec[:, L.R_T]
        f_e = p.motor.pole_pairs * entry.scenario.speed_rpm / 60.0
        sl = metrics.whole_period_window(t, f_e, t_start=t[0] + entry.metric_start)
        traces[trace_name or spec.name] = (t[sl], rec[sl, L.R_TE])
    out = []
    for seed, rec, dv, why in zip(seeds, run["records"], run["diverged"], run["reason"],
                                  strict=True):
        row: dict[str, Any] = {"seed": int(seed), "diverged": bool(dv), "reason": why}
        if not dv:
            row.update(lane_metrics(rec, entry, p.motor.pole_pairs))
        out.append(row)
    return out


def add_paired_metrics(rows: dict[str, list[dict[str, Any]]], none: str = "none",
                       reference: str = "qpmr_ffhc") -> None:
    """Add ``Te_pp_reduction_pct`` and ``score`` to every row, in place.

    ``Te_pp_reduction_pct`` is against no compensation on the same seed; ``score`` is 0 for
    none and 1 for QPMR+FFHC, on Te p-p.
    """
    base = {r["seed"]: r for r in rows.get(none, [])}
    ref = {r["seed"]: r for r in rows.get(reference, [])}
    for name, rs in rows.items():
        for r in rs:
            b = base.get(r["seed"])
            if r["diverged"] or b is None or b["diverged"]:
                continue
            r["Te_pp_reduction_pct"] = metrics.reduction_pct(b["Te_pp"], r["Te_pp"])
            f = ref.get(r["seed"])
            if f is not None and not f["diverged"]:
                den = b["Te_pp"] - f["Te_pp"]
                if abs(den) > 1e-9 * b["Te_pp"]:
                    r["score"] = (b["Te_pp"] - r["Te_pp"]) / den
        _ = name


def finite(values: Sequence[float | None]) -> list[float]:
    """The values that are neither None nor NaN/inf, as floats."""
    return [float(v) for v in values if v is not None and math.isfinite(v)]
