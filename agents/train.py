"""Train stable-baselines3 PPO on the batched environment (``ieds-gym train``).

``ieds-gym train --env ieds_gym/TorqueRipple-v1 [--config FILE] [--timesteps N] [--n-envs K]
[--seed S] [--out DIR] [--name NAME]`` reads the env id's config (:mod:`agents.config`;
default ``agents/configs/<Name>-v1.toml``), builds the batched env through the SB3 adapter
(:func:`agents.sb3_vec_env.make_sb3_vec_env`), wrapped in ``VecMonitor`` and ``VecNormalize``
(and, in the residual mode, :class:`agents.wrappers.ResidualVecEnvWrapper` inside them), and
trains PPO. ``ieds-gym train --resume DIR`` continues an interrupted run (below).

What DIR holds:

* ``policy/``: **the policy to submit** (shipped format, :mod:`agents.policy_io`), named NAME
  (default: DIR's name): the final model, or the best-evaluated one when the config says
  ``export = "best"``;
* ``checkpoints/ppo_<N>_steps.zip`` + ``.json``: the model with its optimiser state (zip) and
  the step and update counters, the VecNormalize statistics, the RNG states and the zip's
  sha256 (json), taken between two rollouts every ``checkpoint_freq`` env steps and at the
  end (:class:`Checkpointer`);
* ``eval/evaluations.npz``: the periodic deterministic evaluation on a separate env
  (``EvalCallback``, the file replaced atomically: :class:`AtomicEvalCallback`), ``tb/``:
  TensorBoard logs;
* ``manifest.json``: written when the run starts (``"status": "running"``) and when it ends
  (``"finished"``): command, resolved config and its hash, seeds, versions, machine, wall time,
  interruptions, and the final evaluation in physical metrics.

The last line printed is the exported policy's Te peak-to-peak reduction on the config's
scenario (a suite entry, e.g. Condition 1) with the training-time evaluation seeds, beside
QPMR+FFHC's on the same seeds (:func:`final_evaluation`).

Resume: ``--resume DIR`` takes the run's settings from ``DIR/manifest.json`` and continues
from the newest checkpoint whose zip matches its recorded hash (a corrupted one is reported
and the previous one used): weights, Adam state, VecNormalize statistics, step and update
counters (so the learning-rate schedule continues where it was), the torch, NumPy and Python
RNG states; the manifest records each interruption. What is not restored: the physical state
of the lanes mid-episode (the env's lanes restart their episodes from the configured start,
with their seeds), the VecNormalize running returns (zero after the reset, as at any reset),
and the evaluation env's position in its stream; so a resumed run reaches the same step
count and update count as an uninterrupted one, with comparable but not bit-identical
weights.

Seeding: PPO gets ``seed``; the training lanes are seeded ``seed + i`` (i < n_envs) at the
first reset (and again at a resume) and continue their streams; the evaluation env is seeded
``EVAL_SEED_OFFSET + seed``. Keep leaderboard evaluation seeds away from both.
"""

from __future__ import annotations

import argparse
import base64
import hashlib
import io
import json
import os
import platform
import random
import shutil
import sys
import time
import zipfile
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

from ieds_gym._cli_args import positive_int
from ieds_gym._cli_args import seed as seed_arg
from ieds_gym._io import write_bytes

from .config import AgentConfig, ConfigError, load_config, parse_config
from .policy_io import export_policy, load_policy, residual_export

__all__ = ["EVAL_SEED_OFFSET", "Checkpointer", "ExportOnBest", "ResumeError", "TorchThreads",
           "TqdmCallback", "TrainResult", "add_train_arguments", "build_model", "cli_command",
           "final_evaluation", "latest_checkpoint", "make_training_env", "resume", "run_train",
           "save_checkpoint", "train"]

#: The in-training evaluation env is seeded EVAL_SEED_OFFSET + seed.
EVAL_SEED_OFFSET = 10_000
#: Where a run keeps its checkpoints and its manifest.
CHECKPOINTS = "checkpoints"
MANIFEST = "manifest.json"


class ResumeError(ValueError):
    """A run that cannot be resumed; the message says why and what to do."""


