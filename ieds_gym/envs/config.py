"""The env's arguments: the one list of them with their defaults, and their validation.

:class:`EnvArgs` is the list (name, type, default) of the ``gymnasium.make`` arguments of
:class:`~ieds_gym.envs.drive_env.IEDSEnv` and :class:`~ieds_gym.envs.vector.IEDSVectorEnv`;
both take ``**kwargs`` and show these arguments through a ``__signature__`` built from it
(:func:`env_signature`), so there is no second copy of the signature to keep in step.
:class:`EnvConfig` is their validated form with the derived quantities.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from .. import tasks as T
from ..physics import layout as L
from ..physics.params import IEDSParams, Lowered, get_preset
from ..physics.simulator import check_dt, check_operating_point
from ..tasks.scenarios import (
    RANDOM_SPEED_RPM,
    RANDOM_TORQUE_NM,
    SCENARIOS,
    LoadStepRandomization,
    Randomization,
    Scenario,
    get_scenario,
)
from . import _kernels as K

#: Named scenarios accepted by ``scenario`` (or pass a :class:`~ieds_gym.tasks.scenarios.Scenario`).
SCENARIO_NAMES: tuple[str, ...] = (*sorted(SCENARIOS), "random")
RENDER_MODES: tuple[str, ...] = ("rgb_array",)
#: Scenario used as the template of scenario="random" (paper preset, 0.2 s pre-roll).
RANDOM_TEMPLATE = Scenario("random", description="operating point drawn uniformly over "
                           f"{RANDOM_SPEED_RPM} rpm x {RANDOM_TORQUE_NM} N·m")


@dataclass(frozen=True)
class EnvArgs:
    """The arguments of the env and their defaults (meaning, units: ``IEDSEnv``'s Arguments)."""

    reward_mode: str = "torque_ripple"
    scenario: str | Scenario = "condition1"
    episode_duration: float = 0.5
    action_period: int = 1
    action_mode: str = "dq"
    observation: str = "default"
    max_voltage: float = 10.0
    increment_scale: float = T.INCREMENT_SCALE
    reward_weights: Mapping[str, float] | None = None
    params: str | IEDSParams | Mapping[str, float] | None = None
    domain_randomization: bool | Randomization = False
    load_steps: bool | LoadStepRandomization = False
    bearing_directions: str = "z"
    dt: float = 10e-6
    render_mode: str | None = None
    record_periods: bool = False
    integrator: str = "multirate"


_R = TypeVar("_R", Randomization, LoadStepRandomization)

#: The argument names, in order.
ENV_ARGS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(EnvArgs))
DEFAULTS = EnvArgs()


def env_signature(*leading: inspect.Parameter) -> inspect.Signature:
    """``(self, *leading, *, <EnvArgs fields with defaults>)``: the env's ``__signature__``."""
    kw = [inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=f.default,
                            annotation=f.type) for f in dataclasses.fields(EnvArgs)]
    self_ = inspect.Parameter("self", inspect.Parameter.POSITIONAL_OR_KEYWORD)
    return inspect.Signature([self_, *leading, *kw])


def unexpected_argument(owner: str, kwargs: Mapping[str, Any],
                        allowed: tuple[str, ...] = ENV_ARGS) -> TypeError | None:
    """Python's own ``TypeError`` for an unknown keyword, followed by the allowed names."""
    unknown = [k for k in kwargs if k not in allowed]
    if not unknown:
        return None
    also = f" (and {unknown[1:]})" if len(unknown) > 1 else ""
    return TypeError(f"{owner}.__init__() got an unexpected keyword argument {unknown[0]!r}"
                     f"{also}; allowed: {list(allowed)}")


def _ranges(name: str, value: Any, cls: type[_R]) -> _R | None:
    """A bool-or-ranges argument: True -> ``cls()`` (its default ranges), False -> None."""
    if value is True:
        return cls()
    if value is False:
        return None
    if isinstance(value, cls):
        return value
    raise ValueError(f"{name} = {value!r}: allowed: True, False or a "
                     f"{cls.__module__}.{cls.__qualname__}")


