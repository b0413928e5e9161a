"""Train stable-baselines3 PPO on the batched environment (``ieds-gym train``).

``ieds-gym train --env ieds_gym/TorqueRipple-v0 --timesteps N --n-envs K --seed S --out DIR
[--config FILE]`` reads the env id's config (:mod:`agents.config`; default
``agents/configs/<Name>-v0.toml``), builds the batched env through the SB3 adapter
(:func:`agents.sb3_vec_env.make_sb3_vec_env`), wrapped in ``VecMonitor`` and ``VecNormalize``
(and, in the residual mode, :class:`agents.wrappers.ResidualVecEnvWrapper` inside them), and
trains PPO with

* a tqdm progress bar (:class:`TqdmCallback`; SB3's own needs ``rich``),
* TensorBoard logs (``DIR/tb``),
* periodic deterministic evaluation on a separate env (``EvalCallback``; ``DIR/eval``), the
  best model (``DIR/best_model.zip``) and its normalisation statistics,
* checkpoints with their VecNormalize statistics (``DIR/checkpoints``),
* the final model and statistics (``DIR/final_model.zip``, ``DIR/vecnormalize.pkl``),
* the exported shipped-format policy (``DIR/policy``: :mod:`agents.policy_io`, the best or
  final model as the config's ``export`` says),
* a run manifest (``DIR/manifest.json``): command, resolved config and its hash, seeds,
  versions, wall time, machine.

Seeding: PPO gets ``seed``; the training lanes are seeded ``seed + i`` (i < n_envs) at the
first reset and continue their streams; the evaluation env is seeded
``EVAL_SEED_OFFSET + seed``. Keep leaderboard evaluation seeds away from both.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from ieds_gym._cli_args import positive_int
from ieds_gym._cli_args import seed as seed_arg

from .config import AgentConfig, ConfigError, load_config
from .policy_io import export_policy

__all__ = ["EVAL_SEED_OFFSET", "ExportOnBest", "TorchThreads", "TqdmCallback", "TrainResult",
           "add_train_arguments", "build_model", "cli_command", "make_training_env", "run_train",
           "train"]

#: The in-training evaluation env is seeded EVAL_SEED_OFFSET + seed.
EVAL_SEED_OFFSET = 10_000


def add_train_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``train`` command's arguments to ``parser`` (and return it)."""
    parser.add_argument("--env", default="ieds_gym/TorqueRipple-v0",
                        help="registered env id (default: %(default)s)")
    parser.add_argument("--config", default=None,
                        help="TOML config (default: agents/configs/<Name>-v0.toml of --env)")
    parser.add_argument("--timesteps", type=positive_int, default=None,
                        help="total agent steps over all lanes (default: the config's)")
    parser.add_argument("--n-envs", type=positive_int, default=None,
                        help="parallel drives in the batch (default: the config's)")
    parser.add_argument("--seed", type=seed_arg, default=None,
                        help="training seed (default: the config's first seed)")
    parser.add_argument("--out", default=None,
                        help="output directory (default: runs/<Name>-v0_seed<S>)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def run_train(args: argparse.Namespace, base_policy: Any = None) -> int:
    """Run the ``train`` command; returns the exit status (0 ok, 2 bad arguments or config).

    :param args: parsed :func:`add_train_arguments` arguments.
    :param base_policy: the base policy object for a config in the residual mode (the CLI
        builds it, e.g. ``baselines.policies.make_policy(config.residual["base"])``).
    """
    try:
        cfg = load_config(args.config, env_id=args.env)
        for name in ("timesteps", "n_envs"):
            v = getattr(args, name)
            if v is not None and v < 1:
                raise ConfigError(f"--{name.replace('_', '-')} = {v}: allowed: an integer >= 1")
        res = train(cfg, args.out, timesteps=args.timesteps, n_envs=args.n_envs, seed=args.seed,
                    progress_bar=not args.no_progress, base_policy=base_policy,
                    command=cli_command(args))
    except ConfigError as e:
        print(f"ieds-gym train: error: {e}", file=sys.stderr)
        return 2
    best = res.manifest.get("best_eval")
    print(f"trained {res.manifest['timesteps_done']} steps in {res.wall_time_s:.1f} s; "
          + (f"best eval reward {best['mean_reward']:.4g} at {best['timesteps']} steps; "
             if best else "")
          + f"policy: {res.policy_dir}; manifest: {res.out_dir / 'manifest.json'}")
    return 0


def cli_command(args: argparse.Namespace) -> str:
    """The ``ieds-gym train`` command line equivalent to ``args`` (recorded in manifests,
    whatever the entry point: the CLI, ``python -m agents.train`` or a script)."""
    parts = ["ieds-gym", "train", "--env", args.env]
    for flag, val in (("--config", args.config), ("--timesteps", args.timesteps),
                      ("--n-envs", args.n_envs), ("--seed", args.seed), ("--out", args.out)):
        if val is not None:
            parts += [flag, str(val)]
    return " ".join(parts)


# ---------------------------------------------------------------------- callbacks ---
class TqdmCallback(BaseCallback):
    """A tqdm progress bar over the training timesteps (SB3's own bar needs ``rich``).

    :param total: the timesteps of the run.
    :param desc: the bar's label.
    """

    def __init__(self, total: int, desc: str = "train"):
        super().__init__()
        self.total = int(total)
        self.desc = desc
        self.bar: Any = None

    def _on_training_start(self) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=self.total, desc=self.desc, unit="step", dynamic_ncols=True,
                        file=sys.stderr)

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_rollout_end(self) -> None:
        ep = self.model.ep_info_buffer
        if ep:
            self.bar.set_postfix(ep_rew=f"{np.mean([e['r'] for e in ep]):.4g}", refresh=False)

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


