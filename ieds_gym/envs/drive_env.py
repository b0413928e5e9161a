"""The Gymnasium environment: one integrated electric drive, the action is the harmonic
compensation voltage added to the current-loop outputs.

:class:`EnvConfig` validates the ``gymnasium.make`` arguments once; :func:`setup_lane` draws an
episode's drive and operating point and builds its start state; both are shared with the batched
:class:`~ieds_gym.envs.vector.IEDSVectorEnv`, so a lane of the batch and this env run the same
Python and the same kernel (:mod:`ieds_gym.envs._kernels`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .. import tasks as T
from ..physics import layout as L
from ..physics.integrate import WORK_SHAPE
from ..physics.params import IEDSParams, ParameterError, get_preset
from ..physics.simulator import DivergenceError, Simulator, check_operating_point
from ..tasks.scenarios import (
    RANDOM_SPEED_RPM,
    RANDOM_TORQUE_NM,
    SCENARIOS,
    Randomization,
    Scenario,
    get_scenario,
)
from . import _kernels as K

#: Named scenarios accepted by ``scenario`` (or pass a :class:`~ieds_gym.scenarios.Scenario`).
SCENARIO_NAMES: tuple[str, ...] = (*sorted(SCENARIOS), "random")
RENDER_MODES: tuple[str, ...] = ("rgb_array",)
#: Defaults of the registered ids (max_episode_steps = 0.5 s / (1 x 100 us) = 5000).
DEFAULT_EPISODE_DURATION = 0.5
DEFAULT_ACTION_PERIOD = 1
DEFAULT_ACTION_MODE = "dq"
DEFAULT_MAX_VOLTAGE = 10.0
DEFAULT_DT = 10e-6
#: Scenario used as the template of scenario="random" (paper preset, 0.2 s pre-roll).
RANDOM_TEMPLATE = Scenario("random", description="operating point drawn uniformly over "
                           f"{RANDOM_SPEED_RPM} rpm x {RANDOM_TORQUE_NM} N·m")
#: Redraws of a refused operating point / a pre-roll that failed before giving up.
MAX_REDRAWS = 100
RESET_OPTIONS: tuple[str, ...] = ("speed_rpm", "torque_nm")
RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)
RENDER_HISTORY = 2000  # control periods of Te kept for render() (0.2 s)

ENV_ARGS: tuple[str, ...] = (
    "reward_mode", "scenario", "episode_duration", "action_period", "action_mode", "max_voltage",
    "reward_weights", "params", "domain_randomization", "bearing_directions", "dt",
    "render_mode", "record_periods")


def max_episode_steps(episode_duration: float = DEFAULT_EPISODE_DURATION,
                      action_period: int = DEFAULT_ACTION_PERIOD,
                      control_period: float = 1e-4) -> int:
    """Agent steps in an episode: episode_duration / (action_period x control_period).

    Pass it as ``gymnasium.make(..., max_episode_steps=...)`` when you change the duration or
    the action period, so that the registered TimeLimit (5000 steps) does not cut the episode.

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
    """Validated arguments of :class:`IEDSEnv` and :class:`~ieds_gym.envs.vector.IEDSVectorEnv`.

    Build it with :meth:`from_kwargs`; see :class:`IEDSEnv` for the meaning of each field.
    """

    reward_mode: str
    scenario: Scenario  # RANDOM_TEMPLATE when scenario_name == "random"
    scenario_name: str
    episode_duration: float
    action_period: int
    action_mode: str  # tasks.ACTION_MODES
    max_voltage: float
    reward_weights: Mapping[str, float]
    params: IEDSParams  # the drive before domain randomisation
    randomization: Randomization | None
    bearing_directions: str
    dt: float
    render_mode: str | None
    record_periods: bool
    control_period: float  # T_s, s
    n_substeps: int  # dt per control period
    n_steps: int  # agent steps per episode
    n_preroll: int  # control periods pre-rolled at reset

    @property
    def n_action(self) -> int:
        """Action length: 2 ("dq") or 12 ("harmonic")."""
        return T.N_ACTION[self.action_mode]

    @property
    def kernel_mode(self) -> int:
        """The kernel's action mode (``_kernels.MODE_DQ`` / ``MODE_HARMONIC``)."""
        return K.MODE_HARMONIC if self.action_mode == "harmonic" else K.MODE_DQ

    @property
    def random_operating_point(self) -> bool:
        return self.scenario_name == "random"

    @property
    def deterministic(self) -> bool:
        """No draw at reset: the pre-rolled start can be cached."""
        return self.randomization is None and not self.random_operating_point

    @classmethod
    def from_kwargs(cls, *, reward_mode: str = "torque_ripple",
                    scenario: str | Scenario = "condition1",
                    episode_duration: float = DEFAULT_EPISODE_DURATION,
                    action_period: int = DEFAULT_ACTION_PERIOD,
                    action_mode: str = DEFAULT_ACTION_MODE,
                    max_voltage: float = DEFAULT_MAX_VOLTAGE,
                    reward_weights: Mapping[str, float] | None = None,
                    params: str | IEDSParams | Mapping[str, float] | None = None,
                    domain_randomization: bool | Randomization = False,
                    bearing_directions: str = "z", dt: float = DEFAULT_DT,
                    render_mode: str | None = None, record_periods: bool = False,
                    owner: str = "IEDSEnv", **unknown: Any) -> EnvConfig:
        """Validate every argument; errors name the argument, its value and what is allowed.

        Raises:
            TypeError: unknown argument names (the message lists the allowed ones).
            ValueError: a bad value (ParameterError, a ValueError, for physical parameters).
        """
        if unknown:
            raise TypeError(f"{owner} got unknown argument(s) {sorted(unknown)}; allowed: "
                            f"{list(ENV_ARGS)}")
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
        sim = Simulator(prm, float(dt))  # validates dt (divides T_s, inside RK4's stability)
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
        if domain_randomization is True:
            rnd: Randomization | None = Randomization()
        elif domain_randomization is False:
            rnd = None
        elif isinstance(domain_randomization, Randomization):
            rnd = domain_randomization
        else:
            raise ValueError(f"domain_randomization = {domain_randomization!r}: allowed: True, "
                             "False or a ieds_gym.scenarios.Randomization")
        if rnd is not None:  # every name must exist: one trial draw at the range midpoints
            prm.with_overrides({k: 0.5 * (lo + hi) for k, (lo, hi) in rnd.ranges.items()})
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode = {render_mode!r} is not supported; allowed: "
                             f"{[None, *RENDER_MODES]}")
        if not isinstance(record_periods, bool):
            raise ValueError(f"record_periods = {record_periods!r}: allowed: True or False")
        if name != "random":
            check_operating_point(prm, sc.speed_rpm, sc.torque_nm)
        return cls(reward_mode=reward_mode, scenario=sc, scenario_name=name,
                   episode_duration=float(episode_duration), action_period=action_period,
                   action_mode=action_mode, max_voltage=float(max_voltage),
                   reward_weights=weights, params=prm,
                   randomization=rnd, bearing_directions=bearing_directions, dt=float(dt),
                   render_mode=render_mode, record_periods=record_periods, control_period=ts,
                   n_substeps=sim.n_sub, n_steps=n_steps, n_preroll=int(round(n_pre)))

    def constants(self, p: np.ndarray) -> np.ndarray:
        """Lane constants (N_CONST,) for lowered parameters ``p``."""
        k = np.zeros(K.N_CONST)
        k[K.K_P:K.K_P + L.N_PARAMS] = p
        k[K.K_VMAX] = self.max_voltage
        w = self.reward_weights
        k[K.K_W_TR], k[K.K_W_BF] = w["torque_ripple"], w["bearing_force"]
        k[K.K_W_AE], k[K.K_W_FAIL] = w["action_effort"], w["failure"]
        k[K.K_BFW:K.K_BFW + 9] = T.bearing_channel_weights(self.bearing_directions)
        return k


