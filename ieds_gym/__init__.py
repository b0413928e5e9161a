"""ieds-gym: harmonic torque-ripple suppression benchmark.

Importing the package registers the Gymnasium ids (the env modules load lazily, at make):

* ``ieds_gym/TorqueRipple-v1``: reward on the electromagnetic torque ripple;
* ``ieds_gym/BearingForce-v1``: reward on the dynamic bearing-force fluctuation.

Both are :class:`ieds_gym.envs.IEDSEnv` (``gymnasium.make``) and
:class:`ieds_gym.envs.IEDSVectorEnv` (``gymnasium.make_vec``). They register no fixed time
limit: ``episode_duration`` and ``action_period`` decide the episode length and the env
truncates itself (5000 agent steps for the default 0.5 s at ``action_period=1``).
"""

from ._numba_cache import configure_numba_cache

configure_numba_cache()  # before any kernel module is imported

from importlib.metadata import PackageNotFoundError, version  # noqa: E402

from gymnasium.envs.registration import register, registry  # noqa: E402

try:
    __version__ = version("ieds-gym")
except PackageNotFoundError:  # run from a checkout that was never installed
    __version__ = "0+unknown"

#: Registered ids and their reward mode.
ENV_IDS: dict[str, str] = {
    "ieds_gym/TorqueRipple-v1": "torque_ripple",
    "ieds_gym/BearingForce-v1": "bearing_force",
}
for _id, _mode in ENV_IDS.items():
    if _id not in registry:
        register(
            id=_id,
            entry_point="ieds_gym.envs.drive_env:IEDSEnv",  # no max_episode_steps: the env's own
            vector_entry_point="ieds_gym.envs.vector:IEDSVectorEnv",
            kwargs={"reward_mode": _mode},
        )
