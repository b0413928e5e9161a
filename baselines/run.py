"""A named baseline controller on a scenario, closed loop: ``ieds-gym simulate --controller``.

The run itself is :func:`ieds_gym.analysis.simulate.run_with_policy` (the one rollout through
the env); this module only designs the policy for the scenario's drive.
"""

from __future__ import annotations

from ieds_gym.analysis.simulate import SimulationResult, run_with_policy
from ieds_gym.physics.params import IEDSParams
from ieds_gym.tasks.scenarios import Scenario

from .policies import make_policy

__all__ = ["nominal_params", "run_with_controller", "scenario_policy"]


def nominal_params(params: IEDSParams) -> IEDSParams:
    """The drive a controller is designed for: the same drive without sensor offsets (the
    controller cannot know the offset)."""
    return params.with_overrides({"sensor.offset_a": 0.0, "sensor.offset_b": 0.0})


def scenario_policy(scenario: Scenario, controller: str, **config_kw):
    """Baseline ``controller`` with gains designed for ``scenario``'s nominal drive."""
    return make_policy(controller, nominal_params(scenario.params()), **config_kw)


def run_with_controller(scenario: Scenario, controller: str, dt: float = 10e-6, seed: int = 0,
                        progress: bool = False) -> tuple[SimulationResult, SimulationResult]:
    """Run ``controller`` on ``scenario``; return ``(with, without)`` results.

    Args:
        scenario: the scenario (``ieds_gym.tasks.scenarios``).
        controller: one of :data:`baselines.policies.CONTROLLER_NAMES`.
        dt: integration step [s].
        seed: env seed (the scenarios used here are deterministic).
        progress: show progress bars.
    """
    return run_with_policy(scenario, scenario_policy(scenario, controller), name=controller,
                           dt=dt, seed=seed, progress=progress)
