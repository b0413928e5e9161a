"""The task layer: what the agent sees, what it is scored on, how its action becomes volts.

Between the physics (SI, float64, :mod:`ieds_gym.physics`) and the Gymnasium environments
(:mod:`ieds_gym.envs`). Everything here is a public constant or a pure function, so a classical
controller, an evaluator and the environments all read one definition:

* the observation layout (``OBS_*``) with the public scale of every element, the opt-in
  elements (``FEATURE_*``: the demodulated error features of ``observation="features"``;
  ``COEF_OBS_NAMES``: the held coefficients of ``action_mode="harmonic_incremental"``),
  :func:`observation_layout` (names, units, scales and bounds of the whole observation for
  given options) and :func:`decode_observation` to turn an observation back into amperes,
  rad/s and N·m;
* the reward terms, each a pure ``@njit`` function of physical signals (``*_term``), their
  normalising scales and default weights;
* the action scaling (:func:`clip_action`, :func:`action_to_voltage`) and the three action
  modes: ``"dq"`` (the d-q compensation voltage itself), ``"harmonic"`` (d-q voltage
  Fourier coefficients of the electrical orders :data:`HARMONIC_ORDERS`, synthesised every
  control period by :func:`synthesise_harmonic`; :func:`harmonic_to_voltage` in numpy) and
  ``"harmonic_incremental"`` (increments of those coefficients, :func:`increment_coefficients`).

The numba functions are called inside the environment's per-step kernel
(:mod:`ieds_gym.envs._kernels`) and can be called from Python with floats just as well.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from numba import njit

from ..physics import layout as L

__all__ = [
    "ACTION_EFFORT_WEIGHT",
    "ACTION_MODES",
    "BEARING_DIRECTIONS",
    "BEARING_FORCE_SCALE",
    "COEF_OBS_NAMES",
    "CURRENT_ERROR_FEATURE_SCALES",
    "CURRENT_SCALE",
    "DEFAULT_REWARD_WEIGHTS",
    "FAILURE_WEIGHT",
    "FEATURE_NAMES",
    "FEATURE_SCALES",
    "FEATURE_SIGNALS",
    "FEATURE_UNITS",
    "HARMONIC_ACTION_NAMES",
    "HARMONIC_ORDERS",
    "INCREMENT_SCALE",
    "N_ACTION",
    "N_FEATURES",
    "N_HARMONIC_ACTION",
    "N_OBS",
    "OBSERVATIONS",
    "OBS_BOUND",
    "OBS_HIGH",
    "OBS_LOW",
    "OBS_NAMES",
    "OBS_SCALES",
    "OBS_UNITS",
    "REWARD_MODES",
    "REWARD_TERMS",
    "SPEED_ERROR_FEATURE_SCALES",
    "SPEED_SCALE",
    "TERM_CAP",
    "TORQUE_RIPPLE_SCALE",
    "TORQUE_SCALE",
    "ObservationLayout",
    "action_effort_term",
    "action_to_voltage",
    "bearing_channel_weights",
    "bearing_force_term",
    "build_observation",
    "clip_action",
    "coefficient_effort_term",
    "decode_observation",
    "demodulate",
    "failure_term",
    "feature_products",
    "harmonic_to_voltage",
    "increment_coefficients",
    "moving_mean_window",
    "observation_layout",
    "synthesise_harmonic",
    "torque_ripple_term",
    "write_features",
]

# ------------------------------------------------------------------------ observation ---
#: Current scale, A: measured and reference d-q currents are divided by it. 100 A is 1.7x the
#: Condition 1 q current (59.5 A at 10 N·m) and 0.56x the rated-torque current (178 A).
CURRENT_SCALE: float = 100.0
#: Mechanical speed scale, rad/s (500 rad/s = 4775 rpm, the rated speed of the paper motor).
SPEED_SCALE: float = 500.0
#: Torque scale, N·m (the rated torque of the paper motor, Table 2).
TORQUE_SCALE: float = 30.0
#: Bound of the scaled physical elements: they are clipped to [-OBS_BOUND, OBS_BOUND], which
#: normal operation never reaches (10 x CURRENT_SCALE = 1000 A; the over-current abort is at
#: 1310 A for the paper preset, so only a failing step can be clipped).
OBS_BOUND: float = 10.0

# index constants (the kernel reads them as compile-time constants)
O_ID_M, O_IQ_M, O_ID_REF, O_IQ_REF = 0, 1, 2, 3
O_SIN1, O_COS1, O_SIN6, O_COS6, O_SIN12, O_COS12 = 4, 5, 6, 7, 8, 9
O_W_M = 10
O_TE_EST = 11
O_PREV_D, O_PREV_Q = 12, 13
N_OBS = 14

#: Name of every observation element, in order.
OBS_NAMES: tuple[str, ...] = (
    "i_d_meas", "i_q_meas", "i_d_ref", "i_q_ref",
    "sin_theta_e", "cos_theta_e", "sin_6theta_e", "cos_6theta_e",
    "sin_12theta_e", "cos_12theta_e",
    "omega_m", "Te_est", "prev_action_d", "prev_action_q",
)
#: Physical unit of every element after multiplying by its scale.
OBS_UNITS: tuple[str, ...] = (
    "A", "A", "A", "A", "-", "-", "-", "-", "-", "-", "rad/s", "N·m", "-", "-",
)
#: physical value = observation x OBS_SCALES (float64, shape (N_OBS,)). The previous action
#: is in action units: multiply by the env's ``max_voltage`` for volts.
OBS_SCALES: np.ndarray = np.array(
    [CURRENT_SCALE] * 4 + [1.0] * 6 + [SPEED_SCALE, TORQUE_SCALE, 1.0, 1.0])
OBS_SCALES.setflags(write=False)
_PHYS = np.array([1] * 4 + [0] * 6 + [1, 1, 0, 0], dtype=bool)
#: Bounds of the observation Box (float32): +-OBS_BOUND for scaled physical signals, +-1 for
#: sin/cos and the previous action.
OBS_HIGH: np.ndarray = np.where(_PHYS, OBS_BOUND, 1.0).astype(np.float32)
OBS_LOW: np.ndarray = -OBS_HIGH
OBS_HIGH.setflags(write=False)
OBS_LOW.setflags(write=False)

_INV_I = 1.0 / CURRENT_SCALE
_INV_W = 1.0 / SPEED_SCALE
_INV_T = 1.0 / TORQUE_SCALE


@njit(cache=True, inline="always")
def _clip(v: float, lo: float, hi: float) -> float:
    return min(max(v, lo), hi)


@njit(cache=True)
def build_observation(c, prev_d: float, prev_q: float, out) -> bool:
    """Write the observation from the controller's samples into ``out``; keep it if not finite.

    Args:
        c: controller state (layout.N_CTRL,), as left by ``step_period``: the signals sampled
            at the end of the last control period (the sample the next control update uses).
        prev_d: the (clipped) d action applied over the last agent step, in [-1, 1].
        prev_q: the same on q.
        out: observation (N_OBS,) float32, overwritten only when every element is finite.

    Returns:
        True when ``out`` was written, False when a sample was not finite (``out`` unchanged).
    """
    th = c[L.C_TH_E]
    v0 = c[L.C_ID_M] * _INV_I
    v1 = c[L.C_IQ_M] * _INV_I
    v2 = c[L.C_ID_REF] * _INV_I
    v3 = c[L.C_IQ_REF] * _INV_I
    v10 = c[L.C_W_M] * _INV_W
    v11 = c[L.C_TE_EST] * _INV_T
    if not (math.isfinite(th) and math.isfinite(v0) and math.isfinite(v1)
            and math.isfinite(v2) and math.isfinite(v3) and math.isfinite(v10)
            and math.isfinite(v11) and math.isfinite(prev_d) and math.isfinite(prev_q)):
        return False
    b = OBS_BOUND
    out[O_ID_M] = _clip(v0, -b, b)
    out[O_IQ_M] = _clip(v1, -b, b)
    out[O_ID_REF] = _clip(v2, -b, b)
    out[O_IQ_REF] = _clip(v3, -b, b)
    out[O_SIN1] = math.sin(th)
    out[O_COS1] = math.cos(th)
    out[O_SIN6] = math.sin(6.0 * th)
    out[O_COS6] = math.cos(6.0 * th)
    out[O_SIN12] = math.sin(12.0 * th)
    out[O_COS12] = math.cos(12.0 * th)
    out[O_W_M] = _clip(v10, -b, b)
    out[O_TE_EST] = _clip(v11, -b, b)
    out[O_PREV_D] = prev_d
    out[O_PREV_Q] = prev_q
    return True


def decode_observation(obs: npt.ArrayLike, max_voltage: float | None = None,
                       observation: str = "default", action_mode: str = "dq") -> dict[str, Any]:
    """Turn observations back into physical signals.

    Args:
        obs: one observation (n,) or a batch (..., n), n = the size of
            ``observation_layout(observation, action_mode)`` (N_OBS for the defaults).
        max_voltage: the env's ``max_voltage`` in V; when given, the previous action is also
            returned in volts (``comp_d``, ``comp_q``).
        observation: the env's ``observation`` option (OBSERVATIONS).
        action_mode: the env's ``action_mode`` (ACTION_MODES; only "harmonic_incremental"
            changes the observation).

    Returns:
        Float64 arrays of shape ``obs.shape[:-1]`` (0-d for one observation): ``i_d_meas``,
        ``i_q_meas``, ``i_d_ref``, ``i_q_ref`` (A, the controller's sampled, offset-corrupted
        currents and its references), ``theta_e`` (rad in (-pi, pi], the sampled electrical
        angle), the six sin/cos entries as observed, ``omega_m`` (rad/s), ``speed_rpm``,
        ``Te_est`` (N·m, torque from the sampled currents), ``prev_action_d``/``_q`` (-1..1)
        and, with ``max_voltage``, ``comp_d``/``comp_q`` (V). With ``observation="features"``
        also every FEATURE_NAMES entry (A or rad/s, unscaled; clipped values stay clipped);
        with "harmonic_incremental" every COEF_OBS_NAMES entry (-1..1, units of max_voltage).

    Raises:
        ValueError: last axis not of the layout's length, or an unknown option.
    """
    lay = observation_layout(observation, action_mode)
    o = np.asarray(obs, dtype=np.float64)
    if o.ndim == 0 or o.shape[-1] != lay.size:
        raise ValueError(f"obs must have shape (..., {lay.size}) with observation="
                         f"{observation!r}, action_mode={action_mode!r}; got {o.shape}")
    phys = o * lay.scales
    out: dict[str, Any] = {name: phys[..., i] for i, name in enumerate(lay.names)}
    out["theta_e"] = np.arctan2(o[..., O_SIN1], o[..., O_COS1])
    out["speed_rpm"] = phys[..., O_W_M] * (60.0 / (2.0 * math.pi))
    if max_voltage is not None:
        out["comp_d"] = phys[..., O_PREV_D] * float(max_voltage)
        out["comp_q"] = phys[..., O_PREV_Q] * float(max_voltage)
    return out


# ----------------------------------------------------------------------------- action ---
#: Action modes (the env's ``action_mode``): "dq", the d-q compensation voltage itself, held
#: for ``action_period`` control periods; "harmonic", d-q voltage Fourier coefficients of the
#: orders HARMONIC_ORDERS, synthesised from the sampled electrical angle every control period;
#: "harmonic_incremental", increments of those coefficients (the env holds the coefficients,
#: :func:`increment_coefficients`), so that a memoryless policy acts as an adaptive law.
ACTION_MODES: tuple[str, ...] = ("dq", "harmonic", "harmonic_incremental")
#: Electrical orders of the harmonic mode: the 1st (phase asymmetry, DC errors) and the 6th and
#: 12th (dead time), the orders of the paper's harmonic current controller (Cui 2025, Sec. 2.3).
HARMONIC_ORDERS: tuple[int, ...] = (1, 6, 12)
#: Harmonic-mode action elements: axis-major (d, then q), then order, then (cos, sin).
HARMONIC_ACTION_NAMES: tuple[str, ...] = tuple(
    f"{axis}_{trig}{h}" for axis in "dq" for h in HARMONIC_ORDERS for trig in ("cos", "sin"))
N_HARMONIC_ACTION: int = len(HARMONIC_ACTION_NAMES)  # 12
#: Action length per mode.
N_ACTION: dict[str, int] = {"dq": 2, "harmonic": N_HARMONIC_ACTION,
                            "harmonic_incremental": N_HARMONIC_ACTION}
#: Default ``increment_scale`` of "harmonic_incremental": the largest change of a held
#: coefficient per agent step, in units of max_voltage (0.05 x 10 V = 0.5 V at the default
#: max_voltage). A coefficient crosses its whole range [-1, 1] in 40 agent steps at full
#: action (0.2 s at action_period 50, 4 ms at action_period 1): small enough that one step
#: is a gentle correction, large enough that an episode (0.5 s) can reach any coefficient.
INCREMENT_SCALE: float = 0.05


@njit(cache=True)
def clip_action(a: float) -> float:
    """One action element clipped to [-1, 1] (out-of-range actions are clipped, not refused)."""
    return min(max(a, -1.0), 1.0)


@njit(cache=True)
def increment_coefficients(coef, a, increment_scale: float) -> None:
    """The "harmonic_incremental" update of the held coefficients, in place.

    ``coef[i] = clip(coef[i] + increment_scale x clip(a[i], -1, 1), -1, 1)``.

    Args:
        coef: the held coefficients (N_HARMONIC_ACTION,), HARMONIC_ACTION_NAMES order, in
            [-1, 1]; updated.
        a: the action (N_HARMONIC_ACTION,), the increments in units of ``increment_scale``.
        increment_scale: the largest change of a coefficient per agent step (> 0).
    """
    for i in range(N_HARMONIC_ACTION):
        coef[i] = clip_action(coef[i] + increment_scale * clip_action(a[i]))


def action_to_voltage(action: npt.ArrayLike, max_voltage: float) -> np.ndarray:
    """Compensation voltage (2,) in V (d, q) for a "dq"-mode action: clipped, times max_voltage.

    The voltage is added to the d and q current-loop outputs (Cui 2025, Fig. 19) and held for
    ``action_period`` control periods.
    """
    return np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0) * float(max_voltage)


@njit(cache=True)
def synthesise_harmonic(coef, theta_e: float) -> tuple[float, float]:
    """The harmonic-mode voltage in units of max_voltage, before its clip to [-1, 1].

    u_d = sum_h (a_d,cos,h cos(h theta_e) + a_d,sin,h sin(h theta_e)), h in HARMONIC_ORDERS,
    likewise u_q; the kernel applies ``clip(max_voltage u, -max_voltage, max_voltage)`` V.

    Args:
        coef: the clipped coefficients (N_HARMONIC_ACTION,), HARMONIC_ACTION_NAMES order.
        theta_e: the sampled electrical angle, rad (``layout.C_TH_E``: the sample the drive's
            current PI uses for the same period).

    Returns:
        (u_d, u_q), dimensionless.
    """
    ud = 0.0
    uq = 0.0
    j = 0
    for h in HARMONIC_ORDERS:
        ch = math.cos(h * theta_e)
        sh = math.sin(h * theta_e)
        ud += coef[j] * ch + coef[j + 1] * sh
        uq += coef[N_HARMONIC_ACTION // 2 + j] * ch + coef[N_HARMONIC_ACTION // 2 + j + 1] * sh
        j += 2
    return ud, uq


def harmonic_to_voltage(action: npt.ArrayLike, theta_e: npt.ArrayLike,
                        max_voltage: float) -> np.ndarray:
    """Compensation voltage in V of a "harmonic"-mode action at electrical angles ``theta_e``.

    The numpy twin of the kernel's synthesis (:func:`synthesise_harmonic`, then the clip to
    +-max_voltage per axis), for analysis, tests and the residual wrapper's harmonic action.

    Args:
        action: (*A, 12) coefficients (clipped to [-1, 1] here), HARMONIC_ACTION_NAMES order
            on the last axis: one action, or a batch.
        theta_e: electrical angles, rad, any shape S that broadcasts with A.
        max_voltage: the env's ``max_voltage``, V.

    Returns:
        (*broadcast(A, S), 2) float64, (comp_d, comp_q) in V.

    Raises:
        ValueError: the last axis of action is not 12 long.
    """
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    if a.ndim == 0 or a.shape[-1] != N_HARMONIC_ACTION:
        raise ValueError(f"a harmonic action has shape ({N_HARMONIC_ACTION},) "
                         f"({', '.join(HARMONIC_ACTION_NAMES)}); got {a.shape}")
    th = np.asarray(theta_e, dtype=np.float64)
    u = np.zeros((*np.broadcast_shapes(a.shape[:-1], th.shape), 2))
    for i, h in enumerate(HARMONIC_ORDERS):
        ch, sh = np.cos(h * th), np.sin(h * th)
        u[..., 0] += a[..., 2 * i] * ch + a[..., 2 * i + 1] * sh
        u[..., 1] += a[..., 6 + 2 * i] * ch + a[..., 6 + 2 * i + 1] * sh
    vmax = float(max_voltage)
    return np.clip(u * vmax, -vmax, vmax)


# ------------------------------------------------------- opt-in observation elements ---
#: Observation options (the env's ``observation``): "default", the N_OBS elements above;
#: "features", those followed by the N_FEATURES demodulated error features.
OBSERVATIONS: tuple[str, ...] = ("default", "features")
#: The error signals of the features: measured d and q current errors i_ref - i_meas (A, the
#: controller's sampled currents, offsets included) and the speed error w_ref - omega_m
#: (rad/s, sampled mechanical speed).
FEATURE_SIGNALS: tuple[str, ...] = ("id_err", "iq_err", "w_err")
#: Feature elements, signal-major, then the electrical order (HARMONIC_ORDERS), then (cos,
#: sin): ``id_err_cos1`` is (2 / W) sum_k (i_d_ref - i_d_meas)_k cos(theta_k) over the last W
#: samples (:func:`feature_products`).
FEATURE_NAMES: tuple[str, ...] = tuple(
    f"{sig}_{trig}{h}" for sig in FEATURE_SIGNALS for h in HARMONIC_ORDERS
    for trig in ("cos", "sin"))
N_FEATURES: int = len(FEATURE_NAMES)  # 18
#: Physical unit of every feature after multiplying by its scale.
FEATURE_UNITS: tuple[str, ...] = ("A",) * 12 + ("rad/s",) * 6
#: Scale (A) of the current-error features of orders 1, 6, 12. Measured amplitudes (plain
#: drive, paper preset) of orders 1 / 6 / 12: Condition 1 d 2.9 / 9.8 / 1.2 A, q 5.8 / 2.3 /
#: 0.31 A; 4000 rpm, 15 N·m (field weakening) d 2.8 / 4.1 / 1.0 A, q 3.5 / 1.1 / 0.16 A;
#: 300-4775 rpm over 2-30 N·m d 0.9-3.4 / 2.1-10 / 0.23-1.3 A, q 3.1-5.8 / 1.1-3.8 / 0.16-0.35
#: A; a 5 A phase-A sensor offset on a drive without the DC error gives 3.4 A (d) / 0.5 A (q)
#: at order 1. So the scaled features are of order 0.1-1.
CURRENT_ERROR_FEATURE_SCALES: tuple[float, ...] = (10.0, 10.0, 1.0)
#: Scale (rad/s) of the speed-error features of orders 1, 6, 12. Measured amplitudes of
#: orders 1 / 6 / 12: Condition 1 0.091 / 0.0056 / 0.00033 rad/s; 4000 rpm, 15 N·m 0.014 /
#: 0.0010 / 0.00043 rad/s; 300-4775 rpm over 2-30 N·m 0.012-0.15 / 0.00085-0.028 /
#: 0.00013-0.0015 rad/s; the 5 A sensor offset alone 0.098 rad/s at order 1 (the speed shows
#: the offset's first-order torque ripple, 0.92 N·m, which the measured currents hide).
SPEED_ERROR_FEATURE_SCALES: tuple[float, ...] = (0.1, 0.01, 0.001)
#: physical feature = scaled feature x FEATURE_SCALES (float64, shape (N_FEATURES,)).
FEATURE_SCALES: np.ndarray = np.array(
    [v for v in CURRENT_ERROR_FEATURE_SCALES for _ in range(2)] * 2
    + [v for v in SPEED_ERROR_FEATURE_SCALES for _ in range(2)])
FEATURE_SCALES.setflags(write=False)
_INV_FEATURE_SCALES = 1.0 / FEATURE_SCALES
_INV_FEATURE_SCALES.setflags(write=False)
#: Observation elements of the held coefficients (action_mode="harmonic_incremental"), in
#: units of max_voltage like the action (HARMONIC_ACTION_NAMES order), bounds +-1.
COEF_OBS_NAMES: tuple[str, ...] = tuple(f"coef_{n}" for n in HARMONIC_ACTION_NAMES)


@njit(cache=True)
def feature_products(c, out) -> None:
    """The N_FEATURES products of one controller sample (FEATURE_NAMES order).

    For each error signal x (FEATURE_SIGNALS) and order h (HARMONIC_ORDERS): x cos(h theta_e)
    and x sin(h theta_e). A feature is (2 / W) x the sum of its product over the last W
    samples (the env keeps the running sums, ``envs._kernels.lane_step``).

    Args:
        c: controller state (layout.N_CTRL,) holding the sample: ``C_ID_REF - C_ID_M`` and
            ``C_IQ_REF - C_IQ_M`` (A), ``C_WREF - C_W_M`` (rad/s), angle ``C_TH_E`` (rad).
        out: (N_FEATURES,) float64, written.
    """
    th = c[L.C_TH_E]
    e_d = c[L.C_ID_REF] - c[L.C_ID_M]
    e_q = c[L.C_IQ_REF] - c[L.C_IQ_M]
    e_w = c[L.C_WREF] - c[L.C_W_M]
    j = 0
    for h in HARMONIC_ORDERS:
        ch = math.cos(h * th)
        sh = math.sin(h * th)
        out[j] = e_d * ch
        out[j + 1] = e_d * sh
        out[6 + j] = e_q * ch
        out[6 + j + 1] = e_q * sh
        out[12 + j] = e_w * ch
        out[12 + j + 1] = e_w * sh
        j += 2


@njit(cache=True)
def write_features(sums, count: int, out, offset: int) -> None:
    """Scaled features into ``out[offset:offset + N_FEATURES]``.

    ``clip((2 / count) sums[i] / FEATURE_SCALES[i], -OBS_BOUND, OBS_BOUND)``, float32.

    Args:
        sums: running sums of the N_FEATURES products over the last ``count`` samples.
        count: samples in the sums (W once the buffer is full), >= 1.
        out: the observation (float32), written from ``offset``.
        offset: index of the first feature (N_OBS).
    """
    g = 2.0 / count
    b = OBS_BOUND
    for i in range(N_FEATURES):
        out[offset + i] = _clip(g * sums[i] * _INV_FEATURE_SCALES[i], -b, b)


def demodulate(x: npt.ArrayLike, theta_e: npt.ArrayLike) -> np.ndarray:
    """The numpy twin of the features of one signal: its (cos, sin) content per order.

    Args:
        x: samples (W,) of one error signal (A or rad/s), oldest first.
        theta_e: their sampled electrical angles (W,), rad.

    Returns:
        (2 x len(HARMONIC_ORDERS),) float64, unscaled: (2 / W) sum x cos(h theta),
        (2 / W) sum x sin(h theta) for h in HARMONIC_ORDERS.
    """
    xs = np.asarray(x, dtype=np.float64)
    th = np.asarray(theta_e, dtype=np.float64)
    out = []
    for h in HARMONIC_ORDERS:
        out += [2.0 / len(xs) * np.sum(xs * np.cos(h * th)),
                2.0 / len(xs) * np.sum(xs * np.sin(h * th))]
    return np.array(out)


@dataclass(frozen=True, eq=False)
class ObservationLayout:
    """Names, units, scales and bounds of the observation for the env's options.

    Build it with :func:`observation_layout`; the arrays are read-only.

    Attributes:
        observation: the env's ``observation`` (OBSERVATIONS).
        action_mode: the env's ``action_mode`` (ACTION_MODES).
        names: one name per element: OBS_NAMES, then FEATURE_NAMES ("features"), then
            COEF_OBS_NAMES ("harmonic_incremental").
        units: their units.
        scales: physical value = observation x scale (float64).
        low: lower bounds of the observation Box (float32).
        high: upper bounds (float32).
        features: index of the first feature, or None.
        coefficients: index of the first held coefficient, or None.
    """

    observation: str
    action_mode: str
    names: tuple[str, ...]
    units: tuple[str, ...]
    scales: np.ndarray
    low: np.ndarray
    high: np.ndarray
    features: int | None
    coefficients: int | None

    @property
    def size(self) -> int:
        """The number of elements."""
        return len(self.names)


@functools.cache
def observation_layout(observation: str = "default",
                       action_mode: str = "dq") -> ObservationLayout:
    """The observation's layout under the env's ``observation`` and ``action_mode``.

    Raises:
        ValueError: an unknown option, naming it, its value and the allowed values.
    """
    if observation not in OBSERVATIONS:
        raise ValueError(f"observation = {observation!r} is unknown; allowed: "
                         f"{list(OBSERVATIONS)}")
    if action_mode not in ACTION_MODES:
        raise ValueError(f"action_mode = {action_mode!r} is unknown; allowed: "
                         f"{list(ACTION_MODES)}")
    names, units = list(OBS_NAMES), list(OBS_UNITS)
    scales, high = [OBS_SCALES], [OBS_HIGH]
    features = coefficients = None
    if observation == "features":
        features = len(names)
        names += FEATURE_NAMES
        units += FEATURE_UNITS
        scales.append(FEATURE_SCALES)
        high.append(np.full(N_FEATURES, OBS_BOUND, np.float32))
    if action_mode == "harmonic_incremental":
        coefficients = len(names)
        names += COEF_OBS_NAMES
        units += ["-"] * N_HARMONIC_ACTION
        scales.append(np.ones(N_HARMONIC_ACTION))
        high.append(np.ones(N_HARMONIC_ACTION, np.float32))
    sc = np.concatenate(scales)
    hi = np.concatenate(high).astype(np.float32)
    lo = -hi
    for a in (sc, hi, lo):
        a.setflags(write=False)
    return ObservationLayout(observation, action_mode, tuple(names), tuple(units), sc, lo, hi,
                             features, coefficients)


# ---------------------------------------------------------------------------- rewards ---
#: Torque-ripple scale, N·m. Uncompensated Condition 1 (Te std 0.65 N·m) gives a mean term of
#: about 0.43.
TORQUE_RIPPLE_SCALE: float = 1.0
#: Bearing-force scale, N. Uncompensated Condition 1 gives a mean z-direction term of about 0.6
#: (dynamic bearing-force std 3.8, 10.9 and 7.1 N on shafts 1-3).
BEARING_FORCE_SCALE: float = 10.0
#: Per-period terms are capped here so that the reward stays finite even when a failing step
#: produces huge (but finite) forces.
TERM_CAP: float = 1e6
#: Default weight of the action-effort term: small against the ripple terms (a 1.5 V injection
#: costs 0.01 x 0.15^2 = 2e-4 per step against ~0.4 of uncompensated ripple).
ACTION_EFFORT_WEIGHT: float = 0.01
#: Default weight of the failure term (1 on a terminating step): a failure costs about half a
#: default-length episode of uncompensated Condition 1 ripple (0.43 x 5000 = 2150), so that
#: ending the episode early is never a way to escape the per-step cost.
FAILURE_WEIGHT: float = 1000.0

#: Reward terms, in the order of the kernel's output.
REWARD_TERMS: tuple[str, ...] = ("torque_ripple", "bearing_force", "action_effort", "failure")
#: Reward modes (the registered ids) and their default weights.
REWARD_MODES: tuple[str, ...] = ("torque_ripple", "bearing_force")
DEFAULT_REWARD_WEIGHTS: dict[str, dict[str, float]] = {
    "torque_ripple": {"torque_ripple": 1.0, "bearing_force": 0.0,
                      "action_effort": ACTION_EFFORT_WEIGHT, "failure": FAILURE_WEIGHT},
    "bearing_force": {"torque_ripple": 0.0, "bearing_force": 1.0,
                      "action_effort": ACTION_EFFORT_WEIGHT, "failure": FAILURE_WEIGHT},
}
#: Allowed ``bearing_directions``: any non-empty combination of the shafts' x (axial),
#: y (radial) and z (tangential) directions, written in x-y-z order.
BEARING_DIRECTIONS: tuple[str, ...] = ("x", "y", "z", "xy", "xz", "yz", "xyz")


@njit(cache=True)
def torque_ripple_term(te: float, te_mean: float) -> float:
    """((Te - mean Te over one electrical period) / TORQUE_RIPPLE_SCALE)^2, capped at TERM_CAP.

    Args:
        te: true electromagnetic torque (eq. 6 on the true currents), N·m.
        te_mean: its moving mean over the last electrical period, N·m.
    """
    d = (te - te_mean) / TORQUE_RIPPLE_SCALE
    v = d * d
    if not (v <= TERM_CAP):  # also catches NaN
        return TERM_CAP
    return v


@njit(cache=True)
def bearing_force_term(dev, weights) -> float:
    """Weighted mean of ((F - mean F over one electrical period) / BEARING_FORCE_SCALE)^2.

    Args:
        dev: deviations of the 9 dynamic bearing forces from their moving means (9,), N,
            shaft-major (shaft 1 x, y, z, shaft 2 x, y, z, shaft 3 x, y, z).
        weights: channel weights (9,) summing to 1 (:func:`bearing_channel_weights`).
    """
    s = 0.0
    for j in range(9):
        d = dev[j] / BEARING_FORCE_SCALE
        s += weights[j] * d * d
    if not (s <= TERM_CAP):
        return TERM_CAP
    return s


@njit(cache=True)
def action_effort_term(a_d: float, a_q: float) -> float:
    """|a|^2 of the clipped "dq"-mode action (dimensionless, in [0, 2])."""
    return a_d * a_d + a_q * a_q


@njit(cache=True)
def coefficient_effort_term(coef) -> float:
    """|a|^2 of the harmonic coefficients (12,) (dimensionless, in [0, 12]).

    The clipped action in "harmonic" mode; the held coefficients (not the increments) in
    "harmonic_incremental" mode, so that both modes penalise the injected voltage alike.
    """
    s = 0.0
    for v in coef:
        s += v * v
    return s


@njit(cache=True)
def failure_term(status: int) -> float:
    """1.0 on a step that ended in a physical failure (kernel status != ST_OK), else 0.0."""
    return 0.0 if status == L.ST_OK else 1.0


def bearing_channel_weights(directions: str) -> np.ndarray:
    """Weights (9,) over the bearing-force records for the given directions, summing to 1.

    Raises:
        ValueError: ``directions`` not one of BEARING_DIRECTIONS.
    """
    if directions not in BEARING_DIRECTIONS:
        raise ValueError(f"bearing_directions = {directions!r} is not allowed; allowed: "
                         f"{list(BEARING_DIRECTIONS)}")
    w = np.zeros(9)
    for shaft in range(3):
        for k, axis in enumerate("xyz"):
            if axis in directions:
                w[3 * shaft + k] = 1.0
    return w / w.sum()


def moving_mean_window(pole_pairs: int, speed_rpm: float, control_period: float) -> int:
    """Samples in one electrical period at the reference speed: round(60 / (P_n n) / T_s).

    Raises:
        ValueError: the window would be shorter than 2 samples or not finite.
    """
    w = 60.0 / (pole_pairs * speed_rpm) / control_period
    if not (math.isfinite(w) and w >= 1.5):
        raise ValueError(f"electrical period at {speed_rpm!r} rpm with {pole_pairs} pole pairs is "
                         f"{w!r} control periods; the moving mean needs at least 2")
    return int(round(w))
