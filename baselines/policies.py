"""Baseline policies with stable-baselines3's ``predict`` interface.

Each policy reads only the environment's observation (:mod:`ieds_gym.tasks` layout and public
scales: sampled currents, their references, the mechanical speed) and returns the normalised
compensation voltage ``clip(comp / max_voltage, -1, 1)`` as float32, batched over environments:
the env's ``action_mode="dq"`` action (the default), at ``action_period=1`` (the controllers are
discretised at the 10 kHz control rate).
Controller memory lives in ``state`` (one row per environment) and is zeroed where
``episode_start`` is True, so ``stable_baselines3.common.evaluation.evaluate_policy`` and our own
evaluator can run them unchanged::

    policy = make_policy("qpmr_ffhc")               # designed from paper_preset()
    action, state = policy.predict(obs, state, episode_start)

The whole per-step compute is one numba call
(:func:`baselines.hcc_policy_kernel.hcc_predict_batch`).
The gains are designed from an :class:`~ieds_gym.physics.params.IEDSParams` (default: the
paper preset, the nominal drive; under domain randomisation a real controller knows only the
nominal drive, so that is also what the baselines are designed from).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ieds_gym import tasks as T
from ieds_gym.physics.params import IEDSParams, paper_preset

from . import hcc_policy_kernel as K
from .gains import HCCConfig, get_config

__all__ = ["CONTROLLER_NAMES", "HCCPolicy", "make_policy", "observation_indices"]

CONTROLLER_NAMES = ("qpmr", "ffhc", "qpmr_ffhc", "qpmr_ffhc_tuned", "speed_resonant")


def observation_indices() -> tuple[np.ndarray, np.ndarray]:
    """Indices and scales of the elements the kernel reads, from :mod:`ieds_gym.tasks`.

    Returns:
        ``(oidx, oscale)``: int64 (5,) and float64 (5,) for i_d,meas, i_q,meas, i_d,ref,
        i_q,ref [A] and omega_m [rad/s], in the kernel's ``OI_*`` order.
    """
    oidx = np.array([T.O_ID_M, T.O_IQ_M, T.O_ID_REF, T.O_IQ_REF, T.O_W_M], dtype=np.int64)
    return oidx, np.ascontiguousarray(T.OBS_SCALES[oidx], dtype=np.float64)


class HCCPolicy:
    """A harmonic current controller as a batched SB3-style policy.

    Args:
        config: which parts and gains (:mod:`baselines.gains`).
        params: the drive the gains are designed for (default: :func:`paper_preset`).
        max_voltage: the env's ``max_voltage`` [V] (action scale); default
            ``config.max_voltage`` (10 V, the env's default).
    """

    def __init__(self, config: HCCConfig, params: IEDSParams | None = None,
                 max_voltage: float | None = None):
        if max_voltage is not None:
            config = config.replace(max_voltage=float(max_voltage))
        self.config = config
        self.params = paper_preset() if params is None else params
        self.lowered = config.lower(self.params)
        self.oidx, self.oscale = observation_indices()
        self.n_obs = T.N_OBS

    @property
    def name(self) -> str:
        return self.config.name

    @property
    def max_voltage(self) -> float:
        return self.config.max_voltage

    def initial_state(self, n_envs: int = 1) -> np.ndarray:
        """Zeroed controller memory for ``n_envs`` environments, shape (n_envs, state_size)."""
        return np.zeros((n_envs, self.lowered.state_size))

    def predict(self, observation: np.ndarray, state: np.ndarray | None = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True,
                ) -> tuple[np.ndarray, np.ndarray]:
        """Normalised compensation voltage for one observation or a batch.

        :param observation: (n_obs,) or (n_envs, n_obs) env observation (normalised units).
        :param state: controller memory from the previous call, (n_envs, state_size), or None
            to start fresh (all lanes reset). Updated in place and returned.
        :param episode_start: (n_envs,) bool; True zeroes that lane's memory first.
        :param deterministic: ignored (the controller is deterministic).
        :return: ``(action, state)``: action float32 (2,) or (n_envs, 2) in [-1, 1].
        """
        obs = np.asarray(observation)
        single = obs.ndim == 1
        if single:
            obs = obs[None, :]
        if obs.ndim != 2 or obs.shape[1] != self.n_obs:
            raise ValueError(f"observation must have shape ({self.n_obs},) or (n_envs, "
                             f"{self.n_obs}); got {np.shape(observation)}")
        if obs.dtype not in (np.float32, np.float64):
            obs = obs.astype(np.float64)
        obs = np.ascontiguousarray(obs)
        n = obs.shape[0]
        if state is None:
            state = self.initial_state(n)
            ep = np.ones(n, dtype=np.bool_)
        else:
            if not (isinstance(state, np.ndarray) and state.shape == (n, self.lowered.state_size)
                    and state.dtype == np.float64 and state.flags.c_contiguous):
                raise ValueError(
                    f"state must be the array returned by the previous predict call, shape "
                    f"({n}, {self.lowered.state_size}) float64; got "
                    f"{getattr(state, 'shape', type(state))}. Pass state=None to start fresh.")
            if episode_start is None:
                ep = np.zeros(n, dtype=np.bool_)
            else:
                ep = np.ascontiguousarray(np.asarray(episode_start, dtype=np.bool_).reshape(n))
        out = np.empty((n, 2), dtype=np.float32)
        lw = self.lowered
        K.hcc_predict_batch(obs, state, ep, lw.cfg, lw.tables, lw.rules, self.oidx,
                            self.oscale, out)
        return (out[0] if single else out), state

    def __repr__(self) -> str:
        return f"HCCPolicy({self.config.name!r}, max_voltage={self.max_voltage:g} V)"


def make_policy(name: str, params: IEDSParams | None = None, max_voltage: float | None = None,
                **config_kw: Any) -> HCCPolicy:
    """A named baseline policy: ``qpmr``, ``ffhc``, ``qpmr_ffhc`` (the paper's coordinated
    strategy, calibrated), ``qpmr_ffhc_tuned`` or ``speed_resonant``."""
    return HCCPolicy(get_config(name, **config_kw), params, max_voltage)
