"""The drive's own field-oriented control at the control rate (10 kHz).

Speed PI (plus the vehicle's torque demand fed forward) -> torque reference -> d-q
current references (i_d* = 0 as in the paper, or MTPA, and field weakening beyond the voltage
limit), d-q current PI with decoupling, the harmonic
compensation voltage added to the current-loop output (the injection point of Cui 2025,
Fig. 19), the voltage limited to the circle U_dc / sqrt 3, one sample of computation delay, and
the inverter's voltage held constant in the stationary frame over each PWM period.
Hand-written numba kernel: it runs inside the stepping loop.
"""

from __future__ import annotations

import math

from numba import njit

from . import layout as L
from .motor import SQRT3, inv_clarke, inv_park, sample_currents, torque


@njit(cache=True, inline="always")
def _measure(x, p, ip):
    """What the drive samples at state x.

    The electrical angle, speed, sin/cos, true phase currents and the sensed
    (offset-corrupted) d-q currents.
    """
    th_e = ip[L.IP_POLE_PAIRS] * x[L.X_TH0]
    w_m = x[L.X_OM0]
    s = math.sin(th_e)
    co = math.cos(th_e)
    i_al, i_be = inv_park(x[L.X_ID], x[L.X_IQ], s, co)
    i_a, i_b, i_c = inv_clarke(i_al, i_be)
    id_m, iq_m = sample_currents(i_a, i_b, s, co, p)
    return th_e, w_m, s, co, i_a, i_b, i_c, id_m, iq_m


@njit(cache=True, inline="always")
def _speed_pi(c, p, w_m: float):
    """Speed PI in torque units with a clamped integrator (anti-windup), plus the vehicle's
    torque demand fed forward (``C_TFF``, zero unless a scenario sets it): the updated
    integrator and the torque reference, N·m. Pure: the caller decides whether to store.
    """
    tmax = p[L.P_TMAX]
    e_w = c[L.C_WREF] - w_m
    iw = min(max(c[L.C_INT_W] + p[L.P_KIW] * p[L.P_TS] * e_w, -tmax), tmax)
    return iw, min(max(p[L.P_KPW] * e_w + iw + c[L.C_TFF], -tmax), tmax)


@njit(cache=True, inline="always")
def steady_voltage_dq(i_d: float, i_q: float, w_e: float, p):
    """d-q voltage (V) the drive must command to hold the currents (i_d, i_q) at electrical
    speed w_e in steady state (eq. 3-5 without the derivatives), including the mean inverter
    error, which opposes the current vector with the fundamental 4 du / pi of the per-phase
    square wave, smoothed like the tanh sign over i_threshold.
    """
    g = p[L.P_EINV] / math.sqrt(i_d * i_d + i_q * i_q + p[L.P_ITH] * p[L.P_ITH])
    u_d = p[L.P_RS] * i_d - w_e * p[L.P_LQ] * i_q + g * i_d
    u_q = p[L.P_RS] * i_q + w_e * (p[L.P_LD] * i_d + p[L.P_PSI]) + g * i_q
    return u_d, u_q


@njit(cache=True, inline="always")
def _voltage_sq(i_d: float, i_q: float, w_e: float, p) -> float:
    u_d, u_q = steady_voltage_dq(i_d, i_q, w_e, p)
    return u_d * u_d + u_q * u_q


@njit(cache=True, inline="always")
def _iq_for_torque(t_ref: float, i_d: float, p, ip) -> float:
    """Q current (A) that gives torque t_ref with d current i_d (eq. 6 solved for i_q)."""
    return t_ref / (1.5 * ip[L.IP_POLE_PAIRS] * (p[L.P_PSI] + (p[L.P_LD] - p[L.P_LQ]) * i_d))