@dataclass
class LaneSetup:
    """An episode's start before the pre-roll: lane state, constants, ext segments."""

    s: np.ndarray  # (N_LANE,)
    k: np.ndarray  # (N_CONST,)
    seg: np.ndarray  # (n_seg, SEG_COLS)
    window: int
    speed_rpm: float
    torque_nm: float
    overrides: dict[str, float] | None


def check_reset_options(options: Mapping[str, Any] | None,
                        extra: tuple[str, ...] = ()) -> dict[str, float]:
    """Validate reset options; return the operating-point overrides they hold."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"options = {options!r}: must be None or a dict with keys from "
                         f"{list(RESET_OPTIONS + extra)}")
    bad = sorted(set(options) - set(RESET_OPTIONS) - set(extra))
    if bad:
        raise ValueError(f"reset options {bad} are unknown; allowed: "
                         f"{list(RESET_OPTIONS + extra)}")
    return {k: float(options[k]) for k in RESET_OPTIONS if k in options}


def setup_lane(cfg: EnvConfig, rng: np.random.Generator,
               op: Mapping[str, float] | None = None) -> LaneSetup:
    """Draw an episode's drive and operating point from ``rng`` and build its start state.

    Draw order (the seeding tree): parameter overrides (``Randomization.sample``), then the
    operating point (scenario="random": speed, then torque, redrawn while
    ``check_operating_point`` refuses them). The start is the simulator's static equilibrium
    (``Simulator.reset``) at scenario time 0.

    Args:
        cfg: the env's configuration.
        rng: the env's (or lane's) ``np_random``.
        op: ``speed_rpm`` / ``torque_nm`` overriding the scenario's operating point.
    """
    overrides = cfg.randomization.sample(rng) if cfg.randomization is not None else None
    params = cfg.params.with_overrides(overrides) if overrides else cfg.params
    op = op or {}
    sc = cfg.scenario
    if cfg.random_operating_point and not ("speed_rpm" in op and "torque_nm" in op):
        for _ in range(MAX_REDRAWS):
            speed = float(rng.uniform(*RANDOM_SPEED_RPM))
            torque = float(rng.uniform(*RANDOM_TORQUE_NM))
            speed = op.get("speed_rpm", speed)
            torque = op.get("torque_nm", torque)
            try:
                check_operating_point(params, speed, torque)
                break
            except ParameterError:
                continue
        else:
            raise ParameterError(f"no admissible operating point in {MAX_REDRAWS} draws over "
                                 f"{RANDOM_SPEED_RPM} rpm x {RANDOM_TORQUE_NM} N·m")
    else:
        speed = op.get("speed_rpm", sc.speed_rpm)
        torque = op.get("torque_nm", sc.torque_nm)
    sim = Simulator(params, cfg.dt)
    sim.reset(speed, torque)  # validates the operating point
    window = T.moving_mean_window(params.motor.pole_pairs, speed, cfg.control_period)
    s = np.zeros(K.N_LANE)
    s[K.S_X:K.S_X + L.N_STATE] = sim.x
    s[K.S_C:K.S_C + L.N_CTRL] = sim.c
    s[K.S_W] = window
    # external torque: steady body load plus the scenario's load steps, as segments
    if sc.load_steps:
        n = cfg.n_preroll + cfg.n_steps * cfg.action_period + 1
        t = np.arange(n) * cfg.control_period
        ext = sim.base_ext + sc.external_torque(sim.p, t)
        starts = np.concatenate([[0], 1 + np.flatnonzero(np.any(ext[1:] != ext[:-1], axis=1))])
        seg = np.empty((len(starts), K.SEG_COLS))
        seg[:, 0] = starts
        seg[:, 1:] = ext[starts]
    else:
        seg = np.empty((1, K.SEG_COLS))
        seg[0, 0] = 0.0
        seg[0, 1:] = sim.base_ext
    s[K.S_NSEG] = len(seg)
    return LaneSetup(s, cfg.constants(sim.p), seg, window, speed, torque, overrides)


def record_info(r: list[float]) -> dict[str, Any]:
    """The physical part of ``info`` from one record row (layout.R_*, as a list of floats)."""
    return {
        "Te": r[L.R_TE], "Te_est": r[L.R_TE_EST], "i_d": r[L.R_ID], "i_q": r[L.R_IQ],
        "F_mesh1": r[L.R_FM1], "F_mesh2": r[L.R_FM2],
        "F_bearing": np.array(r[L.R_FB0:L.R_FB0 + 9]).reshape(3, 3),
        "speed_rpm": r[L.R_SPEED] * RAD_S_TO_RPM, "t": r[L.R_T],
    }


def render_frame(te: np.ndarray, control_period: float, speed_rpm: float, pole_pairs: int,
                 title: str) -> np.ndarray:
    """An RGB frame (H, W, 3) uint8: the recent Te trace and its amplitude spectrum."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # imported here: optional
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.8), dpi=100)
    canvas = FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(2, 1)
    n = len(te)
    t_ms = np.arange(n) * control_period * 1e3
    ax1.plot(t_ms, te, lw=0.8)
    ax1.set_xlabel("time in the window (ms)")
    ax1.set_ylabel("Te (N·m)")
    ax1.set_title(title, fontsize=9)
    if n >= 8:
        win = np.hanning(n)
        amp = 2.0 * np.abs(np.fft.rfft((te - te.mean()) * win)) / win.sum()
        f = np.fft.rfftfreq(n, control_period)
        keep = f <= 1500.0
        ax2.plot(f[keep], amp[keep], lw=0.8)
        fs = pole_pairs * speed_rpm / 60.0
        for h in (1, 6, 12):
            ax2.axvline(h * fs, color="0.6", ls=":", lw=0.8)
    ax2.set_xlabel("frequency (Hz); dotted: 1, 6, 12 x f_s")
    ax2.set_ylabel("|Te| line (N·m)")
    fig.tight_layout()
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()


