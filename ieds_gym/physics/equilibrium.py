"""Static-equilibrium start at an operating point (docs/MODEL.md §5).

Speeds along the ratio chain, shaft twists T/k, mesh deflections b + F/k_m (outside the
backlash, on the flank of the torque's sign), bearing deflections F/k_b, the FOC's own current
references for the torque and speed (i_q = T / (1.5 P_n psi_f) below the voltage limit, field
weakening beyond it), speed-PI integrator at the torque, current-PI
integrators holding R_s i minus the mean inverter error, delay buffer preloaded. From here
0.1-0.2 s of simulation reaches the periodic steady state, instead of the 5 s a naive start
needs.
"""

from __future__ import annotations

import math

import numpy as np

from . import layout as L
from .control import current_references
from .motor import SQRT3


def _clarke(a, b, c):
    return (2.0 * a - b - c) / 3.0, (b - c) / SQRT3


def mean_inverter_error_dq(p: np.ndarray, i_d: float, i_q: float, n: int = 4096):
    """Mean d-q inverter error voltage (V) over one electrical period at steady currents."""
    th = 2.0 * np.pi * np.arange(n) / n
    s, c = np.sin(th), np.cos(th)
    ia = i_d * c - i_q * s
    ib_ = i_d * s + i_q * c
    a = ia
    b = -0.5 * ia + 0.5 * SQRT3 * ib_
    cc = -a - b
    du, ith = p[L.P_DU], p[L.P_ITH]
    ea, eb = _clarke(-du * np.tanh(a / ith) + p[L.P_DCA], -du * np.tanh(b / ith) + p[L.P_DCB],
                     -du * np.tanh(cc / ith) + p[L.P_DCC])
    ed = ea * c + eb * s
    eq = -ea * s + eb * c
    return float(ed.mean()), float(eq.mean())


def equilibrium(p: np.ndarray, ip: np.ndarray, omega_m: float, torque: float,
                theta_m: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State and controller vectors in static equilibrium.

    Args:
        p: lowered parameters (layout.P_*).
        ip: lowered integer parameters (layout.IP_*).
        omega_m: motor speed, rad/s.
        torque: motor-side load torque = mean electromagnetic torque, N·m.
        theta_m: initial rotor angle, rad.

    Returns:
        (x (36,), c (N_CTRL,), ic (N_ICTRL,) int64: period 0, voltage limit not active).
    """
    x = L.STATE.zeros()
    c = L.CTRL.zeros()
    ic = L.ICTRL.zeros()
    th, om = L.X_TH0, L.X_OM0
    m1, m2 = L.P_MESH1, L.P_MESH2
    r1p, r1g = p[m1 + L.M_RBP], p[m1 + L.M_RBG]
    r2p, r2g = p[m2 + L.M_RBP], p[m2 + L.M_RBG]
    # speeds along the chain
    w = np.empty(8)
    w[0] = w[1] = omega_m
    w[2] = w[3] = omega_m * r1p / r1g
    w[4:8] = w[3] * r2p / r2g
    x[om:om + 8] = w
    # static forces
    f1 = torque / r1p
    t2 = f1 * r1g
    f2 = t2 / r2p
    t4 = f2 * r2g
    # the flank in contact: drive for a positive torque, coast (own line of action) otherwise
    n1 = p[m1 + L.M_NX:m1 + L.M_NZ + 1] if f1 >= 0 else p[L.P_NC1:L.P_NC1 + 3]
    n2 = p[m2 + L.M_NX:m2 + L.M_NZ + 1] if f2 >= 0 else p[L.P_NC2:L.P_NC2 + 3]
    u = np.concatenate([-f1 * n1 / p[L.P_KB0], (f1 * n1 - f2 * n2) / p[L.P_KB0 + 1],
                        f2 * n2 / p[L.P_KB0 + 2]])
    x[L.X_U0:L.X_U0 + 9] = u

    def mesh_static(base, ibase, th_p, f):
        z = ip[ibase + L.IM_Z]
        s, co = math.sin(z * th_p), math.cos(z * th_p)
        km = p[base + L.M_KM] * (1.0 + p[base + L.M_S] * (s * p[base + L.M_CPHI]
                                                          + co * p[base + L.M_SPHI]))
        e = p[base + L.M_EA] * (s * p[base + L.M_CPHI0] + co * p[base + L.M_SPHI0])
        sign = 1.0 if f >= 0 else -1.0
        return sign * p[base + L.M_B] + f / km, e

    x[th] = theta_m
    x[th + 1] = theta_m - torque / p[L.P_K1]
    d1, e1 = mesh_static(m1, L.IP_MESH1, x[th + 1], f1)
    x[th + 2] = (r1p * x[th + 1] + n1 @ (u[0:3] - u[3:6]) - e1 - d1) / r1g
    x[th + 3] = x[th + 2] - t2 / p[L.P_K2]
    d2, e2 = mesh_static(m2, L.IP_MESH2, x[th + 3], f2)
    x[th + 4] = (r2p * x[th + 3] + n2 @ (u[3:6] - u[6:9]) - e2 - d2) / r2g
    x[th + 5] = x[th + 6] = x[th + 4] - 0.5 * t4 / p[L.P_KS]
    x[th + 7] = x[th + 5] - 0.5 * t4 / p[L.P_KW]
    # currents and controller: the references the FOC computes for this torque and speed
    pp = ip[L.IP_POLE_PAIRS]
    w_e = pp * omega_m
    i_d, i_q, _ = current_references(torque, w_e, p, ip)
    x[L.X_ID], x[L.X_IQ] = i_d, i_q
    ed, eq = mean_inverter_error_dq(p, i_d, i_q)
    c[L.C_INT_W] = torque
    c[L.C_INT_D] = p[L.P_RS] * i_d - ed
    c[L.C_INT_Q] = p[L.P_RS] * i_q - eq
    vd = c[L.C_INT_D] - w_e * p[L.P_LQ] * i_q
    vq = c[L.C_INT_Q] + w_e * (p[L.P_LD] * i_d + p[L.P_PSI])
    # the command computed one period before t = 0, rotated by its delay compensation angle
    ts = p[L.P_TS]
    th_c = pp * theta_m - w_e * ts + p[L.P_DELAY_COMP] * w_e * ts
    c[L.C_CMD_A] = vd * math.cos(th_c) - vq * math.sin(th_c)
    c[L.C_CMD_B] = vd * math.sin(th_c) + vq * math.cos(th_c)
    c[L.C_WREF] = omega_m
    c[L.C_ID_REF] = i_d
    c[L.C_IQ_REF] = i_q
    return x, c, ic


def load_torque_at_body(p: np.ndarray, torque: float) -> float:
    """Body load (N·m) in equilibrium with a motor-side torque (10 N·m -> 68.3 N·m)."""
    m1, m2 = L.P_MESH1, L.P_MESH2
    return torque * (p[m1 + L.M_RBG] / p[m1 + L.M_RBP]) * (p[m2 + L.M_RBG] / p[m2 + L.M_RBP])
