"""Command line: ``ieds-gym simulate | leaderboard | evaluate | train``.

Thin: it parses arguments and delegates. Policies, the trainer and the closed-loop runner come
from the registry (:mod:`ieds_gym.evaluation.registry`), into which ``baselines`` and
``agents`` register through package entry points; nothing here imports them.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ._cli_args import finite_float, positive_float, seed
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
    """``ieds-gym simulate``: one scenario, optionally with a registered controller."""
    from ._io import write_manifest
    from .analysis.simulate import format_table, paper_comparison, run_scenario, save_run
    from .evaluation import registry

    sc = _build_scenario(args)
    if args.controller != "none":
        registry.get_policy(args.controller, kinds=["classical"])  # a clear error first
        result, before = registry.runner()(sc, args.controller, dt=args.dt, seed=args.seed,
                                           progress=not args.quiet)
    else:
        result, before = run_scenario(sc, dt=args.dt, progress=not args.quiet), None
    out = save_run(result, args.out, figures=not args.no_figures, before=before)
    if before is not None and not args.no_figures:
        from .analysis.plots import plot_run

        comp_dir = out / "before_after"
        comp_dir.mkdir(exist_ok=True)
        plot_run(result, comp_dir, before=before)
        write_manifest(out)  # again, with before_after/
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
              "ours are the physical T / (R_b cos b_b) (docs/MODEL.md §8)")
    print(f"contact loss: {s['contact_loss_substeps']} sub-steps; outputs in {out}/")
    return 0


def cmd_leaderboard(args: argparse.Namespace) -> int:
    """``ieds-gym leaderboard``: the registered (and user) policies on the frozen suite."""
    from pathlib import Path

    from .evaluation import published as P
    from .evaluation import registry
    from .evaluation.cache import ResultsCache
    from .evaluation.report import ENV_ID, run_leaderboard
    from .evaluation.suite import EVAL_SEEDS, QUICK_SEEDS, get_entries

    subset = [f for f, v in (("--quick", args.quick), ("--seeds", args.seeds),
                             ("--scenarios", args.scenarios), ("--policies", args.policies))
              if v]
    fixed = None
    if args.publish and (subset or args.user_policy or args.against_published):
        extra = subset + [f for f, v in (("--user-policy", args.user_policy),
                                         ("--against-published", args.against_published)) if v]
        raise ValueError("--publish writes the published table from the full leaderboard of "
                         f"the built-in policies: drop {extra}")
    if args.against_published:
        if not args.user_policy:
            raise ValueError("--against-published ranks new policies in the published table: "
                             "give them with --user-policy [NAME=]SPEC")
        if subset:
            raise ValueError(f"--against-published runs the published entries and seeds: drop "
                             f"{subset}")
        pub = P.load_published(args.published)
        for note in P.check_meta(pub, ENV_ID):
            print(note)
        entries = get_entries(pub["meta"]["entries"])
        seeds = pub["meta"]["seeds"]
        new = [registry.user_policy(u, args.trust_pickle) for u in args.user_policy]
        taken = {o["policy"] for o in pub["overall"]}
        clash = [s.name for s in new if s.name in taken]
        if clash or len({s.name for s in new}) < len(new):
            raise ValueError(f"policy names {clash or [s.name for s in new]} are taken: name "
                             "each with NAME=SPEC, e.g. --user-policy mine=mypkg.ctrl:Ctrl")
        print(f"checking the published table ({len(entries)} entries, seeds {seeds[0]}-"
              f"{seeds[-1]}) against this environment: no compensation, one seed per entry")
        P.check_physics(pub, entries, ENV_ID)
        specs = P.published_specs(pub) + new
        fixed = pub["per_seed"]
    else:
        seeds = args.seeds or (QUICK_SEEDS if args.quick else EVAL_SEEDS)
        entries = get_entries(args.scenarios, quick=args.quick)
        specs = registry.select(args.policies, args.user_policy or (),
                                trust_pickle=args.trust_pickle)
    cache = None
    if args.ray is None:
        cache = None if args.no_cache else ResultsCache(Path(args.out) / "cache")
        res = run_leaderboard(specs, entries, seeds, args.out, progress=not args.quiet,
                              fixed=fixed, cache=cache)
    else:  # the same cells as Ray tasks (results come back through Ray, not the local cache)
        from .evaluation.distributed import RayTaskFailed, print_failures, ray_leaderboard

        try:
            res = ray_leaderboard(specs, entries, seeds, args.out, address=args.ray,
                                  progress=not args.quiet, fixed=fixed)
        except RayTaskFailed as e:
            print_failures(e, f"leaderboard (finished cells in {args.out}/cells_finished.jsonl)")
            return 1
        except KeyboardInterrupt:
            print(f"ieds-gym leaderboard: interrupted; finished cells in "
                  f"{args.out}/cells_finished.jsonl", file=sys.stderr)
            return 130
    md = (Path(args.out) / "leaderboard.md").read_text()
    print(md.split("## Te peak-to-peak reduction")[0] if not args.full else md)
    n_run = len(specs) - (len(specs) - len(args.user_policy) if fixed else 0)
    print(f"{n_run} policies run x {len(entries)} entries x {len(seeds)} seeds in "
          f"{res['meta']['wall_s']:.0f} s; tables and figures in {args.out}/ (open "
          f"{args.out}/index.html in a browser)")
    if args.publish:
        print(f"published table written to {P.publish(args.out)}")
    if cache is not None:
        print(f"cache {cache.directory}/: {cache.hits} seed results reused, {cache.misses} "
              "computed (--no-cache recomputes all)")
    return 0


def _summary(rows: list[dict]) -> dict[str, dict[str, float]]:
    """Mean [95 % CI] over seeds of every metric of the per-seed ``rows`` (diverged dropped)."""
    from .evaluation.stats import mean_ci

    keys: dict[str, None] = {}
    for r in rows:
        if not r["diverged"]:
            keys.update(dict.fromkeys(k for k in r if k not in ("seed", "diverged", "reason")))
    out = {}
    for k in keys:
        m, lo, hi = mean_ci([r[k] for r in rows if k in r])
        out[k] = {"mean": m, "ci95_low": lo, "ci95_high": hi}
    return out


#: Seeds below which ``evaluate`` warns that the intervals are wide.
MIN_SEEDS = 5


def cmd_evaluate(args: argparse.Namespace) -> int:
    """``ieds-gym evaluate``: one policy's metrics on one suite entry."""
    from functools import partial
    from pathlib import Path

    from ._io import write_json, write_manifest
    from .evaluation import published as P
    from .evaluation import registry
    from .evaluation.cache import ResultsCache
    from .evaluation.evaluator import add_paired_metrics, evaluate_entry
    from .evaluation.report import ENV_ID
    from .evaluation.suite import EVAL_SEEDS, get_entries

    specs = {s.name: s for s in registry.policies()}
    spec = specs.get(args.policy) or registry.user_policy(args.policy, args.trust_pickle)
    entry = get_entries([args.scenario])[0]
    seeds = args.seeds or EVAL_SEEDS[:3]
    cache = None if args.no_cache else ResultsCache(Path(args.out) / "cache")
    run = evaluate_entry if cache is None else partial(cache.rows, evaluate_entry)
    try:  # the best classical reference of the published table
        best = P.best_classical(P.load_published())
    except P.PublishedMismatch:
        best = "speed_resonant"
    refs = ["none"] + ([] if args.no_references else ["qpmr_ffhc", best])
    refs = [n for n in dict.fromkeys(refs) if n in specs and n != spec.name]
    rows = {spec.name: run(spec, entry, seeds, ENV_ID)}
    rows.update({n: run(specs[n], entry, seeds, ENV_ID) for n in refs})
    add_paired_metrics(rows)
    summaries = {n: _summary(r) for n, r in rows.items()}
    out = {"policy": spec.name, "spec": spec.spec or spec.source, "hash": spec.hash,
           "kind": spec.kind, "scenario": entry.name, "seeds": list(seeds),
           "per_seed": rows[spec.name], "summary": summaries[spec.name],
           "references": {n: summaries[n] for n in refs}}
    print(f"{spec.name} on {entry.name}, seeds {list(seeds)}: mean [95 % CI]")
    for k, v in summaries[spec.name].items():
        print(f"  {k:22s} {v['mean']:10.4f}  [{v['ci95_low']:.4f}, {v['ci95_high']:.4f}]")
    n_div = sum(r["diverged"] for r in rows[spec.name])
    if n_div:
        print(f"  diverged on {n_div} seed(s): {[r['reason'] for r in rows[spec.name]]}")
    print("\nbeside the references on the same seeds (mean [95 % CI]):")
    from .analysis.simulate import format_table
    from .evaluation.report import _fmt

    table = [(n + (" (best classical)" if n == best else ""), _fmt(summaries[n].get("Te_pp"), 3),
              _fmt(summaries[n].get("Te_pp_reduction_pct"), 1),
              _fmt(summaries[n].get("score"), 2)) for n in rows]

    print(format_table(table, ("policy", "Te p-p [N·m]", "reduction vs none [%]",
                               "score (1 = QPMR+FFHC)")))
    if len(seeds) < MIN_SEEDS:
        how = (f"ieds-gym leaderboard --user-policy {spec.name}={spec.spec} --against-published"
               if spec.kind == "user" else f"ieds-gym leaderboard --policies {spec.name}")
        print(f"warning: {len(seeds)} seed(s) give wide intervals (use --seeds with at least "
              f"{MIN_SEEDS}); the published table ({len(EVAL_SEEDS)} seeds, every suite entry) "
              f"for this policy: {how}")
    path = Path(args.out)
    write_json(path / f"evaluate_{spec.name}_{entry.name}.json", out, indent=1)
    write_manifest(path, exclude=["cache"])
    print(f"saved {path}/evaluate_{spec.name}_{entry.name}.json")
    if cache is not None:
        print(f"cache {cache.directory}/: {cache.hits} seed results reused, {cache.misses} "
              "computed (--no-cache recomputes all)")
    return 0


