"""Figures of a controlled run against the uncompensated one: ripple, lines, bearing forces,
the shock response of Condition 2 and the paper's RMSE quantities (Tables 10-12).

All figures come from physical signals (true torque, true currents, forces) of two
:class:`ieds_gym.analysis.simulate.SimulationResult` objects of the same scenario, sampled on the
same time grid. Windows:

* steady scenarios (Condition 1, sensor offset, operating points): from
  :func:`ieds_gym.analysis.simulate.metrics_start` (pre-roll + controller convergence) to the
  end, whole electrical periods, plain p-p and AC RMS (what the paper's 2.37 -> 1.30 N·m means);
* a scenario with a load step (Condition 2): the *shock window*, the last 80 % of the (first)
  load step (:func:`shock_window`; 0.52-0.6 s for Condition 2, the leaderboard's ``condition2``
  window of suite v2), where the motor torque holds the shock load: plain p-p and AC RMS of the
  ripple under the load, as the leaderboard measures it. The current overshoot: the peak of
  ``i_q`` above its mean over the last half of the shock, and the peaks of the harmonic parts
  of ``i_d`` and ``i_q`` (:func:`ieds_gym.analysis.metrics.harmonic_part`, what a harmonic
  current controller acts on);
* RMSE (the paper's "RMSE after adopting HCC", read as the RMS difference between the signals
  with and without HCC, the paper's Tables 10-12): from
  :func:`ieds_gym.analysis.simulate.metrics_start` to the end, for every scenario.

Every figure is read from :func:`ieds_gym.analysis.metrics.summarise`, the summary the
leaderboard reads.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ieds_gym.analysis import metrics
from ieds_gym.analysis.simulate import SimulationResult, metrics_start
from ieds_gym.tasks.scenarios import Scenario

__all__ = ["PAPER_RMSE", "RMSE_KEYS", "figure_window", "pair_figures", "shock_window",
           "rmse_figures", "run_figures"]

#: Share of a load step at its start left out of the shock window (the torque's rise).
SHOCK_SETTLE_SHARE = 0.2

#: RMSE quantities (signal key, label, unit).
RMSE_KEYS: tuple[tuple[str, str, str], ...] = (
    ("i_d", "i_d", "A"), ("i_q", "i_q", "A"), ("Te", "Te", "N·m"),
    ("acc_1", "acc_1", "rad/s²"), ("acc_3", "acc_3", "rad/s²"), ("acc_4", "acc_4", "rad/s²"),
    ("F_mesh1", "F_mesh1", "N"), ("F_mesh2", "F_mesh2", "N"),
    ("F_b1z", "F_b1z", "N"), ("F_b2z", "F_b2z", "N"), ("F_b3z", "F_b3z", "N"),
)

#: The paper's RMSE values (Cui 2025 Tables 10-12), by
#: scenario; Table 12 (bearing forces) does not say which condition, listed under condition1.
PAPER_RMSE: dict[str, dict[str, float]] = {
    "condition1": {"i_d": 1.11, "i_q": 0.24, "acc_1": 20.04, "acc_3": 3.40, "acc_4": 1.17,
                   "F_mesh1": 2.89, "F_mesh2": 5.09, "F_b1z": 1.17, "F_b2z": 2.96,
                   "F_b3z": 1.89},
    "condition2": {"i_d": 1.27, "i_q": 0.70, "Te": 1.89, "acc_1": 82.12, "acc_3": 26.41,
                   "acc_4": 8.60},
}


def _signal(r: SimulationResult, key: str) -> np.ndarray:
    if key.startswith("F_b") and key.endswith("z"):
        return r.signals["F_bearing"][:, int(key[3]) - 1, 2]
    return r.signals[key]


def shock_window(scenario: Scenario) -> metrics.Window:
    """The last 80 % of the scenario's first load step, in scenario time (no high-pass)."""
    st = scenario.load_steps[0]
    return metrics.Window(st.t_start + SHOCK_SETTLE_SHARE * st.duration,
                          st.t_start + st.duration)


def figure_window(scenario: Scenario) -> metrics.Window:
    """The window of a run's figures (see the module docstring)."""
    if scenario.load_steps:
        return shock_window(scenario)
    return metrics.Window(metrics_start(scenario))


def _mask(r: SimulationResult, t0: float) -> np.ndarray:
    return r.signals["t"] >= t0 - 1e-12


def run_figures(r: SimulationResult) -> dict[str, Any]:
    """Figures of one run (see the module docstring for the windows)."""
    sc = r.scenario
    s = metrics.summarise(r.records, sc, figure_window(sc))
    out: dict[str, Any] = {
        "Te_mean": s["Te_mean"], "Te_pp": s["Te_pp"], "Te_ac_rms": s["Te_ac_rms"],
        "lines": {k: s["lines"][k]["amplitude"] for k in ("f_s", "6f_s", "12f_s")},
        "bearing_z_ac_rms": [s["F_bearing"][f"shaft{j}_z"]["ac_rms"] for j in (1, 2, 3)],
        "i_d_pp": s["i_d_pp"], "i_q_pp": s["i_q_pp"]}
    if sc.load_steps:
        # the current figures of the shock: raw peaks, and the harmonic parts' peaks (the
        # same window with the high-pass)
        w = figure_window(sc)
        h = metrics.summarise(r.records, sc, metrics.Window(w.start, w.end, highpass=True))
        out.update({k: h[k] for k in ("i_q_peak", "i_q_overshoot", "i_d_peak",
                                      "i_d_harmonic_peak", "i_q_harmonic_peak",
                                      "speed_dip_rpm")})
    return out


def rmse_figures(with_: SimulationResult, without: SimulationResult) -> dict[str, float]:
    """RMS difference with vs without the controller (the paper's Tables 10-12 reading)."""
    m = _mask(with_, metrics_start(with_.scenario))
    n = min(len(with_.signals["t"]), len(without.signals["t"]))
    m = m[:n]
    return {k: metrics.rmse(_signal(with_, k)[:n][m], _signal(without, k)[:n][m])
            for k, _, _ in RMSE_KEYS}


def pair_figures(with_: SimulationResult, without: SimulationResult) -> dict[str, Any]:
    """``{"with": run_figures, "without": run_figures, "rmse": rmse_figures, reductions}``."""
    a, b = run_figures(with_), run_figures(without)
    red = {"Te_pp": metrics.reduction_pct(b["Te_pp"], a["Te_pp"]),
           "Te_ac_rms": metrics.reduction_pct(b["Te_ac_rms"], a["Te_ac_rms"])}
    for k in a["lines"]:
        red[f"line_{k}"] = metrics.reduction_pct(b["lines"][k], a["lines"][k])
    for j in range(3):
        red[f"bearing_z{j + 1}"] = metrics.reduction_pct(b["bearing_z_ac_rms"][j],
                                                         a["bearing_z_ac_rms"][j])
    red["Te_mean_change_pct"] = 100.0 * (a["Te_mean"] - b["Te_mean"]) / b["Te_mean"]
    return {"with": a, "without": b, "rmse": rmse_figures(with_, without), "reduction_pct": red}
