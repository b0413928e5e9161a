"""Command line: ``ieds-gym simulate | leaderboard | evaluate | train``.

Thin: it parses arguments and delegates. Policies, the trainer and the closed-loop runner come
from the registry (:mod:`ieds_gym.evaluation.registry`), into which ``baselines`` and
``agents`` register through package entry points; nothing here imports them.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from .physics.params import ParameterError


def _build_scenario(args: argparse.Namespace):
    from .tasks import scenarios as S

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
    from .analysis.simulate import format_table, paper_comparison, run_scenario, save_run
    from .evaluation import registry

    sc = _build_scenario(args)
    if args.controller != "none":
        registry.get_policy(args.controller, kinds=["classical"])  # a clear error first
        result, before = registry.runner()(sc, args.controller, dt=args.dt, seed=args.seed,
                                           progress=not args.quiet)
    else:
        result, before = run_scenario(sc, dt=args.dt, progress=not args.quiet), None
    out = save_run(result, args.out, figures=not args.no_figures)
    if before is not None and not args.no_figures:
        from .analysis.plots import plot_run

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
    if before is not None:  # the plain paper figure belongs to the uncompensated run
        rows = [r for r in rows if not r[0].startswith("Te peak-to-peak")]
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


def cmd_leaderboard(args: argparse.Namespace) -> int:
    from .evaluation import registry
    from .evaluation.report import run_leaderboard
    from .evaluation.suite import EVAL_SEEDS, QUICK_SEEDS, get_entries

    seeds = args.seeds or (QUICK_SEEDS if args.quick else EVAL_SEEDS)
    entries = get_entries(args.scenarios, quick=args.quick)
    specs = registry.select(args.policies, args.user_policy or ())
    res = run_leaderboard(specs, entries, seeds, args.out, progress=not args.quiet)
    from pathlib import Path

    md = (Path(args.out) / "leaderboard.md").read_text()
    print(md.split("## Te peak-to-peak reduction")[0] if not args.full else md)
    print(f"{len(specs)} policies x {len(entries)} entries x {len(seeds)} seeds in "
          f"{res['meta']['wall_s']:.0f} s; tables and figures in {args.out}/")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from .evaluation import registry
    from .evaluation.evaluator import add_paired_metrics, evaluate
    from .evaluation.stats import mean_ci
    from .evaluation.suite import EVAL_SEEDS, get_entries

    specs = {s.name: s for s in registry.policies()}
    spec = specs.get(args.policy) or registry.user_policy(args.policy)
    entry = get_entries([args.scenario])[0]
    seeds = args.seeds or EVAL_SEEDS[:3]
    rows = {spec.name: evaluate(spec, entry, seeds)}
    if spec.name != "none":
        rows["none"] = evaluate(specs["none"], entry, seeds)
    add_paired_metrics(rows)
    out = {"policy": spec.name, "scenario": entry.name, "seeds": list(seeds),
           "per_seed": rows[spec.name], "summary": {}}
    keys = [k for k in rows[spec.name][0] if k not in ("seed", "diverged", "reason")] \
        if not rows[spec.name][0]["diverged"] else []
    print(f"{spec.name} on {entry.name}, seeds {list(seeds)}: mean [95 % CI]")
    for k in keys:
        vals = [r[k] for r in rows[spec.name] if k in r]
        m, lo, hi = mean_ci(vals)
        out["summary"][k] = {"mean": m, "ci95_low": lo, "ci95_high": hi}
        print(f"  {k:22s} {m:10.4f}  [{lo:.4f}, {hi:.4f}]")
    n_div = sum(r["diverged"] for r in rows[spec.name])
    if n_div:
        print(f"  diverged on {n_div} seed(s): {[r['reason'] for r in rows[spec.name]]}")
    path = Path(args.out)
    path.mkdir(parents=True, exist_ok=True)
    (path / f"evaluate_{spec.name}_{entry.name}.json").write_text(json.dumps(out, indent=1))
    print(f"saved {path}/evaluate_{spec.name}_{entry.name}.json")
    return 0


def cmd_train(argv: list[str]) -> int:
    """``ieds-gym train ...``: the registered trainer parses its own options."""
    from .evaluation import registry

    return registry.trainer()(argv)


def cmd_list(args: argparse.Namespace) -> int:
    from .evaluation import catalog as C

    rows = {"envs": C.env_rows, "entries": C.entry_rows, "scenarios": C.scenario_rows,
            "policies": lambda: C.policy_rows(builtin_policies())}
    if args.what == "observation":
        print(C.observation_table())
        return 0
    sections = [args.what] if args.what else list(C.SECTIONS)
    for i, name in enumerate(sections):
        if len(sections) > 1:
            print(("\n" if i else "") + f"{name}:")
        print(C.format_rows(C.HEADERS[name], rows[name]()))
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
    sp.add_argument("--controller", default="none",
                    help="a registered classical policy, e.g. qpmr, ffhc, qpmr_ffhc "
                         "(ieds-gym leaderboard lists them)")
    sp.add_argument("--out", default="out/simulate")
    sp.add_argument("--no-figures", action="store_true")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")
    sp.set_defaults(func=cmd_simulate)

    lb = sub.add_parser("leaderboard", help="evaluate every policy on the frozen suite")
    lb.add_argument("--out", default="out/leaderboard")
    lb.add_argument("--quick", action="store_true",
                    help="reduced suite (5 entries, 3 seeds): minutes on a laptop")
    lb.add_argument("--seeds", type=int, nargs="+", default=None)
    lb.add_argument("--scenarios", nargs="+", default=None, help="suite entries (default all)")
    lb.add_argument("--policies", nargs="+", default=None,
                    help="built-in policies to include (none and qpmr_ffhc are always in)")
    lb.add_argument("--user-policy", action="append", default=None,
                    help="module:object or a saved model path; repeatable")
    lb.add_argument("--full", action="store_true", help="print every table")
    lb.add_argument("--quiet", action="store_true")
    lb.set_defaults(func=cmd_leaderboard)

    # the train options live in agents.train; parsed there so that other commands do not pay
    # for importing stable-baselines3 and torch
    tr = sub.add_parser("train", add_help=False,
                        help="train a PPO agent (stable-baselines3); --help lists its options")
    tr.set_defaults(func=lambda args: cmd_train([]))

    ev = sub.add_parser("evaluate", help="one policy's metrics on one suite entry")
    ev.add_argument("--policy", required=True,
                    help="built-in name, module:object, or a saved model path")
    ev.add_argument("--scenario", default="condition1")
    ev.add_argument("--seeds", type=int, nargs="+", default=None)
    ev.add_argument("--out", default="out/evaluate")
    ev.set_defaults(func=cmd_evaluate)
    ls = sub.add_parser("list", help="list env ids, policies, suite entries or scenarios")
    ls.add_argument("what", nargs="?",
                    choices=["envs", "policies", "entries", "scenarios", "observation"],
                    help="one section (default: the first four; observation: the layout of "
                    "the observation vector as a markdown table)")
    ls.set_defaults(func=cmd_list)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    from ._compile_notice import install

    install()  # one line when the kernels compile on first use, and how long it took
    if argv[:1] == ["train"]:  # its own parser (see build_parser)
        return cmd_train(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ParameterError, ValueError, FileNotFoundError) as e:
        print(f"ieds-gym: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
