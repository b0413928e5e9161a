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


def policies() -> list[PolicySpec]:
    """One spec per agent shipped under ``agents/models`` (safe format, no pickle)."""
    from .wrappers import ResidualPolicy

    out = []
    for d in sorted(p.parent for p in MODELS.glob("*/policy.json")):
        pol = load_policy(d)
        res = pol.config.get("residual")

        def make(d: Path = d, res: dict[str, Any] | None = res) -> Any:
            agent = load_policy(d)
            if res:
                return ResidualPolicy(agent, _base(res["base"]), res["gain"])
            return agent

        out.append(PolicySpec(d.name, make, pol.interface_kwargs, kind="agent",
                              source=f"agents/models/{d.name}", spec=d.name,
                              hash=sha256_path(d), trained_on=trained_on(pol.config),
                              uses=(res["base"],) if res else ()))
    return out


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
    archive) as a PolicySpec.

    Raises:
        PolicyError: a residual agent (evaluate it through the registry or wrap it).
    """
    pol = load_policy(path, trust_pickle=trust_pickle)
    kw = getattr(pol, "interface_kwargs", None)
    if getattr(pol, "config", {}).get("residual"):
        raise PolicyError(f"--policy {str(path)!r} is a residual agent: evaluate it through "
                          "the registry (agents/models) or wrap it with "
                          "agents.wrappers.ResidualPolicy in a module:object")
    return PolicySpec(path.name, lambda: pol, dict(kw or {}), kind="user", source=str(path))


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


__all__ = ["MODELS", "load_model", "policies", "train_command", "trained_on",
           "tune_command"]
