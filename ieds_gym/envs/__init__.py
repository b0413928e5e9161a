"""Gymnasium environments of the integrated electric drive: the single env and its batch.

``IEDSEnv`` is registered as ``ieds_gym/TorqueRipple-v0`` and ``ieds_gym/BearingForce-v0``;
``IEDSVectorEnv`` is their ``vector_entry_point`` (``gymnasium.make_vec``).
"""

from .drive_env import ENV_ARGS, SCENARIO_NAMES, EnvConfig, IEDSEnv, max_episode_steps
from .vector import IEDSVectorEnv

__all__ = ["ENV_ARGS", "SCENARIO_NAMES", "EnvConfig", "IEDSEnv", "IEDSVectorEnv",
           "max_episode_steps"]
