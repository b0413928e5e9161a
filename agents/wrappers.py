"""Residual mode: the agent learns a correction on top of a base policy (e.g. QPMR+FFHC).

Three ways to learn the compensation voltage, each keeping the action a harmonic compensation
voltage added to the current-loop outputs:

* **dq** (the default): the raw d-q voltage at the control rate, ``action_mode="dq"``,
  ``action_period=1`` (the env as registered);
* **harmonic**: d-q voltage Fourier coefficients of the orders 1, 6 and 12, synthesised at
  10 kHz inside the env from the electrical angle and updated every ``action_period`` control
  periods: ``gymnasium.make(id, action_mode="harmonic", action_period=...)``, a feature of the
  env (see ``IEDSEnv``'s Action Space), not a wrapper;
* **residual** (this module): the applied action is the base policy's action plus
  ``residual_gain`` x the agent's action, both computed from the same observation::

      a_env = clip(a_base(obs) + residual_gain * clip(a_agent, -1, 1), -1, 1)

  With the default ``residual_gain`` :data:`DEFAULT_RESIDUAL_GAIN` = 0.2 and the env's
  default ``max_voltage`` = 10 V the agent moves the voltage by at most +-2 V per axis around
  the base controller's, so a random initial agent cannot undo the base controller and
  the exploration stays near a known-good policy.

The base policy is any object with stable-baselines3's batched
``predict(observation, state=None, episode_start=None, deterministic=True) -> (action, state)``
(``baselines.policies.HCCPolicy`` for example). This package never imports ``baselines``:
the caller builds the base policy and passes it in. Its memory (``state``) is kept here and
reset where an episode starts. The base sees the env's raw observation; put
``VecNormalize`` *outside* :class:`ResidualVecEnvWrapper` so that only the agent sees the
normalised one.

With ``observe_base=True`` the agent also reads the base's action: its observation is the
env's with the base's action for that observation appended (``n_act`` more elements, in the
action's units, -1..1). A classical base with memory (a resonant term integrates the harmonic
error) carries in its action what it has learned of the drive in front of it, e.g. the
fundamental-order voltage a phase's DC error needs; a memoryless agent that sees it can adapt
its correction to the drive instead of replaying one map.

With ``action="harmonic"`` the agent's action is 12 Fourier coefficients of the orders 1, 6
and 12 (``ieds_gym.tasks.HARMONIC_ACTION_NAMES``) instead of the d-q voltage itself
(``"harmonic_6_12"``: the 8 of the orders 6 and 12, the fundamental left to the base); the
wrapper synthesises them at the observation's sampled electrical angle into the d-q residual
(``clip(sum_h c cos(h theta_e) + s sin(h theta_e), -1, 1)`` per axis, the env's own
"harmonic" synthesis, :func:`ieds_gym.tasks.harmonic_to_voltage`), every control period. A
policy whose correction is a steady harmonic then needs only constant outputs, and one that
reads the demodulated errors (``observation="features"``) can close a proportional harmonic
loop on top of the base's resonant ones.

With ``action="scale"`` the agent scales the base instead: two numbers in [-1, 1] and the
applied voltage ``clip(base x (1 + residual_gain x a), -1, 1)`` per axis, a learned gain
schedule of the classical controller. A resonant base leaves a steady residual of each
drive's own harmonic disturbance in inverse proportion to its loop gain, so a larger gain
shrinks it on every drive alike, where an added voltage helps one drive and hurts the next.

:class:`ResidualPolicy` evaluates an agent and its base as one policy (for the leaderboard).
"""

from __future__ import annotations

import copy
import math
import warnings
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from ieds_gym import tasks as T

from .policy_io import RESIDUAL_ACTIONS, RESIDUAL_HARMONIC_ORDERS, base_config_sha256

__all__ = ["DEFAULT_RESIDUAL_GAIN", "RESIDUAL_ACTIONS", "RESIDUAL_HARMONIC_ORDERS",
           "PredictPolicy", "RelativeRewardVecEnvWrapper", "ResidualActionWrapper",
           "ResidualPolicy", "ResidualVecEnvWrapper",
           "base_observation", "combine_actions", "residual_action_names", "residual_voltage",
           "with_base_action"]

#: Default scale of the agent's action in the residual mode (fraction of max_voltage).
DEFAULT_RESIDUAL_GAIN = 0.2


