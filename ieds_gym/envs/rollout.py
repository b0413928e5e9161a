"""The one rollout: any policy, closed loop on :class:`IEDSVectorEnv`, one lane per seed.

Every closed-loop run of the project goes through :func:`rollout`: the leaderboard, ``ieds-gym
evaluate``, ``ieds-gym simulate --controller``, the baseline ablation and tuning (a sweep is one
rollout whose lanes are the candidates, :class:`PolicyPerLane`) and the benchmarks. A policy is
any object with stable-baselines3's batched
``predict(observation, state=None, episode_start=None, deterministic=True) -> (action, state)``;
it is called once per agent step for all lanes, deterministically, with ``episode_start`` True
on the first step only. The lanes are bit-identical to single envs seeded like them
(``tests/test_vector_env.py``).

The records are what the physics computed, every control period (``layout.R_*`` columns); the
metrics come from them (:mod:`ieds_gym.analysis.metrics`), never from the reward.
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..physics import layout as L
from .vector import IEDSVectorEnv

__all__ = ["PREDICT_SIGNATURE", "PolicyError", "PolicyPerLane", "Rollout", "ZeroPolicy",
           "bind_env", "check_predict", "rollout"]


class PolicyError(ValueError):
    """A policy broke the interface (wrong action shape, non-finite actions, no predict)."""


class ZeroPolicy:
    """No compensation: zero actions of the env's shape (the plain drive, the leaderboard's
    zero).
    """

    def __init__(self, action_dim: int = 2):
        self.action_dim = action_dim

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Zeros of shape ``(n_envs, action_dim)`` (or ``(action_dim,)`` for one observation)."""
        obs = np.asarray(observation)
        n = obs.shape[0] if obs.ndim == 2 else 1
        a = np.zeros((n, self.action_dim), np.float32)
        return (a if obs.ndim == 2 else a[0]), state


class PolicyPerLane:
    """Several policies side by side, policy i on lane i (a sweep run as one rollout).

    Args:
        policies: one policy per lane, each with the batched ``predict``.
    """

    def __init__(self, policies: Sequence[Any]):
        if len(policies) == 0:
            raise ValueError("policies must hold at least one policy; got none")
        self.policies = list(policies)

    def predict(self, observation: np.ndarray, state: list[Any] | None = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True,
                ) -> tuple[np.ndarray, list[Any]]:
        """Actions (n_lanes, n_action): policy i's action for observation row i."""
        obs = np.asarray(observation)
        n = len(self.policies)
        if obs.ndim != 2 or obs.shape[0] != n:
            raise ValueError(f"observation must have shape ({n}, n_obs), one row per policy; "
                             f"got {obs.shape}")
        states = [None] * n if state is None else state
        ep = np.ones(n, bool) if episode_start is None else np.asarray(episode_start, bool)
        acts = []
        for i, pol in enumerate(self.policies):
            a, states[i] = pol.predict(obs[i:i + 1], states[i], episode_start=ep[i:i + 1],
                                       deterministic=deterministic)
            acts.append(np.asarray(a, dtype=np.float32).reshape(1, -1))
        return np.concatenate(acts), states


@dataclass(frozen=True)
class Rollout:
    """The records of a rollout, one entry per lane.

    Attributes:
        records: per lane, the (n_i, layout.N_REC) records of every control period of the
            episode, up to its end or up to the failure (finite rows only), SI units.
        status: (n_lanes,) int64, ``layout.ST_OK`` or the kernel status that ended the lane.
        wall_s: wall time of the stepping loop, s.
    """

    records: list[np.ndarray]
    status: np.ndarray
    wall_s: float

    @property
    def diverged(self) -> np.ndarray:
        """(n_lanes,) bool: the lane ended in a physical failure."""
        return self.status != L.ST_OK

    @property
    def reasons(self) -> list[str | None]:
        """Per lane, ``layout.STATUS_TEXT`` of the failure, or None."""
        return [None if s == L.ST_OK else L.STATUS_TEXT[int(s)] for s in self.status]


#: The call the evaluator makes (stable-baselines3's ``predict``).
PREDICT_SIGNATURE = ("predict(self, observation, state=None, episode_start=None, "
                     "deterministic=True) -> (action, state)")


def check_predict(policy: Any, name: str) -> None:
    """Refuse, with the expected signature, a ``predict`` that cannot take SB3's call.

    Raises:
        PolicyError: no ``predict``, or one whose parameters do not accept
            ``predict(observation, state=..., episode_start=..., deterministic=...)``.
    """
    predict = getattr(policy, "predict", None)
    if not callable(predict):
        raise PolicyError(f"policy {name!r} ({type(policy).__name__}) has no predict method; "
                          f"expected {PREDICT_SIGNATURE}")
    try:
        sig = inspect.signature(predict)
    except (TypeError, ValueError):  # a builtin without a signature: let the call decide
        return
    try:
        sig.bind(None, state=None, episode_start=None, deterministic=True)
    except TypeError as e:
        raise PolicyError(f"policy {name!r}: {type(policy).__name__}.predict{sig} cannot take "
                          f"the evaluator's call ({e}); expected {PREDICT_SIGNATURE}, as in "
                          "stable-baselines3") from None


