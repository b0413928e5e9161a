"""Run a scenario, uncompensated or with a policy, and summarise it from physical signals.

``run_scenario`` runs the plain drive on the simulator; ``run_with_policy`` (one policy) and
``run_with_policies`` (several, as the lanes of one rollout) run policies closed loop through
the env (:func:`ieds_gym.envs.rollout.rollout`) and return them with the uncompensated run,
both measured over the same window. Each returns the signals (SI, sampled every control
period) and a summary; ``save_run`` writes ``signals.npz``, ``summary.json`` and the figures.
The CLI's ``simulate`` command is a thin layer over these.

Timing of a controlled run (the env's): the drive pre-rolls ``scenario.settle`` with zero
compensation from its equilibrium, then the policy starts with fresh memory; each period the
observation is the sample at the end of the last control period, and the action is added to
the current-loop output over the next one. The records cover the whole scenario from t = 0:
the pre-roll rows are those of the uncompensated run, which the env's pre-roll equals bit for
bit. The summary window starts :data:`CONVERGENCE_S` after the policy starts
(:func:`metrics_start`), so the steady state is measured, not the controller's convergence.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from .._io import save_npz, write_json, write_manifest
from ..envs.rollout import PolicyPerLane, rollout
from ..physics import layout as L
from ..physics.simulator import DivergenceError, Simulator
from ..tasks.scenarios import Scenario
from . import metrics

#: Time allowed for a controller to converge before the summary window of a controlled run
#: starts, s. The QPMR's resonant terms settle in 30-60 ms, the FFHC's in about 50 ms; 0.3 s
#: leaves a wide margin and still gives Condition 1 a 1.0 s window (66 electrical periods).
CONVERGENCE_S = 0.3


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
    records: np.ndarray | None = None  # (n, layout.N_REC), the raw records of the signals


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


def summary_of(scenario: Scenario, rec: np.ndarray, window: metrics.Window) -> dict[str, Any]:
    """:func:`metrics.summarise` of the records, plus the static mesh forces T / (R_b cos b_b)
    that the printed comparison sets beside the measured means.
    """
    out = metrics.summarise(rec, scenario, window)
    p = scenario.params()
    out["F_mesh1_static"] = scenario.torque_nm / (p.stage1.r_bp * math.cos(p.stage1.beta_b))
    out["F_mesh2_static"] = (scenario.torque_nm * p.stage1.ratio
                             / (p.stage2.r_bp * math.cos(p.stage2.beta_b)))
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
        summary.update(summary_of(scenario, rec, metrics.Window(scenario.settle)))
    summary.update(run_metadata(scenario, dt, wall))
    return SimulationResult(scenario, sig, summary, status, records=rec)


def metrics_start(scenario: Scenario) -> float:
    """Start of the summary window of a controlled run, s: the pre-roll ``scenario.settle`` +
    :data:`CONVERGENCE_S`, or half of what follows the pre-roll when the scenario is shorter
    than 2 x that.
    """
    return scenario.settle + min(CONVERGENCE_S, 0.5 * (scenario.duration - scenario.settle))


def _summarised(scenario: Scenario, rec: np.ndarray, status: int, dt: float, wall: float,
                window: metrics.Window, extra: dict[str, Any]) -> SimulationResult:
    sig = records_to_signals(rec)
    summary: dict[str, Any] = {"status": L.STATUS_TEXT[status], "diverged": status != L.ST_OK}
    if status == L.ST_OK:
        summary.update(summary_of(scenario, rec, window))
    summary.update(run_metadata(scenario, dt, wall))
    summary.update(extra)
    return SimulationResult(scenario, sig, summary, status, records=rec)


def run_with_policies(scenario: Scenario, policies: Mapping[str, Any], *,
                      env_kwargs: Mapping[str, Any] | None = None, dt: float = 10e-6,
                      seed: int = 0, window: metrics.Window | None = None,
                      progress: bool = False,
                      ) -> tuple[dict[str, SimulationResult], SimulationResult]:
    """Run each policy closed loop on ``scenario`` (one rollout, a lane per policy).

    Args:
        scenario: what to simulate; the episode is the scenario after its pre-roll, cut to
            a whole number of agent steps.
        policies: name -> policy with SB3's batched ``predict`` (may be empty: then only the
            uncompensated run).
        env_kwargs: env arguments the policies need (``action_mode``, ``action_period``,
            ``max_voltage``, ...), the same for all of them; not the drive (scenario, params,
            randomisation, dt).
        dt: integration step, s.
        seed: the env seed of every lane (the scenario's randomisation, if any).
        window: what the summaries measure (default: whole electrical periods from
            :func:`metrics_start` to the end).
        progress: show progress bars.

    Returns:
        ``({name: result with the policy}, result without compensation)``, all summarised over
        the same window. A diverged policy's result holds its
        records up to the failure and its ``status``.
    """
    without = run_scenario(scenario, dt=dt, progress=progress)
    assert without.records is not None  # a finished run always has its records
    if without.status != L.ST_OK:
        raise DivergenceError(f"the uncompensated drive of {scenario.name!r} failed: "
                              f"{without.summary['status']}", without.records, without.status)
    window = window or metrics.Window(metrics_start(scenario))
    without.summary.update(summary_of(scenario, without.records, window))
    ts = scenario.params().control.T_s
    kw = dict(env_kwargs or {})
    drive = sorted({"scenario", "params", "domain_randomization", "dt"} & set(kw))
    if drive:
        raise ValueError(f"env_kwargs must not set {drive}: the drive is the scenario's own "
                         "(the uncompensated run supplies the pre-roll rows); pass the "
                         "scenario and dt as arguments")
    kw.update(scenario=scenario, dt=dt)
    step = int(kw.get("action_period", 1)) * ts
    n_steps = int(math.floor((scenario.duration - scenario.settle) / step + 1e-6))
    kw["episode_duration"] = n_steps * step
    names = list(policies)
    pols = [policies[k] for k in names]
    if not pols:
        return {}, without
    run = rollout(pols[0] if len(pols) == 1 else PolicyPerLane(pols), kw, [seed] * len(pols),
                  name=names[0] if len(pols) == 1 else "+".join(names), progress=progress)
    n_pre = int(round(scenario.settle / ts))
    out = {}
    for i, name in enumerate(names):
        rec = np.concatenate([without.records[:n_pre], run.records[i]])
        out[name] = _summarised(scenario, rec, int(run.status[i]), dt, run.wall_s, window,
                                {"controller": name, "seed": seed})
    return out, without


def run_with_policy(scenario: Scenario, policy: Any, *, name: str | None = None,
                    env_kwargs: Mapping[str, Any] | None = None, dt: float = 10e-6,
                    seed: int = 0, window: metrics.Window | None = None,
                    progress: bool = False) -> tuple[SimulationResult, SimulationResult]:
    """Run one policy closed loop on ``scenario``: ``(with, without)`` results, see
    :func:`run_with_policies`; ``name`` (default the class name) labels the summary.
    """
    name = str(name or getattr(policy, "name", None) or type(policy).__name__)
    res, without = run_with_policies(scenario, {name: policy}, env_kwargs=env_kwargs, dt=dt,
                                     seed=seed, window=window, progress=progress)
    return res[name], without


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
        w0, w1 = s["window_s"]
        sl = metrics.whole_period_window(t, metrics.scenario_lines(result.scenario)["f_s"],
                                         t_start=w0, t_end=w1)
        theory = {"f_s": 66.67, "6f_s": 400, "12f_s": 800, "f_m1": 316.67}
        peaks = metrics.peak_frequencies(t[sl], te[sl],
                                         {n: s["lines"][n]["freq_hz"] for n in theory})
        for name, f_paper in theory.items():
            f_peak = peaks[name]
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

    Each file is written atomically, and the folder gets its SHA256SUMS manifest.

    With ``before`` (the uncompensated run of a controlled ``result``), summary.json holds
    both runs: the compensated run's metrics at the top level, the uncompensated run's under
    ``"uncompensated"``, and ``Te_pp_reduction_pct`` between them (same window).
    """
    out = Path(out_dir)
    save_npz(out / "signals.npz", compressed=True, **result.signals)
    summary = dict(result.summary)
    if before is not None:
        summary["uncompensated"] = before.summary
        if "Te_pp" in result.summary and "Te_pp" in before.summary:
            summary["Te_pp_reduction_pct"] = metrics.reduction_pct(before.summary["Te_pp"],
                                                                   result.summary["Te_pp"])
    write_json(out / "summary.json", summary, indent=2, default=_json_default)
    if figures and len(result.signals["t"]) > 10:
        from .plots import plot_run

        plot_run(result, out)
    write_manifest(out)
    return out


__all__ = ["CONVERGENCE_S", "DivergenceError", "SimulationResult", "format_table",
           "metrics_start", "paper_comparison", "records_to_signals", "run_scenario",
           "run_with_policies", "run_with_policy", "save_run", "summary_of"]
