"""ieds-gym: harmonic torque-ripple suppression benchmark.

Importing the package registers the Gymnasium ids (the env modules load lazily, at make):

* ``ieds_gym/TorqueRipple-v0``: reward on the electromagnetic torque ripple;
* ``ieds_gym/BearingForce-v0``: reward on the dynamic bearing-force fluctuation.

Both are :class:`ieds_gym.envs.IEDSEnv` (``gymnasium.make``) and
:class:`ieds_gym.envs.IEDSVectorEnv` (``gymnasium.make_vec``), with a time limit of
``max_episode_steps = 5000`` agent steps = the default 0.5 s episode at ``action_period=1``.
"""

from ._numba_cache import configure_numba_cache

configure_numba_cache()  # before any kernel module is imported

from gymnasium.envs.registration import register, registry  # noqa: E402

__version__ = "0.1.0"

#: Registered ids and their reward mode.
ENV_IDS: dict[str, str] = {
    "ieds_gym/TorqueRipple-v0": "torque_ripple",
    "ieds_gym/BearingForce-v0": "bearing_force",
}
#: Registered time limit: default episode_duration 0.5 s / (action_period 1 x 100 us).
MAX_EPISODE_STEPS = 5000

for _id, _mode in ENV_IDS.items():
    if _id not in registry:
        register(
            id=_id,
            entry_point="ieds_gym.envs.drive_env:IEDSEnv",
            vector_entry_point="ieds_gym.envs.vector:IEDSVectorEnv",
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs={"reward_mode": _mode},
        )
