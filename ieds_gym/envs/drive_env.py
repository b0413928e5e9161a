"""The Gymnasium environment of one integrated electric drive.

The action is the harmonic compensation voltage added to the current-loop outputs.

The env is composed of the parts it shares with the batched
:class:`~ieds_gym.envs.vector.IEDSVectorEnv`: its arguments (:mod:`ieds_gym.envs.config`),
the lane set-up and pre-roll (:mod:`ieds_gym.envs.lanes`, a batch of one lane here), the kernel
(:mod:`ieds_gym.envs._kernels`) and the rendering (:mod:`ieds_gym.envs.render`), so a lane of
the batch and this env run the same Python and the same kernel.
"""

from __future__ import annotations

import inspect
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec

from .. import tasks as T
from ..physics import layout as L
from . import _kernels as K
from .config import DEFAULTS, RENDER_MODES, EnvConfig, env_signature
from .lanes import Lanes, check_reset_options, load_step_info, record_info
from .render import TeHistory, render_frame


def time_limit_conflict(env: gym.Env, n_steps: int, depth: int = 12) -> str | None:
    """The ``max_episode_steps`` of a ``TimeLimit`` wrapping ``env`` when it is not ``n_steps``.

    ``gymnasium.make(..., max_episode_steps=...)`` puts the TimeLimit outside the env, out of
    its sight; at ``reset`` it is on the call stack (``TimeLimit.reset`` calls down to the env),
    which is where this looks (the callers' frames, up to ``depth``).
    """
    frame = inspect.currentframe()
    try:
        for _ in range(depth):
            frame = frame.f_back if frame is not None else None
            if frame is None:
                return None
            w = frame.f_locals.get("self")
            if isinstance(w, gym.wrappers.TimeLimit) and w.unwrapped is env:
                n = w._max_episode_steps
                return None if n == n_steps else str(n)
        return None
    finally:
        del frame


