"""Gymnasium environments of the integrated electric drive: the single env and its batch.

``IEDSEnv`` is registered as ``ieds_gym/TorqueRipple-v1`` and ``ieds_gym/BearingForce-v1``;
``IEDSVectorEnv`` is their ``vector_entry_point`` (``gymnasium.make_vec``). Both are built from
the same parts: the arguments (:mod:`~ieds_gym.envs.config`), the lane set-up and pre-roll
(:mod:`~ieds_gym.envs.lanes`), the kernel (:mod:`~ieds_gym.envs._kernels`) and the rendering
(:mod:`~ieds_gym.envs.render`).
"""

from .config import ENV_ARGS, SCENARIO_NAMES, EnvArgs, EnvConfig, max_episode_steps
from .drive_env import IEDSEnv
from .vector import IEDSVectorEnv

__all__ = ["ENV_ARGS", "SCENARIO_NAMES", "EnvArgs", "EnvConfig", "IEDSEnv", "IEDSVectorEnv",
           "max_episode_steps"]
