"""Which action parameterisation learns best? raw d-q, harmonic, residual on QPMR+FFHC.

Trains PPO on ``ieds_gym/TorqueRipple-v1`` (Condition 1) with each shipped config, for its own
budget (``total_timesteps``) or for the same wall-clock budget (``--budget-s``), then measures
the TRUE torque ripple of the deterministic exported policy over whole electrical periods
(scenario time 0.5-1.5 s, :mod:`agent_eval`) against no compensation and QPMR+FFHC, on
Condition 1 and, to see how each parameterisation transfers, on two operating points it never
saw and on ``sensor_offset``.
Every parameterisation has the same voltage authority, +-2 V per axis:

* ``dq`` (``agents/configs/TorqueRipple-v1.dq.toml``): the raw d-q voltage at the control rate;
* ``harmonic`` (``TorqueRipple-v1.toml``, the shipped agent's): 12 Fourier coefficients of
  orders 1, 6, 12, updated every 50 control periods;
* ``residual`` (``TorqueRipple-v1.residual.toml``): QPMR+FFHC (``baselines.policies``) plus
  0.2 x 10 V x the agent's d-q action at the control rate.

The learning curve is the training-time evaluation (deterministic, 0.3 s episodes) as the mean
cost per control period (ripple term plus action effort), comparable across the modes.

Usage (one training process at a time, torch on one thread; about 15 minutes)::

    python benchmarks/compare_parameterisations.py --out runs/compare
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

sys.path.insert(0, str(Path(__file__).resolve().parent))
import agent_eval as E  # noqa: E402

from agents.config import config_path, load_config  # noqa: E402
from agents.policy_io import load_policy  # noqa: E402
from agents.train import train  # noqa: E402
from agents.wrappers import ResidualPolicy  # noqa: E402
from ieds_gym.tasks.scenarios import operating_point  # noqa: E402

ENV_ID = "ieds_gym/TorqueRipple-v1"
VARIANTS = {"harmonic": None, "dq": "dq", "residual": "residual"}
#: (label, scenario) of the transfer check: operating points not trained on.
TRANSFER = (("sensor_offset", "sensor_offset"),
            ("1500 rpm 15 N·m", operating_point(1500.0, 15.0, duration=1.5)),
            ("700 rpm 5 N·m", operating_point(700.0, 5.0, duration=1.5)))


class StopAfter(BaseCallback):
    """Stop after ``seconds`` of wall time; log (timesteps, wall s) at every rollout end."""

    def __init__(self, seconds: float):
        super().__init__()
        self.seconds = seconds
        self.t0 = 0.0
        self.log: list[tuple[int, float]] = []

    def _on_training_start(self) -> None:
        self.t0 = time.perf_counter()

    def _on_rollout_end(self) -> None:
        self.log.append((int(self.model.num_timesteps), time.perf_counter() - self.t0))

    def _on_step(self) -> bool:
        return time.perf_counter() - self.t0 < self.seconds


def _metrics(policy, kw: dict, scenario) -> dict | None:
    m = E.measure_policy(policy, kw, scenario)
    return None if m["terminated"] else m


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget-s", type=float, default=None,
                    help="wall time per variant (default: each config's total_timesteps)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--out", default="runs/compare")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    from baselines.policies import make_policy  # scripts may import baselines; agents/ not

    refs = {"no compensation": E.ZeroPolicy(2), "QPMR+FFHC": make_policy("qpmr_ffhc")}
    scen = (("Condition 1", "condition1"), *TRANSFER)
    table: dict[str, dict[str, dict | None]] = {
        name: {s: _metrics(p, {}, sc) for s, sc in scen} for name, p in refs.items()}
    rows = []
    for name in args.variants:
        cfg = load_config(config_path(ENV_ID, VARIANTS[name]))
        out = Path(args.out) / name
        stop = StopAfter(args.budget_s if args.budget_s is not None else float("inf"))
        res = train(cfg, out, timesteps=100_000_000 if args.budget_s is not None else None,
                    seed=args.seed, progress_bar=False,
                    tensorboard=False, callbacks=[stop],
                    base_policy=make_policy(cfg.residual["base"])
                    if cfg.residual["enabled"] else None)
        agent = load_policy(res.policy_dir)
        policy = ResidualPolicy(agent, make_policy(cfg.residual["base"]), agent.residual_gain) \
            if cfg.residual["enabled"] else agent
        table[name] = {s: _metrics(policy, agent.interface_kwargs, sc) for s, sc in scen}
        ev = np.load(out / "eval" / "evaluations.npz")
        ap_ = cfg.eval_env.get("action_period", 1)
        n_steps_eval = round(cfg.eval_env["episode_duration"] / (ap_ * 1e-4))
        cost = -ev["results"].mean(axis=1) / n_steps_eval  # per control period
        log_t, log_w = np.array(stop.log, dtype=float).T
        wall = np.interp(ev["timesteps"], log_t, log_w)
        rows.append({"variant": name, "timesteps": res.manifest["timesteps_done"],
                     "wall_s": res.wall_time_s, "steps_per_s": res.manifest["timesteps_done"]
                     / res.wall_time_s, "sim_s": res.manifest["timesteps_done"] * ap_ * 1e-4,
                     "cost_curve": cost.tolist(),
                     "eval_timesteps": ev["timesteps"].tolist(), "eval_wall_s": wall.tolist()})
        print(json.dumps({k: v for k, v in rows[-1].items()
                          if k not in ("cost_curve", "eval_timesteps", "eval_wall_s")}),
              flush=True)

    zero = table["no compensation"]
    budget = "its config's steps" if args.budget_s is None else f"{args.budget_s:.0f} s"
    print(f"\nTrue Te p-p [N·m] (reduction against no compensation, %), whole electrical "
          f"periods of 0.5-1.5 s; each agent trained for {budget} on Condition 1")
    print("| policy | " + " | ".join(s for s, _ in scen) + " |")
    print("|---" * (len(scen) + 1) + "|")
    for name, res_ in table.items():
        cells = []
        for s, _ in scen:
            m = res_[s]
            cells.append("diverged" if m is None else
                         f"{m['Te_pp']:.3f} ({E.reduction(zero[s]['Te_pp'], m['Te_pp']):.0f})")
        print(f"| {name} | " + " | ".join(cells) + " |")
    uncomp = zero["Condition 1"]["Te_ac_rms"] ** 2
    print("\nLearning: evaluation cost per control period (ripple term + action effort, "
          f"deterministic 0.3 s episodes; no compensation about {uncomp:.3f})")
    print("| parameterisation | steps | steps/s | simulated s | first eval (steps, wall s) | "
          "best (steps, wall s) | final |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        c, t, w = r["cost_curve"], r["eval_timesteps"], r["eval_wall_s"]
        b = int(np.argmin(c))
        print(f"| {r['variant']} | {r['timesteps']} | {r['steps_per_s']:.0f} | {r['sim_s']:.0f} | "
              f"{c[0]:.4f} ({t[0]}, {w[0]:.0f}) | {c[b]:.4f} ({t[b]}, {w[b]:.0f}) | {c[-1]:.4f} |")
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "compare.json").write_text(json.dumps(
        {"budget_s": args.budget_s, "seed": args.seed, "table": table, "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