def cmd_train(argv: list[str]) -> int:
    """``ieds-gym train ...``: the registered trainer parses its own options."""
    from .evaluation import registry

    return registry.trainer()(argv)


def cmd_export(argv: list[str]) -> int:
    """``ieds-gym export MODEL.zip --out DIR``: the registered exporter parses its own
    options (it imports stable-baselines3 and torch).
    """
    from .evaluation import registry

    return registry.exporter()(argv)


def cmd_tune(argv: list[str]) -> int:
    """``ieds-gym tune ...``: the registered hyperparameter search parses its own options."""
    from .evaluation import registry

    return registry.tuner()(argv)


def cmd_list(args: argparse.Namespace) -> int:
    """``ieds-gym list [envs|policies|entries|scenarios|observation]``."""
    from .analysis.simulate import format_table
    from .evaluation import catalog as C
    from .evaluation import registry

    rows = {"envs": C.env_rows, "entries": C.entry_rows, "scenarios": C.scenario_rows,
            "policies": lambda: C.policy_rows(registry.policies())}
    if args.what == "observation":
        print(C.observation_table())
        return 0
    sections = [args.what] if args.what else list(C.SECTIONS)
    for i, name in enumerate(sections):
        if len(sections) > 1:
            print(("\n" if i else "") + f"{name}:")
        table = format_table(rows[name](), C.HEADERS[name])
        print("\n".join(ln.rstrip() for ln in table.splitlines()))
    return 0