class TorchThreads(BaseCallback):
    """Set torch's thread count when training starts.

    numba's OpenMP layer, started by the env's first parallel step (the reset inside
    ``learn``), resets the process-wide OpenMP thread count that torch reads, so a
    ``torch.set_num_threads`` before ``learn`` does not hold; this callback runs after that
    reset.
    """

    def __init__(self, n: int):
        super().__init__()
        self.n = int(n)

    def _on_training_start(self) -> None:
        import torch as th

        th.set_num_threads(self.n)

    def _on_step(self) -> bool:
        return True


class ExportOnBest(BaseCallback):
    """``EvalCallback``'s ``callback_on_new_best``: export the policy with the training env's
    VecNormalize statistics of that moment, and remember when it happened.

    :param out_dir: the export directory.
    :param export_kw: keyword arguments of :func:`agents.policy_io.export_policy`.
    """

    def __init__(self, out_dir: Path, export_kw: dict[str, Any]):
        super().__init__()
        self.out_dir = out_dir
        self.export_kw = export_kw
        self.best: dict[str, Any] | None = None

    def _on_step(self) -> bool:
        vn = self.model.get_vec_normalize_env()
        export_policy(self.model, self.out_dir, vec_normalize=vn, **self.export_kw)
        if vn is not None:
            vn.save(str(self.out_dir.parent / "best_vecnormalize.pkl"))
        self.best = {"mean_reward": float(self.parent.best_mean_reward),
                     "timesteps": int(self.model.num_timesteps)}
        return True


# ----------------------------------------------------------------------- building ---
def make_training_env(cfg: AgentConfig, n_envs: int, *, evaluation: bool = False,
                      base_policy: Any = None) -> Any:
    """The SB3 VecEnv of a config: adapter -> [residual] -> VecMonitor -> [VecNormalize].

    :param cfg: the config.
    :param n_envs: lanes.
    :param evaluation: build the evaluation env (``eval_env`` arguments, VecNormalize frozen,
        rewards not normalised).
    :param base_policy: required when ``cfg.residual["enabled"]``.
    """
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from .sb3_vec_env import make_sb3_vec_env
    from .wrappers import ResidualVecEnvWrapper

    kw = cfg.eval_env if evaluation else cfg.env
    venv: Any = make_sb3_vec_env(cfg.env_id, num_envs=n_envs, full_info=False, **kw)
    if cfg.residual["enabled"]:
        if base_policy is None:
            raise ConfigError(
                f"{cfg.source}: [residual] enabled = true needs the base policy object "
                f"{cfg.residual['base']!r}: pass base_policy= (agents never import baselines; "
                "the caller builds it, e.g. baselines.policies.make_policy(name))")
        venv = ResidualVecEnvWrapper(venv, base_policy, cfg.residual["gain"])
    venv = VecMonitor(venv)
    vn = cfg.vec_normalize
    if vn["enabled"]:
        venv = VecNormalize(venv, training=not evaluation, norm_obs=vn["norm_obs"],
                            norm_reward=vn["norm_reward"] and not evaluation,
                            clip_obs=vn["clip_obs"], clip_reward=vn["clip_reward"],
                            gamma=cfg.ppo["gamma"], epsilon=vn["epsilon"])
    return venv