@njit(cache=True)
def _mtpa(t_ref: float, p, ip):
    """Maximum-torque-per-ampere currents (A) for torque t_ref: on the MTPA curve
    i_d = 2 dL i_q^2 / (psi + sqrt(psi^2 + 4 dL^2 i_q^2)), dL = L_d - L_q (dT/d(angle) = 0 at
    fixed |i|), with i_q found by bisection on the torque (monotone in |i_q|, at most
    t_ref / K_t since the reluctance torque helps).
    """
    psi = p[L.P_PSI]
    dl = p[L.P_LD] - p[L.P_LQ]
    k = 1.5 * ip[L.IP_POLE_PAIRS]
    lo, hi = 0.0, abs(t_ref) / p[L.P_KT]
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        i_d = 2.0 * dl * mid * mid / (psi + math.sqrt(psi * psi + 4.0 * dl * dl * mid * mid))
        if k * mid * (psi + dl * i_d) < abs(t_ref):
            lo = mid
        else:
            hi = mid
    i_q = 0.5 * (lo + hi)
    i_d = 2.0 * dl * i_q * i_q / (psi + math.sqrt(psi * psi + 4.0 * dl * dl * i_q * i_q))
    return i_d, math.copysign(i_q, t_ref)


@njit(cache=True)
def _least_voltage_id(t_ref: float, w_e: float, a: float, b: float, p, ip) -> float:
    """The d current in [a, b] (A) at which torque t_ref needs the least steady voltage
    (golden-section search; the voltage is unimodal in i_d there).
    """
    g = 0.5 * (math.sqrt(5.0) - 1.0)
    c = b - g * (b - a)
    d = a + g * (b - a)
    fc = _voltage_sq(c, _iq_for_torque(t_ref, c, p, ip), w_e, p)
    fd = _voltage_sq(d, _iq_for_torque(t_ref, d, p, ip), w_e, p)
    for _ in range(50):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = _voltage_sq(c, _iq_for_torque(t_ref, c, p, ip), w_e, p)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = _voltage_sq(d, _iq_for_torque(t_ref, d, p, ip), w_e, p)
    return 0.5 * (a + b)


@njit(cache=True)
def current_references(t_ref: float, w_e: float, p, ip):
    """d-q current references (A) for the torque reference t_ref (N·m) at electrical speed
    w_e (rad/s), and whether they respect the drive's voltage and current limits.

    Below the voltage limit: i_d* = 0, i_q* = t_ref / K_t (the paper's FOC), or the MTPA point
    with ``control.mtpa = 1`` (``ip[IP_MTPA]``). Beyond it, with ``control.field_weakening = 1``
    (``ip[IP_FW]``): the least negative i_d (bisection) whose steady voltage
    (``steady_voltage_dq``, mean inverter error included) is on the limit ``p[P_UREF]``, with
    i_q from the torque equation; beyond zero d flux (i_d = -psi_f / L_d) down to the i_d of
    least voltage. The current vector is limited to ``p[P_IMAX]`` by reducing i_q.

    Returns:
        (i_d*, i_q*, feasible): feasible is False when the torque needs more voltage or current
        than the limits allow (the returned currents are then the closest the drive can do).
    """
    if ip[L.IP_MTPA] != 0:
        i_d, i_q = _mtpa(t_ref, p, ip)
    else:
        i_d, i_q = 0.0, t_ref / p[L.P_KT]
    u2 = p[L.P_UREF] * p[L.P_UREF]
    ok = True
    if _voltage_sq(i_d, i_q, w_e, p) > u2:
        if ip[L.IP_FW] != 0:
            hi = i_d  # the voltage exceeds the limit at hi and not at lo
            lo = -min(p[L.P_PSI] / p[L.P_LD], p[L.P_IMAX])  # zero d flux
            if _voltage_sq(lo, _iq_for_torque(t_ref, lo, p, ip), w_e, p) > u2:
                # the least voltage lies deeper (the reluctance torque lowers i_q): find it
                hi = lo
                lo = _least_voltage_id(t_ref, w_e, -p[L.P_IMAX], lo, p, ip)
            if _voltage_sq(lo, _iq_for_torque(t_ref, lo, p, ip), w_e, p) > u2:
                i_d = lo
                ok = False
            else:
                for _ in range(50):
                    mid = 0.5 * (lo + hi)
                    if _voltage_sq(mid, _iq_for_torque(t_ref, mid, p, ip), w_e, p) > u2:
                        hi = mid
                    else:
                        lo = mid
                i_d = lo
            i_q = _iq_for_torque(t_ref, i_d, p, ip)
        else:
            ok = False
    imax = p[L.P_IMAX]
    if i_d * i_d + i_q * i_q > imax * imax * (1.0 + 1e-12):
        ok = False
        i_q = math.copysign(math.sqrt(max(imax * imax - i_d * i_d, 0.0)), i_q)
    return i_d, i_q, ok