class PredictPolicy(Protocol):
    """Anything with stable-baselines3's ``predict`` (batched observations)."""

    def predict(self, observation: np.ndarray, state: Any = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True,
                ) -> tuple[np.ndarray, Any]: ...


def combine_actions(base: np.ndarray, residual: np.ndarray, gain: float) -> np.ndarray:
    """``clip(base + gain * clip(residual, -1, 1), -1, 1)`` as float32, shapes equal.

    Raises:
        ValueError: the shapes differ (the base policy's action does not fit the env).
    """
    b = np.asarray(base, dtype=np.float64)
    r = np.asarray(residual, dtype=np.float64)
    if b.shape != r.shape:
        raise ValueError(f"the base policy returned actions of shape {b.shape}, the agent "
                         f"{r.shape}: a residual agent needs a base policy for the same action "
                         "space (the residual mode works with action_mode='dq')")
    return np.clip(b + gain * np.clip(r, -1.0, 1.0), -1.0, 1.0).astype(np.float32)


def _check_gain(gain: float) -> float:
    if isinstance(gain, bool) or not isinstance(gain, (int, float)) \
            or not (np.isfinite(gain) and 0.0 < gain <= 1.0):
        raise ValueError(f"residual_gain = {gain!r}: allowed range (0, 1] (fraction of the "
                         "action range)")
    return float(gain)


def _check_base(base: Any) -> None:
    if not callable(getattr(base, "predict", None)):
        raise TypeError(f"base_policy must have an SB3-style predict(observation, state, "
                        f"episode_start, deterministic) method; got {type(base).__name__}")


def base_observation(base: Any, obs: np.ndarray) -> np.ndarray:
    """What the base policy reads: the first ``base.n_obs`` elements of a wider observation
    (``observation="features"`` appends its elements after the default 14, which the
    classical controllers read), else the observation itself."""
    n = getattr(base, "n_obs", None)
    if isinstance(n, int) and obs.shape[-1] > n:
        return np.ascontiguousarray(obs[..., :n])
    return obs


def _base_action(base: PredictPolicy, obs: np.ndarray, state: Any, episode_start: np.ndarray,
                 n_act: int) -> tuple[np.ndarray, Any]:
    action, state = base.predict(base_observation(base, obs), state=state,
                                 episode_start=episode_start, deterministic=True)
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (obs.shape[0], n_act):
        raise ValueError(f"the base policy returned actions of shape {a.shape} for {obs.shape[0]} "
                         f"observations; the env needs ({obs.shape[0]}, {n_act}) (the residual "
                         "mode works with action_mode='dq')")
    return a, state


def with_base_action(obs: np.ndarray, base_action: np.ndarray) -> np.ndarray:
    """The agent's observation under ``observe_base``: ``obs`` with the base's action appended
    on the last axis, float32 (the env's dtype)."""
    return np.concatenate([np.asarray(obs, np.float32),
                           np.asarray(base_action, np.float32)], axis=-1)


def _check_action(action: str) -> str:
    if action not in RESIDUAL_ACTIONS:
        raise ValueError(f"residual action = {action!r} is unknown; allowed: "
                         f"{list(RESIDUAL_ACTIONS)}")
    return action


def residual_action_names(action: str) -> tuple[str, ...]:
    """The agent's action elements under ``action``: ``("a_d", "a_q")`` for ``"dq"``,
    ``("scale_d", "scale_q")`` for ``"scale"``, else the coefficients of
    ``tasks.HARMONIC_ACTION_NAMES`` of its orders, in that order."""
    if _check_action(action) == "dq":
        return ("a_d", "a_q")
    if action == "scale":
        return ("scale_d", "scale_q")
    # HARMONIC_ACTION_NAMES: axis-major (d, then q), then order, then (cos, sin)
    n_h = len(T.HARMONIC_ORDERS)
    keep = [j for j, h in enumerate(T.HARMONIC_ORDERS) if h in RESIDUAL_HARMONIC_ORDERS[action]]
    return tuple(T.HARMONIC_ACTION_NAMES[2 * (axis * n_h + j) + trig]
                 for axis in (0, 1) for j in keep for trig in (0, 1))


#: Per harmonic residual action, where its elements sit in ``tasks.HARMONIC_ACTION_NAMES``
#: (computed once: :func:`residual_voltage` runs every control period).
_HARMONIC_INDEX: dict[str, np.ndarray] = {
    a: np.array([T.HARMONIC_ACTION_NAMES.index(n) for n in residual_action_names(a)])
    for a in RESIDUAL_HARMONIC_ORDERS}


