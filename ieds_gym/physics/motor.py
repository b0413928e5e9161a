"""PMSM d-q model, inverter voltage error and current sensing (Cui 2025, eq. 1-10).

Small pure numba kernels over scalars and the flat parameter vectors ``p`` (float64) and
``ip`` (int64, the pole pairs) (:mod:`ieds_gym.physics.layout`). Hand-written because they run
inside the integrator kernel.
"""

from __future__ import annotations

import math

from numba import njit

from . import layout as L

SQRT3 = math.sqrt(3.0)


@njit(cache=True, inline="always")
def park(a: float, b: float, s: float, c: float) -> tuple[float, float]:
    """alpha-beta -> d-q with sin/cos of the electrical angle (amplitude-invariant)."""
    return a * c + b * s, -a * s + b * c


@njit(cache=True, inline="always")
def inv_park(d: float, q: float, s: float, c: float) -> tuple[float, float]:
    """d-q -> alpha-beta."""
    return d * c - q * s, d * s + q * c


@njit(cache=True, inline="always")
def clarke(a: float, b: float, c: float) -> tuple[float, float]:
    """Abc -> alpha-beta, amplitude-invariant; the zero sequence is dropped (floating neutral)."""
    return (2.0 * a - b - c) / 3.0, (b - c) / SQRT3


@njit(cache=True, inline="always")
def inv_clarke(alpha: float, beta: float) -> tuple[float, float, float]:
    """alpha-beta -> abc (no zero sequence)."""
    a = alpha
    b = -0.5 * alpha + 0.5 * SQRT3 * beta
    return a, b, -a - b


@njit(cache=True, inline="always")
def torque(i_d: float, i_q: float, p, ip) -> float:
    """Electromagnetic torque, N·m (eq. 6)."""
    return 1.5 * ip[L.IP_POLE_PAIRS] * (p[L.P_PSI] * i_q + (p[L.P_LD] - p[L.P_LQ]) * i_d * i_q)


@njit(cache=True, inline="always")
def current_derivs(i_d: float, i_q: float, u_d: float, u_q: float, w_e: float, p):
    """di_d/dt, di_q/dt in A/s from eq. 3-5 solved for the derivatives."""
    did = (u_d - p[L.P_RS] * i_d + w_e * p[L.P_LQ] * i_q) / p[L.P_LD]
    diq = (u_q - p[L.P_RS] * i_q - w_e * (p[L.P_LD] * i_d + p[L.P_PSI])) / p[L.P_LQ]
    return did, diq


# tanh(x) rounds to exactly +-1.0 in float64 for |x| >= 19.0616 (1 - tanh x < 2^-54); past
# this bound the smoothed sign skips the libm call (same result bit for bit, a test checks it).
TANH_SATURATION = 19.1


@njit(cache=True, inline="always")
def smooth_sign(x: float) -> float:
    """tanh(x), with the saturated range returned directly (the inverter error evaluates it
    three times per right-hand side, mostly at currents far above i_threshold).
    """
    if x > TANH_SATURATION:
        return 1.0
    if x < -TANH_SATURATION:
        return -1.0
    return math.tanh(x)


@njit(cache=True, inline="always")
def electrical_derivs(i_d: float, i_q: float, u_a: float, u_b: float, s: float, c: float,
                      w_e: float, p) -> tuple[float, float]:
    """di_d/dt, di_q/dt in A/s with the inverter voltage: the held alpha-beta command
    ``(u_a, u_b)`` plus the inverter error of the *instantaneous* phase currents (eq. 3-5, 8-9).

    ``s``, ``c``: sin and cos of the electrical angle; ``w_e``: electrical speed, rad/s.
    """
    i_al, i_be = inv_park(i_d, i_q, s, c)
    ia, ib, ic = inv_clarke(i_al, i_be)
    ea, eb = inverter_error_ab(ia, ib, ic, p)
    u_d, u_q = park(u_a + ea, u_b + eb, s, c)
    return current_derivs(i_d, i_q, u_d, u_q, w_e, p)


@njit(cache=True, inline="always")
def inverter_error_ab(i_a: float, i_b: float, i_c: float, p) -> tuple[float, float]:
    """alpha-beta inverter error voltage, V, averaged over one PWM period, for the phase
    currents at that instant (evaluated continuously inside the integrator, not held).

    Each phase loses ``du * sign(i_x)`` to dead time and device drop (eq. 8-9, modelled as a
    voltage per docs/MODEL.md §1, sign smoothed by tanh over the PWM ripple scale), and gains
    its leg's DC error (phase asymmetry). The Y-connected winding rejects the common mode, which
    the amplitude-invariant Clarke transform drops. The square-wave error produces the 6n +- 1
    phase (6n d-q) harmonics; the DC errors produce a 1st-order d-q harmonic.
    """
    du = p[L.P_DU]
    ith = p[L.P_ITH]
    ea = -du * smooth_sign(i_a / ith) + p[L.P_DCA]
    eb = -du * smooth_sign(i_b / ith) + p[L.P_DCB]
    ec = -du * smooth_sign(i_c / ith) + p[L.P_DCC]
    return clarke(ea, eb, ec)


@njit(cache=True, inline="always")
def sample_currents(i_a: float, i_b: float, s: float, c: float, p) -> tuple[float, float]:
    """Measured d-q currents from two phase sensors with offsets (eq. 10), A.

    Phase C is reconstructed as -(A + B), as in a two-sensor drive, so the offsets appear as a
    rotating 1st-order error in d-q.
    """
    ia = i_a + p[L.P_OFFA]
    ib = i_b + p[L.P_OFFB]
    alpha = ia
    beta = (ia + 2.0 * ib) / SQRT3
    return park(alpha, beta, s, c)
