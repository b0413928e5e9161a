"""Ablation table of the harmonic current controllers: every baseline on every paper scenario.

    python benchmarks/ablation.py [--out out/ablation] [--dt 1e-5]

Rows: none, QPMR, FFHC, QPMR+FFHC (the paper's coordinated strategy, calibrated), the tuned
QPMR+FFHC and the speed-resonant reference. Scenarios: condition1, condition2, sensor_offset
(the paper drive plus a 5 A phase-A sensor offset). For each: Te p-p and AC RMS, the f_s,
6 f_s and 12 f_s torque lines, the z bearing-force AC RMS per shaft, Condition 2's current
overshoot, and the paper's RMSE quantities of Tables 10-12 (RMS difference with vs without the
controller) beside the paper's values. Windows and definitions: :mod:`baselines.evaluate`.

Prints markdown and writes ``OUT/ablation.md`` and ``OUT/ablation.json``. Each scenario is one
rollout through the env with a lane per controller
(:func:`ieds_gym.analysis.simulate.run_with_policies`).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from baselines.evaluate import PAPER_RMSE, RMSE_KEYS, pair_figures
from baselines.run import scenario_policy
from ieds_gym.analysis.simulate import run_with_policies
from ieds_gym.tasks.scenarios import get_scenario

CONTROLLERS = ("none", "qpmr", "ffhc", "qpmr_ffhc", "qpmr_ffhc_tuned", "speed_resonant")
LABELS = {"none": "none", "qpmr": "QPMR", "ffhc": "FFHC", "qpmr_ffhc": "QPMR+FFHC (paper)",
          "qpmr_ffhc_tuned": "QPMR+FFHC tuned", "speed_resonant": "speed-resonant + QPMR"}
SCENARIOS = ("condition1", "condition2", "sensor_offset")
DURATION = {"condition1": 1.5, "condition2": 1.0, "sensor_offset": 1.5}


def run_all(dt: float, scenarios=SCENARIOS, controllers=CONTROLLERS) -> dict[str, Any]:
    results: dict[str, Any] = {}
    for name in scenarios:
        sc = get_scenario(name, duration=DURATION[name])
        t0 = time.perf_counter()
        pols = {c: scenario_policy(sc, c) for c in controllers if c != "none"}
        runs, without = run_with_policies(sc, pols, dt=dt)
        wall = time.perf_counter() - t0
        results[name] = {}
        for ctrl in controllers:
            r = without if ctrl == "none" else runs[ctrl]
            if r.status != 0:
                results[name][ctrl] = {"diverged": r.summary["status"]}
                continue
            fig = pair_figures(r, without)
            fig["wall_s"] = wall
            results[name][ctrl] = fig
            print(f"  {name:14s} {ctrl:16s} Te p-p {fig['with']['Te_pp']:.3f} N·m "
                  f"({-fig['reduction_pct']['Te_pp']:+.1f} %)", flush=True)
    return results


def _f(x: float, nd: int = 3) -> str:
    return f"{x:.{nd}f}"


def markdown(results: dict[str, Any]) -> str:
    out = []
    for name, rows in results.items():
        shock = name == "condition2"
        head = ["controller", "Te p-p [N·m] (change)", "Te AC RMS [N·m]", "f_s [N·m]", "6f_s [N·m]",
                "12f_s [N·m]", "F_b1z / F_b2z / F_b3z AC RMS [N]"]
        if shock:
            head += ["i_q peak / overshoot [A]", "harmonic i_d / i_q peak [A]"]
        else:
            head += ["i_d / i_q p-p [A]"]
        out.append(f"### {name}" + (" (shock window 0.52-0.6 s, the last 80 % of the shock, "
                                    "as the leaderboard's condition2)"
                                    if shock else " (steady window from 0.5 s)"))
        out.append("")
        out.append("| " + " | ".join(head) + " |")
        out.append("|" + "---|" * len(head))
        for ctrl, fig in rows.items():
            if "diverged" in fig:
                out.append(f"| {LABELS[ctrl]} | diverged: {fig['diverged']} |")
                continue
            a, red = fig["with"], fig["reduction_pct"]
            pp = (f"{_f(a['Te_pp'])} ({-red['Te_pp']:+.1f} %)" if ctrl != "none"
                  else _f(a["Te_pp"]))
            cells = [LABELS[ctrl], pp, _f(a["Te_ac_rms"]),
                     *(_f(a["lines"][k]) for k in ("f_s", "6f_s", "12f_s")),
                     " / ".join(_f(v, 2) for v in a["bearing_z_ac_rms"])]
            if shock:
                cells += [f"{a['i_q_peak']:.1f} / {a['i_q_overshoot']:.1f}",
                          f"{a['i_d_harmonic_peak']:.1f} / {a['i_q_harmonic_peak']:.1f}"]
            else:
                cells += [f"{a['i_d_pp']:.1f} / {a['i_q_pp']:.1f}"]
            out.append("| " + " | ".join(cells) + " |")
        out.append("")
        keys = [k for k, _, _ in RMSE_KEYS]
        out.append(f"RMSE with vs without ({name}, from 0.5 s; paper Tables 10-12):")
        out.append("")
        out.append("| controller | " + " | ".join(f"{lab} [{u}]" for _, lab, u in RMSE_KEYS)
                   + " |")
        out.append("|" + "---|" * (len(keys) + 1))
        paper = PAPER_RMSE.get(name)
        if paper:
            out.append("| paper (QPMR+FFHC) | " + " | ".join(
                f"{paper[k]:g}" if k in paper else "-" for k in keys) + " |")
        for ctrl, fig in rows.items():
            if ctrl == "none" or "diverged" in fig:
                continue
            out.append(f"| {LABELS[ctrl]} | " + " | ".join(
                _f(fig["rmse"][k], 2) for k in keys) + " |")
        out.append("")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/ablation")
    ap.add_argument("--dt", type=float, default=10e-6)
    ap.add_argument("--scenarios", nargs="*", default=list(SCENARIOS), choices=SCENARIOS)
    ap.add_argument("--controllers", nargs="*", default=list(CONTROLLERS), choices=CONTROLLERS)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    results = run_all(args.dt, tuple(args.scenarios), tuple(args.controllers))
    md = markdown(results)
    print(md)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "ablation.md").write_text(md + "\n")
    (out / "ablation.json").write_text(json.dumps(results, indent=1))
    print(f"written {out / 'ablation.md'} and {out / 'ablation.json'} "
          f"({time.perf_counter() - t0:.0f} s, dt = {args.dt:g} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