class IEDSEnv(gym.Env[np.ndarray, np.ndarray]):
    """An integrated electric drive whose agent adds a harmonic compensation voltage.

    ## Description

    An electric-vehicle integrated electric drive system (IEDS) after Cui et al., *Actuators*
    2025, 14, 386: a PMSM with its inverter non-idealities (dead time, phase asymmetry,
    current-sensor offsets) and field-oriented control (speed PI, d-q current PI, one-sample
    delay), driving a two-stage helical reducer with time-varying mesh stiffness and backlash,
    three shafts on bearings, half-shafts, wheels and the vehicle body (36 states; by default
    the multirate integrator: electrical RK4 at 2 `dt` = 20 µs, mechanics velocity Verlet at
    2 `dt` / 3, per 100 µs control period). The inverter's dead time produces
    6th- and 12th-order torque ripple, its phase asymmetry a 1st-order one. The agent is the
    harmonic current controller of the paper's Fig. 19: each step it adds a compensation
    voltage to the d and q current-loop outputs, and it is rewarded for a smooth
    electromagnetic torque (`ieds_gym/TorqueRipple-v1`) or for smooth dynamic bearing forces
    (`ieds_gym/BearingForce-v1`). Zero action is the plain drive.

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

    The element numbers of the 12 coefficients (`tasks.HARMONIC_ACTION_NAMES`, named
    `<axis>_<cos|sin><h>`), each in [-1, 1] and in units of `max_voltage` (V):

    | Axis | cos1 | sin1 | cos6 | sin6 | cos12 | sin12 |
    |------|------|------|------|------|-------|-------|
    | d    | 0    | 1    | 2    | 3    | 4     | 5     |
    | q    | 6    | 7    | 8    | 9    | 10    | 11    |

    A periodic ripple at a steady operating point is cancelled by constant coefficients, so
    the agent can act every `action_period` control periods (e.g. 50: 5 ms) with a
    12-number action instead of producing the 10 kHz waveform itself.

    `action_mode="harmonic_incremental"`: `Box(-1, 1, (12,), float32)`, the same 12 elements
    in the same order, but each is an increment: at every agent step the env's held
    coefficients become `coef = clip(coef + increment_scale x clip(a, -1, 1), -1, 1)`
    (`tasks.increment_coefficients`; `increment_scale` default `tasks.INCREMENT_SCALE` = 0.05,
    i.e. at most 0.5 V per step at the default 10 V), and the voltage is synthesised every
    control period from the held coefficients exactly as in "harmonic". The coefficients
    start at 0 at every reset and are appended to the observation, so a memoryless policy is
    a learned adaptive law (an integrator of its own output), as the resonant controllers of
    the classical baselines are.

    In all modes out-of-range actions are clipped to [-1, 1] (the clipped value is what the
    reward's action effort sees); an action with NaN or inf, or not of the mode's shape,
    raises `ValueError`. `info["records"]` (`record_periods=True`) holds each period's applied
    voltage in its `layout.R_COMP_D` / `R_COMP_Q` columns.

    Timing: the observation holds the samples taken at the end of the last control period,
    t_(k+1), which is the very sample the drive's current PI uses at that instant; the action
    is added to that PI output and, after the drive's one-period computation delay, reaches the
    motor over [t_(k+1) + T_s, t_(k+1) + 2 T_s): the same delay as the drive's own current loop.

    ## Observation Space

    `Box(float32)` of shape `(14,)` by default, what a drive controller can measure; no hidden
    simulator state. Element i is the physical value divided by its public scale
    `tasks.OBS_SCALES[i]` (`tasks.decode_observation` turns an observation back into A, rad/s
    and N·m). Scaled physical values are clipped to +-10 (`tasks.OBS_BOUND`), which normal
    operation never reaches (1000 A, 5000 rad/s, 300 N·m).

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
    `max_voltage`: the clipped action in "dq" mode, the last synthesised voltage in the
    harmonic modes (so the shape is the same in all modes).

    The options `observation` and `action_mode` append elements after these 14 (names, units,
    scales and bounds of the whole observation: `tasks.observation_layout(observation,
    action_mode)`; `tasks.decode_observation(obs, observation=..., action_mode=...)` decodes
    them too); the default observation is the 14 elements above, unchanged.

    `observation="features"`: shape `(32,)`, the 14 elements, then 18 demodulated error
    features (lock-in / sliding DFT over the last electrical period, what a resonant
    controller integrates). For each error signal x, the measured current errors
    `i_d_ref - i_d_meas`, `i_q_ref - i_q_meas` (A, `layout.C_ID_REF - C_ID_M`, ...) and the
    speed error `w_ref - omega_m` (rad/s, `C_WREF - C_W_M`), and each electrical order
    h = 1, 6, 12: `x_cos_h = (2/W) sum_k x_k cos(h theta_k)` and `x_sin_h` alike, over the
    last W samples k (the samples the observation shows, one per control period, the present
    one included; theta_k the sampled electrical angle; W the moving means' window of Rewards;
    before the buffer is full the sum is divided by the count), divided by the public scale
    `tasks.FEATURE_SCALES` and clipped to +-10. The kernel keeps running sums of the 18
    products over circular buffers (one add and one subtract per period, re-summed once per
    window), so the cost does not grow with W; `tasks.demodulate` is the numpy twin. The
    scales (`tasks.CURRENT_ERROR_FEATURE_SCALES`, `SPEED_ERROR_FEATURE_SCALES`) put the plain
    drive's features at about 0.1-1 from 300 to 4775 rpm. A current-sensor offset shows mainly
    in the speed-error order-1 features: the current loop regulates the measured current, so
    its errors keep only the loop's tracking residual while the true current and the speed
    carry the offset's ripple (docs/MODEL.md §3; a 5 A phase-A offset alone: speed 0.98,
    d current 0.34, q current 0.05, scaled order-1 amplitudes).

    The element numbers of the 18 features (`tasks.FEATURE_NAMES`, named
    `<signal>_<cos|sin><h>`), with their unit and scale per order h = 1, 6, 12; each element
    lies in [-10, 10]:

    | Signal | Unit  | cos1 | sin1 | cos6 | sin6 | cos12 | sin12 | Scale            |
    |--------|-------|------|------|------|------|-------|-------|------------------|
    | id_err | A     | 14   | 15   | 16   | 17   | 18    | 19    | 10, 10, 1        |
    | iq_err | A     | 20   | 21   | 22   | 23   | 24    | 25    | 10, 10, 1        |
    | w_err  | rad/s | 26   | 27   | 28   | 29   | 30    | 31    | 0.1, 0.01, 0.001 |

    `action_mode="harmonic_incremental"`: the 12 held coefficients follow, after the features
    when both options are on (element 14 + offset, or 32 + offset with the features: shape
    `(26,)` or `(44,)`), in units of `max_voltage`, after this step's increment; 0 at reset.

    Offset j holds the coefficient of action element j (Action Space), named `coef_` and the
    action's name (`tasks.COEF_OBS_NAMES`: `coef_d_cos1` ... `coef_q_sin12`), dimensionless,
    in [-1, 1].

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
    the sum of the 12 squared coefficients in "harmonic" mode (once per agent step); in
    "harmonic_incremental" mode the sum of the 12 squared held coefficients after the step's
    increment (the injected voltage, as in "harmonic", not the increment).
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
    `scenarios.RANDOM_SPEED_RPM` x `scenarios.RANDOM_TORQUE_NM` = 300-4775 rpm x 2-30 N·m
    (redrawn while `check_operating_point` refuses it); `domain_randomization` draws parameter
    overrides with `Randomization.sample(np_random)` (dead-time error, phase asymmetry, sensor
    offsets, mesh phases, motor constants; ranges in `scenarios.Randomization`). All draws come
    from `self.np_random` (`reset(seed=...)`; `seed=None` never reseeds).
    `reset(options={"speed_rpm": ..., "torque_nm": ...})` overrides the operating point for
    that episode.

    `load_steps=True` (or a `scenarios.LoadStepRandomization`) adds Condition 2-style load
    shocks for training: at each reset, with probability `probability` (default 0.5), one
    `LoadStep` at the motor output (`node="input_shaft"`, with the torque demand's
    feed-forward answer, as Condition 2) is laid on top of the scenario's load profile (fixed
    scenarios and "random" alike): its start uniform over the episode (scenario time
    [0.2, 0.2 + episode_duration) s), its duration uniform over `duration` (default
    0.02-0.1 s), its torque `+-` a magnitude uniform over `delta_torque_nm` (default
    2-20 N·m, sign + or - with equal odds), redrawn while `check_operating_point` refuses the
    loaded point (steady torque + step). Draw order after the operating point: the
    probability's uniform, then start, duration, magnitude, sign. `info["load_step"]` at reset
    holds the drawn step (`t_start` s, `duration` s, `delta_torque_nm` N·m). The step starts
    after the pre-roll, so a fixed scenario keeps its cached start.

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
    2. Truncation: the episode has run `episode_duration`, i.e.
       `ieds_gym.envs.max_episode_steps(episode_duration, action_period)` agent steps (default
       0.5 s = 5000 steps). `episode_duration` and `action_period` are the one source of the
       episode length: the env truncates itself, the ids register no fixed TimeLimit, and
       `env.spec.max_episode_steps` reports the env's own length. A `max_episode_steps` given
       to `gymnasium.make` or `make_vec` must equal it (else `ValueError`, at `make_vec` or
       at the first `reset`); `-1` (no TimeLimit) is always accepted.

    `info` at every step (and at reset): `Te`, `Te_est` (N·m; true torque and the estimate
    from sampled currents), `i_d`, `i_q` (true currents, A), `F_mesh1`, `F_mesh2` (dynamic
    mesh forces, N), `F_bearing` ((3, 3) N, shaft x direction x-y-z), `speed_rpm`, `t` (s),
    `diverged`; step only: `reward_terms`; reset only: `speed_ref_rpm`, `load_torque_nm`
    (the operating point), with randomisation `randomization` (the drawn overrides) and,
    with `load_steps` when a step was drawn, `load_step`.
    For `action_period > 1` the signals are those of the step's last control period;
    `record_periods=True` adds `info["records"]`, the (action_period, layout.N_REC) records
    of every period of the step (columns `layout.R_*`).

    ## Arguments

    ```python
    import gymnasium as gym
    import ieds_gym
    env = gym.make("ieds_gym/TorqueRipple-v1", scenario="condition2", max_voltage=10.0)
    obs, info = env.reset(seed=0)
    ```

    | Parameter              | Type, unit             | Default        |
    |------------------------|------------------------|----------------|
    | `reward_mode`          | str                    | set by the id  |
    | `scenario`             | str or `Scenario`      | "condition1"   |
    | `episode_duration`     | float, s               | 0.5            |
    | `action_period`        | int, control periods   | 1              |
    | `action_mode`          | str                    | "dq"           |
    | `observation`          | str                    | "default"      |
    | `max_voltage`          | float, V               | 10.0           |
    | `increment_scale`      | float, -               | 0.05           |
    | `reward_weights`       | dict[str, float]       | see Rewards    |
    | `params`               | str, IEDSParams, dict  | the scenario's |
    | `domain_randomization` | bool or Randomization  | False          |
    | `load_steps`           | bool or LoadStepRand.  | False          |
    | `bearing_directions`   | str                    | "z"            |
    | `dt`                   | float, s               | 10e-6          |
    | `render_mode`          | str or None            | None           |
    | `record_periods`       | bool                   | False          |
    | `integrator`           | str                    | "multirate"    |

    - `reward_mode`: "torque_ripple" or "bearing_force" (the default weights above).
    - `scenario`: "condition1" (1000 rpm, 10 N·m), "condition2" (plus the 10 -> 30 N·m shock at
      the motor output at 0.5-0.6 s, answered by the torque demand), "condition2_differential"
      (the same step at the differential, speed PI only), "sensor_offset" (plus a 5 A phase-A
      sensor offset), "random", or a `scenarios.Scenario`.
    - `episode_duration`: a whole number of agent steps (else `ValueError`); it sets the
      episode length (Episode End).
    - `action_period`: control periods (100 µs) per agent step, in [1, 100000]; 1 = the agent
      acts at 10 kHz.
    - `action_mode`: "dq" (the d-q voltage), "harmonic" (its Fourier coefficients of
      orders 1, 6, 12, synthesised every control period) or "harmonic_incremental"
      (increments of those coefficients, which the env holds); see Action Space.
    - `observation`: "default" (the 14 elements) or "features" (plus the 18 demodulated
      error features); see Observation Space.
    - `max_voltage`: the action scale, in (0, U_dc/sqrt3] = (0, 66.4] V for the paper drive.
    - `increment_scale`: "harmonic_incremental" only (ignored otherwise): the largest change
      of a held coefficient per agent step, in units of `max_voltage`, in (0, 1].
    - `reward_weights`: weights >= 0 of terms in `tasks.REWARD_TERMS`; the terms it names
      replace the defaults, unknown terms are rejected.
    - `params`: a preset name ("paper", "default") or an `IEDSParams` (the scenario's own
      overrides still apply on top), or a dict of dotted overrides on the scenario's drive,
      e.g. {"sensor.offset_a": 2.0}.
    - `domain_randomization`: True (ranges of `scenarios.Randomization()`) or a
      `Randomization`: parameter overrides redrawn at every reset, on top of `params`.
    - `load_steps`: True (ranges of `scenarios.LoadStepRandomization()`) or a
      `LoadStepRandomization`: a random load step per episode (see Starting State).
    - `bearing_directions`: bearing-force channels, "x", "y", "z", "xy", "xz", "yz" or "xyz".
    - `dt`: integration step; must divide T_s and lie in RK4's stability region (<= 20 µs).
    - `render_mode`: "rgb_array" (recent Te trace and spectrum, (480, 640, 3) uint8) or None.
    - `record_periods`: add `info["records"]`, the per-period records of the step.
    - `integrator`: "multirate" (electrical RK4 at 2 `dt`, mechanics velocity Verlet at
      2 `dt` / 3) or "rk4" (monolithic RK4 on all states at `dt`); see
      `ieds_gym.physics.integrate`.

    The list of arguments with their defaults is `ieds_gym.envs.EnvArgs` (the signature of
    this class is built from it). Unknown arguments raise `TypeError` in Python's own words
    (`IEDSEnv.__init__() got an unexpected keyword argument 'name'`), followed by the allowed
    names; bad values raise `ValueError`, naming what is allowed.

    ## Vectorized environment

    `gymnasium.make_vec(id, num_envs=N)` builds `ieds_gym.envs.IEDSVectorEnv`, which steps
    the N drives in one numba call (prange); each lane equals this env exactly under the same
    seed and actions. `agents.sb3_vec_env.IEDSSB3VecEnv` exposes it as a stable-baselines3
    `VecEnv`.

    ## Version History

    * v1 (ieds-gym 0.2.0): the drive's dynamics changed, so results of v0 and v1 are not
      comparable: the inverter's dead-time/device error is evaluated continuously from the
      instantaneous phase currents (v0 held it over each PWM period), field weakening lets
      the drive run its whole torque-speed envelope up to 4775 rpm, the coast flank has its
      own line of action, the default integrator is the multirate scheme, Condition 2 is the
      paper's load shock at the motor output, and `scenario="random"` draws over the
      envelope. Observation, action and reward layouts are unchanged. Within v1, the opt-in
      `observation="features"` (demodulated error features), `action_mode=
      "harmonic_incremental"` (with `increment_scale`) and `load_steps` were added; the
      default observation, action and dynamics are unchanged (bit for bit), so the ids keep
      -v1.
    * v0 (ieds-gym 0.1.0): initial version. Within v0, the opt-in `action_mode="harmonic"`
      was added (the default "dq" mode unchanged, so the ids kept -v0). `gymnasium.make`
      of a -v0 id now raises gymnasium's `DeprecatedEnv`, naming -v1.
    """

    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES), "render_fps": 10,
                                "control_period": 1e-4, "dt": DEFAULTS.dt,
                                "agent_period": 1e-4}

    def __init__(self, **kwargs: Any):
        """See the class docstring for every argument (units, defaults, allowed values)."""
        self.config = cfg = EnvConfig.from_kwargs(owner=type(self).__name__, **kwargs)
        self.render_mode = cfg.render_mode
        self.metadata = {**type(self).metadata, "control_period": cfg.control_period,
                         "dt": cfg.dt, "agent_period": cfg.action_period * cfg.control_period}
        self.action_space = spaces.Box(-1.0, 1.0, (cfg.n_action,), np.float32)
        lay = cfg.obs_layout
        self.observation_space = spaces.Box(lay.low, lay.high, dtype=np.float32)
        self.max_episode_steps = cfg.n_steps
        self._a = np.zeros(cfg.n_action)
        self._lanes = Lanes(cfg, 1)
        self._views()
        self._elapsed = 0
        self._needs_reset = True
        self._limit_checked = False
        self._hist = TeHistory(1) if cfg.render_mode is not None else None

    __init__.__signature__ = env_signature()  # type: ignore[attr-defined]

    @property
    def spec(self) -> EnvSpec | None:
        """The registration spec, with ``max_episode_steps`` the env's own episode length."""
        return self._spec

    @spec.setter
    def spec(self, value: EnvSpec | None) -> None:
        self._spec = None if value is None else replace(
            value, max_episode_steps=self.max_episode_steps)

    _spec: EnvSpec | None = None

    def _views(self) -> None:
        """Row views of the lane arrays for the kernel (taken again when they grow)."""
        ln = self._lanes
        self._v = (ln.S[0], ln.SI[0], ln.K[0], ln.KI[0], ln.WORK[0], ln.BUF[0], ln.SEG[0],
                   ln.REC[0])
        self._obs = ln.OBS[0]
        self._out = ln.OUT[0]

    # ------------------------------------------------------------------------ reset ---
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode at the pre-rolled steady state (see Starting State).

        Args:
            seed: reseeds ``np_random`` when given; None continues its stream.
            options: ``{"speed_rpm": rpm, "torque_nm": N·m}`` overrides the operating point.

        Raises:
            ValueError: a bad option, or (first reset) a TimeLimit around the env whose
                ``max_episode_steps`` contradicts the env's own episode length.
        """
        super().reset(seed=seed)
        if not self._limit_checked:
            bad = time_limit_conflict(self, self.max_episode_steps)
            if bad is not None:
                cfg = self.config
                raise ValueError(
                    f"max_episode_steps = {bad} contradicts episode_duration = "
                    f"{cfg.episode_duration:g} s / (action_period = {cfg.action_period} x "
                    f"{cfg.control_period:g} s) = {cfg.n_steps} steps: the env truncates at "
                    f"its own length; leave max_episode_steps out or pass {cfg.n_steps}")
            self._limit_checked = True
        op = check_reset_options(options)
        ln = self._lanes
        ln.start([0], [self.np_random], op)
        self._views()
        self._elapsed = 0
        self._needs_reset = False
        if self._hist is not None:
            self._hist.clear(0)
        info = record_info(ln.REC[0, int(ln.SI[0, K.IS_LAST])].tolist())
        info["diverged"] = False
        info["speed_ref_rpm"] = float(ln.ops[0, 0])
        info["load_torque_nm"] = float(ln.ops[0, 1])
        if ln.overrides[0] is not None:
            info["randomization"] = dict(ln.overrides[0])
        step = ln.load_steps[0]
        if step is not None:
            info["load_step"] = load_step_info(step)
        return self._obs.copy(), info

    # ------------------------------------------------------------------------- step ---
    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``action`` (clipped to [-1, 1]) for action_period periods (Action Space).

        Raises:
            ValueError: action not of shape (2,) ("dq") / (12,) (the harmonic modes) or not
                finite.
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
                    "harmonic coefficients in [-1, 1]: " + ", ".join(T.HARMONIC_ACTION_NAMES)
                    if cfg.action_mode == "harmonic" else
                    "increments of the harmonic coefficients in [-1, 1]: "
                    + ", ".join(T.HARMONIC_ACTION_NAMES))
            raise ValueError(f"action must have shape ({cfg.n_action},) with action_mode="
                             f"{cfg.action_mode!r} ({what}); got shape {action.shape}")
        a = self._a
        a[:] = action
        if not K.all_finite(a):
            raise ValueError(f"action must be finite; got {action!r}")
        s, si, k, ki, work, buf, seg, rec = self._v
        st = K.lane_step(s, si, k, ki, work, buf, seg, rec, a, cfg.kernel_mode,
                         cfg.action_period, self._obs, self._out)
        self._elapsed += 1
        o = self._out.tolist()
        info = record_info(rec[si[K.IS_LAST]].tolist())
        info["diverged"] = st != L.ST_OK
        info["reward_terms"] = {"torque_ripple": o[K.Q_TR], "bearing_force": o[K.Q_BF],
                                "action_effort": o[K.Q_AE], "failure": o[K.Q_FAIL]}
        terminated = st != L.ST_OK
        if terminated:
            info["termination_reason"] = L.STATUS_TEXT[st]
            info["status"] = st
            self._needs_reset = True
        if cfg.record_periods:
            info["records"] = rec.copy()
        if self._hist is not None:
            self._hist.push(0, rec[:si[K.IS_NDONE], L.R_TE])
        return (self._obs.copy(), o[K.Q_REWARD], terminated, self._elapsed >= cfg.n_steps,
                info)

    # ----------------------------------------------------------------------- render ---
    def render(self) -> np.ndarray | None:
        """The recent Te trace (up to 0.2 s) and its spectrum as an RGB frame.

        Returns:
            render_mode="rgb_array": a (480, 640, 3) uint8 frame; render_mode=None: None.
        """
        if self._hist is None:
            return None
        cfg = self.config
        speed, torque = self._lanes.ops[0]
        return render_frame(self._hist.recent(0), cfg.control_period, float(speed),
                            cfg.params.motor.pole_pairs,
                            f"{self.spec.id if self.spec else 'IEDSEnv'}: {cfg.scenario_name}, "
                            f"{speed:.0f} rpm, {torque:.1f} N·m")

    def __repr__(self) -> str:
        return f"<IEDSEnv {self.config.reward_mode} {self.config.scenario_name}>"


__all__ = ["IEDSEnv", "time_limit_conflict"]
