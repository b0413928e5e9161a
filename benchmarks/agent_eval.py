"""Physical-signal evaluation of a policy on one scenario, for the agent training scripts.

Runs any SB3-style policy (``predict(obs, state, episode_start, deterministic)``) through
``gymnasium.make`` with ``record_periods=True`` and measures the TRUE electromagnetic torque and
the bearing forces of every control period, over whole electrical periods from ``t_start``
(scenario time; the episode starts after the 0.2 s pre-roll): Te peak-to-peak and AC RMS, the
f_s / 6 f_s / 12 f_s lines, the bearing z-force AC RMS per shaft, the mesh-force AC RMS and the
RMS compensation voltage. The same window as ``baselines.run.metrics_start`` (pre-roll + 0.3 s
of controller convergence) by default.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

import ieds_gym  # noqa: F401  (registers the ids)
from ieds_gym.analysis import metrics
from ieds_gym.envs import max_episode_steps
from ieds_gym.physics import layout as L

#: Default evaluation: scenario time 0.2-1.5 s (Condition 1's 1.5 s), metrics from 0.5 s.
EVAL_DURATION = 1.3
METRICS_START = 0.5


class ZeroPolicy:
    """No compensation: zeros of the env's action shape."""

    name = "zero"

    def __init__(self, n_act: int = 2):
        self.n_act = n_act

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        shape = (self.n_act,) if obs.ndim == 1 else (obs.shape[0], self.n_act)
        return np.zeros(shape, np.float32), state


def rollout(policy: Any, env_id: str = "ieds_gym/TorqueRipple-v0",
            env_kwargs: dict[str, Any] | None = None, duration: float = EVAL_DURATION,
            seed: int = 0) -> dict[str, np.ndarray]:
    """One deterministic episode of ``duration`` s; per-period records of the whole episode.

    Returns ``{"rec": (n, N_REC) records, "terminated": bool}``.
    """
    kw = dict(env_kwargs or {})
    kw.update(episode_duration=duration, record_periods=True)
    ap = int(kw.get("action_period", 1))
    env = gym.make(env_id, max_episode_steps=max_episode_steps(duration, ap), **kw)
    obs, _ = env.reset(seed=seed)
    state = None
    start = np.ones(1, bool)
    recs = []
    terminated = False
    while True:
        action, state = policy.predict(obs[None], state=state, episode_start=start,
                                       deterministic=True)
        start = np.zeros(1, bool)
        obs, _, terminated, truncated, info = env.step(np.asarray(action)[0])
        recs.append(info["records"])
        if terminated or truncated:
            break
    env.close()
    return {"rec": np.concatenate(recs), "terminated": bool(terminated)}


def physical_metrics(rec: np.ndarray, speed_rpm: float = 1000.0, pole_pairs: int = 4,
                     t_start: float = METRICS_START) -> dict[str, Any]:
    """Metrics of the records ``rec`` (n, N_REC) over whole electrical periods from t_start."""
    t = rec[:, L.R_T]
    fs = pole_pairs * speed_rpm / 60.0
    te = rec[:, L.R_TE]
    rs = metrics.ripple_summary(t, te, fs, lines={"f_s": fs, "6f_s": 6 * fs, "12f_s": 12 * fs},
                                t_start=t_start)
    sl = metrics.whole_period_window(t, fs, t_start=t_start)
    fb = rec[sl, L.R_FB0:L.R_FB0 + 9].reshape(-1, 3, 3)
    bz = [metrics.mean_pp_acrms(fb[:, s, 2])[2] for s in range(3)]
    mesh = [metrics.mean_pp_acrms(rec[sl, c])[2] for c in (L.R_FM1, L.R_FM2)]
    comp = rec[sl][:, [L.R_COMP_D, L.R_COMP_Q]]
    return {"Te_mean": rs["Te_mean"], "Te_pp": rs["Te_pp"], "Te_ac_rms": rs["Te_ac_rms"],
            "lines": {k: v["amplitude"] for k, v in rs["lines"].items()},
            "bearing_z_ac_rms": [float(v) for v in bz],
            "mesh_ac_rms": [float(v) for v in mesh],
            "comp_rms_v": float(np.sqrt(np.mean(np.sum(comp ** 2, axis=1)))),
            "n_periods": rs["n_periods"]}


def evaluate(policy: Any, env_id: str = "ieds_gym/TorqueRipple-v0",
             env_kwargs: dict[str, Any] | None = None, duration: float = EVAL_DURATION,
             t_start: float = METRICS_START, seed: int = 0) -> dict[str, Any]:
    """:func:`rollout` then :func:`physical_metrics` (``terminated`` added)."""
    r = rollout(policy, env_id, env_kwargs, duration, seed)
    if r["terminated"]:
        return {"terminated": True}
    out = physical_metrics(r["rec"], t_start=t_start)
    out["terminated"] = False
    return out


def reduction(before: float, after: float) -> float:
    """Reduction in % of ``after`` against ``before``."""
    return 100.0 * (1.0 - after / before)
