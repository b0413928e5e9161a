"""The batched drive as a stable-baselines3 ``VecEnv``.

SB3 cannot take a ``gymnasium.vector.VectorEnv``; this adapter runs
:class:`ieds_gym.envs.IEDSVectorEnv` in its ``SAME_STEP`` autoreset mode and translates to SB3's
semantics: finished lanes are reset inside ``step_wait``, their last observation is in
``infos[i]["terminal_observation"]``, ``infos[i]["TimeLimit.truncated"]`` marks a time-limit
end, ``dones = terminated | truncated``, infos are a list of per-lane dicts (for a finished lane:
the info of its last step, like ``DummyVecEnv``), reset infos in ``reset_infos``.

Example::

    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor
    from agents.sb3_vec_env import make_sb3_vec_env

    venv = VecMonitor(make_sb3_vec_env("ieds_gym/TorqueRipple-v1", num_envs=16))
    PPO("MlpPolicy", venv).learn(100_000)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

import ieds_gym  # noqa: F401  (registers the ids)
from ieds_gym.envs.vector import IEDSVectorEnv

__all__ = ["IEDSSB3VecEnv", "make_sb3_vec_env", "split_infos"]


def split_infos(infos: dict[str, Any], n: int, skip: Sequence[str] = ()) -> list[dict[str, Any]]:
    """Turn a ``VectorEnv`` info (per-lane arrays with ``_key`` masks) into n per-lane dicts.

    Scalars become Python numbers, per-lane arrays (``F_bearing``) views of fresh arrays,
    nested dicts (``reward_terms``) nested dicts. Keys in ``skip`` are left out.
    """
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    for key, val in infos.items():
        if key.startswith("_") or key in skip:
            continue
        mask = infos.get("_" + key)
        lanes = range(n) if mask is None or mask.all() else np.flatnonzero(mask).tolist()
        if isinstance(val, dict):
            sub = split_infos(val, n)
            for i in lanes:
                out[i][key] = sub[i]
            continue
        vals = val.tolist() if (val.ndim == 1 and val.dtype != object) else val
        for i in lanes:
            out[i][key] = vals[i]
    return out


class IEDSSB3VecEnv(VecEnv):
    """An :class:`~ieds_gym.envs.IEDSVectorEnv` behind SB3's ``VecEnv`` interface.

    :param venv: the batched env; its autoreset mode must be ``SAME_STEP``
        (:func:`make_sb3_vec_env` builds one).
    :param full_info: include the physical signals (``Te``, forces, currents, ``reward_terms``)
        in every step's per-lane info (default). ``False`` keeps only what SB3 reads
        (``terminal_observation``, ``TimeLimit.truncated``) and the termination fields, which
        saves the per-lane dict building on large batches.
    """

    def __init__(self, venv: IEDSVectorEnv, full_info: bool = True):
        if not isinstance(venv, IEDSVectorEnv):
            raise TypeError(f"venv must be an ieds_gym.envs.IEDSVectorEnv; got "
                            f"{type(venv).__name__} (use make_sb3_vec_env)")
        if venv.autoreset_mode is not AutoresetMode.SAME_STEP:
            raise ValueError(f"venv.autoreset_mode = {venv.autoreset_mode}: the SB3 adapter "
                             "needs AutoresetMode.SAME_STEP (SB3 resets finished lanes inside "
                             "step_wait)")
        self.venv = venv
        self.full_info = bool(full_info)
        self._lanes_started = False  # the first reset must reset every lane (IEDSVectorEnv)
        self._actions = np.zeros((venv.num_envs, *venv.single_action_space.shape))
        super().__init__(venv.num_envs, venv.single_observation_space,
                         venv.single_action_space)
        self.metadata = {**venv.metadata, **self.metadata}

    # --------------------------------------------------------------------- stepping ---
    def reset(self) -> VecEnvObs:
        """Reset every lane, with the seeds of ``seed()`` and the options of
        ``set_options()`` (each used once). Lanes with different options are reset group by
        group (``reset_mask``)."""
        n = self.num_envs
        seeds = list(self._seeds)
        opts = [dict(o) if o else {} for o in self._options]
        seed_arg = None if all(s is None for s in seeds) else seeds
        keys = [repr(sorted(o.items())) for o in opts]
        if len(set(keys)) == 1:
            obs, infos = self.venv.reset(seed=seed_arg, options=opts[0] or None)
            self.reset_infos = split_infos(infos, n)
        else:
            if not self._lanes_started:
                self.venv.reset(seed=seed_arg)  # the first reset starts every lane
            infos_list: list[dict[str, Any]] = [{} for _ in range(n)]
            for key in dict.fromkeys(keys):
                idx = [i for i, k in enumerate(keys) if k == key]
                mask = np.zeros(n, bool)
                mask[idx] = True
                group_seeds = [seeds[i] if mask[i] else None for i in range(n)]
                obs, infos = self.venv.reset(
                    seed=None if all(s is None for s in group_seeds) else group_seeds,
                    options={**opts[idx[0]], "reset_mask": mask})
                lane = split_infos(infos, n)
                for i in idx:
                    infos_list[i] = lane[i]
            self.reset_infos = infos_list
        self._lanes_started = True
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, terminated, truncated, infos = self.venv.step(self._actions)
        n = self.num_envs
        dones = terminated | truncated
        done_lanes = np.flatnonzero(dones).tolist()
        if self.full_info:
            lane_infos = split_infos(infos, n, skip=("final_obs", "final_info"))
            if done_lanes:
                final = split_infos(infos["final_info"], n)
                for i in done_lanes:
                    self.reset_infos[i] = lane_infos[i]  # the top level holds the reset info
                    lane_infos[i] = final[i]
            for d in lane_infos:  # as DummyVecEnv: on every lane
                d["TimeLimit.truncated"] = False
        else:
            lane_infos = [{} for _ in range(n)]
            if done_lanes:
                fi = infos["final_info"]
                for i in done_lanes:
                    if fi["diverged"][i]:
                        lane_infos[i] = {"diverged": True,
                                         "termination_reason": fi["termination_reason"][i]}
        for i in done_lanes:
            lane_infos[i]["terminal_observation"] = infos["final_obs"][i]
            lane_infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, rewards.astype(np.float32), dones, lane_infos

    def close(self) -> None:
        self.venv.close()

    # ---------------------------------------------------------------- attribute access ---
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The batched env's attribute, once per requested lane (the lanes share it)."""
        return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call a method of the batched env once; its result is repeated per lane."""
        res = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [res for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper],
                       indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.render()
        if frames is None:
            return [None] * self.num_envs
        return list(frames)


def make_sb3_vec_env(env_id: str = "ieds_gym/TorqueRipple-v1", num_envs: int = 1,
                     full_info: bool = True, **env_kwargs: Any) -> IEDSSB3VecEnv:
    """Build the batched env through ``gymnasium.make_vec`` and wrap it for SB3.

    :param env_id: a registered ieds_gym id.
    :param num_envs: number of drives.
    :param full_info: see :class:`IEDSSB3VecEnv`.
    :param env_kwargs: arguments of the env (see ``IEDSEnv``), and ``max_episode_steps``.
    """
    venv = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                        autoreset_mode=AutoresetMode.SAME_STEP, **env_kwargs)
    return IEDSSB3VecEnv(venv.unwrapped if not isinstance(venv, IEDSVectorEnv) else venv,
                         full_info=full_info)