def _agent_action_space(action: str, env_space: spaces.Box) -> spaces.Box:
    if action == "dq":
        return env_space
    if env_space.shape != (2,):
        raise ValueError(f"residual action = {action!r} needs an env with action_mode='dq' "
                         f"(2 elements); its action space is {env_space}")
    return spaces.Box(-1.0, 1.0, (len(residual_action_names(action)),), np.float32)


def residual_voltage(action: str, agent_action: np.ndarray, obs: np.ndarray,
                     base_action: np.ndarray) -> np.ndarray:
    """The agent's d-q residual (N, 2) in units of the action range, before the gain: its
    action itself (``"dq"``); its harmonic coefficients (N, n_coef) synthesised at the sampled
    electrical angle of ``obs`` (N, n_obs) (``"harmonic"``, ``"harmonic_6_12"``); or, for
    ``"scale"``, its action (clipped to [-1, 1]) times the base's action ``base_action`` (N, 2)
    per axis, so that the applied voltage is ``base x (1 + gain x a)`` (module docstring)."""
    a = np.asarray(agent_action, np.float64)
    if action == "dq":
        return a
    if action == "scale":
        return np.clip(a, -1.0, 1.0) * np.asarray(base_action, np.float64)
    index = _HARMONIC_INDEX[_check_action(action)]
    if index.size != T.N_HARMONIC_ACTION:  # the orders left out are zero
        full = np.zeros((*a.shape[:-1], T.N_HARMONIC_ACTION))
        full[..., index] = a
        a = full
    o = np.asarray(obs, np.float64)
    theta = np.arctan2(o[..., T.O_SIN1], o[..., T.O_COS1])
    return T.harmonic_to_voltage(a, theta, 1.0)


def _observe_base_space(space: spaces.Space, n_act: int) -> spaces.Box:
    if not isinstance(space, spaces.Box) or len(space.shape) != 1:
        raise TypeError(f"observe_base needs a flat Box observation space; got {space}")
    return spaces.Box(np.concatenate([space.low, -np.ones(n_act, space.dtype)]),
                      np.concatenate([space.high, np.ones(n_act, space.dtype)]),
                      dtype=space.dtype)


class ResidualActionWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """A single env whose action is a residual on top of ``base_policy`` (module docstring).

    With ``action="dq"`` (the default) the action space is the env's (``Box(-1, 1, (2,))`` for
    ``action_mode="dq"``) and the applied action is
    ``clip(a_base(obs) + residual_gain * clip(action, -1, 1), -1, 1)`` with ``obs`` the
    observation the agent acts on; the other ``action`` values change what the agent's action
    means (:func:`residual_voltage`), not the env's. ``info["base_action"]`` and
    ``info["applied_action"]`` report both parts.

    :param env: the env (its action space a ``Box``).
    :param base_policy: an object with SB3's batched ``predict``; called with one-row batches,
        its state reset at every ``reset``.
    :param residual_gain: scale of the agent's action, in (0, 1].
    :param observe_base: append the base's action to the observation (module docstring).
    :param action: the agent's action, one of :data:`RESIDUAL_ACTIONS` (module docstring).
    """

    def __init__(self, env: gym.Env, base_policy: PredictPolicy,
                 residual_gain: float = DEFAULT_RESIDUAL_GAIN, observe_base: bool = False,
                 action: str = "dq"):
        gym.utils.RecordConstructorArgs.__init__(self, base_policy=base_policy,
                                                 residual_gain=residual_gain,
                                                 observe_base=observe_base, action=action)
        super().__init__(env)
        if not isinstance(env.action_space, spaces.Box):
            raise TypeError(f"the residual mode needs a Box action space; got {env.action_space}")
        _check_base(base_policy)
        self.base_policy = base_policy
        self.residual_gain = _check_gain(residual_gain)
        self.observe_base = bool(observe_base)
        self.action = _check_action(action)
        self._n_act = int(np.prod(env.action_space.shape))
        self.action_space = _agent_action_space(self.action, env.action_space)
        if self.observe_base:
            self.observation_space = _observe_base_space(env.observation_space, self._n_act)
        self._obs: np.ndarray | None = None
        self._base: np.ndarray | None = None
        self._state: Any = None

    def _next(self, obs: Any, start: bool) -> Any:
        """Store ``obs``, run the base on it; the agent's observation."""
        self._obs = np.asarray(obs)
        base, self._state = _base_action(self.base_policy, self._obs[None], self._state,
                                         np.full(1, start), self._n_act)
        self._base = b = base[0]
        return with_base_action(obs, b) if self.observe_base else obs

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._state = None
        return self._next(obs, True), info

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self._base is None or self._obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        base = self._base
        r = residual_voltage(self.action, np.asarray(action).reshape(self.action_space.shape),
                             self._obs, base)
        applied = combine_actions(base, r, self.residual_gain)
        obs, reward, terminated, truncated, info = self.env.step(applied)
        info["base_action"] = base.astype(np.float32)
        info["applied_action"] = applied
        return self._next(obs, False), reward, terminated, truncated, info


