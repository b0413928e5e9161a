"""Hyperparameter search with Ray Tune and Optuna (``ieds-gym tune``).

``ieds-gym tune --env ID --config FILE --trials N [--ray [ADDRESS]] [--out DIR]`` samples
``N`` configurations from the search space that the config declares in its ``[tune]`` section
(like the RL Zoo's hyperparameter files), trains each with :func:`agents.train.train` as a
Ray Tune trial (Optuna's TPE sampler through ``OptunaSearch``; ASHA stops poor trials early),
shows Tune's progress table, and writes

* ``DIR/<Name>.tuned.toml``: the config with the best trial's values, without the ``[tune]``
  section; ``ieds-gym train --config DIR/<Name>.tuned.toml`` trains it as is;
* ``DIR/tune_results.json``: every trial's values, last evaluation, budget, status and error.

Selection uses the training-time evaluation only: the evaluation env seeded
``10000 + seed`` (``[train] seeds`` first seed, the one every trial trains with), never the
leaderboard's seeds (20 000 and up); a config whose seeds would reach them is refused.

The ``[tune]`` section::

    [tune]
    timesteps = 20000        # budget of a trial (ASHA's max_t), agent steps
    grace_timesteps = 5000   # ASHA: no trial stops before this many steps
    reduction_factor = 3     # ASHA: keep the best 1/3 at each rung
    seed = 0                 # Optuna sampler seed
    [tune.space]             # "<section>.<key>" = { <distribution> = [...] }
    "ppo.learning_rate" = { loguniform = [1e-5, 1e-3] }
    "ppo.gamma" = { uniform = [0.8, 0.99] }
    "ppo.n_epochs" = { int = [3, 20] }               # integers, both ends included
    "ppo.net_arch" = { choice = [[64, 64], [128, 128]] }

Sections are ``env``, ``ppo``, ``train``, ``vec_normalize``, ``residual`` (the config's);
every sampled configuration is validated like a file (:func:`agents.config.parse_config`).
A trial reports each evaluation of the training-time ``EvalCallback`` (``[train] eval_freq``
must be > 0). A trial whose worker dies is retried; one that fails is reported with its error
and the others are kept; Ctrl-C ends the search and writes what finished.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import sys
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback

from ieds_gym.evaluation.distributed import (
    MAX_RETRIES,
    RayTaskFailed,
    add_ray_argument,
    print_failures,
    ray_session,
    single_thread,
)
from ieds_gym.evaluation.suite import EVAL_SEEDS

from .config import SCHEMA, ConfigError, load_config, parse_config
from .train import EVAL_SEED_OFFSET, train

__all__ = ["METRIC", "TuneSpec", "parse_tune", "run_tune", "tuned_config"]

#: The selection metric: mean reward of the training-time evaluation (higher is better).
METRIC = "eval_reward"
DISTRIBUTIONS = ("uniform", "loguniform", "int", "choice")
TUNE_KEYS = ("timesteps", "grace_timesteps", "reduction_factor", "seed", "space")
SECTIONS = ("env", *SCHEMA)


class TuneSpec:
    """The validated ``[tune]`` section of a config (see the module docstring)."""

    def __init__(self, timesteps: int, grace_timesteps: int, reduction_factor: float,
                 seed: int, space: dict[str, tuple[str, list[Any]]]):
        self.timesteps = timesteps
        self.grace_timesteps = grace_timesteps
        self.reduction_factor = reduction_factor
        self.seed = seed
        self.space = space

    def param_space(self) -> dict[str, Any]:
        """Ray Tune's search space (non-scalar choices as JSON strings: Optuna's categorical
        values must be scalars)."""
        from ray import tune

        out: dict[str, Any] = {}
        for key, (dist, arg) in self.space.items():
            if dist == "uniform":
                out[key] = tune.uniform(*arg)
            elif dist == "loguniform":
                out[key] = tune.loguniform(*arg)
            elif dist == "int":
                out[key] = tune.randint(arg[0], arg[1] + 1)
            else:
                out[key] = tune.choice([_encode(v) for v in arg])
        return out


def _encode(v: Any) -> Any:
    return json.dumps(v) if isinstance(v, (list, dict)) else v


def _decode(key: str, v: Any, spec: TuneSpec) -> Any:
    dist, arg = spec.space[key]
    if dist == "choice" and any(isinstance(a, (list, dict)) for a in arg) and isinstance(v, str):
        return json.loads(v)
    if dist == "int":
        return int(v)
    return v


def parse_tune(raw: Mapping[str, Any], source: str) -> TuneSpec:
    """Validate a config's ``[tune]`` section; :class:`ConfigError` names the key and what is
    allowed."""
    t = raw.get("tune")
    if not isinstance(t, Mapping):
        raise ConfigError(f"{source}: ieds-gym tune needs a [tune] section with a [tune.space] "
                          "table (see agents/tune.py)")
    bad = sorted(set(t) - set(TUNE_KEYS))
    if bad:
        raise ConfigError(f"{source}: unknown key(s) {bad} in [tune]; allowed: {list(TUNE_KEYS)}")

    def integer(key: str, default: int, lo: int) -> int:
        v = t.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ConfigError(f"{source}: [tune] {key} = {v!r}; allowed: an integer >= {lo}")
        return int(v)

    timesteps = integer("timesteps", 20_000, 1)
    grace = integer("grace_timesteps", max(timesteps // 9, 1), 1)
    if grace > timesteps:
        raise ConfigError(f"{source}: [tune] grace_timesteps = {grace} exceeds timesteps = "
                          f"{timesteps}; allowed: 1 to timesteps")
    rf = t.get("reduction_factor", 3)
    if isinstance(rf, bool) or not isinstance(rf, (int, float)) or not rf > 1:
        raise ConfigError(f"{source}: [tune] reduction_factor = {rf!r}; allowed: a number > 1")
    seed = integer("seed", 0, 0)
    space_raw = t.get("space")
    if not isinstance(space_raw, Mapping) or not space_raw:
        raise ConfigError(f"{source}: [tune.space] is missing or empty; allowed: "
                          "\"<section>.<key>\" = { <distribution> = [...] } entries")
    space: dict[str, tuple[str, list[Any]]] = {}
    for key, val in space_raw.items():
        section, _, name = key.partition(".")
        if section not in SECTIONS or not name:
            raise ConfigError(f"{source}: [tune.space] {key!r}: allowed: \"<section>.<key>\" "
                              f"with a section in {list(SECTIONS)}")
        if section != "env" and name not in SCHEMA[section]:
            raise ConfigError(f"{source}: [tune.space] {key!r}: unknown key {name!r} in "
                              f"[{section}]; allowed: {sorted(SCHEMA[section])}")
        if not isinstance(val, Mapping) or len(val) != 1 or next(iter(val)) not in DISTRIBUTIONS:
            raise ConfigError(f"{source}: [tune.space] {key} = {val!r}; allowed: one of "
                              + ", ".join(f"{{ {d} = [...] }}" for d in DISTRIBUTIONS))
        dist, arg = next(iter(val.items()))
        if not isinstance(arg, list) or not arg:
            raise ConfigError(f"{source}: [tune.space] {key}: {dist} needs a non-empty list")
        if dist != "choice":
            ok = len(arg) == 2 and all(isinstance(a, (int, float)) and not isinstance(a, bool)
                                       and math.isfinite(a) for a in arg) and arg[0] < arg[1]
            if dist == "loguniform":
                ok = ok and arg[0] > 0
            if dist == "int":
                ok = ok and all(isinstance(a, int) for a in arg)
            if not ok:
                raise ConfigError(f"{source}: [tune.space] {key} = {{ {dist} = {arg!r} }}; "
                                  f"allowed: [low, high] with low < high"
                                  + (", low > 0" if dist == "loguniform" else "")
                                  + (", integers" if dist == "int" else ""))
        space[key] = (dist, list(arg))
    return TuneSpec(timesteps, grace, float(rf), seed, space)


def apply_params(raw: Mapping[str, Any], params: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of the config mapping ``raw`` with ``{"section.key": value}`` set."""
    out = copy.deepcopy(dict(raw))
    for key, val in params.items():
        section, _, name = key.partition(".")
        out.setdefault(section, {})
        out[section] = {**out[section], name: val}
    return out


