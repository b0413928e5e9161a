"""Physical-signal measure of a policy on one scenario, for the agent training scripts.

Runs any SB3-style policy through the one rollout
(:func:`ieds_gym.analysis.simulate.run_with_policy`) and reads its summary: the TRUE
electromagnetic torque and the bearing forces of every control period, over whole electrical
periods from :func:`ieds_gym.analysis.simulate.metrics_start` (the 0.2 s pre-roll + 0.3 s of
controller convergence) to the end of the scenario: Te peak-to-peak and AC RMS, the
f_s / 6 f_s / 12 f_s lines, the bearing z-force AC RMS per shaft, the mesh-force AC RMS and the
RMS compensation voltage.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ieds_gym.analysis.metrics import reduction_pct as reduction
from ieds_gym.analysis.simulate import run_with_policy
from ieds_gym.envs.rollout import ZeroPolicy
from ieds_gym.tasks.scenarios import Scenario, get_scenario

__all__ = ["DURATION", "ZeroPolicy", "measure_policy", "reduction"]

#: Scenario time of the measure, s: Condition 1's 1.5 s (metrics from 0.5 s).
DURATION = 1.5


def measure_policy(policy: Any, env_kwargs: Mapping[str, Any] | None = None,
                   scenario: Scenario | str = "condition1") -> dict[str, Any]:
    """``policy``'s figures on ``scenario`` (a name: that scenario over :data:`DURATION`).

    Returns ``{"terminated": True}`` for a diverged run, else the figures with
    ``"terminated": False``.
    """
    sc = get_scenario(scenario, duration=DURATION) if isinstance(scenario, str) else scenario
    r, _ = run_with_policy(sc, policy, env_kwargs=env_kwargs)
    if r.summary["diverged"]:
        return {"terminated": True}
    s = r.summary
    return {"Te_mean": s["Te_mean"], "Te_pp": s["Te_pp"], "Te_ac_rms": s["Te_ac_rms"],
            "lines": {k: s["lines"][k]["amplitude"] for k in ("f_s", "6f_s", "12f_s")},
            "bearing_z_ac_rms": [s["F_bearing"][f"shaft{j}_z"]["ac_rms"] for j in (1, 2, 3)],
            "mesh_ac_rms": [s["F_mesh1_ac_rms"], s["F_mesh2_ac_rms"]],
            "comp_rms_v": s["comp_rms_V"], "n_periods": s["n_electrical_periods"],
            "terminated": False}
