"""Run a scenario on the simulator and summarise it from physical signals.

``run_scenario`` returns the signals (SI, sampled every control period) and a summary;
``save_run`` writes ``signals.npz``, ``summary.json`` and the figures. The CLI's ``simulate``
command is a thin layer over these.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..physics import layout as L
from ..physics.simulator import DivergenceError, Simulator
from ..tasks.scenarios import Scenario
from . import metrics

PAPER_FIGURES_NOTE = ("paper: Cui et al. 2025, Sec. 3.2.1, 4.2.1 and Table 8; mean mesh forces "
                      "in the paper follow its eq. 18-19, which inflate them (docs/MODEL.md §8)")


@dataclass
class SimulationResult:
    """Signals of a run and its summary.

    ``signals`` maps names to arrays sampled at the start of every control period:
    t [s], Te [N·m] (true), Te_est [N·m] (from sampled currents), i_d, i_q [A] (true),
    i_d_meas, i_q_meas [A], speed_rpm, F_mesh1, F_mesh2 [N], F_bearing (n, 3, 3) [N]
    (shaft 1-3 x (x, y, z)), acc_m, acc_1 .. acc_4 [rad/s^2], v_d, v_q, comp_d, comp_q [V],
    contact_loss [sub-steps in backlash per period].
    """

    scenario: Scenario
    signals: dict[str, np.ndarray]
    summary: dict[str, Any]
    status: int = L.ST_OK
    extras: dict[str, Any] = field(default_factory=dict)


def records_to_signals(rec: np.ndarray) -> dict[str, np.ndarray]:
    """Name the record columns (layout.R_*) with SI units."""
    sig = {
        "t": rec[:, L.R_T], "Te": rec[:, L.R_TE], "Te_est": rec[:, L.R_TE_EST],
        "i_d": rec[:, L.R_ID], "i_q": rec[:, L.R_IQ],
        "i_d_meas": rec[:, L.R_ID_M], "i_q_meas": rec[:, L.R_IQ_M],
        "i_d_ref": rec[:, L.R_ID_REF], "i_q_ref": rec[:, L.R_IQ_REF],
        "speed_rpm": rec[:, L.R_SPEED] * 60.0 / (2.0 * math.pi),
        "F_mesh1": rec[:, L.R_FM1], "F_mesh2": rec[:, L.R_FM2],
        "F_bearing": rec[:, L.R_FB0:L.R_FB0 + 9].reshape(-1, 3, 3),
        "v_d": rec[:, L.R_VD], "v_q": rec[:, L.R_VQ],
        "comp_d": rec[:, L.R_COMP_D], "comp_q": rec[:, L.R_COMP_Q],
        "contact_loss": rec[:, L.R_CONTACT_LOSS],
        "theta_e": rec[:, L.R_TH_E],
    }
    for j, n in enumerate(("m", "1", "2", "3", "4")):
        sig[f"acc_{n}"] = rec[:, L.R_ACC0 + j]
    return {k: np.ascontiguousarray(v) for k, v in sig.items()}


def characteristic_lines(scenario: Scenario) -> dict[str, float]:
    p = scenario.params()
    return metrics.characteristic_frequencies(scenario.speed_rpm, p.motor.pole_pairs,
                                              p.stage1.z_p, p.stage1.z_g, p.stage2.z_p)


def peak_frequency(t: np.ndarray, x: np.ndarray, f0: float, rel: float = 0.03) -> float:
    """Frequency (Hz) of the largest windowed-DFT line within +-rel of f0 (0.05 Hz grid)."""
    fs = np.arange(f0 * (1 - rel), f0 * (1 + rel), 0.05)
    amps = [metrics.line_amplitude(t, x, f) for f in fs]
    return float(fs[int(np.argmax(amps))])


def summarize(scenario: Scenario, sig: dict[str, np.ndarray],
              t_start: float | None = None, t_end: float | None = None) -> dict[str, Any]:
    """Metrics over whole electrical periods from ``t_start`` to ``t_end``.

    ``t_start`` defaults to the scenario's settle time. The metrics: torque mean / p-p / AC RMS
    and lines, mesh- and bearing-force stats.
    """
    p = scenario.params()
    f_e = p.motor.pole_pairs * scenario.speed_rpm / 60.0
    t = sig["t"]
    t0 = scenario.settle if t_start is None else t_start
    sl = metrics.whole_period_window(t, f_e, t_start=t0, t_end=t_end)
    tw = t[sl]
    lines = characteristic_lines(scenario)
    rip = metrics.ripple_summary(tw, sig["Te"][sl], f_e, lines)
    out: dict[str, Any] = {
        "Te_mean": rip["Te_mean"], "Te_pp": rip["Te_pp"], "Te_ac_rms": rip["Te_ac_rms"],
        "lines": rip["lines"],
        "window_s": [float(tw[0]), float(tw[-1] + (t[1] - t[0]))],
        "n_electrical_periods": rip["n_periods"],
    }
    for k in ("F_mesh1", "F_mesh2"):
        st = metrics.force_stats(sig[k][sl])
        out[f"{k}_mean"], out[f"{k}_pp"], out[f"{k}_ac_rms"] = st["mean"], st["pp"], st["ac_rms"]
    fb = sig["F_bearing"][sl]
    out["F_bearing"] = {f"shaft{s + 1}_{d}": metrics.force_stats(fb[:, s, j])
                        for s in range(3) for j, d in enumerate("xyz")}
    for k in ("i_d", "i_q"):
        out[f"{k}_lines"] = metrics.line_amplitudes(
            tw, sig[k][sl], {n: lines[n] for n in ("f_s", "6f_s", "12f_s")})
        out[f"{k}_mean"], out[f"{k}_pp"], out[f"{k}_ac_rms"] = metrics.mean_pp_acrms(sig[k][sl])
    out["acc_ac_rms"] = {n: float(np.std(sig[f"acc_{n}"][sl])) for n in ("m", "1", "2", "3", "4")}
    out["contact_loss_substeps"] = int(sig["contact_loss"].sum())
    r1 = p.stage1.r_bp * math.cos(p.stage1.beta_b)
    r2 = p.stage2.r_bp * math.cos(p.stage2.beta_b)
    out["F_mesh1_static"] = scenario.torque_nm / r1
    out["F_mesh2_static"] = scenario.torque_nm * p.stage1.ratio / r2
    out["comp_rms_V"] = float(np.sqrt(np.mean(sig["comp_d"][sl] ** 2 + sig["comp_q"][sl] ** 2)))
    return out


def run_scenario(scenario: Scenario, dt: float = 10e-6, progress: bool = False,
                 chunk_s: float = 0.05) -> SimulationResult:
    """Simulate a scenario without compensation from the equilibrium start.

    A divergence does not raise: the result holds the signals up to it and ``status``.
    """
    params = scenario.params()
    sim = Simulator(params, dt)
    sim.reset(scenario.speed_rpm, scenario.torque_nm)
    ts = params.control.T_s
    n_total = int(round(scenario.duration / ts))
    n_chunk = max(1, int(round(chunk_s / ts)))
    recs = []
    status = L.ST_OK
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_total, unit="period", desc=f"simulate {scenario.name}", leave=False)
    wall0 = time.perf_counter()
    done = 0
    while done < n_total and status == L.ST_OK:
        n = min(n_chunk, n_total - done)
        t = (done + np.arange(n)) * ts
        res = sim.run(n, ext=scenario.external_torque(sim.p, t), raise_on_divergence=False)
        recs.append(res.records)
        status = res.status
        done += len(res.records)
        if bar is not None:
            bar.update(len(res.records))
    wall = time.perf_counter() - wall0
    if bar is not None:
        bar.close()
    rec = np.concatenate(recs) if recs else np.zeros((0, L.N_REC))
    sig = records_to_signals(rec)
    summary: dict[str, Any] = {"status": L.STATUS_TEXT[status], "diverged": status != L.ST_OK}
    if status == L.ST_OK:
        summary.update(summarize(scenario, sig))
    summary.update(run_metadata(scenario, dt, wall))
    return SimulationResult(scenario, sig, summary, status)


def run_metadata(scenario: Scenario, dt: float, wall_s: float) -> dict[str, Any]:
    return {
        "scenario": {"name": scenario.name, "speed_rpm": scenario.speed_rpm,
                     "torque_nm": scenario.torque_nm, "duration_s": scenario.duration,
                     "preset": scenario.preset, "overrides": dict(scenario.overrides),
                     "load_steps": [vars(s) for s in scenario.load_steps],
                     "settle_s": scenario.settle, "description": scenario.description},
        "dt_s": dt, "wall_s": wall_s,
        "simulated_s_per_wall_s": scenario.duration / wall_s if wall_s > 0 else None,
        "params": scenario.params().as_dict(),
        "version": __version__,
    }


def paper_comparison(result: SimulationResult) -> list[tuple[str, str, str]]:
    """Rows (quantity, paper, ours) for the printed summary."""
    s = result.summary
    rows = []
    if result.scenario.name in ("condition1", "condition2", "sensor_offset"):
        rows.append(("Te mean [N·m]", "10", f"{s['Te_mean']:.3f}"))
        if result.scenario.name == "condition1":
            rows.append(("Te peak-to-peak [N·m]", "2.37", f"{s['Te_pp']:.3f}"))
        rows.append(("Te AC RMS [N·m]", "-", f"{s['Te_ac_rms']:.3f}"))
        t, te = result.signals["t"], result.signals["Te"]
        sl = metrics.whole_period_window(t, characteristic_lines(result.scenario)["f_s"],
                                         t_start=result.scenario.settle)
        theory = {"f_s": 66.67, "6f_s": 400, "12f_s": 800, "f_m1": 316.67}
        for name, f_paper in theory.items():
            f_ours = s["lines"][name]["freq_hz"]
            f_peak = peak_frequency(t[sl], te[sl], f_ours)
            rows.append((f"Te line {name}: freq [Hz] / amplitude [N·m]", f"{f_paper}",
                         f"{f_peak:.2f} / {s['lines'][name]['amplitude']:.4f}"))
        rows.append(("mean mesh force stage 1 [N]", "1515.8*",
                     f"{s['F_mesh1_mean']:.1f} (T/(R_b cos b_b) = {s['F_mesh1_static']:.1f})"))
        rows.append(("mean mesh force stage 2 [N]", "2664.8*",
                     f"{s['F_mesh2_mean']:.1f} (T/(R_b cos b_b) = {s['F_mesh2_static']:.1f})"))
        rows.append(("mesh force p-p stage 1 / 2 [N]", "53.4 / 87.1",
                     f"{s['F_mesh1_pp']:.1f} / {s['F_mesh2_pp']:.1f}"))
    if result.scenario.name == "condition2" and result.scenario.load_steps:
        st = result.scenario.load_steps[0]  # the shock: its last 80 %, the speed from its start
        t, te, n = result.signals["t"], result.signals["Te"], result.signals["speed_rpm"]
        last = (t >= st.t_start + 0.2 * st.duration) & (t < st.t_start + st.duration)
        if last.any():
            before = n[t < st.t_start].mean()
            after = n[t >= st.t_start]
            rows.append(("Te over the shock's last 80 % [N·m]", "30",
                         f"{te[last].mean():.2f} ({te[last].min():.2f} - {te[last].max():.2f})"))
            rows.append(("speed during and after the shock [rpm]", "constant",
                         f"{after.min() - before:+.1f} / {after.max() - before:+.1f}"))
    return rows


def format_table(rows: list[tuple[str, ...]], header: tuple[str, ...]) -> str:
    """A plain-text table of ``rows`` under ``header``, columns padded to their widest cell."""
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = "  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))
    out = [line, "  ".join("-" * w for w in widths)]
    out += ["  ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    return "\n".join(out)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o)}")


def save_run(result: SimulationResult, out_dir: str | Path, figures: bool = True,
             before: SimulationResult | None = None) -> Path:
    """Write signals.npz, summary.json and (optionally) PNG figures into out_dir.

    With ``before`` (the uncompensated run of a controlled ``result``), summary.json holds
    both runs: the compensated run's metrics at the top level, the uncompensated run's under
    ``"uncompensated"``, and ``Te_pp_reduction_pct`` between them (same window).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out / "signals.npz", **result.signals)  # pyright: ignore[reportArgumentType]
    summary = dict(result.summary)
    if before is not None:
        summary["uncompensated"] = before.summary
        if "Te_pp" in result.summary and "Te_pp" in before.summary:
            summary["Te_pp_reduction_pct"] = metrics.reduction_pct(before.summary["Te_pp"],
                                                                   result.summary["Te_pp"])
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default))
    if figures and len(result.signals["t"]) > 10:
        from .plots import plot_run

        plot_run(result, out)
    return out


__all__ = ["DivergenceError", "SimulationResult", "run_scenario", "save_run", "summarize",
           "paper_comparison", "format_table", "records_to_signals"]