def tuned_config(raw: Mapping[str, Any], params: Mapping[str, Any]) -> dict[str, Any]:
    """The best configuration as a config mapping: ``raw`` with ``params``, no ``[tune]``."""
    out = apply_params(raw, params)
    out.pop("tune", None)
    return out


class TuneReport(BaseCallback):
    """Report every evaluation of the run's ``EvalCallback`` to Ray Tune (``eval_reward``,
    ``timesteps``); ASHA decides on these."""

    def __init__(self) -> None:
        super().__init__()
        self.seen = 0
        self.eval: Any = None

    def _on_training_start(self) -> None:
        # the EvalCallback sits in the same CallbackList, which SB3's learn passes on as
        # ``callback`` (its locals reach every callback)
        self.eval = _find(self.locals.get("callback"), EvalCallback)

    def _report(self) -> None:
        from ray import tune

        ev = self.eval
        if ev is not None and len(ev.evaluations_results) > self.seen:
            self.seen = len(ev.evaluations_results)
            tune.report({METRIC: float(np.mean(ev.evaluations_results[-1])),
                         "timesteps": int(ev.evaluations_timesteps[-1])})

    def _on_step(self) -> bool:  # runs before the EvalCallback: reports the step before's
        self._report()
        return True

    def _on_training_end(self) -> None:
        self._report()