def add_train_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``train`` command's arguments to ``parser`` (and return it)."""
    parser.add_argument("--env", default="ieds_gym/TorqueRipple-v1",
                        help="registered env id (default: %(default)s)")
    parser.add_argument("--config", default=None,
                        help="TOML config (default: agents/configs/<Name>-v1.toml of --env)")
    parser.add_argument("--timesteps", type=positive_int, default=None,
                        help="total agent steps over all lanes (default: the config's)")
    parser.add_argument("--n-envs", type=positive_int, default=None,
                        help="parallel drives in the batch (default: the config's)")
    parser.add_argument("--seed", type=seed_arg, default=None,
                        help="training seed (default: the config's first seed)")
    parser.add_argument("--out", default=None,
                        help="output directory (default: runs/<Name>-v1_seed<S>)")
    parser.add_argument("--name", default=None,
                        help="name of the exported policy (default: the output directory's)")
    parser.add_argument("--resume", default=None, metavar="RUN_DIR",
                        help="continue the interrupted run in RUN_DIR from its last checkpoint, "
                             "with the run's own settings (RUN_DIR/manifest.json)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def run_train(args: argparse.Namespace, base_policy: Any = None) -> int:
    """Run the ``train`` command; returns the exit status (0 ok, 2 bad arguments, config or
    run directory).

    :param args: parsed :func:`add_train_arguments` arguments.
    :param base_policy: the base policy object of a residual config (default: the registry's
        policy named in ``[residual] base``).
    """
    try:
        if args.resume is not None:
            given = [f"--{k.replace('_', '-')}" for k in ("config", "timesteps", "n_envs",
                                                          "seed", "out", "name")
                     if getattr(args, k, None) is not None]
            if given:
                raise ResumeError(f"--resume continues {args.resume} with its own settings "
                                  f"({args.resume}/{MANIFEST}); drop {', '.join(given)}")
            res = resume(args.resume, progress_bar=not args.no_progress,
                         base_policy=base_policy)
        else:
            cfg = load_config(args.config, env_id=args.env)
            for name in ("timesteps", "n_envs"):
                v = getattr(args, name)
                if v is not None and v < 1:
                    raise ConfigError(f"--{name.replace('_', '-')} = {v}: allowed: an integer "
                                      ">= 1")
            res = train(cfg, args.out, timesteps=args.timesteps, n_envs=args.n_envs,
                        seed=args.seed, progress_bar=not args.no_progress,
                        base_policy=base_policy, name=args.name, command=cli_command(args))
    except (ConfigError, ResumeError) as e:
        print(f"ieds-gym train: error: {e}", file=sys.stderr)
        return 2
    m = res.manifest
    print(f"trained {m['timesteps_done']} env steps in {res.wall_time_s:.1f} s "
          f"({m['timesteps_done'] / max(m['wall_time_s'], 1e-9):,.0f} env-steps/s); "
          f"manifest: {res.out_dir / MANIFEST}")
    print(f"policy to submit: {res.policy_dir} (name {m['name']!r})")
    fe = m.get("final_evaluation")
    if fe:
        print(f"{fe['entry']}, training-time evaluation seeds {fe['seeds']}: Te p-p reduction "
              f"{m['name']} {fe['policy_pct']:.1f} %, QPMR+FFHC {fe['qpmr_ffhc_pct']:.1f} % "
              "(true torque vs no compensation)")
    return 0


def cli_command(args: argparse.Namespace) -> str:
    """The ``ieds-gym train`` command line equivalent to ``args`` (recorded in manifests,
    whatever the entry point: the CLI, ``python -m agents.train`` or a script)."""
    if getattr(args, "resume", None) is not None:
        return f"ieds-gym train --resume {args.resume}"
    parts = ["ieds-gym", "train", "--env", args.env]
    for flag, val in (("--config", args.config), ("--timesteps", args.timesteps),
                      ("--n-envs", args.n_envs), ("--seed", args.seed), ("--out", args.out),
                      ("--name", getattr(args, "name", None))):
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

        self.bar = tqdm(total=self.total, initial=self.model.num_timesteps, desc=self.desc,
                        unit="step", dynamic_ncols=True, file=sys.stderr)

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
        export_policy(self.model, self.out_dir, vec_normalize=self.model.get_vec_normalize_env(),
                      **self.export_kw)
        self.best = {"mean_reward": float(self.parent.best_mean_reward),
                     "timesteps": int(self.model.num_timesteps)}
        return True


class Checkpointer(BaseCallback):
    """Resumable checkpoints (:func:`save_checkpoint`) every ``every`` env steps, taken when a
    rollout starts: after the previous update, so that the weights, the optimiser, the
    counters and the RNG states belong to one moment and a resumed run repeats no update and
    skips none.

    :param directory: the checkpoint folder.
    :param every: env steps between checkpoints (0: none).
    :param wall_offset: wall time of the run before this session, s (for the records).
    """

    def __init__(self, directory: Path, every: int, wall_offset: float = 0.0):
        super().__init__()
        self.directory = directory
        self.every = int(every)
        self.wall_offset = float(wall_offset)
        self.last = 0
        self.t0 = time.perf_counter()

    def _on_training_start(self) -> None:
        self.last = int(self.model.num_timesteps)
        self.t0 = time.perf_counter()

    def _on_rollout_start(self) -> None:
        if self.every > 0 and self.model.num_timesteps - self.last >= self.every:
            self.save()

    def _on_step(self) -> bool:
        return True

    def wall(self) -> float:
        return self.wall_offset + time.perf_counter() - self.t0

    def save(self) -> Path:
        self.last = int(self.model.num_timesteps)
        return save_checkpoint(self.model, self.directory, wall_time_s=self.wall())


class AtomicEvalCallback(EvalCallback):
    """SB3's ``EvalCallback`` whose ``evaluations.npz`` is replaced atomically.

    ``EvalCallback`` rewrites the file in place after every evaluation (``np.savez``), so a
    run killed during that write left a truncated file, and ``--resume`` then failed reading
    it. Here SB3 writes ``evaluations.partial.npz`` and the callback renames it over
    ``evaluations.npz`` (``os.replace``): a kill at any moment leaves the previous complete
    file.
    """

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.final_path: Path | None = None
        if self.log_path is not None:  # SB3 appends ".npz" to log_path when it saves
            self.final_path = Path(self.log_path + ".npz")
            self.log_path = self.log_path + ".partial"

    def _on_step(self) -> bool:
        go_on = super()._on_step()
        # SB3 evaluates (and writes) on the calls where n_calls is a multiple of eval_freq
        if self.final_path is not None and self.eval_freq > 0 \
                and self.n_calls % self.eval_freq == 0:
            partial = Path(self.log_path + ".npz")
            if partial.exists():
                os.replace(partial, self.final_path)
        return go_on


# -------------------------------------------------------------------- checkpoints ---
def _write_json(path: Path, obj: Any) -> None:
    write_bytes(path, (json.dumps(obj, indent=2) + "\n").encode())


def _rms_state(rms: Any) -> dict[str, Any]:
    return {"mean": np.asarray(rms.mean, np.float64).tolist(),
            "var": np.asarray(rms.var, np.float64).tolist(), "count": float(rms.count)}


def _set_rms(rms: Any, d: dict[str, Any]) -> None:
    rms.mean = np.asarray(d["mean"], np.float64).reshape(np.shape(rms.mean))
    rms.var = np.asarray(d["var"], np.float64).reshape(np.shape(rms.var))
    rms.count = float(d["count"])


def rng_states() -> dict[str, Any]:
    """The torch, NumPy (global, used by SB3's minibatch shuffling) and Python RNG states,
    JSON-serialisable."""
    import torch as th

    kind, keys, pos, has_gauss, gauss = np.random.get_state()  # noqa: NPY002 (SB3 draws from the global state)
    version, state, pgauss = random.getstate()
    return {"torch": base64.b64encode(th.get_rng_state().numpy().tobytes()).decode(),
            "numpy": [kind, np.asarray(keys).tolist(), int(pos), int(has_gauss), float(gauss)],
            "python": [version, list(state), pgauss]}


def set_rng_states(d: dict[str, Any]) -> None:
    """Restore what :func:`rng_states` recorded."""
    import torch as th

    th.set_rng_state(th.frombuffer(bytearray(base64.b64decode(d["torch"])), dtype=th.uint8))
    kind, keys, pos, has_gauss, gauss = d["numpy"]
    np.random.set_state((kind, np.asarray(keys, np.uint32), pos, has_gauss, gauss))  # noqa: NPY002 (SB3 draws from the global state)
    version, state, pgauss = d["python"]
    random.setstate((version, tuple(state), pgauss))


def save_checkpoint(model: Any, directory: Path, wall_time_s: float = 0.0) -> Path:
    """Write ``ppo_<N>_steps.zip`` (SB3's archive: weights, optimiser state) and, last,
    ``ppo_<N>_steps.json`` (counters, VecNormalize statistics, RNG states, the zip's sha256),
    each atomically; returns the json's path. A checkpoint counts only when its json exists
    and the zip matches the hash in it."""
    directory.mkdir(parents=True, exist_ok=True)
    steps = int(model.num_timesteps)
    stem = f"ppo_{steps}_steps"
    buf = io.BytesIO()
    model.save(buf)
    data = buf.getvalue()
    write_bytes(directory / f"{stem}.zip", data)
    vn = model.get_vec_normalize_env()
    rec = {"num_timesteps": steps, "n_updates": int(model._n_updates),
           "zip": f"{stem}.zip", "zip_sha256": hashlib.sha256(data).hexdigest(),
           "vec_normalize": None if vn is None else {"obs_rms": _rms_state(vn.obs_rms),
                                                     "ret_rms": _rms_state(vn.ret_rms)},
           "rng": rng_states(), "wall_time_s": round(float(wall_time_s), 3),
           "saved_utc": datetime.now(UTC).isoformat(timespec="seconds")}
    path = directory / f"{stem}.json"
    _write_json(path, rec)
    return path


def _steps_of(path: Path) -> int:
    try:
        return int(path.name.split("_")[1])
    except (IndexError, ValueError):
        return -1


def latest_checkpoint(directory: Path, model: Any) -> dict[str, Any]:
    """Load the newest usable checkpoint of ``directory`` into ``model`` (weights, optimiser,
    counters, VecNormalize statistics, RNG states) and return its record.

    A checkpoint whose json does not parse, whose zip is missing or does not match the
    recorded sha256, or that does not load is reported on stderr, and the previous one is
    tried.

    :raises ResumeError: no usable checkpoint.
    """
    cands = sorted(directory.glob("ppo_*_steps.json"), key=_steps_of, reverse=True)
    problems = []
    for j in cands:
        try:
            rec = json.loads(j.read_text())
            z = directory / rec["zip"]
            digest = hashlib.sha256(z.read_bytes()).hexdigest()
            if digest != rec["zip_sha256"]:
                raise ResumeError(f"{z.name} does not match the sha256 recorded in {j.name} "
                                  "(truncated or changed)")
            model.set_parameters(str(z), exact_match=True, device="cpu")
        except (OSError, ValueError, KeyError, RuntimeError) as e:
            problems.append(f"{j.name}: {e}")
            print(f"ieds-gym train: warning: checkpoint {j} is not usable ({e}); trying the "
                  "previous one", file=sys.stderr)
            continue
        model.num_timesteps = int(rec["num_timesteps"])
        model._n_updates = int(rec["n_updates"])
        vn = model.get_vec_normalize_env()
        if rec["vec_normalize"] is not None and vn is not None:
            _set_rms(vn.obs_rms, rec["vec_normalize"]["obs_rms"])
            _set_rms(vn.ret_rms, rec["vec_normalize"]["ret_rms"])
        set_rng_states(rec["rng"])
        rec["path"] = str(j)
        return rec
    raise ResumeError(f"no usable checkpoint in {directory}"
                      + (f" ({'; '.join(problems)})" if problems else
                         " (the run was stopped before its first checkpoint: start it again)"))


# --------------------------------------------------------------- final evaluation ---
def final_evaluation(policy: Any, env_kwargs: dict[str, Any], env_id: str, scenario: str,
                     seeds: list[int]) -> dict[str, Any] | None:
    """Te peak-to-peak reduction (true torque, against no compensation on the same seeds) of
    ``policy`` and of QPMR+FFHC on the suite entry named ``scenario``, averaged over
    ``seeds``; None when ``scenario`` is not a suite entry."""
    from ieds_gym.evaluation import evaluator, registry, suite

    try:
        entry = suite.get_entries([scenario])[0]
    except ValueError:
        return None
    specs = {"none": registry.NONE, "qpmr_ffhc": registry.get_policy("qpmr_ffhc"),
             "policy": evaluator.PolicySpec("policy", lambda: policy, dict(env_kwargs),
                                            kind="agent")}
    rows = {k: evaluator.evaluate_entry(sp, entry, seeds, env_id) for k, sp in specs.items()}
    evaluator.add_paired_metrics(rows)

    def mean(k: str) -> float:
        v = [r.get("Te_pp_reduction_pct", float("nan")) for r in rows[k]]
        return float(np.mean(v))

    return {"entry": entry.name, "seeds": [int(s) for s in seeds],
            "policy_pct": mean("policy"), "qpmr_ffhc_pct": mean("qpmr_ffhc"),
            "Te_pp": {k: [r.get("Te_pp") for r in v] for k, v in rows.items()}}


# ----------------------------------------------------------------------- building ---
def make_training_env(cfg: AgentConfig, n_envs: int, *, evaluation: bool = False,
                      base_policy: Any = None) -> Any:
    """The SB3 VecEnv of a config: adapter -> [residual] -> [relative reward] -> VecMonitor ->
    [VecNormalize].

    :param cfg: the config.
    :param n_envs: lanes.
    :param evaluation: build the evaluation env (``eval_env`` arguments, VecNormalize frozen,
        rewards not normalised).
    :param base_policy: required when ``cfg.residual["enabled"]``.
    """
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from .sb3_vec_env import make_sb3_vec_env
    from .wrappers import RelativeRewardVecEnvWrapper, ResidualVecEnvWrapper

    kw = cfg.env_kwargs(evaluation)
    venv: Any = make_sb3_vec_env(cfg.env_id, num_envs=n_envs, full_info=False, **kw)
    if cfg.residual["enabled"]:
        venv = ResidualVecEnvWrapper(venv, base_policy or residual_base(cfg),
                                     cfg.residual["gain"], cfg.residual["observe_base"],
                                     cfg.residual["action"])
    vn = cfg.vec_normalize
    if vn["relative_window"] > 0:
        venv = RelativeRewardVecEnvWrapper(venv, vn["relative_window"], vn["relative_mode"],
                                           vn["relative_power"], vn["relative_cap"],
                                           vn["epsilon"])
    venv = VecMonitor(venv)
    if vn["enabled"]:
        venv = VecNormalize(venv, training=not evaluation, norm_obs=vn["norm_obs"],
                            norm_reward=vn["norm_reward"] and not evaluation,
                            clip_obs=vn["clip_obs"], clip_reward=vn["clip_reward"],
                            gamma=cfg.ppo["gamma"], epsilon=vn["epsilon"])
    return venv


def residual_base(cfg: AgentConfig) -> Any:
    """A fresh base policy of a residual config, from the policy registry by name."""
    from ieds_gym.evaluation.evaluator import PolicyError
    from ieds_gym.evaluation.registry import get_policy

    try:
        return get_policy(cfg.residual["base"]).make()
    except (PolicyError, ValueError, KeyError) as e:
        raise ConfigError(f"{cfg.source}: [residual] base = {cfg.residual['base']!r}: {e}"
                          ) from e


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
          command: str | None = None, callbacks: list[Any] | None = None,
          final_eval: bool = True) -> TrainResult:
    """Train PPO as configured; see the module docstring for the outputs.

    :param cfg: a loaded config (:func:`agents.config.load_config`).
    :param out_dir: output directory (default ``runs/<Name>_seed<S>``).
    :param timesteps, n_envs, seed: override the config's ``total_timesteps``, ``n_envs``
        and first seed.
    :param progress_bar: show the tqdm bar.
    :param base_policy: the base policy of a residual config (default: the registry's).
    :param tensorboard: write TensorBoard logs.
    :param name: the exported policy's name (default: the output directory's name).
    :param command: the command line recorded in the manifest (default: ``sys.argv``).
    :param callbacks: extra SB3 callbacks (e.g. a wall-clock stop for comparisons).
    :param final_eval: end with :func:`final_evaluation` (recorded in the manifest).
    """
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
    command = command or " ".join(["ieds-gym train" if Path(sys.argv[0]).name == "ieds-gym"
                                   else sys.argv[0], *sys.argv[1:]])
    manifest = {
        "status": "running", "command": command, "env_id": cfg.env_id,
        "name": name or out.resolve().name, "config": cfg.to_dict(), "config_raw": cfg.raw,
        "seed": seed, "train_lane_seeds": [seed + i for i in range(n)],
        "eval_seed": EVAL_SEED_OFFSET + seed, "n_envs": n, "timesteps_requested": total,
        "started_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "versions": versions(), "interruptions": [],
        "outputs": {"policy": "policy", "checkpoints": CHECKPOINTS, "tensorboard": "tb",
                    "eval": "eval"},
    }
    _write_json(out / MANIFEST, manifest)
    return _run(cfg, out, manifest, None, progress_bar=progress_bar, base_policy=base_policy,
                tensorboard=tensorboard, callbacks=callbacks, final_eval=final_eval)


