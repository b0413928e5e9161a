"""The drive's own field-oriented control at the control rate (10 kHz).

Speed PI -> i_q reference (i_d* = 0), d-q current PI with decoupling, the harmonic
compensation voltage added to the current-loop output (the injection point of Cui 2025,
Fig. 19), the voltage limited to the circle U_dc / sqrt 3, one sample of computation delay, and
the inverter's voltage held constant in the stationary frame over each PWM period.
Hand-written numba kernel: it runs inside the stepping loop.
"""

from __future__ import annotations

import math

from numba import njit

from . import layout as L
from .motor import SQRT3, inv_clarke, inv_park, inverter_error_ab, sample_currents, torque


@njit(cache=True, inline="always")
def _measure(x, p):
    """What the drive samples at state x.

    The electrical angle, speed, sin/cos, true phase currents and the sensed
    (offset-corrupted) d-q currents.
    """
    th_e = p[L.P_POLE_PAIRS] * x[L.X_TH0]
    w_m = x[L.X_OM0]
    s = math.sin(th_e)
    co = math.cos(th_e)
    i_al, i_be = inv_park(x[L.X_ID], x[L.X_IQ], s, co)
    ia, ib, ic = inv_clarke(i_al, i_be)
    id_m, iq_m = sample_currents(ia, ib, s, co, p)
    return th_e, w_m, s, co, ia, ib, ic, id_m, iq_m


@njit(cache=True, inline="always")
def _speed_pi(c, p, w_m: float):
    """Speed PI in torque units with a clamped integrator (anti-windup).

    Returns the updated integrator and the torque reference, N·m. Pure: the caller decides
    whether to store.
    """
    tmax = p[L.P_TMAX]
    e_w = c[L.C_WREF] - w_m
    iw = min(max(c[L.C_INT_W] + p[L.P_KIW] * p[L.P_TS] * e_w, -tmax), tmax)
    return iw, min(max(p[L.P_KPW] * e_w + iw, -tmax), tmax)


@njit(cache=True)
def sample_into(x, c, p) -> None:
    """Write what the controller measures at state x into ``c``, without updating integrators.

    That is C_ID_M .. C_TE_EST, C_TH_E, C_W_M and the current references the speed PI will
    produce from them. Called at the end of every period, so ``c`` always holds the sample the next
    control update will use: the observation an agent acts on has the same one-period delay to
    the inverter as the current PI.
    """
    th_e, w_m, s, co, ia, ib, ic, id_m, iq_m = _measure(x, p)
    _, t_ref = _speed_pi(c, p, w_m)
    c[L.C_ID_M] = id_m
    c[L.C_IQ_M] = iq_m
    c[L.C_ID_REF] = 0.0
    c[L.C_IQ_REF] = t_ref / p[L.P_KT]
    c[L.C_TH_E] = th_e
    c[L.C_W_M] = w_m
    c[L.C_TE_EST] = torque(id_m, iq_m, p)


@njit(cache=True)
def control_update(x, c, p, comp_d: float, comp_q: float) -> None:
    """Sample at the start of a control period and update the controller state ``c`` in place.

    Sets the alpha-beta voltage applied over the coming period (``C_UA``, ``C_UB``): the command
    computed one period earlier plus the inverter error for the present phase currents; then
    computes the new command (applied from the next period on).

    Args:
        x: continuous state (36,).
        c: controller state (N_CTRL,), updated in place.
        p: parameter vector.
        comp_d: harmonic compensation voltage added to the d loop output, V.
        comp_q: the same on q, V.
    """
    th_e, w_m, s, co, ia, ib, ic, id_m, iq_m = _measure(x, p)
    w_e = p[L.P_POLE_PAIRS] * w_m
    ts = p[L.P_TS]
    iw, t_ref = _speed_pi(c, p, w_m)
    c[L.C_INT_W] = iw
    iq_ref = t_ref / p[L.P_KT]
    id_ref = 0.0
    # current PI with decoupling, plus the harmonic compensation voltage
    ed = id_ref - id_m
    eq = iq_ref - iq_m
    vd = p[L.P_KPD] * ed + c[L.C_INT_D] - w_e * p[L.P_LQ] * iq_m + comp_d
    vq = p[L.P_KPQ] * eq + c[L.C_INT_Q] + w_e * (p[L.P_LD] * id_m + p[L.P_PSI]) + comp_q
    umax = p[L.P_UDC] / SQRT3
    mag = math.sqrt(vd * vd + vq * vq)
    if mag > umax:
        vd *= umax / mag
        vq *= umax / mag
        c[L.C_SAT] = 1.0  # conditional integration: hold the integrators while limited
    else:
        c[L.C_SAT] = 0.0
        c[L.C_INT_D] += p[L.P_KID] * ts * ed
        c[L.C_INT_Q] += p[L.P_KIQ] * ts * eq
    # applied over this period: last period's command plus the inverter error
    ea, eb = inverter_error_ab(ia, ib, ic, p)
    c[L.C_UA] = c[L.C_CMD_A] + ea
    c[L.C_UB] = c[L.C_CMD_B] + eb
    # new command, rotated ahead by the delay compensation angle
    th_c = th_e + p[L.P_DELAY_COMP] * w_e * ts
    c[L.C_CMD_A], c[L.C_CMD_B] = inv_park(vd, vq, math.sin(th_c), math.cos(th_c))
    c[L.C_ID_M] = id_m
    c[L.C_IQ_M] = iq_m
    c[L.C_ID_REF] = id_ref
    c[L.C_IQ_REF] = iq_ref
    c[L.C_TH_E] = th_e
    c[L.C_W_M] = w_m
    c[L.C_VD] = vd
    c[L.C_VQ] = vq
    c[L.C_COMP_D] = comp_d
    c[L.C_COMP_Q] = comp_q
    c[L.C_TE_EST] = torque(id_m, iq_m, p)