class IEDSEnv(gym.Env[np.ndarray, np.ndarray]):
    """
    ## Description

    An electric-vehicle integrated electric drive system (IEDS) after Cui et al., *Actuators*
    2025, 14, 386: a PMSM with its inverter non-idealities (dead time, phase asymmetry,
    current-sensor offsets) and field-oriented control (speed PI, d-q current PI, one-sample
    delay), driving a two-stage helical reducer with time-varying mesh stiffness and backlash,
    three shafts on bearings, half-shafts, wheels and the vehicle body (36 states, RK4 at
    `dt` = 10 µs, 10 sub-steps per 100 µs control period). The inverter's dead time produces
    6th- and 12th-order torque ripple, its phase asymmetry a 1st-order one. The agent is the
    harmonic current controller of the paper's Fig. 19: each step it adds a compensation
    voltage to the d and q current-loop outputs, and it is rewarded for a smooth
    electromagnetic torque (`ieds_gym/TorqueRipple-v0`) or for smooth dynamic bearing forces
    (`ieds_gym/BearingForce-v0`). Zero action is the plain drive.

    Time steps: dt = 10 µs (integration), T_s = 100 µs (control period, `metadata
    ["control_period"]`), one agent step = `action_period` x T_s (`metadata["agent_period"]`).

    ## Action Space

    Two parameterisations of the same compensation voltage (`action_mode`); both add a d-q
    voltage to the d and q current-PI outputs before the voltage limit.

    `action_mode="dq"` (default): `Box(-1, 1, (2,), float32)`, the compensation voltage in units
    of `max_voltage`, held for `action_period` control periods.

    | Num | Action          | Unit | Scale         | Min | Max |
    |-----|-----------------|------|---------------|-----|-----|
    | 0   | comp_d          | V    | max_voltage   | -1  | 1   |
    | 1   | comp_q          | V    | max_voltage   | -1  | 1   |

    The voltage `action x max_voltage` (V, default max_voltage 10 V, the FFHC's output range)
    is applied unchanged over the agent step.

    `action_mode="harmonic"`: `Box(-1, 1, (12,), float32)`, d-q voltage Fourier coefficients
    of the electrical orders h = 1, 6, 12 (`tasks.HARMONIC_ORDERS`), held for `action_period`
    control periods. Every control period (10 kHz) the kernel synthesises
    `comp_d = clip(max_voltage sum_h (d_cos_h cos(h theta_e) + d_sin_h sin(h theta_e)),
    -max_voltage, max_voltage)`, and `comp_q` alike from the q coefficients, with theta_e the
    sampled electrical angle that the drive's current PI uses in the same period
    (`tasks.synthesise_harmonic`; `tasks.harmonic_to_voltage` is its numpy twin). The clip
    keeps `max_voltage` the largest injection on each axis, as in "dq" mode.

    | Num | Action     | Unit | Scale       | Min | Max |
    |-----|------------|------|-------------|-----|-----|
    | 0   | d_cos1     | V    | max_voltage | -1  | 1   |
    | 1   | d_sin1     | V    | max_voltage | -1  | 1   |
    | 2   | d_cos6     | V    | max_voltage | -1  | 1   |
    | 3   | d_sin6     | V    | max_voltage | -1  | 1   |
    | 4   | d_cos12    | V    | max_voltage | -1  | 1   |
    | 5   | d_sin12    | V    | max_voltage | -1  | 1   |
    | 6   | q_cos1     | V    | max_voltage | -1  | 1   |
    | 7   | q_sin1     | V    | max_voltage | -1  | 1   |
    | 8   | q_cos6     | V    | max_voltage | -1  | 1   |
    | 9   | q_sin6     | V    | max_voltage | -1  | 1   |
    | 10  | q_cos12    | V    | max_voltage | -1  | 1   |
    | 11  | q_sin12    | V    | max_voltage | -1  | 1   |

    A periodic ripple at a steady operating point is cancelled by constant coefficients, so
    the agent can act every `action_period` control periods (e.g. 50: 5 ms) with a
    12-number action instead of producing the 10 kHz waveform itself.

    In both modes out-of-range actions are clipped to [-1, 1] (the clipped value is what the
    reward's action effort sees); an action with NaN or inf, or not of the mode's shape,
    raises `ValueError`. `info["records"]` (`record_periods=True`) holds each period's applied
    voltage in its `layout.R_COMP_D` / `R_COMP_Q` columns.

    Timing: the observation holds the samples taken at the end of the last control period,
    t_(k+1), which is the very sample the drive's current PI uses at that instant; the action
    is added to that PI output and, after the drive's one-period computation delay, reaches the
    motor over [t_(k+1) + T_s, t_(k+1) + 2 T_s): the same delay as the drive's own current loop.

    ## Observation Space

    `Box(float32)` of shape `(14,)`, what a drive controller can measure; no hidden simulator
    state. Element i is the physical value divided by its public scale `tasks.OBS_SCALES[i]`
    (`tasks.decode_observation` turns an observation back into A, rad/s and N·m). Scaled
    physical values are clipped to +-10 (`tasks.OBS_BOUND`), which normal operation never
    reaches (1000 A, 5000 rad/s, 300 N·m).

    | Num | Observation   | Unit  | Scale | Min | Max | Meaning                           |
    |-----|---------------|-------|-------|-----|-----|-----------------------------------|
    | 0   | i_d_meas      | A     | 100   | -10 | 10  | sampled d current (with offsets)  |
    | 1   | i_q_meas      | A     | 100   | -10 | 10  | sampled q current (with offsets)  |
    | 2   | i_d_ref       | A     | 100   | -10 | 10  | d current reference (0)           |
    | 3   | i_q_ref       | A     | 100   | -10 | 10  | q current reference (speed PI)    |
    | 4   | sin_theta_e   | -     | 1     | -1  | 1   | sin of the electrical angle       |
    | 5   | cos_theta_e   | -     | 1     | -1  | 1   | cos of the electrical angle       |
    | 6   | sin_6theta_e  | -     | 1     | -1  | 1   | sin of 6 x the electrical angle   |
    | 7   | cos_6theta_e  | -     | 1     | -1  | 1   | cos of 6 x the electrical angle   |
    | 8   | sin_12theta_e | -     | 1     | -1  | 1   | sin of 12 x the electrical angle  |
    | 9   | cos_12theta_e | -     | 1     | -1  | 1   | cos of 12 x the electrical angle  |
    | 10  | omega_m       | rad/s | 500   | -10 | 10  | sampled mechanical (rotor) speed  |
    | 11  | Te_est        | N·m   | 30    | -10 | 10  | torque from sampled currents      |
    | 12  | prev_action_d | -     | 1     | -1  | 1   | last comp_d / max_voltage         |
    | 13  | prev_action_q | -     | 1     | -1  | 1   | last comp_q / max_voltage         |

    The currents are the controller's samples at the start of the control period: with a
    sensor offset (scenario "sensor_offset", randomisation) they differ from the true ones.
    The angle is the sampled rotor electrical angle theta_e = P_n theta_m; Te_est is eq. 6 on
    the sampled currents (it hides a sensor offset; the reward uses the true torque).
    The previous action is the compensation voltage of the step's last control period over
    `max_voltage`: the clipped action in "dq" mode, the last synthesised voltage in
    "harmonic" mode (so the shape is the same in both modes).

    ## Rewards

    `reward = -sum_i w_i term_i`, every term logged in `info["reward_terms"]` (pure functions
    in `ieds_gym.tasks`; for `action_period > 1` the per-period terms are averaged over the
    step). Moving means are over one electrical period at the reference speed,
    W = round(60 / (P_n n_ref) / T_s) samples (150 at 1000 rpm), the present sample included,
    in a per-drive circular buffer filled during the pre-roll. Per-period terms are capped at
    1e6 so that the reward is always finite.

    | Term          | Definition (per control period)            | w TorqueRipple | w BearingForce |
    |---------------|--------------------------------------------|----------------|----------------|
    | torque_ripple | ((Te - mean_W Te) / 1 N·m)^2               | 1.0            | 0.0            |
    | bearing_force | mean_ch ((F_b - mean_W F_b) / 10 N)^2      | 0.0            | 1.0            |
    | action_effort | sum of squares of the clipped action       | 0.01           | 0.01           |
    | failure       | 1 on a step ending in a physical failure   | 1000           | 1000           |

    Te is the TRUE electromagnetic torque (eq. 6 on the true currents, `layout.R_TE`), not the
    estimate from the sampled currents. Scales: `tasks.TORQUE_RIPPLE_SCALE` = 1 N·m,
    `tasks.BEARING_FORCE_SCALE` = 10 N. The action effort is a_d^2 + a_q^2 in "dq" mode and
    the sum of the 12 squared coefficients in "harmonic" mode (once per agent step).
    Bearing-force channels: the dynamic bearing forces (k u + c v) of the three shafts; the
    tangential z direction by default, any of x (axial), y (radial), z with
    `bearing_directions` ("xyz" for all three). Uncompensated Condition 1 gives about 0.43
    (torque_ripple) and 0.6 (bearing_force, z). `reward_weights` sets the weights it names and
    keeps the defaults of the others.

    ## Starting State

    The static equilibrium of the operating point (`Simulator.reset`: speeds along the ratio
    chain, shaft twists, mesh and bearing deflections, currents and controller integrators),
    pre-rolled with zero compensation for `scenario.settle` = 0.2 s (2000 control periods),
    so the first step is already in the periodic steady state. For scenarios without
    randomisation the pre-rolled start is computed once and cached, and the seed changes
    nothing. `scenario="random"` draws the operating point uniformly over
    `scenarios.RANDOM_SPEED_RPM` x `scenarios.RANDOM_TORQUE_NM` = 300-3000 rpm x 2-25 N·m
    (redrawn while `check_operating_point` refuses it); `domain_randomization` draws parameter
    overrides with `Randomization.sample(np_random)` (dead-time error, phase asymmetry, sensor
    offsets, mesh phases, motor constants; ranges in `scenarios.Randomization`). All draws come
    from `self.np_random` (`reset(seed=...)`; `seed=None` never reseeds).
    `reset(options={"speed_rpm": ..., "torque_nm": ...})` overrides the operating point for
    that episode.

    Time: the simulation starts at scenario time t = 0 at the equilibrium; the episode starts
    after the pre-roll, at t = 0.2 s. `info["t"]` is the scenario time (s) at the start of the
    step's last control period, so episode time = `info["t"] - 0.2 s`. Load profiles
    (`Scenario.external_torque`) run on scenario time: Condition 2's 10 -> 30 N·m shock at
    0.5-0.6 s falls at 0.3-0.4 s of a default 0.5 s episode.

    ## Episode End

    1. Termination (physical failure only): the kernel status is not `layout.ST_OK`, i.e. a
       state became non-finite or the current vector exceeded the abort current
       `params.control.abort_current_factor x` peak-torque current (2 x 654.8 = 1309.5 A for
       the paper preset). `info["diverged"] = True`, `info["status"]` is the status code
       (`layout.ST_*`) and `info["termination_reason"]` its text
       `layout.STATUS_TEXT[status]`; the observation is the last finite one.
    2. Truncation: the episode has run `episode_duration` (default 0.5 s = 5000 steps). The
       env truncates itself at its own limit, and the ids are registered with
       `max_episode_steps = 5000` (TimeLimit), matching the defaults. When you lengthen the
       episode or change `action_period`, pass the matching
       `max_episode_steps=ieds_gym.envs.max_episode_steps(duration, action_period)` (or -1 to
       rely on the env's own limit) to `gymnasium.make`, otherwise the registered TimeLimit
       cuts at 5000 steps.

    `info` at every step (and at reset): `Te`, `Te_est` (N·m; true torque and the estimate
    from sampled currents), `i_d`, `i_q` (true currents, A), `F_mesh1`, `F_mesh2` (dynamic
    mesh forces, N), `F_bearing` ((3, 3) N, shaft x direction x-y-z), `speed_rpm`, `t` (s),
    `diverged`; step only: `reward_terms`; reset only: `speed_ref_rpm`, `load_torque_nm`
    (the operating point) and, with randomisation, `randomization` (the drawn overrides).
    For `action_period > 1` the signals are those of the step's last control period;
    `record_periods=True` adds `info["records"]`, the (action_period, layout.N_REC) records
    of every period of the step (columns `layout.R_*`).

    ## Arguments

    ```python
    import gymnasium as gym
    import ieds_gym
    env = gym.make("ieds_gym/TorqueRipple-v0", scenario="condition2", max_voltage=10.0)
    obs, info = env.reset(seed=0)
    ```

    | Parameter              | Type, unit             | Default        |
    |------------------------|------------------------|----------------|
    | `reward_mode`          | str                    | set by the id  |
    | `scenario`             | str or `Scenario`      | "condition1"   |
    | `episode_duration`     | float, s               | 0.5            |
    | `action_period`        | int, control periods   | 1              |
    | `action_mode`          | str                    | "dq"           |
    | `max_voltage`          | float, V               | 10.0           |
    | `reward_weights`       | dict[str, float]       | see Rewards    |
    | `params`               | str, IEDSParams, dict  | the scenario's |
    | `domain_randomization` | bool or Randomization  | False          |
    | `bearing_directions`   | str                    | "z"            |
    | `dt`                   | float, s               | 10e-6          |
    | `render_mode`          | str or None            | None           |
    | `record_periods`       | bool                   | False          |

    - `reward_mode`: "torque_ripple" or "bearing_force" (the default weights above).
    - `scenario`: "condition1" (1000 rpm, 10 N·m), "condition2" (plus the 10 -> 30 N·m shock at
      0.5-0.6 s), "sensor_offset" (plus a 5 A phase-A sensor offset), "random", or a
      `scenarios.Scenario`.
    - `episode_duration`: a whole number of agent steps (else `ValueError`); see Episode End
      for the registered TimeLimit.
    - `action_period`: control periods (100 µs) per agent step, in [1, 100000]; 1 = the agent
      acts at 10 kHz.
    - `action_mode`: "dq" (the d-q voltage) or "harmonic" (its Fourier coefficients of
      orders 1, 6, 12, synthesised every control period); see Action Space.
    - `max_voltage`: the action scale, in (0, U_dc/sqrt3] = (0, 66.4] V for the paper drive.
    - `reward_weights`: weights >= 0 of terms in `tasks.REWARD_TERMS`; the terms it names
      replace the defaults, unknown terms are rejected.
    - `params`: a preset name ("paper", "default") or an `IEDSParams` (the scenario's own
      overrides still apply on top), or a dict of dotted overrides on the scenario's drive,
      e.g. {"sensor.offset_a": 2.0}.
    - `domain_randomization`: True (ranges of `scenarios.Randomization()`) or a
      `Randomization`: parameter overrides redrawn at every reset, on top of `params`.
    - `bearing_directions`: bearing-force channels, "x", "y", "z", "xy", "xz", "yz" or "xyz".
    - `dt`: RK4 step; must divide T_s and lie in RK4's stability region (<= 20 µs).
    - `render_mode`: "rgb_array" (recent Te trace and spectrum, (480, 640, 3) uint8) or None.
    - `record_periods`: add `info["records"]`, the per-period records of the step.

    Unknown arguments raise `TypeError`, bad values `ValueError`; both list what is allowed.

    ## Vectorized environment

    `gymnasium.make_vec(id, num_envs=N)` builds `ieds_gym.envs.IEDSVectorEnv`, which steps
    the N drives in one numba call (prange); each lane equals this env exactly under the same
    seed and actions. `agents.sb3_vec_env.IEDSSB3VecEnv` exposes it as a stable-baselines3
    `VecEnv`.

    ## Version History

    * v0: Initial version (ieds-gym 0.1.0). Within v0, the opt-in `action_mode="harmonic"`
      was added. The default `action_mode="dq"` is bit-identical to the initial version
      (dynamics, defaults, observation, reward and termination of the registered ids are
      unchanged, and a test holds every lane of the batch to the single env in both modes),
      so results of the ids stay comparable and the ids keep -v0; a run in the harmonic mode
      is identified by its `action_mode` argument, as by any other make argument.
    """

    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES), "render_fps": 10,
                                "control_period": 1e-4, "dt": DEFAULT_DT,
                                "agent_period": 1e-4}

    def __init__(self, reward_mode: str = "torque_ripple",
                 scenario: str | Scenario = "condition1",
                 episode_duration: float = DEFAULT_EPISODE_DURATION,
                 action_period: int = DEFAULT_ACTION_PERIOD,
                 action_mode: str = DEFAULT_ACTION_MODE,
                 max_voltage: float = DEFAULT_MAX_VOLTAGE,
                 reward_weights: Mapping[str, float] | None = None,
                 params: str | IEDSParams | Mapping[str, float] | None = None,
                 domain_randomization: bool | Randomization = False,
                 bearing_directions: str = "z", dt: float = DEFAULT_DT,
                 render_mode: str | None = None, record_periods: bool = False,
                 **kwargs: Any):
        """See the class docstring for every argument (units, defaults, allowed values)."""
        self.config = EnvConfig.from_kwargs(
            reward_mode=reward_mode, scenario=scenario, episode_duration=episode_duration,
            action_period=action_period, action_mode=action_mode, max_voltage=max_voltage,
            reward_weights=reward_weights,
            params=params, domain_randomization=domain_randomization,
            bearing_directions=bearing_directions, dt=dt, render_mode=render_mode,
            record_periods=record_periods, owner=type(self).__name__, **kwargs)
        cfg = self.config
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "control_period": cfg.control_period,
                         "dt": cfg.dt, "agent_period": cfg.action_period * cfg.control_period}
        self.action_space = spaces.Box(-1.0, 1.0, (cfg.n_action,), np.float32)
        self.observation_space = spaces.Box(T.OBS_LOW, T.OBS_HIGH, dtype=np.float32)
        self.max_episode_steps = cfg.n_steps
        self._a = np.zeros(cfg.n_action)
        self._zero_a = np.zeros(2)
        self._s = np.zeros(K.N_LANE)
        self._k = np.zeros(K.N_CONST)
        self._work = np.zeros(WORK_SHAPE)
        self._buf = np.zeros((K.N_CH, 1))
        self._seg = np.zeros((1, K.SEG_COLS))
        self._rec = np.zeros((cfg.action_period, L.N_REC))
        self._obs = np.zeros(T.N_OBS, np.float32)
        self._out = np.zeros(K.N_OUT)
        self._cache: tuple | None = None
        self._elapsed = 0
        self._needs_reset = True
        self._op = (float("nan"), float("nan"))
        self._hist = np.zeros(RENDER_HISTORY) if render_mode is not None else None
        self._hist_n = 0

    # ------------------------------------------------------------------------ reset ---
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode at the pre-rolled steady state (see Starting State).

        Args:
            seed: reseeds ``np_random`` when given; None continues its stream.
            options: ``{"speed_rpm": rpm, "torque_nm": N·m}`` overrides the operating point.
        """
        super().reset(seed=seed)
        op = check_reset_options(options)
        cfg = self.config
        if cfg.deterministic and not op and self._cache is not None:
            s, buf, seg, k, obs, info, self._op = self._cache
            self._s[:] = s
            self._k = k
            self._seg = seg
            if self._buf.shape != buf.shape:
                self._buf = np.zeros_like(buf)
            self._buf[:] = buf
            self._obs[:] = obs
            info = _copy_info(info)
        else:
            info = self._fresh_start(op)
            if cfg.deterministic and not op:
                self._cache = (self._s.copy(), self._buf.copy(), self._seg, self._k,
                               self._obs.copy(), _copy_info(info), self._op)
        self._elapsed = 0
        self._needs_reset = False
        self._hist_n = 0
        return self._obs.copy(), info

    def _fresh_start(self, op: dict[str, float]) -> dict[str, Any]:
        cfg = self.config
        for _ in range(MAX_REDRAWS):
            ls = setup_lane(cfg, self.np_random, op)
            self._s[:] = ls.s
            self._k = ls.k
            self._seg = ls.seg
            self._buf = np.zeros((K.N_CH, ls.window))
            st = K.lane_step(self._s, self._k, self._work, self._buf, self._seg, self._rec,
                             self._zero_a, K.MODE_DQ, cfg.n_preroll, self._obs, self._out)
            if st == L.ST_OK:
                break
            if cfg.deterministic or op:
                raise DivergenceError(
                    f"the pre-roll of scenario {cfg.scenario_name!r} failed: "
                    f"{L.STATUS_TEXT[st]}", self._rec.copy(), st)
        else:
            raise DivergenceError(f"{MAX_REDRAWS} drawn drives all failed in the pre-roll",
                                  self._rec.copy(), st)
        self._op = (ls.speed_rpm, ls.torque_nm)
        info = record_info(self._rec[int(self._out[K.Q_LAST])].tolist())
        info["diverged"] = False
        info["speed_ref_rpm"] = ls.speed_rpm
        info["load_torque_nm"] = ls.torque_nm
        if ls.overrides is not None:
            info["randomization"] = dict(ls.overrides)
        return info

    # ------------------------------------------------------------------------- step ---
    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``action`` (clipped to [-1, 1]) for action_period periods (Action Space).

        Raises:
            ValueError: action not of shape (2,) ("dq") / (12,) ("harmonic") or not finite.
            gymnasium.error.ResetNeeded: before the first reset or after a termination.
        """
        if self._needs_reset:
            raise gym.error.ResetNeeded("call reset() before step(): the episode "
                                        + ("has not started" if self._elapsed == 0 else
                                           "ended in a physical failure (terminated)"))
        if type(action) is not np.ndarray:
            action = np.asarray(action, dtype=np.float64)
        cfg = self.config
        if action.shape != (cfg.n_action,):
            what = ("d, q compensation in [-1, 1]" if cfg.action_mode == "dq" else
                    "harmonic coefficients in [-1, 1]: " + ", ".join(T.HARMONIC_ACTION_NAMES))
            raise ValueError(f"action must have shape ({cfg.n_action},) with action_mode="
                             f"{cfg.action_mode!r} ({what}); got shape {action.shape}")
        a = self._a
        a[:] = action
        if not K.all_finite(a):
            raise ValueError(f"action must be finite; got {action!r}")
        st = K.lane_step(self._s, self._k, self._work, self._buf, self._seg, self._rec, a,
                         cfg.kernel_mode, cfg.action_period, self._obs, self._out)
        self._elapsed += 1
        o = self._out.tolist()
        rec = self._rec
        info = record_info(rec[int(o[K.Q_LAST])].tolist())
        info["diverged"] = st != L.ST_OK
        info["reward_terms"] = {"torque_ripple": o[K.Q_TR], "bearing_force": o[K.Q_BF],
                                "action_effort": o[K.Q_AE], "failure": o[K.Q_FAIL]}
        terminated = st != L.ST_OK
        if terminated:
            info["termination_reason"] = L.STATUS_TEXT[st]
            info["status"] = st
            self._needs_reset = True
        if self.config.record_periods:
            info["records"] = rec.copy()
        if self._hist is not None:
            self._push_history(rec[:int(o[K.Q_NDONE]), L.R_TE])
        return (self._obs.copy(), o[K.Q_REWARD], terminated,
                self._elapsed >= self.config.n_steps, info)

    # ----------------------------------------------------------------------- render ---
    def _push_history(self, te: np.ndarray) -> None:
        h = self._hist
        n = len(te)
        if n >= len(h):
            h[:] = te[-len(h):]
        else:
            h[:-n] = h[n:]
            h[-n:] = te
        self._hist_n = min(self._hist_n + n, len(h))

    def render(self) -> np.ndarray | None:
        """render_mode="rgb_array": the recent Te trace (up to 0.2 s) and its spectrum,
        (480, 640, 3) uint8; render_mode=None: None."""
        if self.render_mode is None:
            return None
        te = self._hist[len(self._hist) - self._hist_n:]
        cfg = self.config
        return render_frame(te, cfg.control_period, self._op[0], cfg.params.motor.pole_pairs,
                            f"{self.spec.id if self.spec else 'IEDSEnv'}: {cfg.scenario_name}, "
                            f"{self._op[0]:.0f} rpm, {self._op[1]:.1f} N·m")

    def __repr__(self) -> str:
        return f"<IEDSEnv {self.config.reward_mode} {self.config.scenario_name}>"


def _copy_info(info: dict[str, Any]) -> dict[str, Any]:
    out = dict(info)
    out["F_bearing"] = info["F_bearing"].copy()
    if "randomization" in info:
        out["randomization"] = dict(info["randomization"])
    return out


__all__ = ["ENV_ARGS", "SCENARIO_NAMES", "EnvConfig", "IEDSEnv", "LaneSetup",
           "max_episode_steps", "record_info", "render_frame", "setup_lane"]
