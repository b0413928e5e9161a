"""The versioned evaluation suite, the evaluator, statistics and the leaderboard report.

Sits above the envs and the analysis; never imports ``agents`` or ``baselines`` (the CLI passes
policies in). Every closed-loop run is the one :func:`rollout` (defined in
:mod:`ieds_gym.envs.rollout`, re-exported here).
"""

from ..envs.rollout import PolicyError, PolicyPerLane, Rollout, ZeroPolicy, rollout

__all__ = ["PolicyError", "PolicyPerLane", "Rollout", "ZeroPolicy", "rollout"]
