"""Training at the drive's speed: the env's own speed, PPO's training speed, the result.

For every shipped config (``agents/configs/*.toml``), in one run:

* **env**: the batched env alone (``gymnasium.make_vec``, the config's env arguments and
  lanes, actions drawn uniformly in [-1, 1] beforehand), env-steps per wall second, best of 3
  timed runs of ``--env-seconds`` after a warm-up, measured before the first training and
  after each one, the mean of those (the load on a shared machine drifts during a run);
* **train**: PPO through :func:`agents.train.train` (the function ``ieds-gym train`` calls:
  the config's adapter and wrappers, evaluation, checkpoints, export) for ``--timesteps``
  env steps, env-steps per wall second of ``learn``; **rollout** (collecting, with the
  callbacks that run inside it: evaluation, checkpoints) and **update** (PPO's gradient
  epochs) apart, each as env-steps per second of its own wall time;
* **ratio** = env / train (the issue's target: <= 3 for the dq and harmonic configs);
* **C1 red.**: the exported policy's Condition 1 Te peak-to-peak reduction against no
  compensation (true torque, whole electrical periods of 0.5-1.5 s; :mod:`agent_eval`), the
  mean over ``--seeds`` (each seed a separate training, run one after the other).

``--set SECTION.KEY=VALUE`` (repeatable; VALUE in TOML syntax) measures a variant of the
configs instead of the shipped settings, e.g. ``--set train.n_envs=32 ppo.batch_size=1024``;
the table's config column then names the changes.

``--against DIR`` runs the same measurements with the code checked out at DIR (its
``agents``, ``ieds_gym`` and its own configs, in a subprocess) and prints its rows beside
these, so old and new are compared in one run. Timings on a shared machine are only
comparable as ratios within one run.

Usage::

    python benchmarks/bench_train.py                        # all configs, budget 50 000, seed 0
    python benchmarks/bench_train.py --configs dq harmonic --timesteps 200000 --seeds 0 1 2 \\
        --against /path/to/old/checkout
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
#: the checkout measured (``--code`` changes it)
CODE_ROOT = HERE.parent
#: short name -> (env id, config variant)
CONFIGS = {"harmonic": ("ieds_gym/TorqueRipple-v1", None),
           "dq": ("ieds_gym/TorqueRipple-v1", "dq"),
           "residual": ("ieds_gym/TorqueRipple-v1", "residual"),
           "bearing": ("ieds_gym/BearingForce-v1", None)}


def env_speed(cfg: Any, n: int, seconds: float) -> tuple[float, float]:
    """Env-steps per wall second and per CPU second of the batched env alone (best of 3)."""
    import gymnasium as gym

    venv = gym.make_vec(cfg.env_id, num_envs=n, vectorization_mode="vector_entry_point",
                        **cfg.env)
    venv.reset(seed=0)
    pool = np.random.default_rng(0).uniform(-1, 1, (64, *venv.action_space.shape))
    pool = pool.astype(np.float32)
    for i in range(20):
        venv.step(pool[i % 64])
    t0 = time.perf_counter()
    venv.step(pool[0])
    k = max(int(seconds / max(time.perf_counter() - t0, 1e-6)), 10)
    best = np.full(2, np.inf)
    for _ in range(3):
        t0 = np.array([time.perf_counter(), time.process_time()])
        for i in range(k):
            venv.step(pool[i % 64])
        best = np.minimum(best, np.array([time.perf_counter(), time.process_time()]) - t0)
    venv.close()
    return n * k / best[0], n * k / best[1]


def phase_timer() -> Any:
    """An SB3 callback that sums the wall and CPU (process) time of rollouts and of the
    updates between them."""
    from stable_baselines3.common.callbacks import BaseCallback

    def now() -> np.ndarray:
        return np.array([time.perf_counter(), time.process_time()])

    class PhaseTimer(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.t = {k: np.zeros(2) for k in ("rollout", "update", "learn")}
            self._mark = self._start = now()

        def _on_training_start(self) -> None:
            self._start = self._mark = now()

        def _on_rollout_start(self) -> None:
            t = now()
            self.t["update"] += t - self._mark
            self._mark = t

        def _on_rollout_end(self) -> None:
            t = now()
            self.t["rollout"] += t - self._mark
            self._mark = t

        def _on_step(self) -> bool:
            return True

        def _on_training_end(self) -> None:
            t = now()
            self.t["update"] += t - self._mark
            self.t["learn"] = t - self._start

    return PhaseTimer()


def parse_sets(sets: list[str]) -> dict[tuple[str, str], Any]:
    """``["ppo.n_epochs=5", ...]`` -> ``{("ppo", "n_epochs"): 5, ...}`` (values read as TOML)."""
    import tomllib

    out = {}
    for item in sets:
        key, sep, val = item.partition("=")
        section, dot, k = key.strip().partition(".")
        if not (sep and dot and section and k):
            raise SystemExit(f"--set {item!r}: write SECTION.KEY=VALUE, e.g. ppo.n_epochs=5")
        out[(section, k)] = tomllib.loads(f"v = {val.strip()}")["v"]
    return out


def variant_config(env_id: str, variant: str | None, sets: dict[tuple[str, str], Any]) -> Any:
    """The config of (env id, variant) with ``sets`` applied (validated like a file)."""
    import tomllib

    from agents.config import config_path, load_config, parse_config

    path = config_path(env_id, variant)
    if not sets:
        return load_config(path)
    raw = tomllib.loads(path.read_text())
    for (section, k), v in sets.items():
        raw.setdefault(section, {})[k] = v
    return parse_config(raw, source=f"{path} + --set")


def measure(name: str, timesteps: int, seeds: list[int], env_seconds: float,
            sets: dict[tuple[str, str], Any] | None = None) -> dict[str, Any]:
    """One config's row: env speed, train speeds, Condition 1 reductions per seed."""
    sys.path.insert(0, str(CODE_ROOT / "benchmarks"))
    import agent_eval as E

    from agents.policy_io import load_policy
    from agents.train import train
    from agents.wrappers import ResidualPolicy
    from baselines.policies import make_policy

    env_id, variant = CONFIGS[name]
    cfg = variant_config(env_id, variant, sets or {})
    n = cfg.train["n_envs"]
    speeds = [env_speed(cfg, n, env_seconds)]
    label = " ".join([name, *(f"{a}.{b}={v}" for (a, b), v in (sets or {}).items())])
    row: dict[str, Any] = {"config": label, "n_envs": n, "mode": cfg.env.get("action_mode"),
                           "seeds": {}}
    extra = {"final_eval": False} if "final_eval" in inspect.signature(train).parameters else {}
    base = make_policy(cfg.residual["base"]) if cfg.residual["enabled"] else None
    zero = E.measure_policy(E.ZeroPolicy(2))
    for seed in seeds:
        timer = phase_timer()
        with tempfile.TemporaryDirectory() as tmp:
            res = train(cfg, Path(tmp) / "run", timesteps=timesteps, seed=seed,
                        progress_bar=False, base_policy=base, tensorboard=False,
                        callbacks=[timer], **extra)
            steps = int(res.model.num_timesteps)
            pol = load_policy(res.policy_dir)
        policy = ResidualPolicy(pol, base, pol.residual_gain) if base is not None else pol
        m = E.measure_policy(policy, pol.interface_kwargs)
        red = float("nan") if m.get("terminated") else E.reduction(zero["Te_pp"], m["Te_pp"])
        row["seeds"][seed] = {"steps": steps, "reduction_pct": red,
                              "bearing_z_ac_rms": m.get("bearing_z_ac_rms"),
                              **{k: steps / v[0] for k, v in timer.t.items()},
                              **{k + "_cpu": steps / v[1] for k, v in timer.t.items()}}
        print(f"  {label} seed {seed}: {steps} steps, learn {timer.t['learn'][0]:.1f} s, "
              f"C1 {red:.1f} %, load average {os.getloadavg()[0]:.2f}", file=sys.stderr, flush=True)
        # the env again after every training: on a shared machine the load drifts, and the
        # ratio should compare the env and PPO under the same load
        speeds.append(env_speed(cfg, n, env_seconds))
    row["env"], row["env_cpu"] = (float(x) for x in np.mean(speeds, axis=0))
    row["env_runs"] = [float(w) for w, _ in speeds]
    return row


