"""Tuning and calibration of the baseline gains, as commands whose output is the documentation.

``python -m baselines.tune --paper``
    The calibration of the paper's QPMR+FFHC: Condition 1 p-p reduction against the FFHC PI gain
    scale (the part that decides the figure), and the value that gives the paper's 45 %.

``python -m baselines.tune --controller qpmr_ffhc_tuned``
    Coordinate search for the tuned QPMR+FFHC (lowest ripple), on a *tuning set* of operating
    points that the evaluation never uses (:data:`TUNING_SETS`): 800 rpm / 8 N·m and
    1250 rpm / 12 N·m on the paper drive, and a load step (900 rpm, 8 -> 20 N·m at the
    differential for 0.1 s from 0.6 s) so that a gain that is quiet in steady state but rings
    in a transient loses. Objective: the mean over the set of the Te ripple relative to the
    uncompensated drive (steady: p-p over whole periods from 0.5 s; load step: AC RMS of the
    harmonic part, high-pass at f_s / 2, over 0.6-0.9 s). A candidate is refused when it
    diverges, moves the mean torque by more than 1 % in steady state, or clips the action in
    more than 1 % of the periods. Each parameter in turn is set to the best value of its grid
    (:data:`GRIDS`), the others held; passes until one changes nothing (at most ten).

``python -m baselines.tune --controller speed_resonant``
    The same search for the speed-resonant reference, on the same set plus a sensor-offset
    drive (900 rpm, 10 N·m, 3 A on phase B; the evaluation uses 5 A on phase A).

The winning values are copied by hand into :data:`baselines.gains.TUNED` and
:data:`baselines.gains.SPEED_TUNED` (kept as literals so that a policy never runs a search).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from ieds_gym.analysis import metrics
from ieds_gym.analysis.simulate import (
    SimulationResult,
    format_table,
    metrics_start,
    run_with_policies,
)
from ieds_gym.physics import layout as L
from ieds_gym.tasks.scenarios import LoadStep, Scenario, condition1, operating_point

from .gains import (
    FFHCGains,
    HCCConfig,
    QPMRGains,
    SpeedResonantGains,
    apply_overrides,
    qpmr_ffhc_config,
)
from .policies import HCCPolicy
from .run import nominal_params

__all__ = ["GRIDS", "TUNING_SETS", "coordinate_search", "fuzzy_sweep", "paper_sweep",
           "run_configs", "tuning_objectives"]

#: Tuning scenarios per controller (held out from the evaluation scenarios).
_STEADY = (operating_point(800.0, 8.0, duration=1.0),
           operating_point(1250.0, 12.0, duration=1.0))
#: Load step of the tuning sets, and the window where its ripple is scored, s.
_STEP = operating_point(900.0, 8.0, duration=1.0,
                        load_steps=(LoadStep(0.6, 0.1, 12.0, "differential"),)).replace(
    name="op_900rpm_8Nm_step_12Nm")
STEP_WINDOW = (0.6, 0.9)
TUNING_SETS: dict[str, tuple[Scenario, ...]] = {
    "qpmr_ffhc_tuned": (*_STEADY, _STEP),
    "speed_resonant": (
        *_STEADY, _STEP,
        operating_point(900.0, 10.0, duration=1.0).replace(
            name="op_900rpm_10Nm_offset_b3A", overrides=(("sensor.offset_b", 3.0),)),
    ),
}

#: Search grids (dotted config fields).
GRIDS: dict[str, dict[str, tuple[Any, ...]]] = {
    "qpmr_ffhc_tuned": {
        "qpmr.kr_over_kp": (10.0, 25.0, 50.0, 100.0),
        "qpmr.w_c": (5.0, 10.0, 20.0, 40.0),
        "ffhc.gain_scale": (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0),
        "ffhc.w_i": (300.0, 1000.0, 2000.0, 4000.0),
        "ffhc.leak": (3.0, 10.0, 30.0),
        "ffhc.e_max": (15.0, 30.0, 45.0),
    },
    "speed_resonant": {
        "qpmr.kr_over_kp": (10.0, 25.0, 50.0, 100.0, 200.0),
        "qpmr.w_c": (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 40.0),
        "speed.loop_gain": (1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0),
        "speed.w_c": (0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 40.0),
        "speed.u_max": (1.0, 2.0, 3.0, 5.0, 10.0),
    },
}

def run_configs(sc: Scenario, configs: list[HCCConfig], dt: float
                ) -> tuple[list[SimulationResult], SimulationResult]:
    """Every configuration on ``sc`` as the lanes of one rollout (gains designed for the
    scenario's nominal drive); returns (results in the order of ``configs``, without)."""
    design = nominal_params(sc.params())
    pols = {str(i): HCCPolicy(cfg, design) for i, cfg in enumerate(configs)}
    res, without = run_with_policies(sc, pols, dt=dt)
    return [res[str(i)] for i in range(len(configs))], without


def _step_ripple(r: SimulationResult) -> float:
    """AC RMS of the harmonic part of Te over :data:`STEP_WINDOW` (the leaderboard's
    high-pass, :func:`ieds_gym.analysis.metrics.harmonic_part`)."""
    return metrics.summarise(r.records, r.scenario,
                             metrics.Window(*STEP_WINDOW, highpass=True))["Te_ac_rms"]


def tuning_objectives(cfgs: list[HCCConfig], scenarios: tuple[Scenario, ...],
                      dt: float = 20e-6) -> list[tuple[float, list[dict[str, float]]]]:
    """Per configuration: the objective (mean relative Te ripple; inf when refused) and the
    per-scenario figures. Each scenario is one rollout with a lane per configuration."""
    rows: list[list[dict[str, float]]] = [[] for _ in cfgs]
    refused = [False] * len(cfgs)
    for sc in scenarios:
        results, b = run_configs(sc, cfgs, dt)
        for i, (cfg, r) in enumerate(zip(cfgs, results, strict=True)):
            if r.status != L.ST_OK:
                refused[i] = True
                continue
            s = r.summary
            t = r.signals["t"]
            m = t >= metrics_start(sc)
            vmax = cfg.max_voltage
            clip = float(np.mean((np.abs(r.signals["comp_d"][m]) >= vmax * (1 - 1e-6))
                                 | (np.abs(r.signals["comp_q"][m]) >= vmax * (1 - 1e-6))))
            if sc.load_steps:
                rel = _step_ripple(r) / _step_ripple(b)
                mean_err = 0.0
            else:
                rel = s["Te_pp"] / b.summary["Te_pp"]
                mean_err = abs(s["Te_mean"] - b.summary["Te_mean"]) / abs(b.summary["Te_mean"])
            rows[i].append({"scenario": sc.name, "rel_pp": rel, "clip": clip,
                            "mean_err": mean_err})
            refused[i] |= clip > 0.01 or mean_err > 0.01
    return [(float("inf") if bad else float(np.mean([r["rel_pp"] for r in rs])), rs)
            for bad, rs in zip(refused, rows, strict=True)]


def coordinate_search(base: HCCConfig, grid: dict[str, tuple[Any, ...]],
                      scenarios: tuple[Scenario, ...], passes: int = 10, dt: float = 20e-6,
                      verbose: bool = True) -> tuple[dict[str, Any], float, list[tuple]]:
    """Coordinate search over ``grid`` from ``base``, pass after pass until a whole pass
    changes nothing (at most ``passes``); returns (best overrides, objective, log)."""
    current = {k: _get(base, k) for k in grid}
    best_obj = tuning_objectives([apply_overrides(base, current)], scenarios, dt)[0][0]
    log = [("start", str(current), f"{best_obj:.4f}")]
    for p in range(passes):
        changed = False
        for name in grid:
            values = [v for v in grid[name] if v != current[name]]
            trials = [{**current, name: v} for v in values]
            objs = tuning_objectives([apply_overrides(base, t) for t in trials], scenarios, dt)
            for v, trial, (obj, _) in zip(values, trials, objs, strict=True):
                if obj < best_obj - 1e-6:
                    best_obj, current, changed = obj, trial, True
                    log.append((f"pass {p + 1}", f"{name} = {v}", f"{obj:.4f}"))
                    if verbose:
                        print(f"  pass {p + 1}: {name} = {v} -> {obj:.4f}", flush=True)
        if not changed:
            log.append((f"pass {p + 1}", "no change: converged", f"{best_obj:.4f}"))
            break
    return current, best_obj, log


def _get(cfg: HCCConfig, key: str) -> Any:
    g, _, name = key.partition(".")
    return getattr(getattr(cfg, g), name)


def paper_sweep(scales: tuple[float, ...] = (0.0, 0.1, 0.15, 0.2, 0.25, 0.3, 0.5, 1.0),
                dt: float = 10e-6) -> list[tuple[str, ...]]:
    """Condition 1 Te p-p reduction against the FFHC PI gain scale (QPMR on, fuzzy-PI blend),
    plus the PI-alone variant (no blend, docs/MODEL.md §7's prototype) for comparison."""
    sc = condition1()
    modes = ("fuzzy_pi", "pi")
    cfgs = [qpmr_ffhc_config(gain_scale=g).replace(ffhc=FFHCGains(gain_scale=g, mode=mode))
            for g in scales for mode in modes]
    results, without = run_configs(sc, cfgs, dt)
    b = without.summary
    rows = []
    for j, g in enumerate(scales):
        out = []
        for k in range(len(modes)):
            s = results[j * len(modes) + k].summary
            out.append(f"{s['Te_pp']:.3f} ({100 * (1 - s['Te_pp'] / b['Te_pp']):.1f} %)")
        lines = results[j * len(modes)].summary["lines"]  # the fuzzy-PI blend (paper)
        rows.append((f"{g:g}", *out, f"{lines['f_s']['amplitude']:.3f}",
                     f"{lines['6f_s']['amplitude']:.3f}"))
    rows.insert(0, ("none", f"{b['Te_pp']:.3f}", "-", f"{b['lines']['f_s']['amplitude']:.3f}",
                    f"{b['lines']['6f_s']['amplitude']:.3f}"))
    return rows


def fuzzy_sweep(dt: float = 10e-6) -> list[tuple[str, ...]]:
    """Condition 1 with the paper's calibrated QPMR+FFHC and variants of the fuzzy part: the
    paper's E_c universe (2000 A/s), the designed one, the blend on E in amperes, the printed
    Table 9. Columns: Te p-p (reduction), compensation RMS, share of periods with the action
    clipped, and the RMS of comp_d above 2 kHz (the limit cycle of a too-high derivative gain
    sits at f_c / 4 = 2.5 kHz)."""
    sc = condition1()
    g = qpmr_ffhc_config().ffhc.gain_scale
    variants = (
        ("designed: E_c = u_max/(0.5 L_d), eta on K_e E", FFHCGains(gain_scale=g)),
        ("paper E_c universe 2000 A/s", FFHCGains(gain_scale=g, ec_max=2000.0)),
        ("E_c universe 20 000 A/s", FFHCGains(gain_scale=g, ec_max=2e4)),
        ("eta on E in amperes", FFHCGains(gain_scale=g, blend_input="amperes")),
        ("Table 9 as printed (PS row)", FFHCGains(gain_scale=g, rules="printed")),
        ("PI alone (no fuzzy, eta = 1)", FFHCGains(gain_scale=g, mode="pi")),
    )
    results, without = run_configs(sc, [qpmr_ffhc_config().replace(ffhc=ff)
                                         for _, ff in variants], dt)
    b = without.summary
    rows = []
    for (label, _), r in zip(variants, results, strict=True):
        s = r.summary
        t = r.signals["t"]
        m = t >= metrics_start(sc)
        cd = r.signals["comp_d"][m]
        vmax = 10.0
        clip = np.mean((np.abs(cd) >= vmax * (1 - 1e-6))
                       | (np.abs(r.signals["comp_q"][m]) >= vmax * (1 - 1e-6)))
        spec = np.fft.rfft(cd - cd.mean())
        f = np.fft.rfftfreq(len(cd), t[1] - t[0])
        hf = np.sqrt(2.0 * np.sum(np.abs(spec[f > 2000.0]) ** 2)) / len(cd)
        rows.append((label, f"{s['Te_pp']:.3f} ({100 * (1 - s['Te_pp'] / b['Te_pp']):.1f} %)",
                     f"{s['comp_rms_V']:.2f}", f"{100 * clip:.1f}", f"{hf:.2f}"))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m baselines.tune", description=__doc__)
    ap.add_argument("--paper", action="store_true", help="FFHC gain sweep on Condition 1")
    ap.add_argument("--controller", choices=sorted(GRIDS), default=None)
    ap.add_argument("--dt", type=float, default=20e-6, help="integration step of the search")
    args = ap.parse_args(argv)
    if args.paper:
        rows = paper_sweep()
        print("Condition 1, QPMR + FFHC, Te p-p (reduction) against the FFHC PI gain scale")
        print(format_table(rows, ("FFHC gain scale", "fuzzy-PI blend (paper)",
                                  "PI alone (eta = 1)", "Te f_s line [N·m]",
                                  "Te 6f_s line [N·m]")))
        print()
        print("Condition 1, paper QPMR+FFHC, variants of the fuzzy part")
        print(format_table(fuzzy_sweep(), ("FFHC variant", "Te p-p (reduction)",
                                           "comp RMS [V]", "action clipped [% periods]",
                                           "comp_d RMS above 2 kHz [V]")))
    if args.controller:
        base = {"qpmr_ffhc_tuned": HCCConfig(name="qpmr_ffhc_tuned", qpmr=QPMRGains(),
                                             ffhc=FFHCGains()),
                "speed_resonant": HCCConfig(name="speed_resonant", qpmr=QPMRGains(),
                                            speed=SpeedResonantGains())}[args.controller]
        t0 = time.perf_counter()
        scen = TUNING_SETS[args.controller]
        print(f"coordinate search for {args.controller} on "
              f"{[s.name for s in scen]} (dt = {args.dt:g} s)")
        best, obj, log = coordinate_search(base, GRIDS[args.controller], scen, dt=args.dt)
        print(format_table(log, ("step", "change", "objective (mean relative ripple)")))
        print(f"best: {best}  objective {obj:.4f}  ({time.perf_counter() - t0:.0f} s)")
        _, rows = tuning_objectives([apply_overrides(base, best)], scen, args.dt)[0]
        for r in rows:
            what = "harmonic Te RMS" if "step" in r["scenario"] else "Te p-p"
            print(f"  {r['scenario']}: {what} x {r['rel_pp']:.3f}, clipped {100 * r['clip']:.2f} % "
                  f"of periods, mean torque off by {100 * r['mean_err']:.2f} %")
    if not (args.paper or args.controller):
        ap.print_help()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