def _find(cb: Any, kind: type) -> Any:
    if isinstance(cb, kind):
        return cb
    for c in cb.callbacks if isinstance(cb, CallbackList) else []:
        found = _find(c, kind)
        if found is not None:
            return found
    return None


def _trial(params: dict[str, Any], *, raw: dict[str, Any], source: str, spec: TuneSpec,
           make_base: Callable[[str], Any] | None) -> None:
    """One Tune trial: train the sampled config in a temporary directory, reporting each
    training-time evaluation."""
    single_thread(torch_threads=True)
    values = {k: _decode(k, v, spec) for k, v in params.items()}
    trial_raw = apply_params(raw, values)
    trial_raw.pop("tune", None)
    trial_raw["train"] = {**trial_raw.get("train", {}), "checkpoint_freq": 0}
    cfg = parse_config(trial_raw, source=f"{source} (trial {values})")
    if make_base is None:
        from .registry import _base as make_base  # the registry's policy of that name
    base = make_base(cfg.residual["base"]) if cfg.residual["enabled"] else None
    with tempfile.TemporaryDirectory(prefix="ieds-gym-trial-") as tmp:
        train(cfg, Path(tmp) / "run", timesteps=spec.timesteps, progress_bar=False,
              tensorboard=False, base_policy=base, callbacks=[TuneReport()],
              command="ieds-gym tune (trial)")


def _check_seeds(cfg: Any, source: str) -> None:
    seed = cfg.train["seeds"][0]
    lanes = range(seed, seed + cfg.train["n_envs"])
    ev = EVAL_SEED_OFFSET + seed
    if ev >= EVAL_SEEDS[0] or lanes[-1] >= EVAL_SEEDS[0]:
        raise ConfigError(f"{source}: [train] seeds = {cfg.train['seeds']}: trials would train "
                          f"or be evaluated on seeds {lanes[0]}-{lanes[-1]} / {ev}, reaching "
                          f"the leaderboard's ({EVAL_SEEDS[0]} and up); allowed: seeds below "
                          f"{EVAL_SEEDS[0] - EVAL_SEED_OFFSET}")
    if cfg.train["eval_freq"] <= 0:
        raise ConfigError(f"{source}: [train] eval_freq = 0: trials report their training-time "
                          "evaluations; allowed: eval_freq > 0")