def build_model(cfg: AgentConfig, venv: Any, seed: int, tensorboard_log: str | None = None
                ) -> Any:
    """``stable_baselines3.PPO("MlpPolicy", venv, ...)`` with the config's hyperparameters."""
    import torch as th
    from stable_baselines3 import PPO

    kw = cfg.ppo_kwargs()
    pk = kw.pop("policy_kwargs")
    pk["activation_fn"] = {"tanh": th.nn.Tanh, "relu": th.nn.ReLU}[pk.pop("activation")]
    pk["net_arch"] = list(pk["net_arch"])
    return PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0,
               tensorboard_log=tensorboard_log, policy_kwargs=pk, **kw)


# ------------------------------------------------------------------------- training ---
@dataclass
class TrainResult:
    """What :func:`train` produced."""

    out_dir: Path
    policy_dir: Path
    model: Any
    wall_time_s: float
    manifest: dict[str, Any] = field(default_factory=dict)


def _repo_relative(path: str) -> str:
    """``path`` relative to the repository root when it lies inside it (manifests and shipped
    policies should not carry the build machine's absolute paths)."""
    root = Path(__file__).resolve().parents[1]
    try:
        return str(Path(path).resolve().relative_to(root))
    except (ValueError, OSError):
        return path


def _have_tensorboard() -> bool:
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return False
    return True


def machine_info() -> dict[str, Any]:
    """The machine a run used (for manifests and budgets)."""
    import numba
    import torch as th

    return {"node": platform.node(), "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(), "torch_threads": th.get_num_threads(),
            "numba_threads": numba.get_num_threads(), "python": platform.python_version()}


def versions() -> dict[str, str]:
    import gymnasium
    import numba
    import stable_baselines3
    import torch as th

    import ieds_gym

    return {"ieds_gym": ieds_gym.__version__, "stable_baselines3": stable_baselines3.__version__,
            "torch": th.__version__, "gymnasium": gymnasium.__version__,
            "numpy": np.__version__, "numba": numba.__version__}


