"""Operating scenarios of the drive.

The paper's Conditions 1 and 2, the sensor-offset variant, any operating point, and randomised
drives for training and held-out evaluation.

A :class:`Scenario` is pure data (frozen); ``params()`` builds the drive and
``external_torque(t)`` the load profile, so the simulator, the environment and the benchmark
all read the same definition.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..physics import layout as L
from ..physics.params import IEDSParams, ParameterError, get_preset

# Torsional DOF where a load change can act. Condition 2's shock acts at the motor output (the
# input shaft), where the paper states it; condition2_differential's at the differential, where
# the wheel-end load enters the reducer (at the vehicle body a step is absorbed by the body's
# inertia and the soft tyres).
LOAD_NODES: dict[str, tuple[int, ...]] = {
    "motor": (0,), "input_shaft": (1,), "intermediate_shaft": (2,), "differential": (4,),
    "wheels": (5, 6), "body": (7,)}


@dataclass(frozen=True)
class LoadStep:
    """A load change: ``delta_torque_nm`` (motor-side equivalent, N·m) from ``t_start`` for
    ``duration`` s at ``node`` (one of LOAD_NODES). With ``feedforward`` the vehicle
    controller answers it: the drive's torque demand (fed forward past the speed PI, layout
    ``E_TFF``) rises by the same motor-side torque over the same interval.
    """

    t_start: float
    duration: float
    delta_torque_nm: float
    node: str = "differential"
    feedforward: bool = False

    def __post_init__(self) -> None:
        if self.node not in LOAD_NODES:
            raise ParameterError(f"load step node = {self.node!r} is unknown; allowed: "
                                 f"{sorted(LOAD_NODES)}")
        for name in ("t_start", "duration"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(f"load step {name} = {v!r} s: allowed range [0, inf) s")
        if not math.isfinite(self.delta_torque_nm):
            raise ParameterError(f"load step delta_torque_nm = {self.delta_torque_nm!r}: must be "
                                 "finite")


@dataclass(frozen=True)
class Scenario:
    """A drive, an operating point and a load profile.

    Attributes:
        name: identifier.
        speed_rpm: motor speed reference, rpm.
        torque_nm: steady motor-side load torque, N·m (acts at the vehicle body, scaled by the
            gear ratio: 10 N·m -> 68.3 N·m).
        duration: simulated time, s.
        preset: parameter preset name ("paper" or "default").
        overrides: dotted-name parameter overrides, e.g. {"sensor.offset_a": 5.0}.
        load_steps: load changes on top of the steady load.
        settle: time after which metrics are taken, s (the equilibrium start settles in 0.2 s).
    """

    name: str
    speed_rpm: float = 1000.0
    torque_nm: float = 10.0
    duration: float = 1.5
    preset: str = "paper"
    overrides: tuple[tuple[str, float], ...] = ()
    load_steps: tuple[LoadStep, ...] = ()
    settle: float = 0.2
    description: str = ""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ParameterError(f"duration = {self.duration!r} s: allowed range (0, inf) s")
        if not (math.isfinite(self.settle) and 0 <= self.settle < self.duration):
            raise ParameterError(f"settle = {self.settle!r} s: allowed range [0, duration = "
                                 f"{self.duration}) s")

    def params(self) -> IEDSParams:
        """The scenario's drive: its preset with its overrides."""
        return get_preset(self.preset).with_overrides(dict(self.overrides))

    def replace(self, **kw: Any) -> Scenario:
        """A copy with the given fields replaced."""
        return dataclasses.replace(self, **kw)

    def external_torque(self, p: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Load changes (n, layout.N_EXT) in N·m at the period start times ``t``.

        The steady body load is added by the simulator. Motor-side torques are scaled to the
        node by the gear ratio.
        """
        out = np.zeros((len(t), L.N_EXT))
        r1 = p[L.P_MESH1 + L.M_RBG] / p[L.P_MESH1 + L.M_RBP]
        r2 = p[L.P_MESH2 + L.M_RBG] / p[L.P_MESH2 + L.M_RBP]
        scale = {"motor": 1.0, "input_shaft": 1.0, "intermediate_shaft": r1,
                 "differential": r1 * r2, "wheels": r1 * r2, "body": r1 * r2}
        for st in self.load_steps:
            on = (t >= st.t_start - 1e-12) & (t < st.t_start + st.duration - 1e-12)
            nodes = LOAD_NODES[st.node]
            for j in nodes:
                out[on, j] -= st.delta_torque_nm * scale[st.node] / len(nodes)
            if st.feedforward:
                out[on, L.E_TFF] += st.delta_torque_nm
        return out


def condition1(**kw: Any) -> Scenario:
    """Paper Condition 1: 1000 rpm, 10 N·m, steady state (Sec. 3.2.1)."""
    return Scenario("condition1", 1000.0, 10.0, description="1000 rpm, 10 N·m steady (paper "
                    "Condition 1)").replace(**kw)


def condition2(**kw: Any) -> Scenario:
    """Paper Condition 2 (Sec. 3.2.2): Condition 1 plus a shock that raises the load torque at
    the motor output from 10 to 30 N·m at 0.5 s for 0.1 s, at constant speed.

    Load model: the shock acts at the motor output (the reducer's input shaft, the gear-1
    node), and the vehicle's torque demand answers it with the same +20 N·m fed forward past
    the speed PI (an EV drive's torque command; the paper's speed PI, unchanged, only trims),
    so the motor torque follows 10 -> 30 N·m at near-constant speed; before the shock the
    run is Condition 1 exactly. See docs/MODEL.md §9.4.
    """
    return Scenario("condition2", 1000.0, 10.0, duration=1.0,
                    load_steps=(LoadStep(0.5, 0.1, 20.0, "input_shaft", feedforward=True),),
                    description="Condition 1 with a 10 -> 30 N·m load shock at the motor output "
                    "at 0.5-0.6 s, answered by the torque demand (paper Condition 2)"
                    ).replace(**kw)


def condition2_differential(**kw: Any) -> Scenario:
    """Condition 1 plus a 10 -> 30 N·m (motor-side) load step at the differential at 0.5 s for
    0.1 s, with no torque demand: the speed PI alone answers it, so the motor torque lags
    (about 24 N·m peak) while the drivetrain rings and the speed dips about 26 rpm.
    """
    return Scenario("condition2_differential", 1000.0, 10.0, duration=1.0,
                    load_steps=(LoadStep(0.5, 0.1, 20.0, "differential"),),
                    description="Condition 1 with a 10 -> 30 N·m (motor-side) load step at the "
                    "differential at 0.5-0.6 s, speed PI only").replace(**kw)


def sensor_offset(offset_a: float = 5.0, offset_b: float = 0.0, **kw: Any) -> Scenario:
    """The paper preset plus a current-sensor offset (docs/MODEL.md §3).

    Its ripple cannot be removed by a controller that reads only the measured currents.
    """
    return Scenario("sensor_offset", 1000.0, 10.0,
                    overrides=(("sensor.offset_a", offset_a), ("sensor.offset_b", offset_b)),
                    description=f"Condition 1 plus a {offset_a:g} A / {offset_b:g} A current-"
                    "sensor offset on phases A/B").replace(**kw)


def operating_point(speed_rpm: float, torque_nm: float, duration: float = 1.0,
                    load_steps: tuple[LoadStep, ...] = (), **kw: Any) -> Scenario:
    """Any operating point of the paper drive."""
    return Scenario(f"op_{speed_rpm:g}rpm_{torque_nm:g}Nm", speed_rpm, torque_nm, duration,
                    load_steps=load_steps, **kw)


SCENARIOS = {"condition1": condition1, "condition2": condition2,
             "condition2_differential": condition2_differential, "sensor_offset": sensor_offset}


def get_scenario(name: str, **kw: Any) -> Scenario:
    """A named scenario of SCENARIOS built with ``kw``; unknown names raise, listing them."""
    try:
        return SCENARIOS[name](**kw)
    except KeyError:
        raise ParameterError(f"scenario {name!r} is unknown; allowed: {sorted(SCENARIOS)}") \
            from None


@dataclass(frozen=True)
class Randomization:
    """Ranges of the randomised drive (uniform draws from the env's ``np_random``).

    Each entry: dotted parameter name -> (low, high). The defaults span plausible drives around
    the paper preset: dead-time error, phase asymmetry, sensor offsets, mesh phases, motor
    constants. Used by ``scenario="random"`` with ``domain_randomization=True``.
    """

    ranges: dict[str, tuple[float, float]] = field(default_factory=lambda: {
        "inverter.deadtime_error_scale": (2.0, 5.0),
        "inverter.dc_error_a": (-2.0, 2.0),
        "inverter.dc_error_b": (-1.0, 1.0),
        "sensor.offset_a": (-3.0, 3.0),
        "sensor.offset_b": (-3.0, 3.0),
        "stage1.phase": (-math.pi, math.pi),
        "stage2.phase": (-math.pi, math.pi),
        "motor.psi_f": (0.0266, 0.0294),
        "motor.R_s": (0.0108, 0.0132),
        "motor.L_d": (0.09e-3, 0.11e-3),
        "motor.L_q": (0.117e-3, 0.143e-3),
    })

    def sample(self, rng: np.random.Generator) -> dict[str, float]:
        """One draw of every override, uniform over its range, from ``rng``."""
        return {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in self.ranges.items()}


# Operating-point range of scenario="random": speed (rpm) x motor torque (N·m), uniform, up to
# the paper motor's rated speed and torque (Table 2: 4775 rpm, 30 N·m), which field weakening
# puts inside its envelope (benchmarks/envelope.py); a drive whose envelope is smaller (other
# parameters, control.field_weakening = 0) redraws the points its check refuses.
RANDOM_SPEED_RPM = (300.0, 4775.0)
RANDOM_TORQUE_NM = (2.0, 30.0)


@dataclass(frozen=True)
class LoadStepRandomization:
    """Ranges of the random load step of the env's ``load_steps`` (Condition 2-style shocks).

    At every reset, with probability ``probability``, one :class:`LoadStep` at ``node`` (with
    the torque demand's ``feedforward`` answer, as in :func:`condition2`) is drawn from the
    env's ``np_random`` and added to the scenario's own load profile: its start uniform over
    the episode (scenario time [settle, settle + episode_duration)), its duration uniform over
    ``duration`` and its motor-side torque ``sign x magnitude``, the magnitude uniform over
    ``delta_torque_nm`` and the sign + or - with equal odds. A step whose loaded point (the
    steady operating point's torque plus the step) the drive cannot hold
    (``physics.simulator.check_operating_point``, e.g. below 0 N·m or beyond the envelope) is
    redrawn (start, duration, magnitude and sign).

    Attributes:
        probability: chance of a load step in an episode, in [0, 1].
        delta_torque_nm: (low, high) magnitude of the step, N·m (motor side), 0 < low <= high.
        duration: (low, high) length of the step, s, 0 < low <= high.
        node: where the step acts (LOAD_NODES); the motor output by default, as Condition 2.
        feedforward: the vehicle's torque demand answers the step (as Condition 2).
    """

    probability: float = 0.5
    delta_torque_nm: tuple[float, float] = (2.0, 20.0)
    duration: tuple[float, float] = (0.02, 0.1)
    node: str = "input_shaft"
    feedforward: bool = True

    def __post_init__(self) -> None:
        p = self.probability
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not 0.0 <= p <= 1.0:
            raise ParameterError(f"LoadStepRandomization.probability = {p!r}: allowed range "
                                 "[0, 1]")
        for name, unit in (("delta_torque_nm", "N·m"), ("duration", "s")):
            v = getattr(self, name)
            ok = (isinstance(v, tuple) and len(v) == 2
                  and all(isinstance(e, (int, float)) and not isinstance(e, bool)
                          and math.isfinite(e) for e in v)
                  and 0.0 < v[0] <= v[1])
            if not ok:
                raise ParameterError(f"LoadStepRandomization.{name} = {v!r}: allowed: a tuple "
                                     f"(low, high) {unit} with 0 < low <= high")
        if self.node not in LOAD_NODES:
            raise ParameterError(f"LoadStepRandomization.node = {self.node!r} is unknown; "
                                 f"allowed: {sorted(LOAD_NODES)}")
        if not isinstance(self.feedforward, bool):
            raise ParameterError(f"LoadStepRandomization.feedforward = {self.feedforward!r}: "
                                 "allowed: True or False")

    def draw_step(self, rng: np.random.Generator, t_begin: float,
                  episode_duration: float) -> LoadStep:
        """One step drawn from ``rng`` in this order: the start, uniform over
        [t_begin, t_begin + episode_duration) s (scenario time), the duration, the magnitude,
        the sign. Whether an episode has a step at all is the caller's first draw
        (``rng.uniform() < probability``, ``envs.lanes.draw_load_step``).
        """
        t_start = float(t_begin + rng.uniform(0.0, episode_duration))
        duration = float(rng.uniform(*self.duration))
        magnitude = float(rng.uniform(*self.delta_torque_nm))
        sign = 1.0 if rng.uniform() < 0.5 else -1.0
        return LoadStep(t_start, duration, sign * magnitude, self.node, self.feedforward)