class ResidualVecEnvWrapper(VecEnvWrapper):
    """The SB3 ``VecEnv`` version of :class:`ResidualActionWrapper`, batched over the lanes.

    The base policy is called once per step with the (N, n_obs) raw observations and its
    state; ``episode_start`` is True for every lane after ``reset`` and for the lanes that
    finished in the previous step (SB3 resets them inside ``step_wait``), so the base memory
    restarts with each episode exactly as in evaluation. Wrap ``VecNormalize`` around this
    wrapper, not inside it.

    With ``observe_base`` a finished lane's ``infos[i]["terminal_observation"]`` carries the
    base's action on that terminal observation too (computed on a copy of the base's state,
    for the value bootstrap of truncated episodes), so it means what every other observation
    means.

    :param venv: the SB3 VecEnv (e.g. :func:`agents.sb3_vec_env.make_sb3_vec_env`).
    :param base_policy: an object with SB3's batched ``predict``.
    :param residual_gain: scale of the agent's action, in (0, 1].
    :param observe_base: append the base's action to the observation (module docstring).
    :param action: the agent's action, one of :data:`RESIDUAL_ACTIONS` (module docstring).
    """

    def __init__(self, venv: VecEnv, base_policy: PredictPolicy,
                 residual_gain: float = DEFAULT_RESIDUAL_GAIN, observe_base: bool = False,
                 action: str = "dq"):
        if not isinstance(venv.action_space, spaces.Box):
            raise TypeError(f"the residual mode needs a Box action space; got "
                            f"{venv.action_space}")
        _check_base(base_policy)
        n_act = int(np.prod(venv.action_space.shape))
        super().__init__(venv, observation_space=_observe_base_space(venv.observation_space,
                                                                     n_act)
                         if observe_base else None,
                         action_space=_agent_action_space(_check_action(action),
                                                          venv.action_space))
        self.base_policy = base_policy
        self.residual_gain = _check_gain(residual_gain)
        self.observe_base = bool(observe_base)
        self.action = action
        self._n_act = n_act
        self._obs: np.ndarray | None = None
        self._base: np.ndarray | None = None
        self._state: Any = None
        self._applied: np.ndarray | None = None

    def _next(self, obs: Any, start: np.ndarray) -> Any:
        """Run the base on the new observations; the agent's observations."""
        self._obs = np.asarray(obs)
        self._base, self._state = _base_action(self.base_policy, self._obs, self._state,
                                               start, self._n_act)
        return with_base_action(obs, self._base) if self.observe_base else obs

    def reset(self) -> VecEnvObs:
        obs = self.venv.reset()
        self._state = None
        return self._next(obs, np.ones(self.num_envs, bool))

    def step_async(self, actions: np.ndarray) -> None:
        if self._base is None or self._obs is None:
            raise RuntimeError("call reset() before step()")
        r = residual_voltage(self.action, np.asarray(actions), self._obs, self._base)
        self._applied = combine_actions(self._base, r, self.residual_gain)
        self.venv.step_async(self._applied)

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        done = np.asarray(dones, bool).copy()
        if self.observe_base and done.any():
            last = np.array(obs, copy=True)
            for i in np.flatnonzero(done):
                last[i] = infos[i]["terminal_observation"]
            a_last, _ = _base_action(self.base_policy, last, copy.deepcopy(self._state),
                                     np.zeros(self.num_envs, bool), self._n_act)
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = with_base_action(last[i], a_last[i])
        return self._next(obs, done), rewards, dones, infos


