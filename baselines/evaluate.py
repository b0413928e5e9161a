"""Figures of a controlled run against the uncompensated one: ripple, lines, bearing forces,
the shock response of Condition 2 and the paper's RMSE quantities (Tables 10-12).

All figures come from physical signals (true torque, true currents, forces) of two
:class:`ieds_gym.analysis.simulate.SimulationResult` objects of the same scenario, sampled on
the same time grid. Windows:

* steady scenarios (Condition 1, sensor offset, operating points): from
  :func:`baselines.run.metrics_start` (pre-roll + controller convergence) to the end, whole
  electrical periods, plain p-p and AC RMS (what the paper's 2.37 -> 1.30 N·m means);
* Condition 2: the *shock window* :data:`SHOCK_WINDOW` (0.5-0.8 s: the 0.1 s shock and 0.2 s
  after its release). There the torque and forces change by tens of N·m and N on purpose (the
  speed loop and the 8.5 and 29 Hz drivetrain modes), so the ripple is the harmonic part of the
  signal, :func:`harmonic`: a zero-phase 4th-order Butterworth high-pass at half the electrical
  frequency; its p-p and RMS are reported. The current overshoot: the peak of ``i_q`` above
  its mean over the last half of the shock (the speed loop's doing, mostly), and the peaks of
  the harmonic parts of ``i_d`` and ``i_q`` (what a harmonic current controller acts on);
* RMSE (the paper's "RMSE after adopting HCC", read as the RMS difference between the signals
  with and without HCC, ``paper_figures.json``): from :func:`baselines.run.metrics_start` to the
  end, for every scenario.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ieds_gym.analysis import metrics
from ieds_gym.analysis.simulate import SimulationResult

from .run import metrics_start

__all__ = ["PAPER_RMSE", "RMSE_KEYS", "SHOCK_WINDOW", "harmonic", "pair_figures", "ripple",
           "rmse_figures", "run_figures"]

#: Shock window of Condition 2, s (shock 0.5-0.6 s).
SHOCK_WINDOW = (0.5, 0.8)
#: Last half of the shock, s: the reference level of the i_q overshoot.
SHOCK_PLATEAU = (0.55, 0.6)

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


def electrical_window(r: SimulationResult) -> int:
    """Samples in one electrical period at the scenario's reference speed."""
    sc = r.scenario
    p = sc.params()
    return max(2, int(round(60.0 / (p.motor.pole_pairs * sc.speed_rpm) / p.control.T_s)))


def ripple(x: np.ndarray, w: int) -> np.ndarray:
    """``x`` minus its centred moving mean over ``w`` samples (edges: shrinking window)."""
    c = np.concatenate([[0.0], np.cumsum(x)])
    n = len(x)
    i = np.arange(n)
    lo = np.clip(i - w // 2, 0, n)
    hi = np.clip(lo + w, 0, n)
    lo = np.clip(hi - w, 0, n)
    return x - (c[hi] - c[lo]) / (hi - lo)


def harmonic(x: np.ndarray, f_e: float, ts: float) -> np.ndarray:
    """Harmonic part of ``x``: zero-phase 4th-order Butterworth high-pass at ``f_e / 2``."""
    from scipy.signal import butter, sosfiltfilt

    sos = butter(4, 0.5 * f_e, btype="highpass", fs=1.0 / ts, output="sos")
    return sosfiltfilt(sos, x)


def _f_e(r: SimulationResult) -> tuple[float, float]:
    p = r.scenario.params()
    return p.motor.pole_pairs * r.scenario.speed_rpm / 60.0, p.control.T_s


def _mask(r: SimulationResult, t0: float, t1: float | None = None) -> np.ndarray:
    t = r.signals["t"]
    return (t >= t0 - 1e-12) & (t < (t1 if t1 is not None else math.inf) - 1e-12)


def run_figures(r: SimulationResult) -> dict[str, Any]:
    """Figures of one run (see the module docstring for the windows)."""
    sc = r.scenario
    out: dict[str, Any] = {}
    shock = bool(sc.load_steps)
    s = r.summary
    out["Te_mean"] = s["Te_mean"]
    out["lines"] = {k: s["lines"][k]["amplitude"] for k in ("f_s", "6f_s", "12f_s")}
    if shock:
        f_e, ts = _f_e(r)
        m = _mask(r, *SHOCK_WINDOW)
        te = harmonic(r.signals["Te"], f_e, ts)[m]
        out["Te_pp"] = float(te.max() - te.min())
        out["Te_ac_rms"] = float(np.sqrt(np.mean(te ** 2)))
        out["bearing_z_ac_rms"] = [
            float(np.std(harmonic(r.signals["F_bearing"][:, j, 2], f_e, ts)[m]))
            for j in range(3)]
        iq = r.signals["i_q"]
        plateau = float(np.mean(iq[_mask(r, *SHOCK_PLATEAU)]))
        out["i_q_peak"] = float(iq[m].max())
        out["i_q_overshoot"] = float(iq[m].max() - plateau)
        out["i_d_peak"] = float(np.abs(r.signals["i_d"][m]).max())
        out["i_d_harmonic_peak"] = float(np.abs(harmonic(r.signals["i_d"], f_e, ts)[m]).max())
        out["i_q_harmonic_peak"] = float(np.abs(harmonic(iq, f_e, ts)[m]).max())
        out["speed_dip_rpm"] = float(sc.speed_rpm - r.signals["speed_rpm"][m].min())
    else:
        out["Te_pp"] = s["Te_pp"]
        out["Te_ac_rms"] = s["Te_ac_rms"]
        out["bearing_z_ac_rms"] = [s["F_bearing"][f"shaft{j + 1}_z"]["ac_rms"] for j in range(3)]
        out["i_d_pp"] = s["i_d_pp"]
        out["i_q_pp"] = s["i_q_pp"]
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