@njit(cache=True, inline="always")
def _store_sample(c, p, ip, id_m: float, iq_m: float, id_ref: float, iq_ref: float, th_e: float,
                  w_m: float) -> None:
    """Write the sampled signals and the references into ``c`` (what the observation reads)."""
    c[L.C_ID_M] = id_m
    c[L.C_IQ_M] = iq_m
    c[L.C_ID_REF] = id_ref
    c[L.C_IQ_REF] = iq_ref
    c[L.C_TH_E] = th_e
    c[L.C_W_M] = w_m
    c[L.C_TE_EST] = torque(id_m, iq_m, p, ip)


@njit(cache=True)
def sample_into(x, c, p, ip) -> None:
    """Write what the controller measures at state x into ``c``, without updating integrators.

    That is C_ID_M .. C_TE_EST, C_TH_E, C_W_M and the current references the speed PI will
    produce from them. Called at the end of every period, so ``c`` always holds the sample the next
    control update will use: the observation an agent acts on has the same one-period delay to
    the inverter as the current PI.
    """
    th_e, w_m, _s, _co, _ia, _ib, _ic, id_m, iq_m = _measure(x, p, ip)
    _, t_ref = _speed_pi(c, p, w_m)
    id_ref, iq_ref, _ = current_references(t_ref, ip[L.IP_POLE_PAIRS] * w_m, p, ip)
    _store_sample(c, p, ip, id_m, iq_m, id_ref, iq_ref, th_e, w_m)


@njit(cache=True)
def control_update(x, c, ic, p, ip, comp_d: float, comp_q: float) -> None:
    """Sample at the start of a control period and update the controller state ``c``, ``ic``
    in place.

    Sets the alpha-beta voltage commanded over the coming period (``C_UA``, ``C_UB``): the
    command computed one period earlier (the inverter error adds to it continuously, from the
    instantaneous currents, inside the integrator); then computes the new command (applied from
    the next period on).

    Args:
        x: continuous state (36,).
        c: controller state (N_CTRL,), updated in place.
        ic: the controller's integer state (N_ICTRL,): the saturation flag is written.
        p: parameter vector (layout.P_*).
        ip: integer parameters (layout.IP_*).
        comp_d: harmonic compensation voltage added to the d loop output, V.
        comp_q: the same on q, V.
    """
    th_e, w_m, s, co, _ia, _ib, _ic, id_m, iq_m = _measure(x, p, ip)
    w_e = ip[L.IP_POLE_PAIRS] * w_m
    ts = p[L.P_TS]
    iw, t_ref = _speed_pi(c, p, w_m)
    c[L.C_INT_W] = iw
    id_ref, iq_ref, _ = current_references(t_ref, w_e, p, ip)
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
        ic[L.IC_SAT] = 1  # conditional integration: hold the integrators while limited
    else:
        ic[L.IC_SAT] = 0
        c[L.C_INT_D] += p[L.P_KID] * ts * ed
        c[L.C_INT_Q] += p[L.P_KIQ] * ts * eq
    # commanded over this period: last period's command, held in the stationary frame (the
    # inverter error adds to it continuously inside the integrator, motor.electrical_derivs)
    c[L.C_UA] = c[L.C_CMD_A]
    c[L.C_UB] = c[L.C_CMD_B]
    # new command, rotated ahead by the delay compensation angle
    th_c = th_e + p[L.P_DELAY_COMP] * w_e * ts
    c[L.C_CMD_A], c[L.C_CMD_B] = inv_park(vd, vq, math.sin(th_c), math.cos(th_c))
    _store_sample(c, p, ip, id_m, iq_m, id_ref, iq_ref, th_e, w_m)
    c[L.C_VD] = vd
    c[L.C_VQ] = vq
    c[L.C_COMP_D] = comp_d
    c[L.C_COMP_Q] = comp_q
