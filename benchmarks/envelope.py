"""The drive's torque-speed envelope and the torque ripple of the plain drive over it.

    python benchmarks/envelope.py --out DIR [--preset paper] [--mtpa]

For each point of a coarse grid (speeds 500, 1000, ..., 4500, 4775 rpm x motor torques 5, 10,
20, 30, ..., 110 N·m) the script asks the simulator's operating-point check whether the drive
reaches it (voltage and current limits together, field weakening beyond the voltage limit), and
simulates the allowed ones without compensation from the equilibrium start: 0.2 s settle, then
whole electrical periods over at least 0.1 s. It prints the Te peak-to-peak table (N·m; "-" is
outside the envelope, "FW" marks field-weakening points), the largest torque at each speed,
and writes ``envelope.png`` (allowed region, Te p-p, the envelope boundary, the rated point and
Condition 1) and ``envelope.json`` to DIR. About 3 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from ieds_gym.analysis.simulate import run_scenario  # noqa: E402
from ieds_gym.physics.params import get_preset  # noqa: E402
from ieds_gym.physics.simulator import (  # noqa: E402
    max_torque_at_speed,
    steady_operating_point,
)
from ieds_gym.tasks.scenarios import operating_point  # noqa: E402

SPEEDS_RPM = (500.0, 1000.0, 1500.0, 2000.0, 2500.0, 3000.0, 3500.0, 4000.0, 4500.0, 4775.0)
TORQUES_NM = (5.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 90.0, 100.0, 110.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--mtpa", action="store_true", help="MTPA references below the voltage "
                    "limit (control.mtpa = 1) instead of i_d = 0")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    overrides = (("control.mtpa", 1.0),) if args.mtpa else ()
    params = get_preset(args.preset).with_overrides(dict(overrides))
    low = params.lower(params.control.T_s)
    base = params.with_overrides({"control.field_weakening": 0})
    low_base = base.lower(params.control.T_s)
    pp = np.full((len(TORQUES_NM), len(SPEEDS_RPM)), np.nan)
    fw = np.zeros_like(pp, dtype=bool)
    t0 = time.perf_counter()
    for j, s in enumerate(SPEEDS_RPM):
        for i, t in enumerate(TORQUES_NM):
            if not steady_operating_point(params, s, t, low)[3]:
                continue
            # field weakening: the base law (i_d = 0 or MTPA) alone would exceed the voltage
            fw[i, j] = not steady_operating_point(base, s, t, low_base)[3]
            t_elec = 60.0 / (params.motor.pole_pairs * s)
            dur = 0.2 + max(0.1, 3 * t_elec)
            res = run_scenario(operating_point(s, t, duration=dur, preset=args.preset,
                                               overrides=overrides))
            pp[i, j] = res.summary["Te_pp"] if res.summary.get("Te_pp") is not None else np.nan
    wall = time.perf_counter() - t0
    s_fine = np.linspace(50.0, params.motor.rated_speed_rpm, 60)
    t_fine = np.array([max_torque_at_speed(params, s, low) or 0.0 for s in s_fine])

    head = "T [N·m] \\ n [rpm] " + "".join(f"{s:>9.0f}" for s in SPEEDS_RPM)
    print(f"Te peak-to-peak of the plain drive [N·m], preset {args.preset!r}, "
          f"{'MTPA' if args.mtpa else 'i_d = 0'} below the voltage limit; FW: field weakening")
    print(head)
    print("-" * len(head))
    for i in range(len(TORQUES_NM) - 1, -1, -1):
        cells = []
        for j in range(len(SPEEDS_RPM)):
            if np.isnan(pp[i, j]):
                cells.append(f"{'-':>9}")
            else:
                cells.append(f"{pp[i, j]:>6.2f}{' FW' if fw[i, j] else '   '}")
        print(f"{TORQUES_NM[i]:>18.0f} " + "".join(cells))
    print("\nlargest torque at speed [N·m]: " + ", ".join(
        f"{s:.0f} rpm: {max_torque_at_speed(params, s, low):.1f}" for s in SPEEDS_RPM))
    print(f"{int(np.isfinite(pp).sum())} points simulated in {wall:.0f} s")

    data = {"preset": args.preset, "mtpa": args.mtpa, "speeds_rpm": list(SPEEDS_RPM),
            "torques_nm": list(TORQUES_NM),
            "Te_pp_Nm": [[None if np.isnan(v) else float(v) for v in row] for row in pp],
            "field_weakening": fw.tolist(),
            "boundary": {"speed_rpm": s_fine.tolist(), "max_torque_nm": t_fine.tolist()}}
    (out / "envelope.json").write_text(json.dumps(data, indent=1))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 5.5))
    ss, tt = np.meshgrid(SPEEDS_RPM, TORQUES_NM)
    sc = ax.scatter(ss[np.isfinite(pp)], tt[np.isfinite(pp)], c=pp[np.isfinite(pp)], s=150,
                    marker="s", cmap="viridis")
    fig.colorbar(sc, ax=ax, label="Te peak-to-peak, plain drive [N·m]")
    ax.scatter(ss[fw], tt[fw], s=30, marker="x", color="tab:orange", label="field weakening")
    ax.fill_between(s_fine, t_fine, 0.0, color="C0", alpha=0.12, label="allowed region")
    ax.plot(s_fine, t_fine, "k-", lw=1.5, label="envelope (voltage and current limits)")
    ax.plot([params.motor.rated_speed_rpm], [params.motor.rated_torque], "r*", ms=14,
            label="rated point 4775 rpm / 30 N·m")
    ax.plot([1000.0], [10.0], "o", mfc="none", mec="r", ms=12, label="Condition 1")
    ax.set_xlabel("motor speed [rpm]")
    ax.set_ylabel("motor torque [N·m]")
    ax.set_title(f"Operating envelope and torque ripple ({args.preset} preset, "
                 f"{'MTPA' if args.mtpa else 'i_d = 0'} below the voltage limit)", fontsize=10)
    ax.set_ylim(0, params.motor.peak_torque * 1.08)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "envelope.png", dpi=130)
    print(f"wrote {out / 'envelope.png'} and {out / 'envelope.json'}")


if __name__ == "__main__":
    main()