DESCRIPTION = """\
ieds-gym: a Gymnasium benchmark where reinforcement-learning agents and classical controllers
compete at suppressing harmonic torque ripple in an electric-vehicle drive (PMSM, inverter,
field-oriented control at 10 kHz, two-stage helical gearbox; Cui et al., Actuators 2025)."""

EPILOG = """\
typical use:
  ieds-gym list                                   what exists: envs, policies, entries, scenarios
  ieds-gym evaluate --policy qpmr_ffhc            one policy on Condition 1, beside the references
  ieds-gym evaluate --policy mine=ctrl.py:MyController --seeds 20000 20001 20002 20003 20004
  ieds-gym leaderboard --quick --out out/lb       every built-in policy, reduced suite (minutes)
  ieds-gym leaderboard --user-policy mine=mypkg.ctrl:MyController --against-published
  ieds-gym train --help                           train a PPO agent
A policy spec is [NAME=]module:object, [NAME=]path/to/file.py:Object or [NAME=]MODEL_DIR; run
from the folder that holds your module (no PYTHONPATH needed). 'ieds-gym COMMAND --help' gives
each command's options with their defaults."""

SPEC_HELP = ("[NAME=]module:object, [NAME=]path/to/file.py:Object or [NAME=]MODEL_DIR (NAME "
             "sets the row name)")