class RelativeRewardVecEnvWrapper(VecEnvWrapper):
    """Each lane's reward relative to its own level: a reward normalised per drive.

    The ripple terms are squares of physical deviations, so a drive at 4000 rpm and 30 N·m,
    whose bearing force is mostly the uncontrollable mesh content (20 N), weighs a hundred
    times a perturbed drive at 1000 rpm (1.6 N) in the return, and ``VecNormalize``'s single
    scale cannot tell them apart. This wrapper divides lane i's reward by a level of its own
    ``|reward|`` in the current episode, so that every drive's return measures its *relative*
    improvement::

        r'_t = r_t / (min(L_{t-1}, cap) + eps)^power      (L_{-1} = |r_0|)

    ``mode`` picks the level ``L``, from the running mean
    ``m_t = m_{t-1} + (|r_t| - m_{t-1}) / min(n_t, window)`` (``n_t``: steps so far in the
    episode; the plain mean over the first ``window`` steps):

    * ``"mean"``: ``L = m``. A load shock raises the level with the force, so the shock's
      steps count about as much as the quiet ones.
    * ``"floor"``: ``L`` = the lowest ``m`` of the episode once ``window`` steps have passed
      (``m`` itself before): the drive's quiet level. Within an episode the reward keeps its
      absolute shape (a shock weighs what it weighs in the raw reward); across drives it is
      normalised.

    ``power`` in (0, 1] sets how far: 1 makes every drive count by its relative improvement,
    0.5 halfway between that and the raw reward (in the logarithm of the weights).

    ``cap`` > 0 bounds the level from above: drives louder than it keep the raw reward's
    weights among themselves (divided by one constant), only the quieter ones are raised to
    their relative scale; 0 means no cap.

    Over the PPO horizon (``1 / (1 - gamma)`` steps, shorter than ``window``) the level is
    nearly constant, so the advantage ranks actions as the raw reward does, with a per-drive
    scale. Training only: evaluation reads physical metrics, never the reward. Put it inside
    ``VecMonitor`` / ``VecNormalize`` (the monitor then reports the relative return).

    :param venv: the SB3 VecEnv.
    :param window: steps of the running mean, >= 1.
    :param mode: "mean" or "floor".
    :param power: exponent of the level, in (0, 1].
    :param cap: upper bound of the level, >= 0 (0: none).
    :param epsilon: added to the level, > 0.
    """

    MODES = ("mean", "floor")

    def __init__(self, venv: VecEnv, window: int, mode: str = "mean", power: float = 1.0,
                 cap: float = 0.0, epsilon: float = 1e-8):
        if not (isinstance(window, int | np.integer) and window >= 1):
            raise ValueError(f"window = {window!r} is not allowed; allowed: an integer >= 1")
        if mode not in self.MODES:
            raise ValueError(f"mode = {mode!r} is not allowed; allowed: {list(self.MODES)}")
        if not (0 < power <= 1):
            raise ValueError(f"power = {power!r} is not allowed; allowed: (0, 1]")
        if not (cap >= 0 and math.isfinite(cap)):
            raise ValueError(f"cap = {cap!r} is not allowed; allowed: a finite number >= 0")
        if not (epsilon > 0):
            raise ValueError(f"epsilon = {epsilon!r} is not allowed; allowed: > 0")
        super().__init__(venv)
        self.cap = float(cap) if cap > 0 else math.inf
        self.window = int(window)
        self.mode = mode
        self.power = float(power)
        self.epsilon = float(epsilon)
        self._mean = np.zeros(venv.num_envs)
        self._level = np.zeros(venv.num_envs)
        self._n = np.zeros(venv.num_envs, np.int64)

    def reset(self) -> VecEnvObs:
        self._mean[:] = 0.0
        self._level[:] = 0.0
        self._n[:] = 0
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        r = np.asarray(rewards, np.float64)
        mag = np.abs(r)
        first = self._n == 0
        level = np.minimum(np.where(first, mag, self._level), self.cap)
        out = r / (level + self.epsilon) ** self.power
        prev = np.where(first, mag, self._mean)
        self._n += 1
        self._mean = prev + (mag - prev) / np.minimum(self._n, self.window)
        if self.mode == "mean":
            self._level = self._mean.copy()
        else:
            self._level = np.where(self._n <= self.window, self._mean,
                                   np.minimum(self._level, self._mean))
        done = np.asarray(dones, bool)
        self._mean[done] = 0.0
        self._level[done] = 0.0
        self._n[done] = 0
        return obs, out.astype(np.float32), dones, infos