def run_local(args: argparse.Namespace) -> list[dict[str, Any]]:
    import torch

    torch.set_num_threads(1)
    sets = parse_sets(args.set)
    return [measure(c, args.timesteps, args.seeds, args.env_seconds, sets) for c in args.configs]


def run_against(args: argparse.Namespace) -> list[dict[str, Any]]:
    """The same measurements with the code at ``args.against`` (a subprocess)."""
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as f:
        out = f.name
    cmd = [sys.executable, str(Path(__file__).resolve()), "--code", args.against,
           "--json", out, "--timesteps", str(args.timesteps), "--env-seconds",
           str(args.env_seconds), "--configs", *args.configs, "--seeds",
           *map(str, args.seeds), *(["--set", *args.set] if args.set else [])]
    subprocess.run(cmd, check=True, cwd=args.against)
    rows = json.loads(Path(out).read_text())
    os.unlink(out)
    return rows


def print_table(rows: list[dict[str, Any]], timesteps: int) -> None:
    print(f"PPO training through agents.train.train (= ieds-gym train) vs the env alone, "
          f"env-steps per wall second (CPU second in brackets); budget {timesteps} env steps; "
          "rollout includes the evaluation and checkpoint callbacks; C1 red. = Condition 1 "
          "Te p-p reduction of the exported policy, mean (per seed)")
    print("| code | config | mode | lanes | env | train | rollout | update | ratio env/train "
          "wall (CPU) | C1 red. [%] |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        s = list(r["seeds"].values())
        sp = {k: float(np.mean([x[k] for x in s])) for k in s[0]
              if k not in ("steps", "reduction_pct", "bearing_z_ac_rms")}
        reds = [x["reduction_pct"] for x in s]
        per = ", ".join(f"{v:.1f}" for v in reds)
        print(f"| {r['code']} | {r['config']} | {r['mode']} | {r['n_envs']} | "
              f"{r['env']:,.0f} ({r['env_cpu']:,.0f}) | {sp['learn']:,.0f} "
              f"({sp['learn_cpu']:,.0f}) | {sp['rollout']:,.0f} ({sp['rollout_cpu']:,.0f}) | "
              f"{sp['update']:,.0f} ({sp['update_cpu']:,.0f}) | "
              f"{r['env'] / sp['learn']:.1f} ({r['env_cpu'] / sp['learn_cpu']:.1f}) | "
              f"{np.mean(reds):.1f} ({per}) |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    ap.add_argument("--timesteps", type=int, default=50_000,
                    help="training budget in env steps (default: %(default)s)")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0],
                    help="training seeds, one training each (default: 0)")
    ap.add_argument("--env-seconds", type=float, default=1.0,
                    help="length of one timed env run (default: %(default)s)")
    ap.add_argument("--set", nargs="+", default=[], metavar="SECTION.KEY=VALUE",
                    help="measure a variant: override config keys (VALUE in TOML syntax)")
    ap.add_argument("--against", default=None,
                    help="another checkout whose rows are measured and printed beside these")
    ap.add_argument("--code", default=None, help=argparse.SUPPRESS)  # --against's subprocess
    ap.add_argument("--json", default=None, help="also write the rows to this JSON file")
    args = ap.parse_args()
    if args.code:
        global CODE_ROOT
        CODE_ROOT = Path(args.code).resolve()
        sys.path.insert(0, str(CODE_ROOT))
    rows = []
    if args.against:
        rows += [{**r, "code": Path(args.against).name} for r in run_against(args)]
    rows += [{**r, "code": CODE_ROOT.name} for r in run_local(args)]
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    if not args.code:
        print_table(rows, args.timesteps)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