class _Defaults(argparse.ArgumentDefaultsHelpFormatter):
    """Shows ``(default: X)`` where there is one (not for flags or unset options, whose help
    says what happens without them).
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default in (None, False) or action.required:
            return action.help
        return super()._get_help_string(action)


def _parser(sub: argparse._SubParsersAction, name: str, help: str) -> argparse.ArgumentParser:
    return sub.add_parser(name, help=help, description=help[0].upper() + help[1:] + ".",
                          formatter_class=_Defaults)


def build_parser(policy_names: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The ``ieds-gym`` argument parser (``train`` parses its own options).

    ``policy_names`` (the registry's, asked only for ``--help``, since loading the registry
    costs seconds) are shown as the choices of ``--policies``.
    """
    from .evaluation.suite import EVAL_SEEDS, QUICK_SEEDS, default_suite

    entry_names = [e.name for e in default_suite()]
    known = (f"; registered: {', '.join(policy_names)}" if policy_names else
             " (ieds-gym list policies)")
    seeds = f"{EVAL_SEEDS[0]}-{EVAL_SEEDS[-1]}"
    ap = argparse.ArgumentParser(prog="ieds-gym", description=DESCRIPTION, epilog=EPILOG,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sp = _parser(sub, "simulate", "simulate a scenario and write signals, summary and figures")
    sp.add_argument("--scenario", default="condition1",
                    choices=["condition1", "condition2", "condition2_differential",
                             "sensor_offset", "op"],
                    help="what to simulate (op: an operating point, with --speed-rpm and "
                    "--torque-nm)")
    sp.add_argument("--speed-rpm", type=finite_float, default=None, help="motor speed [rpm]")
    sp.add_argument("--torque-nm", type=finite_float, default=None,
                    help="motor-side load torque [N·m]")
    sp.add_argument("--duration", type=positive_float, default=None,
                    help="simulated time [s] (default: the scenario's own)")
    sp.add_argument("--dt", type=positive_float, default=10e-6, help="integration step [s]")
    sp.add_argument("--seed", type=seed, default=0, help="seed of the closed-loop run")
    sp.add_argument("--offset-a", type=finite_float, default=None,
                    help="sensor_offset scenario: phase-A sensor offset [A] (default: 5 A)")
    sp.add_argument("--controller", default="none",
                    help="a registered classical policy, e.g. qpmr, ffhc, qpmr_ffhc "
                         "(ieds-gym list policies)")
    sp.add_argument("--out", default="out/simulate", help="output folder")
    sp.add_argument("--no-figures", action="store_true", help="write no PNG figures")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")
    sp.set_defaults(func=cmd_simulate)

    lb = _parser(sub, "leaderboard", "evaluate policies on the frozen suite and write the "
                 "tables, figures and index.html")
    lb.add_argument("--out", default="out/leaderboard", help="output folder")
    lb.add_argument("--quick", action="store_true",
                    help="reduced suite (5 entries, 3 seeds): minutes on a laptop")
    lb.add_argument("--seeds", type=seed, nargs="+", default=None, metavar="SEED",
                    help=f"evaluation seeds (default: the published {seeds}; --quick: "
                    f"{QUICK_SEEDS[0]}-{QUICK_SEEDS[-1]})")
    lb.add_argument("--scenarios", nargs="+", default=None, choices=entry_names,
                    metavar="ENTRY", help="suite entries (default: all; ieds-gym list entries): "
                    + ", ".join(entry_names))
    lb.add_argument("--policies", nargs="+", default=None, metavar="NAME",
                    choices=list(policy_names) if policy_names else None,
                    help="built-in policies to include (default: all; none and qpmr_ffhc are "
                    f"always in){known}")
    lb.add_argument("--user-policy", action="append", default=None, metavar="SPEC",
                    help=f"a policy of yours, repeatable: {SPEC_HELP}")
    lb.add_argument("--against-published", action="store_true",
                    help="run only the --user-policy policies and rank them in the published "
                    "table of this suite (same entries and seeds; the env must match)")
    lb.add_argument("--published", default=None, metavar="FILE",
                    help="the table --against-published ranks in (default: the package's "
                    "published table of this suite)")
    lb.add_argument("--publish", action="store_true",
                    help="after a full run of the built-in policies, write the published table "
                    "into the package (maintainers)")
    lb.add_argument("--full", action="store_true", help="print every table")
    lb.add_argument("--no-cache", action="store_true",
                    help="recompute every cell (default: reuse OUT/cache, fill it as cells end)")
    lb.add_argument("--trust-pickle", action="store_true",
                    help="allow --user-policy .zip models (they can run code when loaded)")
    lb.add_argument("--quiet", action="store_true", help="no progress bar")
    from .evaluation.distributed import add_ray_argument  # ray itself is not imported

    add_ray_argument(lb)
    lb.set_defaults(func=cmd_leaderboard)

    # the train options live with the registered trainer (agents.train); parsed there so that
    # other commands do not pay for importing stable-baselines3 and torch
    tr = sub.add_parser("train", add_help=False,
                        help="train a PPO agent (stable-baselines3); --help lists its options")
    tr.set_defaults(func=lambda args: cmd_train([]))
    tu = sub.add_parser("tune", add_help=False,
                        help="hyperparameter search (Ray Tune + Optuna); --help lists options")
    tu.set_defaults(func=lambda args: cmd_tune([]))

    ev = _parser(sub, "evaluate", "one policy on one suite entry, beside the reference "
                 "policies on the same seeds")
    ev.add_argument("--policy", required=True, metavar="SPEC",
                    help=f"a built-in name{known}, or {SPEC_HELP}")
    ev.add_argument("--scenario", default="condition1", choices=entry_names, metavar="ENTRY",
                    help="suite entry: " + ", ".join(entry_names))
    ev.add_argument("--seeds", type=seed, nargs="+", default=None, metavar="SEED",
                    help=f"seeds (default: {EVAL_SEEDS[0]}-{EVAL_SEEDS[2]}; fewer than "
                    f"{MIN_SEEDS} give wide intervals)")
    ev.add_argument("--no-references", action="store_true",
                    help="run no compensation only, not QPMR+FFHC and the best classical")
    ev.add_argument("--out", default="out/evaluate", help="output folder")
    ev.add_argument("--no-cache", action="store_true", help="recompute (default: reuse OUT/cache)")
    ev.add_argument("--trust-pickle", action="store_true",
                    help="allow a .zip model (it can run code when loaded)")
    ev.set_defaults(func=cmd_evaluate)

    ex = sub.add_parser("export", add_help=False,  # its own parser, like train
                        help="convert an SB3 .zip (+ VecNormalize) into the safe policy format")
    ex.set_defaults(func=lambda args: cmd_export([]))

    ls = _parser(sub, "list", "list env ids, policies, suite entries or scenarios")
    ls.add_argument("what", nargs="?",
                    choices=["envs", "policies", "entries", "scenarios", "observation"],
                    help="one section (default: the first four; observation: the layout of the "
                    "observation vector as a markdown table)")
    ls.set_defaults(func=cmd_list)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``ieds-gym ARGS``; returns the exit status (2 on bad input)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    from ._compile_notice import install

    install()  # one line when the kernels compile on first use, and how long it took
    if argv[:1] == ["train"]:  # its own parser (see build_parser)
        return cmd_train(argv[1:])
    if argv[:1] == ["export"]:
        return cmd_export(argv[1:])
    if argv[:1] == ["tune"]:
        return cmd_tune(argv[1:])
    names = None
    if {"-h", "--help"} & set(argv) and argv[:1] in (["leaderboard"], ["evaluate"]):
        from .evaluation import registry

        names = registry.names()  # the choices are shown only where asked for (seconds)
    args = build_parser(names).parse_args(argv)
    try:
        return int(args.func(args))
    except (ParameterError, ValueError, FileNotFoundError) as e:
        print(f"ieds-gym: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a full disk, no permission: outputs are written atomically
        print(f"ieds-gym: error: {e}; files written before are intact and finished results "
              "are cached: fix the cause and run the same command again", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