def resume(run_dir: str | Path, *, progress_bar: bool = True, base_policy: Any = None,
           tensorboard: bool = True, callbacks: list[Any] | None = None,
           final_eval: bool = True) -> TrainResult:
    """Continue the interrupted run in ``run_dir`` from its newest usable checkpoint (see
    the module docstring for what is restored); its manifest records the interruption.

    :raises ResumeError: no manifest, a finished run, or no usable checkpoint.
    """
    out = Path(run_dir)
    try:
        manifest = json.loads((out / MANIFEST).read_text())
        raw, src, sha = (manifest["config_raw"], manifest["config"]["source"],
                         manifest["config"]["sha256"])
    except (OSError, ValueError, KeyError) as e:
        raise ResumeError(f"{out / MANIFEST} cannot be read ({e}): --resume needs a run "
                          "directory written by ieds-gym train") from e
    if manifest.get("status") == "finished":
        raise ResumeError(f"the run in {out} finished at {manifest['timesteps_done']} steps; "
                          "nothing to resume (train a new run to go further)")
    cfg = parse_config(raw, source=src, sha256=sha)
    return _run(cfg, out, manifest, out / CHECKPOINTS, progress_bar=progress_bar,
                base_policy=base_policy, tensorboard=tensorboard, callbacks=callbacks,
                final_eval=final_eval)