def bind_env(policy: Any, name: str, config: Any) -> None:
    """Check ``predict`` (:func:`check_predict`) and hand the policy the env configuration.

    A policy that defines ``set_env_config(config)`` receives the env's
    :class:`~ieds_gym.envs.config.EnvConfig` (``max_voltage``, ``action_mode``,
    ``action_period``, ``control_period``, ``scenario``, ``params``, ...) once, before its
    first ``predict``; it may raise ``ValueError`` to refuse a configuration it was not written
    for (a controller tuned for 10 V under a 2 V env), rather than run wrong quietly.

    Raises:
        PolicyError: a bad ``predict``, or ``set_env_config`` refused the configuration.
    """
    check_predict(policy, name)
    hook = getattr(policy, "set_env_config", None)
    if callable(hook):
        try:
            hook(config)
        except (ValueError, TypeError, KeyError) as e:
            raise PolicyError(f"policy {name!r} refuses this env configuration "
                              f"(max_voltage = {config.max_voltage} V, action_mode = "
                              f"{config.action_mode!r}, action_period = "
                              f"{config.action_period}): {e}") from e


def _check_action(name: str, act: Any, n: int, dim: int) -> np.ndarray:
    a = np.asarray(act, dtype=np.float32)
    if a.shape != (n, dim):
        raise PolicyError(f"policy {name!r} returned an action of shape {a.shape}; the "
                          f"env expects ({n}, {dim}) for {n} lanes (action space "
                          f"Box(-1, 1, ({dim},)))")
    if not np.all(np.isfinite(a)):
        raise PolicyError(f"policy {name!r} returned non-finite actions")
    return a


def rollout(policy: Any, env_kwargs: Mapping[str, Any] | None, seeds: Sequence[int], *,
            n_steps: int | None = None, name: str | None = None,
            progress: bool = False) -> Rollout:
    """Run ``policy`` closed loop, one lane per seed, for one episode; return the records.

    Args:
        policy: an object with the batched SB3 ``predict``; it sees (n_lanes, n_obs) float32
            observations (n_obs = 14 by default; ``observation="features"`` and
            ``action_mode="harmonic_incremental"`` append elements,
            ``tasks.observation_layout``) and returns (n_lanes, n_action) actions in [-1, 1].
        env_kwargs: arguments of :class:`~ieds_gym.envs.IEDSEnv` (scenario, episode_duration,
            action_period, action_mode, observation, max_voltage, domain_randomization, dt,
            ...);
            ``record_periods`` is always on.
        seeds: one reset seed per lane (what the lane's randomisation draws).
        n_steps: agent steps to run (default: the episode, ``episode_duration``).
        name: the policy's name in error messages (default its class name).
        progress: show a progress bar over the agent steps.

    Returns:
        :class:`Rollout`: per-lane records and status.

    Raises:
        PolicyError: ``policy`` has no ``predict`` or returns actions of the wrong shape or
            non-finite actions.
        ValueError: bad env arguments or seeds (the env's own errors).
    """
    name = name or type(policy).__name__
    check_predict(policy, name)
    seeds = [int(s) for s in seeds]
    n = len(seeds)
    if n == 0:
        raise ValueError("seeds must hold at least one seed (one lane each); got none")
    kwargs = {**(env_kwargs or {}), "record_periods": True}
    venv = IEDSVectorEnv(num_envs=n, autoreset_mode="Disabled", max_episode_steps=n_steps,
                         **kwargs)
    bind_env(policy, name, venv.config)  # set_env_config(config), where the policy has it
    dim = int(venv.config.n_action)
    ap = venv.config.action_period
    steps = venv.max_episode_steps
    rec = np.empty((n, steps * ap, L.N_REC))
    status = np.full(n, L.ST_OK, np.int64)
    alive = np.ones(n, bool)
    lengths = np.zeros(n, np.int64)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=steps, unit="step", desc=f"{name}", leave=False)
    wall0 = time.perf_counter()
    obs, _ = venv.reset(seed=seeds)
    state = None
    start = np.ones(n, bool)
    for k in range(steps):
        try:
            act, state = policy.predict(obs, state=state, episode_start=start,
                                        deterministic=True)
            a = _check_action(name, act, n, dim)
        except PolicyError as e:
            raise PolicyError(f"{e} at agent step {k} of {steps}") from None
        except Exception as e:  # the policy's own fault: the leaderboard marks the cell failed
            raise PolicyError(f"policy {name!r} raised {type(e).__name__}: {e} at agent step "
                              f"{k} of {steps}") from e
        obs, _, term, trunc, info = venv.step(a)
        start = np.zeros(n, bool)
        rec[:, k * ap:(k + 1) * ap] = info["records"]
        lengths[alive] += ap
        for i in np.flatnonzero(term & alive):
            status[i] = info["status"][i]
            alive[i] = False
        if bar is not None and k % 100 == 0:
            bar.update(min(100, steps - k))
        if not alive.any() or np.all(trunc | ~alive):
            break
    wall = time.perf_counter() - wall0
    if bar is not None:
        bar.close()
    venv.close()
    out = []
    for i in range(n):
        ri = rec[i, :lengths[i]]
        out.append(ri[np.all(np.isfinite(ri), axis=1)])
    return Rollout(out, status, wall)
