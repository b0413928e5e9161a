"""The classical baselines as entries of the ``ieds_gym`` policy registry.

Declared in ``pyproject.toml`` (entry-point groups ``ieds_gym.policies`` and
``ieds_gym.runners``); :mod:`ieds_gym.evaluation.registry` reads them, so ``ieds_gym`` never
imports this package.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

from ieds_gym.evaluation.evaluator import PolicySpec
from ieds_gym.evaluation.specs import sha256_path

from .policies import CONTROLLER_NAMES, make_policy


def policies() -> list[PolicySpec]:
    """One spec per named controller of :data:`baselines.policies.CONTROLLER_NAMES`."""
    code = sha256_path(Path(__file__).resolve().parent)  # the controllers are this package
    return [PolicySpec(name, partial(make_policy, name), kind="classical",
                       source=f"baselines.policies.make_policy({name!r})", spec=name,
                       hash=code)
            for name in CONTROLLER_NAMES]


__all__ = ["policies"]