def train(cfg: AgentConfig, out_dir: str | Path | None = None, *, timesteps: int | None = None,
          n_envs: int | None = None, seed: int | None = None, progress_bar: bool = True,
          base_policy: Any = None, tensorboard: bool = True, name: str | None = None,
          command: str | None = None, callbacks: list[Any] | None = None) -> TrainResult:
    """Train PPO as configured; see the module docstring for the outputs.

    :param cfg: a loaded config (:func:`agents.config.load_config`).
    :param out_dir: output directory (default ``runs/<Name>_seed<S>``).
    :param timesteps, n_envs, seed: override the config's ``total_timesteps``, ``n_envs``
        and first seed.
    :param progress_bar: show the tqdm bar.
    :param base_policy: the base policy of a residual config.
    :param tensorboard: write TensorBoard logs.
    :param name: the exported policy's name (default: ``ppo_<reward_mode>``, plus
        ``_<variant>`` for a ``<Name>-v0.<variant>.toml`` config).
    :param command: the command line recorded in the manifest (default: ``sys.argv``).
    :param callbacks: extra SB3 callbacks (e.g. a wall-clock stop for comparisons).
    """
    import torch as th
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback

    import ieds_gym

    t = cfg.train
    total = int(timesteps if timesteps is not None else t["total_timesteps"])
    n = int(n_envs if n_envs is not None else t["n_envs"])
    seed = int(seed if seed is not None else t["seeds"][0])
    rollout = cfg.ppo["n_steps"] * n
    if cfg.ppo["batch_size"] > rollout:
        raise ConfigError(f"[ppo] batch_size = {cfg.ppo['batch_size']} is larger than the "
                          f"rollout n_steps x n_envs = {rollout} with n_envs = {n}; use more "
                          "envs or a config with a smaller batch")
    short = cfg.env_id.split("/", 1)[1]
    out = Path(out_dir) if out_dir is not None else Path("runs") / f"{short}_seed{seed}"
    out.mkdir(parents=True, exist_ok=True)
    th.set_num_threads(t["torch_threads"])
    reward_mode = ieds_gym.ENV_IDS[cfg.env_id]
    variant = Path(cfg.source).stem.split(".", 1)[1] if "." in Path(cfg.source).stem else ""
    name = name or f"ppo_{reward_mode}" + (f"_{variant}" if variant else "")
    command = command or " ".join(["ieds-gym train" if Path(sys.argv[0]).name == "ieds-gym"
                                   else sys.argv[0], *sys.argv[1:]])
    started = datetime.now(UTC)
    t0 = time.perf_counter()

    venv = make_training_env(cfg, n, base_policy=base_policy)
    venv.seed(seed)
    eval_env = make_training_env(cfg, 1, evaluation=True, base_policy=base_policy)
    eval_env.seed(EVAL_SEED_OFFSET + seed)
    if tensorboard and not _have_tensorboard():
        print("ieds-gym train: tensorboard is not installed (pip install tensorboard); "
              "training without TensorBoard logs", file=sys.stderr)
        tensorboard = False
    model = build_model(cfg, venv, seed, str(out / "tb") if tensorboard else None)

    residual = ({"base": cfg.residual["base"], "gain": cfg.residual["gain"]}
                if cfg.residual["enabled"] else None)
    training_info = {"command": command, "config_source": _repo_relative(cfg.source),
                     "config_sha256": cfg.sha256, "config_version": cfg.config_version,
                     "seed": seed, "n_envs": n, "timesteps_requested": total}
    export_kw = {"env_id": cfg.env_id, "env_kwargs": cfg.env, "name": name,
                 "training": training_info, "residual": residual}
    best_dir = out / "policy_best"
    on_best = ExportOnBest(best_dir, export_kw)
    callbacks = [TorchThreads(t["torch_threads"]), *(callbacks or [])]
    if progress_bar:
        callbacks.append(TqdmCallback(total, desc=f"{short} seed {seed}"))
    if t["eval_freq"] > 0:
        callbacks.append(EvalCallback(
            eval_env, callback_on_new_best=on_best, n_eval_episodes=t["n_eval_episodes"],
            eval_freq=max(t["eval_freq"] // n, 1), log_path=str(out / "eval"),
            best_model_save_path=str(out), deterministic=True, verbose=0))
    if t["checkpoint_freq"] > 0:
        callbacks.append(CheckpointCallback(max(t["checkpoint_freq"] // n, 1),
                                            str(out / "checkpoints"), name_prefix="ppo",
                                            save_vecnormalize=True))
    model.learn(total, callback=CallbackList(callbacks), tb_log_name="ppo",
                progress_bar=False)
    wall = time.perf_counter() - t0

    model.save(str(out / "final_model.zip"))
    vn = model.get_vec_normalize_env()
    if vn is not None:
        vn.save(str(out / "vecnormalize.pkl"))
    training_info.update({"timesteps": int(model.num_timesteps), "wall_time_s": round(wall, 1),
                          "machine": machine_info(), "versions": versions(),
                          "finished_utc": datetime.now(UTC).isoformat(timespec="seconds")})
    final_dir = out / "policy_final"
    export_policy(model, final_dir, vec_normalize=vn, **export_kw)
    use_best = t["export"] == "best" and on_best.best is not None
    chosen = best_dir if use_best else final_dir
    if use_best:  # refresh the budget in the best export (it was written mid-run)
        cfg_path = best_dir / "policy.json"
        pj = json.loads(cfg_path.read_text())
        pj["training"] = {**training_info, "selected": "best deterministic evaluation",
                          "selected_at_timesteps": on_best.best["timesteps"]}
        cfg_path.write_text(json.dumps(pj, indent=2) + "\n")
    policy_dir = out / "policy"
    if policy_dir.exists():
        shutil.rmtree(policy_dir)
    shutil.copytree(chosen, policy_dir)
    manifest = {
        "command": command, "env_id": cfg.env_id, "config": cfg.to_dict(),
        "seed": seed, "train_lane_seeds": [seed + i for i in range(n)],
        "eval_seed": EVAL_SEED_OFFSET + seed, "n_envs": n, "timesteps_requested": total,
        "timesteps_done": int(model.num_timesteps), "wall_time_s": round(wall, 1),
        "started_utc": started.isoformat(timespec="seconds"),
        "finished_utc": training_info["finished_utc"], "versions": versions(),
        "machine": machine_info(), "best_eval": on_best.best,
        "exported": "best" if use_best else "final",
        "outputs": {"policy": "policy", "final_model": "final_model.zip",
                    "vecnormalize": "vecnormalize.pkl", "tensorboard": "tb",
                    "eval": "eval", "checkpoints": "checkpoints"},
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    venv.close()
    eval_env.close()
    return TrainResult(out, policy_dir, model, wall, manifest)


def main(argv: list[str] | None = None) -> int:
    """``python -m agents.train``: the ``train`` command without the ``ieds-gym`` CLI."""
    parser = add_train_arguments(argparse.ArgumentParser(
        prog="python -m agents.train", description="Train PPO on an ieds-gym env id."))
    return run_train(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
