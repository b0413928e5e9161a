"""Train the shipped PPO agents and measure them on Condition 1 against QPMR+FFHC.

For each agent this runs exactly ``ieds-gym train --env <id> [--config <variant file>] --out
<OUT>/<name>`` (the shipped config, its budget and first seed; here through
``agents.train.run_train``, the function the CLI calls; the residual agent gets the QPMR+FFHC
policy object from ``baselines.policies``, as the CLI passes it), copies the exported policy
(``policy.npz`` + ``policy.json``) to ``agents/models/<name>/`` with a README holding the
command and the budget, then measures it on Condition 1: the TRUE torque Te and the bearing
forces of every control period over whole electrical periods of scenario time 0.5-1.5 s
(:mod:`agent_eval`), against no compensation and the paper-calibrated QPMR+FFHC
(``baselines.policies``) on the same scenario.

Usage (a few minutes per agent on the 2-core machine; one training at a time)::

    python benchmarks/train_agents.py                  # train all, ship, measure
    python benchmarks/train_agents.py --eval-only      # measure the shipped agents
    python benchmarks/train_agents.py --seeds 1 2 --agents ppo_torque_ripple
                                                       # other training seeds, not shipped
    python benchmarks/train_agents.py --agents ppo_torque_ripple_generalist \
        --from-run runs/compare_generalisation/TorqueRipple-v1/<design>_seed0_<N>_<sha>
                                                       # ship seed 0 of the comparison
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
import agent_eval as E  # noqa: E402

from agents.config import config_path, load_config  # noqa: E402
from agents.policy_io import load_policy  # noqa: E402
from agents.registry import exported_policy  # noqa: E402
from agents.train import add_train_arguments, run_train  # noqa: E402

MODELS = ROOT / "agents" / "models"
#: name -> (env id, config variant or None)
AGENTS = {"ppo_torque_ripple": ("ieds_gym/TorqueRipple-v1", None),
          "ppo_bearing_force": ("ieds_gym/BearingForce-v1", None),
          "ppo_torque_ripple_residual": ("ieds_gym/TorqueRipple-v1", "residual"),
          # the generalists (issue: agents that generalise): the design chosen by
          # benchmarks/compare_generalisation.py on training-time evaluation seeds; the
          # shipped seed is seed 0 of the shipped command (the config's first seed), fixed
          # before training, whatever seeds 1 and 2 give
          "ppo_torque_ripple_generalist": ("ieds_gym/TorqueRipple-v1",
                                           "generalist-residual_sr_long"),
          # the bearing design by the rule of README "Generalists" on the retuned
          # speed_resonant (2026-12-20): the reward normalised per drive, capped at 0.3
          "ppo_bearing_force_generalist": ("ieds_gym/BearingForce-v1",
                                           "generalist-residual_sr_long_cap03")}
#: The Condition 1 check recorded in a generalist's policy.json ("check") and reproduced by
#: tests/test_agents_generalist.py: one training-time evaluation seed.
CHECK_SEEDS = [10_000]


def record_check(name: str, env_id: str) -> dict:
    """Evaluate the shipped ``name`` on the suite's Condition 1 entry with :data:`CHECK_SEEDS`
    through the leaderboard's own spec of it, and record the figure in its policy.json."""
    from agents.registry import policies
    from ieds_gym.evaluation import evaluator, registry, suite

    entry = suite.get_entries(["condition1"])[0]
    spec = {s.name: s for s in policies()}[name]
    rows = {"none": evaluator.evaluate_entry(registry.NONE, entry, CHECK_SEEDS, env_id),
            name: evaluator.evaluate_entry(spec, entry, CHECK_SEEDS, env_id)}
    evaluator.add_paired_metrics(rows)
    r = rows[name][0]
    check = {"entry": "condition1", "env_id": env_id, "seeds": CHECK_SEEDS,
             "Te_pp": r["Te_pp"], "Te_pp_reduction_pct": r["Te_pp_reduction_pct"],
             "Fb_z_ac_rms": [r[f"Fb{j}z_ac_rms"] for j in (1, 2, 3)],
             "how": "ieds_gym.evaluation.evaluator.evaluate_entry of the registry's spec on "
                    "suite entry condition1 (benchmarks/train_agents.py record_check)"}
    pj_path = MODELS / name / "policy.json"
    pj = json.loads(pj_path.read_text())
    pj["check"] = check
    pj_path.write_text(json.dumps(pj, indent=2) + "\n")
    return check


