"""Command line: ``ieds-gym simulate | ...``. Thin: parses arguments and delegates.

This is the one module that may import ``baselines`` and ``agents``, lazily, inside the command
that needs them.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from .physics.params import ParameterError

CONTROLLERS = ("none", "qpmr", "ffhc", "qpmr_ffhc", "qpmr_ffhc_tuned", "speed_resonant")


def _build_scenario(args: argparse.Namespace):
    from . import scenarios as S

    kw = {}
    if args.duration is not None:
        kw["duration"] = args.duration
    if args.scenario == "op":
        if args.speed_rpm is None or args.torque_nm is None:
            raise ParameterError("--scenario op needs --speed-rpm and --torque-nm")
        return S.operating_point(args.speed_rpm, args.torque_nm, **kw)
    if args.scenario == "sensor_offset" and args.offset_a is not None:
        kw["offset_a"] = args.offset_a
    sc = S.get_scenario(args.scenario, **kw)
    if args.speed_rpm is not None:
        sc = sc.replace(speed_rpm=args.speed_rpm, name=f"{sc.name}_{args.speed_rpm:g}rpm")
    if args.torque_nm is not None:
        sc = sc.replace(torque_nm=args.torque_nm, name=f"{sc.name}_{args.torque_nm:g}Nm")
    return sc


def cmd_simulate(args: argparse.Namespace) -> int:
    from .simulate import format_table, paper_comparison, run_scenario, save_run

    sc = _build_scenario(args)
    if args.controller != "none":
        from baselines.run import run_with_controller  # lazy: baselines sit on top

        result, before = run_with_controller(sc, args.controller, dt=args.dt, seed=args.seed,
                                             progress=not args.quiet)
    else:
        result, before = run_scenario(sc, dt=args.dt, progress=not args.quiet), None
    out = save_run(result, args.out, figures=not args.no_figures)
    if before is not None and not args.no_figures:
        from .plots import plot_run

        comp_dir = out / "before_after"
        comp_dir.mkdir(exist_ok=True)
        plot_run(result, comp_dir, before=before)
    s = result.summary
    print(f"scenario {sc.name}: {sc.description or ''}")
    print(f"dt = {args.dt:g} s, duration = {sc.duration:g} s, wall = {s['wall_s']:.2f} s "
          f"({s['simulated_s_per_wall_s']:.1f} simulated s per s), controller = {args.controller}")
    if s.get("diverged"):
        print(f"DIVERGED: {s['status']} (signals up to the failure are saved in {out})")
        return 3
    print(f"metrics over {s['window_s'][0]:.3f}-{s['window_s'][1]:.3f} s "
          f"({s['n_electrical_periods']} electrical periods)")
    rows = paper_comparison(result)
    if before is not None:
        b = before.summary
        rows.insert(0, ("Te p-p without -> with HCC [N·m]", "2.37 -> 1.30 (45.1 %)",
                        f"{b['Te_pp']:.3f} -> {s['Te_pp']:.3f} "
                        f"({100 * (b['Te_pp'] - s['Te_pp']) / b['Te_pp']:.1f} %)"))
    if not rows:
        rows = [("Te mean [N·m]", "-", f"{s['Te_mean']:.3f}"),
                ("Te peak-to-peak [N·m]", "-", f"{s['Te_pp']:.3f}")]
    print(format_table(rows, ("quantity", "paper", "ieds-gym")))
    if any("*" in r[1] for r in rows):
        print("* the paper's mean mesh forces follow its eq. 18-19, which inflate them ~2.5x; "
              "ours are the physical T / (R_b cos b_b) (MODEL_NOTES s.2)")
    print(f"contact loss: {s['contact_loss_substeps']} sub-steps; outputs in {out}/")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="ieds-gym", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    sp = sub.add_parser("simulate", help="simulate a scenario and write signals, summary, figures")
    sp.add_argument("--scenario", default="condition1",
                    choices=["condition1", "condition2", "sensor_offset", "op"])
    sp.add_argument("--speed-rpm", type=float, default=None)
    sp.add_argument("--torque-nm", type=float, default=None, help="motor-side load torque")
    sp.add_argument("--duration", type=float, default=None, help="simulated time [s]")
    sp.add_argument("--dt", type=float, default=10e-6, help="integration step [s]")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--offset-a", type=float, default=None,
                    help="sensor_offset scenario: phase-A sensor offset [A]")
    sp.add_argument("--controller", default="none", choices=CONTROLLERS)
    sp.add_argument("--out", default="out/simulate")
    sp.add_argument("--no-figures", action="store_true")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")
    sp.set_defaults(func=cmd_simulate)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ParameterError as e:
        print(f"ieds-gym: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