class ResidualPolicy:
    """An agent and its base policy evaluated as one SB3-style policy.

    ``predict`` returns ``clip(a_base(obs) + residual_gain * clip(a_agent(obs), -1, 1), -1, 1)``;
    both see the same raw observation (the agent normalises it itself, as
    :class:`agents.policy_io.AgentPolicy` does). The state is the pair
    ``(agent_state, base_state)``; ``episode_start`` is passed to both. With ``observe_base``
    the agent reads the observation with the base's action appended (module docstring).

    :param agent: the trained residual agent (an object with SB3's ``predict`` on raw
        observations, e.g. :func:`agents.policy_io.load_policy`).
    :param base: the base policy it was trained on (the caller builds it, e.g.
        ``baselines.policies.make_policy("qpmr_ffhc")``).
    :param residual_gain: the gain it was trained with (default: the agent's
        ``residual_gain`` attribute when it has one, else :data:`DEFAULT_RESIDUAL_GAIN`).
    :param observe_base: whether the agent was trained reading the base's action (default:
        the agent's ``residual_observe_base`` attribute when it has one, else False).
    :param action: the agent's action, one of :data:`RESIDUAL_ACTIONS` (default: the agent's
        ``residual_action`` attribute when it has one, else ``"dq"``).
    """

    def __init__(self, agent: PredictPolicy, base: PredictPolicy,
                 residual_gain: float | None = None, observe_base: bool | None = None,
                 action: str | None = None):
        _check_base(agent)
        _check_base(base)
        self.agent = agent
        self.base = base
        if residual_gain is None:
            residual_gain = getattr(agent, "residual_gain", None) or DEFAULT_RESIDUAL_GAIN
        self.residual_gain = _check_gain(residual_gain)
        if observe_base is None:
            observe_base = bool(getattr(agent, "residual_observe_base", False))
        self.observe_base = bool(observe_base)
        self.action = _check_action(action or getattr(agent, "residual_action", None) or "dq")
        trained = getattr(agent, "residual_base_config_sha256", None)
        now = None if trained is None else base_config_sha256(base)
        if now is not None and now != trained:
            warnings.warn(
                f"the base policy {getattr(base, 'name', type(base).__name__)!r} is not "
                f"configured as when this agent was trained (configuration sha256 "
                f"{trained[:12]} then, {now[:12]} now): its actions, and its results, will "
                "differ from the training-time evaluation", UserWarning, stacklevel=2)

    @property
    def name(self) -> str:
        return f"{getattr(self.agent, 'name', 'agent')}+{getattr(self.base, 'name', 'base')}"

    def predict(self, observation: np.ndarray, state: tuple[Any, Any] | None = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True,
                ) -> tuple[np.ndarray, tuple[Any, Any]]:
        """Action for one observation (n_obs,) or a batch (n, n_obs); float32, same batch."""
        obs = np.asarray(observation)
        single = obs.ndim == 1
        batch = obs[None] if single else obs
        if state is None:
            s_agent, s_base = None, None
        else:
            s_agent, s_base = state
        start = None if episode_start is None else \
            np.asarray(episode_start, bool).reshape(batch.shape[0])
        a_base, s_base = self.base.predict(base_observation(self.base, batch), state=s_base,
                                           episode_start=start, deterministic=True)
        a_base = np.asarray(a_base).reshape(batch.shape[0], -1)
        seen = with_base_action(batch, a_base) if self.observe_base else batch
        a_agent, s_agent = self.agent.predict(seen, state=s_agent, episode_start=start,
                                              deterministic=deterministic)
        a_agent = np.asarray(a_agent).reshape(batch.shape[0], -1)
        a = combine_actions(a_base, residual_voltage(self.action, a_agent, batch, a_base),
                            self.residual_gain)
        return (a[0] if single else a), (s_agent, s_base)

    def __repr__(self) -> str:
        extra = (", observe_base=True" if self.observe_base else "") + \
            (f", action={self.action!r}" if self.action != "dq" else "")
        return (f"ResidualPolicy({self.agent!r}, {self.base!r}, gain={self.residual_gain:g}"
                f"{extra})")