def _fmt_bz(v: list[float]) -> str:
    return " / ".join(f"{x:.2f}" for x in v)


def as_policy(path: Path):
    """The loaded agent, combined with its base policy when it is a residual agent."""
    return exported_policy(path), load_policy(path)


def measure(path: Path, zero: dict, base: dict) -> dict:
    policy, pol = as_policy(path)
    m = E.measure_policy(policy, pol.interface_kwargs)
    m["reduction_pct"] = E.reduction(zero["Te_pp"], m["Te_pp"])
    m["bearing_z_reduction_pct"] = [E.reduction(a, b) for a, b in
                                    zip(zero["bearing_z_ac_rms"], m["bearing_z_ac_rms"],
                                        strict=True)]
    m["beats_qpmr_ffhc_Te_pp"] = m["Te_pp"] < base["Te_pp"]
    m["beats_qpmr_ffhc_bearing_z"] = all(
        a < b for a, b in zip(m["bearing_z_ac_rms"], base["bearing_z_ac_rms"], strict=True))
    return m


def write_readme(name: str, m: dict, zero: dict, base: dict) -> None:
    pj = json.loads((MODELS / name / "policy.json").read_text())
    tr = pj["training"]
    mach = tr.get("machine", {})
    kw = pj["env_kwargs"]
    res = pj.get("residual")
    residual_note = "" if not res else (
        f"\n\nA residual agent: its action is added, times {res['gain']}, to the action of the "
        f"base policy `{res['base']}`; evaluate\n`agents.wrappers.ResidualPolicy(agent, "
        f"baselines.policies.make_policy(\"{res['base']}\"))`. Training needs the base\n"
        "policy object too (the CLI builds it from `[residual] base`).")
    weights = "(the id's reward weights)" if "reward_weights" not in kw else \
        f"(reward weights {kw['reward_weights']} on top of the id's defaults)"
    text = f"""# {name}

PPO ({pj['architecture']['activation']} MLP {pj['architecture']['hidden_sizes']}) on
`{pj['env_id']}`, `action_mode="{kw.get('action_mode', 'dq')}"`,
`action_period={kw.get('action_period', 1)}`, `max_voltage={kw.get('max_voltage', 10.0)}`,
trained on `{kw.get('scenario', 'condition1')}` with episodes of {kw.get('episode_duration')} s
{weights}.

Files: `policy.npz` (float32 weights, loaded with `allow_pickle=False`) and `policy.json`
(architecture, observation normalisation, env arguments, budget). Load with
`agents.policy_io.load_policy("agents/models/{name}")`; evaluate it in an env made with
`{pj['env_id']}` and `**policy.interface_kwargs`.{residual_note}

## Reproduce

```bash
{tr['command']}
cp runs/{name}/policy/policy.* agents/models/{name}/
```

(`python benchmarks/train_agents.py --agents {name}` runs the same and measures it.)

Budget: {tr['timesteps']} agent steps ({tr['n_envs']} drives in the batch), seed {tr['seed']},
{tr['wall_time_s']:.0f} s wall time on `{mach.get('node', '?')}` ({mach.get('cpu_count')} CPU
cores, {mach.get('processor', '?')}; torch {mach.get('torch_threads')} thread, numba
{mach.get('numba_threads')} threads), config `{Path(tr['config_source']).name}` (sha256
`{tr['config_sha256'][:12]}`), exported: {tr.get('selected', 'final model')}.

## Condition 1 (true torque, whole electrical periods of 0.5-1.5 s)

| policy | Te p-p [N·m] | reduction [%] | f_s / 6f_s / 12f_s [N·m] | bearing z AC RMS 1/2/3 [N] |
|---|---|---|---|---|
"""
    for label, r in (("no compensation", zero), ("QPMR+FFHC", base), (name, m)):
        red = "-" if r is zero else f"{E.reduction(zero['Te_pp'], r['Te_pp']):.1f}"
        lines = " / ".join(f"{r['lines'][k]:.3f}" for k in ("f_s", "6f_s", "12f_s"))
        text += (f"| {label} | {r['Te_pp']:.3f} | {red} | {lines} | "
                 f"{_fmt_bz(r['bearing_z_ac_rms'])} |\n")
    text += "\nMeasured by `python benchmarks/train_agents.py --eval-only`.\n"
    (MODELS / name / "README.md").write_text(text)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", nargs="+", default=list(AGENTS), choices=list(AGENTS))
    ap.add_argument("--out", default="runs", help="training output root (default: runs)")
    ap.add_argument("--eval-only", action="store_true", help="measure the shipped agents")
    ap.add_argument("--seeds", nargs="+", type=int, default=None,
                    help="train these seeds into OUT/<name>_seed<S> and measure them; nothing "
                         "is shipped")
    ap.add_argument("--from-run", default=None, metavar="RUN_DIR",
                    help="ship the finished run RUN_DIR of the agent's shipped command (e.g. "
                         "seed 0 of benchmarks/compare_generalisation.py, which trains through "
                         "the same agents.train.train) instead of training it again; one agent")
    args = ap.parse_args()
    from baselines.policies import make_policy  # scripts may import baselines; agents/ not

    if args.from_run is not None:
        if len(args.agents) != 1 or args.seeds or args.eval_only:
            ap.error("--from-run ships one agent: give --agents NAME, without --seeds or "
                     "--eval-only")
        name = args.agents[0]
        env_id, variant = AGENTS[name]
        man = json.loads((Path(args.from_run) / "manifest.json").read_text())
        cfg_file = config_path(env_id, variant)
        if man.get("status") != "finished" or man["config"]["source"] != str(cfg_file):
            ap.error(f"{args.from_run} is not a finished run of {cfg_file.name}")
        dest = MODELS / name
        dest.mkdir(parents=True, exist_ok=True)
        for f in ("policy.npz", "policy.json"):
            shutil.copy(Path(args.from_run) / "policy" / f, dest / f)
        print(f"{name}: shipped from {args.from_run} ({man['command']}); check recorded "
              f"{record_check(name, env_id)}")
        args.eval_only = True

    runs: dict[str, Path] = {}
    for name in args.agents:
        env_id, variant = AGENTS[name]
        for seed in (args.seeds or [None]):
            run = f"{name}_seed{seed}" if seed is not None else name
            argv = ["--env", env_id, "--out", f"{args.out}/{run}"]
            if variant is not None:
                argv += ["--config", str(config_path(env_id, variant).relative_to(ROOT))]
            if seed is not None:
                argv += ["--seed", str(seed)]
            runs[run] = Path(args.out) / run / "policy" if args.seeds else MODELS / name
            if args.eval_only:
                continue
            targs = add_train_arguments(argparse.ArgumentParser()).parse_args(argv)
            cfg = load_config(targs.config, env_id=env_id)
            base = make_policy(cfg.residual["base"]) if cfg.residual["enabled"] else None
            if run_train(targs, base_policy=base) != 0:
                return 1
            if args.seeds:
                continue
            dest = MODELS / name
            dest.mkdir(parents=True, exist_ok=True)
            for f in ("policy.npz", "policy.json"):
                shutil.copy(Path(args.out) / name / "policy" / f, dest / f)
            if variant is not None and variant.startswith("generalist"):
                print(f"{name}: check recorded {record_check(name, env_id)}")
    zero = E.measure_policy(E.ZeroPolicy(2))
    base = E.measure_policy(make_policy("qpmr_ffhc"))
    results = {"zero": zero, "qpmr_ffhc": base}
    print(f"Condition 1, true Te over whole electrical periods of 0.5-1.5 s "
          f"({zero['n_periods']} periods)")
    print("| policy | Te p-p [N·m] | reduction [%] | f_s / 6f_s / 12f_s [N·m] | "
          "bearing z AC RMS 1/2/3 [N] | comp RMS [V] | steps | wall [s] |")
    print("|---|---|---|---|---|---|---|---|")

    def row(label: str, r: dict, steps: str = "-", wall: str = "-") -> None:
        red = "-" if r is zero else f"{E.reduction(zero['Te_pp'], r['Te_pp']):.1f}"
        lines = " / ".join(f"{r['lines'][k]:.3f}" for k in ("f_s", "6f_s", "12f_s"))
        print(f"| {label} | {r['Te_pp']:.3f} | {red} | {lines} | "
              f"{_fmt_bz(r['bearing_z_ac_rms'])} | {r['comp_rms_v']:.2f} | {steps} | {wall} |")

    row("no compensation", zero)
    row("QPMR+FFHC", base)
    for run, path in runs.items():
        if not (path / "policy.json").is_file():
            print(f"| {run} | no policy at {path} |")
            continue
        m = measure(path, zero, base)
        tr = json.loads((path / "policy.json").read_text())["training"]
        row(run, m, str(tr["timesteps"]), f"{tr['wall_time_s']:.0f}")
        if not args.seeds:
            write_readme(run, m, zero, base)
        results[run] = m
    (Path(args.out)).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "train_agents_results.json").write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
