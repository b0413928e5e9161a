"""The shipped agents, the saved-model loader and ``ieds-gym train`` as registry entries.

Declared in ``pyproject.toml`` (entry-point groups ``ieds_gym.policies``,
``ieds_gym.policy_loaders`` and ``ieds_gym.trainers``); :mod:`ieds_gym.evaluation.registry`
reads them, so ``ieds_gym`` never imports this package. A residual agent's base policy is
asked from the same registry by name, so this package does not import ``baselines`` either.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ieds_gym.evaluation.evaluator import PolicyError, PolicySpec
from ieds_gym.evaluation.registry import get_policy
from ieds_gym.evaluation.specs import sha256_path

from .policy_io import load_policy

MODELS = Path(__file__).resolve().parent / "models"


def _base(name: str) -> Any:
    """A fresh base policy of a residual agent, from the registry."""
    return get_policy(name).make()


def exported_policy(path: Path, *, trust_pickle: bool = False) -> Any:
    """An exported agent as the leaderboard runs it: a residual agent wrapped around a fresh
    base from the registry (the base its ``policy.json`` names, with the recorded gain), any
    other as loaded: what the shipped agents, ``--user-policy DIR`` and the benchmark scripts
    run (training wraps the model it trains around the base instance it trained with).
    """
    from .wrappers import ResidualPolicy

    agent = load_policy(path, trust_pickle=trust_pickle)
    res = (getattr(agent, "config", None) or {}).get("residual")
    return ResidualPolicy(agent, _base(res["base"]), res["gain"]) if res else agent


def export_spec(path: Path, name: str, *, kind: str = "agent", source: str = "",
                spec: str = "", hash: str = "", trust_pickle: bool = False) -> PolicySpec:
    """The PolicySpec of an exported agent: :func:`exported_policy` as its factory, the
    export's interface settings, what it was trained on, and (residual agents) its base in
    ``uses`` so that the results cache follows the base's code.
    """
    pol = load_policy(path, trust_pickle=trust_pickle)
    config = getattr(pol, "config", None) or {}
    res = config.get("residual")
    return PolicySpec(name, lambda: exported_policy(path, trust_pickle=trust_pickle),
                      dict(getattr(pol, "interface_kwargs", None) or {}), kind=kind,
                      source=source or str(path), spec=spec, hash=hash,
                      trained_on=trained_on(config) if config else "",
                      uses=(res["base"],) if res else ())


def policies() -> list[PolicySpec]:
    """One spec per agent shipped under ``agents/models`` (safe format, no pickle)."""
    return [export_spec(d, d.name, source=f"agents/models/{d.name}", spec=d.name,
                        hash=sha256_path(d))
            for d in sorted(p.parent for p in MODELS.glob("*/policy.json"))]


def trained_on(config: dict[str, Any]) -> str:
    """What an exported policy was trained on, from its ``policy.json``, with the command."""
    kw, tr = config.get("env_kwargs", {}), config.get("training", {})
    what = [config.get("env_id", "?"), f"scenario {kw.get('scenario', '?')}"]
    if kw.get("domain_randomization"):
        what.append("domain randomisation")
    if tr.get("timesteps"):
        what.append(f"{tr['timesteps']} steps")
    return ", ".join(what) + (f" ({tr['command']})" if tr.get("command") else "")


def load_model(path: Path, *, trust_pickle: bool = False) -> PolicySpec:
    """A user's saved model (a shipped-format directory, or with ``trust_pickle`` an SB3
    archive) as a PolicySpec of kind ``"user"``; a residual agent runs with its base from
    the registry, as the shipped ones do (:func:`exported_policy`).

    Raises:
        PolicyError: a residual agent whose base is not a registered classical policy.
    """
    spec = export_spec(path, path.name, kind="user", trust_pickle=trust_pickle)
    for base in spec.uses:  # checked here, not per shipped agent: listing them is the registry
        try:
            get_policy(base, kinds=("classical",))
        except PolicyError as e:
            raise PolicyError(f"{path}: a residual agent on base {base!r} (policy.json "
                              f"'residual.base'), not a registered classical policy: {e}"
                              ) from None
    return spec


def train_command(argv: list[str]) -> int:
    """``ieds-gym train ARGS``: parse the options of :func:`agents.train.add_train_arguments`
    and train; 2 on a bad config."""
    from .config import ConfigError, load_config
    from .train import add_train_arguments, run_train  # stable-baselines3 and torch: lazy

    if any(a.split("=")[0] in ("--seeds", "--ray") for a in argv):  # several seeds, or Ray
        from .distributed import run_seeds_command

        return run_seeds_command(argv, make_base=_base)
    ap = argparse.ArgumentParser(prog="ieds-gym train",
                                 description="Train PPO on the batched ieds-gym env.")
    add_train_arguments(ap)
    targs = ap.parse_args(argv)
    try:
        cfg = load_config(targs.config, env_id=targs.env)
    except ConfigError as e:
        print(f"ieds-gym train: error: {e}", file=sys.stderr)
        return 2
    base = _base(cfg.residual["base"]) if cfg.residual.get("enabled") else None
    return run_train(targs, base_policy=base)


def tune_command(argv: list[str]) -> int:
    """``ieds-gym tune ARGS``: :func:`agents.tune.main` (Ray Tune and Optuna: lazy)."""
    from .tune import main

    return main(argv, make_base=_base)


__all__ = ["MODELS", "export_spec", "exported_policy", "load_model", "policies",
           "train_command", "trained_on", "tune_command"]