def _restore_evaluations(cb: Any, path: Path, upto: int) -> None:
    """Give a resumed run's EvalCallback the evaluations made before the checkpoint.

    A file that cannot be read (truncated by a kill in a run from before
    :class:`AtomicEvalCallback`) is reported on stderr and the run goes on without them.
    """
    if not path.is_file():
        return
    try:
        with np.load(path, allow_pickle=False) as d:
            keep = d["timesteps"] <= upto
            timesteps, results = d["timesteps"][keep], d["results"][keep]
            lengths = d["ep_lengths"][keep]
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as e:
        print(f"ieds-gym train: warning: {path} cannot be read ({type(e).__name__}: {e}); "
              "the evaluations before the checkpoint are not restored", file=sys.stderr)
        return
    cb.evaluations_timesteps = timesteps.tolist()
    cb.evaluations_results = results.tolist()
    cb.evaluations_length = lengths.tolist()
    if cb.evaluations_results:
        cb.best_mean_reward = float(np.max(np.mean(cb.evaluations_results, axis=1)))


def _run(cfg: AgentConfig, out: Path, manifest: dict[str, Any], checkpoints: Path | None, *,
         progress_bar: bool, base_policy: Any, tensorboard: bool,
         callbacks: list[Any] | None, final_eval: bool) -> TrainResult:
    """The training itself, from scratch (``checkpoints`` None) or from a checkpoint."""
    import torch as th
    from stable_baselines3.common.callbacks import CallbackList

    t = cfg.train
    n, seed, total = manifest["n_envs"], manifest["seed"], manifest["timesteps_requested"]
    short = cfg.env_id.split("/", 1)[1]
    th.set_num_threads(t["torch_threads"])
    t0 = time.perf_counter()
    if cfg.residual["enabled"] and base_policy is None:
        base_policy = residual_base(cfg)
    venv = make_training_env(cfg, n, base_policy=base_policy)
    venv.seed(seed)
    eval_env = make_training_env(cfg, 1, evaluation=True, base_policy=base_policy)
    eval_env.seed(EVAL_SEED_OFFSET + seed)
    if tensorboard and not _have_tensorboard():
        print("ieds-gym train: tensorboard is not installed (pip install tensorboard); "
              "training without TensorBoard logs", file=sys.stderr)
        tensorboard = False
    model = build_model(cfg, venv, seed, str(out / "tb") if tensorboard else None)
    wall_before = 0.0
    if checkpoints is not None:
        rec = latest_checkpoint(checkpoints, model)
        wall_before = rec["wall_time_s"]
        manifest["interruptions"].append({
            "resumed_utc": datetime.now(UTC).isoformat(timespec="seconds"),
            "from_checkpoint": str(Path(rec["path"]).relative_to(out)),
            "at_timesteps": int(rec["num_timesteps"]), "n_updates": int(rec["n_updates"])})
        manifest["status"] = "running"
        _write_json(out / MANIFEST, manifest)
    done = int(model.num_timesteps)

    residual = (residual_export(cfg.residual, base_policy) if cfg.residual["enabled"]
                else None)
    training_info = {"command": manifest["command"],
                     "config_source": _repo_relative(cfg.source), "config_sha256": cfg.sha256,
                     "config_version": cfg.config_version, "seed": seed, "n_envs": n,
                     "timesteps_requested": total}
    export_kw = {"env_id": cfg.env_id, "env_kwargs": cfg.env, "name": manifest["name"],
                 "training": training_info, "residual": residual}
    policy_dir = out / "policy"
    on_best = ExportOnBest(policy_dir, export_kw)
    ckpt = Checkpointer(out / CHECKPOINTS, t["checkpoint_freq"], wall_offset=wall_before)
    cbs = [TorchThreads(t["torch_threads"]), ckpt, *(callbacks or [])]
    if progress_bar:
        cbs.append(TqdmCallback(total, desc=f"{short} seed {seed}"))
    if t["eval_freq"] > 0:
        ev = AtomicEvalCallback(eval_env, callback_on_new_best=on_best
                                if t["export"] == "best" else None,
                                n_eval_episodes=t["n_eval_episodes"],
                                eval_freq=max(t["eval_freq"] // n, 1),
                                log_path=str(out / "eval"), deterministic=True, verbose=0)
        ev.n_calls = done // n  # the evaluation schedule continues where it was
        if ev.final_path is not None:
            _restore_evaluations(ev, ev.final_path, done)
        cbs.append(ev)
    model.learn(total - done, callback=CallbackList(cbs), tb_log_name="ppo",
                reset_num_timesteps=checkpoints is None, progress_bar=False)
    wall = wall_before + time.perf_counter() - t0
    ckpt.save()  # the final state: continuable like any checkpoint
    vn = model.get_vec_normalize_env()
    finished = datetime.now(UTC).isoformat(timespec="seconds")
    training_info.update({"timesteps": int(model.num_timesteps), "wall_time_s": round(wall, 1),
                          "machine": machine_info(), "versions": versions(),
                          "finished_utc": finished})
    use_best = t["export"] == "best" and on_best.best is not None
    if use_best:  # refresh the budget in the best export (it was written mid-run)
        cfg_path = policy_dir / "policy.json"
        pj = json.loads(cfg_path.read_text())
        pj["training"] = {**training_info, "selected": "best deterministic evaluation",
                          "selected_at_timesteps": on_best.best["timesteps"]}
        _write_json(cfg_path, pj)
    else:
        if policy_dir.exists():
            shutil.rmtree(policy_dir)
        export_policy(model, policy_dir, vec_normalize=vn, **export_kw)
    venv.close()
    eval_env.close()
    fe = None
    if final_eval:
        from .wrappers import ResidualPolicy

        pol = load_policy(policy_dir)
        agent = (ResidualPolicy(pol, base_policy, pol.residual_gain) if residual else pol)
        fe = final_evaluation(agent, pol.interface_kwargs, cfg.env_id,
                              cfg.eval_env.get("scenario", "condition1"),
                              [EVAL_SEED_OFFSET + seed + i for i in range(t["n_eval_episodes"])])
    manifest.update({
        "status": "finished", "timesteps_done": int(model.num_timesteps),
        "n_updates": int(model._n_updates), "wall_time_s": round(wall, 1),
        "finished_utc": finished, "machine": machine_info(), "best_eval": on_best.best,
        "exported": "best" if use_best else "final", "final_evaluation": fe})
    _write_json(out / MANIFEST, manifest)
    return TrainResult(out, policy_dir, model, wall, manifest)


def main(argv: list[str] | None = None) -> int:
    """``python -m agents.train``: the ``train`` command without the ``ieds-gym`` CLI."""
    parser = add_train_arguments(argparse.ArgumentParser(
        prog="python -m agents.train", description="Train PPO on an ieds-gym env id."))
    return run_train(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