def max_episode_steps(episode_duration: float = DEFAULTS.episode_duration,
                      action_period: int = DEFAULTS.action_period,
                      control_period: float = 1e-4) -> int:
    """Agent steps in an episode: episode_duration / (action_period x control_period).

    The env truncates its episodes at this step itself (the ids register no fixed TimeLimit).

    Raises:
        ValueError: the duration is not a whole number of agent steps (nothing is rounded).
    """
    if not (isinstance(episode_duration, (int, float)) and not isinstance(episode_duration, bool)
            and math.isfinite(episode_duration) and episode_duration > 0):
        raise ValueError(f"episode_duration = {episode_duration!r} s: allowed range (0, inf) s")
    step = action_period * control_period
    ratio = episode_duration / step
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * max(ratio, 1.0):
        lo, hi = max(math.floor(ratio), 1) * step, max(math.ceil(ratio), 1) * step
        raise ValueError(
            f"episode_duration = {episode_duration!r} s is not a whole number of agent steps of "
            f"action_period x T_s = {step:.6g} s; allowed: multiples of {step:.6g} s, e.g. "
            f"{lo:.6g} or {hi:.6g} s")
    return int(n)


@dataclass(frozen=True)
class EnvConfig:
    """The validated arguments of the envs, with the quantities derived from them.

    Shared by :class:`~ieds_gym.envs.drive_env.IEDSEnv` and
    :class:`~ieds_gym.envs.vector.IEDSVectorEnv`.
    Build it with :meth:`from_kwargs`; see ``IEDSEnv`` for the meaning of each field.
    """

    reward_mode: str
    scenario: Scenario  # RANDOM_TEMPLATE when scenario_name == "random"
    scenario_name: str
    episode_duration: float
    action_period: int
    action_mode: str  # tasks.ACTION_MODES
    observation: str  # tasks.OBSERVATIONS
    max_voltage: float
    increment_scale: float  # harmonic_incremental: coefficient change per unit action
    reward_weights: Mapping[str, float]
    params: IEDSParams  # the drive before domain randomisation
    randomization: Randomization | None
    load_steps: LoadStepRandomization | None  # the random load step drawn at reset, if any
    bearing_directions: str
    dt: float
    render_mode: str | None
    record_periods: bool
    control_period: float  # T_s, s
    n_substeps: int  # dt per control period
    n_steps: int  # agent steps per episode
    n_preroll: int  # control periods pre-rolled at reset
    integrator: str  # layout.INTEGRATORS

    @property
    def n_action(self) -> int:
        """Action length: 2 ("dq") or 12 ("harmonic", "harmonic_incremental")."""
        return T.N_ACTION[self.action_mode]

    @property
    def kernel_mode(self) -> int:
        """The kernel's action mode (``_kernels.MODE_DQ``, ``MODE_HARMONIC``,
        ``MODE_HARMONIC_INCREMENTAL``).
        """
        return K.ACTION_MODE_CODES[self.action_mode]

    @property
    def obs_layout(self) -> T.ObservationLayout:
        """Names, units, scales and bounds of the observation (``tasks.observation_layout``)."""
        return T.observation_layout(self.observation, self.action_mode)

    @property
    def features(self) -> bool:
        """observation="features": the kernel keeps the demodulated error features."""
        return self.observation == "features"

    @property
    def n_buffer_rows(self) -> int:
        """Rows of the lane's circular buffers: the moving means, plus the feature products."""
        return K.N_CH + (T.N_FEATURES if self.features else 0)

    @property
    def random_operating_point(self) -> bool:
        """scenario="random": the operating point is drawn at every reset."""
        return self.scenario_name == "random"

    @property
    def deterministic(self) -> bool:
        """No draw before the pre-roll at reset: the pre-rolled start can be cached.

        A random load step (``load_steps``) starts inside the episode, after the pre-roll, so
        it is drawn on top of the cached start.
        """
        return self.randomization is None and not self.random_operating_point

    @classmethod
    def from_kwargs(cls, *, owner: str = "IEDSEnv", **kwargs: Any) -> EnvConfig:
        """Validate every argument; errors name the argument, its value and what is allowed.

        Args:
            owner: the class named in errors.
            **kwargs: the fields of :class:`EnvArgs`.

        Raises:
            TypeError: an unknown argument name, in Python's own wording followed by the
                allowed names.
            ValueError: a bad value (ParameterError, a ValueError, for physical parameters).
        """
        err = unexpected_argument(owner, kwargs)
        if err is not None:
            raise err
        return cls.from_args(EnvArgs(**kwargs))

    @classmethod
    def from_args(cls, args: EnvArgs) -> EnvConfig:
        """Validate :class:`EnvArgs` (see :meth:`from_kwargs`)."""
        (reward_mode, scenario, episode_duration, action_period, action_mode, observation,
         max_voltage, increment_scale, reward_weights, params, domain_randomization,
         load_steps, bearing_directions, dt, render_mode, record_periods,
         integrator) = (getattr(args, n) for n in ENV_ARGS)  # (shallow)
        if reward_mode not in T.REWARD_MODES:
            raise ValueError(f"reward_mode = {reward_mode!r} is unknown; allowed: "
                             f"{list(T.REWARD_MODES)}")
        # scenario
        if isinstance(scenario, Scenario):
            sc, name = scenario, scenario.name
        elif isinstance(scenario, str) and scenario in SCENARIO_NAMES:
            name = scenario
            sc = RANDOM_TEMPLATE if scenario == "random" else get_scenario(scenario)
        else:
            raise ValueError(f"scenario = {scenario!r} is unknown; allowed: "
                             f"{list(SCENARIO_NAMES)} or a ieds_gym.scenarios.Scenario")
        # drive parameters: base preset (or object), the scenario's overrides, the user's
        if params is None:
            prm = sc.params()
        elif isinstance(params, str):
            prm = get_preset(params).with_overrides(dict(sc.overrides))
        elif isinstance(params, IEDSParams):
            prm = params.with_overrides(dict(sc.overrides))
        elif isinstance(params, Mapping):
            prm = sc.params().with_overrides(dict(params))
        else:
            raise ValueError(f"params = {params!r}: allowed: None, a preset name, an IEDSParams "
                             "or a dict of dotted overrides such as {'sensor.offset_a': 2.0}")
        # time steps
        if isinstance(dt, bool) or not isinstance(dt, (int, float)):
            raise ValueError(f"dt = {dt!r} s: must be a positive number of seconds")
        n_sub = check_dt(prm, float(dt))  # divides T_s, inside RK4's stability region
        if integrator not in L.INTEGRATORS:
            raise ValueError(f"integrator = {integrator!r} is unknown; allowed: "
                             f"{list(L.INTEGRATORS)}")
        ts = prm.control.T_s
        if isinstance(action_period, bool) or not isinstance(action_period, (int, np.integer)) \
                or not 1 <= int(action_period) <= 100_000:
            raise ValueError(f"action_period = {action_period!r} control periods: allowed: an "
                             "integer in [1, 100000]")
        action_period = int(action_period)
        n_steps = max_episode_steps(episode_duration, action_period, ts)
        n_pre = sc.settle / ts
        if round(n_pre) < 1 or abs(n_pre - round(n_pre)) > 1e-9 * n_pre:
            raise ValueError(f"scenario.settle = {sc.settle!r} s is the pre-roll at reset: "
                             f"allowed: a whole number >= 1 of control periods T_s = {ts} s")
        # action
        if not isinstance(action_mode, str) or action_mode not in T.ACTION_MODES:
            raise ValueError(f"action_mode = {action_mode!r} is unknown; allowed: "
                             f"{list(T.ACTION_MODES)}")
        u_max = prm.inverter.u_max
        if isinstance(max_voltage, bool) or not isinstance(max_voltage, (int, float)) \
                or not (math.isfinite(max_voltage) and 0.0 < max_voltage <= u_max):
            raise ValueError(f"max_voltage = {max_voltage!r} V is outside the allowed range "
                             f"(0, {u_max:.4g}] V (the inverter's linear range U_dc/sqrt3)")
        if isinstance(increment_scale, bool) or not isinstance(increment_scale, (int, float)) \
                or not (math.isfinite(increment_scale) and 0.0 < increment_scale <= 1.0):
            raise ValueError(f"increment_scale = {increment_scale!r} is outside the allowed "
                             "range (0, 1] (the largest coefficient change per agent step of "
                             "action_mode='harmonic_incremental', in units of max_voltage)")
        # observation
        if not isinstance(observation, str) or observation not in T.OBSERVATIONS:
            raise ValueError(f"observation = {observation!r} is unknown; allowed: "
                             f"{list(T.OBSERVATIONS)}")
        # reward
        weights = dict(T.DEFAULT_REWARD_WEIGHTS[reward_mode])
        if reward_weights is not None:
            if not isinstance(reward_weights, Mapping):
                raise ValueError(f"reward_weights = {reward_weights!r}: must be a dict of term "
                                 f"-> weight with terms from {list(T.REWARD_TERMS)}")
            for term, wt in reward_weights.items():
                if term not in T.REWARD_TERMS:
                    raise ValueError(f"reward_weights has unknown term {term!r}; allowed: "
                                     f"{list(T.REWARD_TERMS)}")
                if isinstance(wt, bool) or not isinstance(wt, (int, float)) \
                        or not (math.isfinite(wt) and wt >= 0):
                    raise ValueError(f"reward_weights[{term!r}] = {wt!r}: allowed range "
                                     "[0, inf)")
                weights[term] = float(wt)
        T.bearing_channel_weights(bearing_directions)  # validates
        # randomisation
        rnd = _ranges("domain_randomization", domain_randomization, Randomization)
        if rnd is not None:  # every name must exist: one trial draw at the range midpoints
            prm.with_overrides({k: 0.5 * (lo + hi) for k, (lo, hi) in rnd.ranges.items()})
        steps = _ranges("load_steps", load_steps, LoadStepRandomization)
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode = {render_mode!r} is not supported; allowed: "
                             f"{[None, *RENDER_MODES]}")
        if not isinstance(record_periods, bool):
            raise ValueError(f"record_periods = {record_periods!r}: allowed: True or False")
        if name != "random":
            check_operating_point(prm, sc.speed_rpm, sc.torque_nm)
        return cls(reward_mode=reward_mode, scenario=sc, scenario_name=name,
                   episode_duration=float(episode_duration), action_period=action_period,
                   action_mode=action_mode, observation=observation,
                   max_voltage=float(max_voltage), increment_scale=float(increment_scale),
                   reward_weights=weights, params=prm, randomization=rnd, load_steps=steps,
                   bearing_directions=bearing_directions, dt=float(dt),
                   render_mode=render_mode, record_periods=record_periods, control_period=ts,
                   n_substeps=n_sub, n_steps=n_steps, n_preroll=int(round(n_pre)),
                   integrator=integrator)

    def constants(self, low: Lowered) -> tuple[np.ndarray, np.ndarray]:
        """Lane constants ``(k (N_CONST,) float64, ki (N_ICONST,) int64)`` for the lowered
        parameters ``low`` (``IEDSParams.lower``).
        """
        k = K.CONST.zeros()
        k[K.K_P:K.K_P + L.N_PARAMS] = low.p
        k[K.K_VMAX] = self.max_voltage
        w = self.reward_weights
        k[K.K_W_TR], k[K.K_W_BF] = w["torque_ripple"], w["bearing_force"]
        k[K.K_W_AE], k[K.K_W_FAIL] = w["action_effort"], w["failure"]
        k[K.K_BFW:K.K_BFW + 9] = T.bearing_channel_weights(self.bearing_directions)
        k[K.K_INC] = self.increment_scale
        ki = K.ICONST.zeros()
        ki[K.IK_IP:K.IK_IP + L.N_IPARAMS] = low.ip
        lay = self.obs_layout
        ki[K.IK_FEATURES] = -1 if lay.features is None else lay.features
        ki[K.IK_OBS_COEF] = -1 if lay.coefficients is None else lay.coefficients
        return k, ki

__all__ = ["DEFAULTS", "ENV_ARGS", "RENDER_MODES", "SCENARIO_NAMES", "EnvArgs", "EnvConfig",
           "env_signature", "max_episode_steps", "unexpected_argument"]