def run_tune(config: str | Path | None, env_id: str, trials: int, out_dir: str | Path, *,
             ray_address: str | None = None, make_base: Callable[[str], Any] | None = None,
             storage: str | None = None, verbose: int = 1) -> dict[str, Any]:
    """Run the search; write the best config and every trial's result (module docstring).

    :param config: the TOML config with a ``[tune]`` section (None: the env id's shipped one).
    :param env_id: the env id (the config's must match).
    :param trials: number of sampled configurations.
    :param out_dir: where ``<Name>.tuned.toml`` and ``tune_results.json`` go.
    :param ray_address: where Ray runs (:func:`~ieds_gym.evaluation.distributed.ray_session`;
        None as ``"local"``: Tune always runs on Ray).
    :param make_base: builds a residual config's base policy from its name.
    :param storage: Tune's storage path or URI (default ``out_dir/ray_results``); reports come
        back through Ray, so it need not be shared by the nodes.
    :param verbose: Tune's verbosity (1: the progress table).
    :returns: ``{"best": {...} | None, "trials": [...], "failed": {...}, "path": ...}``.
    """
    import tomli_w
    from ray import tune
    from ray.tune.schedulers import ASHAScheduler
    from ray.tune.search.optuna import OptunaSearch

    if trials < 1:
        raise ConfigError(f"--trials = {trials}: allowed: an integer >= 1")
    cfg = load_config(config, env_id=env_id)
    spec = parse_tune(cfg.raw, cfg.source)
    _check_seeds(cfg, cfg.source)
    for k, v in ((k, d[1][0]) for k, d in spec.space.items()):  # the space's corners validate
        parse_config(tuned_config(cfg.raw, {k: v}), source=f"{cfg.source} [tune.space] {k}")
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    short = cfg.env_id.split("/", 1)[1]
    trainable = tune.with_resources(
        tune.with_parameters(_trial, raw=dict(cfg.raw), source=cfg.source, spec=spec,
                             make_base=make_base),
        {"cpu": cfg.train["torch_threads"]})
    with ray_session(ray_address):
        tuner = tune.Tuner(
            trainable, param_space=spec.param_space(),
            tune_config=tune.TuneConfig(
                metric=METRIC, mode="max", num_samples=trials,
                search_alg=OptunaSearch(seed=spec.seed),
                scheduler=ASHAScheduler(time_attr="timesteps", max_t=spec.timesteps,
                                        grace_period=spec.grace_timesteps,
                                        reduction_factor=spec.reduction_factor)),
            run_config=tune.RunConfig(
                name=f"tune_{short}", storage_path=storage or str(out / "ray_results"),
                failure_config=tune.FailureConfig(max_failures=MAX_RETRIES),
                verbose=verbose))
        grid = tuner.fit()
    rows, failed = [], {}
    for i, r in enumerate(grid):
        values = {k: _decode(k, v, spec) for k, v in (r.config or {}).items()}
        name = f"trial {i} {values}"
        row = {"trial": i, "params": values, "eval_reward": r.metrics.get(METRIC),
               "timesteps": r.metrics.get("timesteps"), "error": None}
        if r.error is not None:
            failed[name] = f"{type(r.error).__name__}: {str(r.error).strip().splitlines()[-1]}"
            row["error"] = failed[name]
        rows.append(row)
    done = [r for r in rows if r["error"] is None and r["eval_reward"] is not None]
    best = None
    if done:  # the best of the trials that ran the longest (ASHA stopped the others early)
        top = max(r["timesteps"] for r in done)
        best = max((r for r in done if r["timesteps"] == top), key=lambda r: r[METRIC])
    result = {"env_id": cfg.env_id, "config": cfg.source, "trials": rows, "failed": failed,
              "best": best, "metric": METRIC, "eval_seed": EVAL_SEED_OFFSET
              + cfg.train["seeds"][0], "budget_timesteps": spec.timesteps, "path": None}
    if best is not None:
        path = out / f"{short}.tuned.toml"
        tuned = tuned_config(cfg.raw, best["params"])
        tuned["description"] = (f"{cfg.raw.get('description', '')} (tuned: best of {trials} "
                                f"trials on the training-time evaluation)").strip()
        header = (f"# Written by ieds-gym tune from {cfg.source}: trial {best['trial']} of "
                  f"{len(rows)},\n# {METRIC} = {best[METRIC]:.6g} after {best['timesteps']} steps "
                  f"on the evaluation env seeded {result['eval_seed']}.\n")
        path.write_text(header + tomli_w.dumps(tuned))
        result["path"] = str(path)
    (out / "tune_results.json").write_text(json.dumps(result, indent=2, default=str) + "\n")
    return result


def main(argv: list[str] | None = None, make_base: Callable[[str], Any] | None = None) -> int:
    """``ieds-gym tune``; returns the exit status (0 done, 1 trials failed, 2 bad arguments)."""
    ap = argparse.ArgumentParser(prog="ieds-gym tune", description="Hyperparameter search "
                                 "with Ray Tune and Optuna over a config's [tune] space.")
    ap.add_argument("--env", default="ieds_gym/TorqueRipple-v1", help="registered env id")
    ap.add_argument("--config", default=None, help="TOML config with a [tune] section")
    ap.add_argument("--trials", type=int, default=8, help="sampled configurations")
    ap.add_argument("--out", default=None, help="output directory (default runs/tune_<Name>)")
    ap.add_argument("--storage", default=None,
                    help="Ray Tune storage path or URI (default OUT/ray_results)")
    add_ray_argument(ap)
    args = ap.parse_args(argv)
    out = args.out or f"runs/tune_{args.env.split('/', 1)[-1]}"
    try:
        res = run_tune(args.config, args.env, args.trials, out, ray_address=args.ray,
                       make_base=make_base, storage=args.storage)
    except ConfigError as e:
        print(f"ieds-gym tune: error: {e}", file=sys.stderr)
        return 2
    b = res["best"]
    if b is not None:
        print(f"best: trial {b['trial']} {b['params']}: {METRIC} {b[METRIC]:.6g} after "
              f"{b['timesteps']} steps; config: {res['path']} (ieds-gym train --config "
              f"{res['path']})")
    print(f"all trials: {Path(out) / 'tune_results.json'}")
    if res["failed"]:
        print_failures(RayTaskFailed(res["failed"], res["trials"]), "tune")
        return 1
    return 0 if b is not None else 1
