"""Fixed-step integration of the coupled model: classical RK4 on all 36 states, sub-stepping
each control period with the inverter voltage and external torques held.

``rhs`` has the signature of an ODE right-hand side with held inputs, so
``scipy.integrate.solve_ivp`` can integrate the very same equations as an oracle.
``run_lane`` steps one drive; ``run_batch`` steps N drives in parallel (``prange``) over the
same scalar code, so every lane equals the single drive bit for bit.

Hand-written numba kernels: this is the hot loop (about 10^5 steps per simulated second).
"""

from __future__ import annotations

import math

from numba import njit, prange

from . import layout as L
from .control import control_update, sample_into
from .drivetrain import mechanical_derivs
from .motor import current_derivs, park, torque

# rows of the per-lane work array
_W_K1, _W_K2, _W_K3, _W_K4, _W_XT, _W_AUX, _W_AUX0, _W_K1_0 = 0, 1, 2, 3, 4, 5, 6, 7
WORK_SHAPE = (8, L.N_STATE)


@njit(cache=True)
def rhs(x, u_a: float, u_b: float, ext, p, dx, aux) -> None:
    """Time derivative of the state, with held alpha-beta voltage and external torques.

    Args:
        x: state (36,) (layout.X_*), SI.
        u_a, u_b: alpha-beta voltage applied by the inverter, V.
        ext: external torques on the 8 torsional DOF (8,), N·m.
        p: parameter vector (layout.P_*).
        dx: output derivative (36,).
        aux: output auxiliaries (layout.N_AUX,): Te, mesh and bearing forces, deflections.
    """
    pp = p[L.P_POLE_PAIRS]
    th_e = pp * x[L.X_TH0]
    w_e = pp * x[L.X_OM0]
    u_d, u_q = park(u_a, u_b, math.sin(th_e), math.cos(th_e))
    i_d = x[L.X_ID]
    i_q = x[L.X_IQ]
    dx[L.X_ID], dx[L.X_IQ] = current_derivs(i_d, i_q, u_d, u_q, w_e, p)
    te = torque(i_d, i_q, p)
    aux[L.A_TE] = te
    mechanical_derivs(x, te, ext, p, dx, aux)


@njit(cache=True)
def rk4_period(x, u_a: float, u_b: float, ext, p, n_sub: int, dt: float, work, aux0) -> int:
    """Advance x in place by n_sub RK4 steps; aux0 gets the auxiliaries at the period start.

    Returns the number of sub-steps with a mesh inside its backlash (contact loss).
    """
    k1 = work[_W_K1]
    k2 = work[_W_K2]
    k3 = work[_W_K3]
    k4 = work[_W_K4]
    xt = work[_W_XT]
    aux = work[_W_AUX, :L.N_AUX]
    n = x.shape[0]
    loss = 0
    b1 = p[L.P_MESH1 + L.M_B]
    b2 = p[L.P_MESH2 + L.M_B]
    for k in range(n_sub):
        rhs(x, u_a, u_b, ext, p, k1, aux)
        if k == 0:
            for i in range(L.N_AUX):
                aux0[i] = aux[i]
            k1_0 = work[_W_K1_0]
            for i in range(n):
                k1_0[i] = k1[i]
        if abs(aux[L.A_DELTA1]) <= b1 or abs(aux[L.A_DELTA2]) <= b2:
            loss += 1
        h2 = 0.5 * dt
        for i in range(n):
            xt[i] = x[i] + h2 * k1[i]
        rhs(xt, u_a, u_b, ext, p, k2, aux)
        for i in range(n):
            xt[i] = x[i] + h2 * k2[i]
        rhs(xt, u_a, u_b, ext, p, k3, aux)
        for i in range(n):
            xt[i] = x[i] + dt * k3[i]
        rhs(xt, u_a, u_b, ext, p, k4, aux)
        h6 = dt / 6.0
        for i in range(n):
            x[i] += h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
    return loss


# A mesh deflection beyond this many half-backlashes means the gears have diverged (normal
# operation: b + F/k, a few percent above b).
MESH_DIVERGENCE_FACTOR = 20.0


@njit(cache=True)
def check_state(x, p, aux) -> int:
    """Status code (layout.ST_*): finite state, current below the abort limit, and mesh
    deflections (``aux``, from the last right-hand-side evaluation) within 20 half-backlashes."""
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return L.ST_NONFINITE
    if x[L.X_ID] * x[L.X_ID] + x[L.X_IQ] * x[L.X_IQ] > p[L.P_IABORT] * p[L.P_IABORT]:
        return L.ST_OVERCURRENT
    if (abs(aux[L.A_DELTA1]) > MESH_DIVERGENCE_FACTOR * p[L.P_MESH1 + L.M_B]
            or abs(aux[L.A_DELTA2]) > MESH_DIVERGENCE_FACTOR * p[L.P_MESH2 + L.M_B]):
        return L.ST_MESH
    return L.ST_OK


@njit(cache=True)
def step_period(x, c, p, comp_d: float, comp_q: float, ext, rec, work) -> int:
    """One control period: FOC update at its start, then the held-input RK4 sub-steps.

    ``rec`` (N_REC,) receives the signals sampled at the period start (t_k = k T_s): true and
    sampled currents, Te, forces, accelerations. Returns a status code (layout.ST_*).
    """
    control_update(x, c, p, comp_d, comp_q)
    ts = p[L.P_TS]
    dt = p[L.P_DT]
    n_sub = int(p[L.P_NSUB])  # validated T_s / dt, set once by IEDSParams.lower
    rec[L.R_ID] = x[L.X_ID]
    rec[L.R_IQ] = x[L.X_IQ]
    aux0 = work[_W_AUX0, :L.N_AUX]
    loss = rk4_period(x, c[L.C_UA], c[L.C_UB], ext, p, n_sub, dt, work, aux0)
    k1_0 = work[_W_K1_0]
    rec[L.R_T] = c[L.C_K] * ts
    rec[L.R_TE] = aux0[L.A_TE]
    rec[L.R_ID_M] = c[L.C_ID_M]
    rec[L.R_IQ_M] = c[L.C_IQ_M]
    rec[L.R_SPEED] = c[L.C_W_M]
    rec[L.R_FM1] = aux0[L.A_FM1]
    rec[L.R_FM2] = aux0[L.A_FM2]
    for j in range(9):
        rec[L.R_FB0 + j] = aux0[L.A_FB0 + j]
    for j in range(5):
        rec[L.R_ACC0 + j] = k1_0[L.X_OM0 + j]
    rec[L.R_VD] = c[L.C_VD]
    rec[L.R_VQ] = c[L.C_VQ]
    rec[L.R_COMP_D] = comp_d
    rec[L.R_COMP_Q] = comp_q
    rec[L.R_CONTACT_LOSS] = loss
    rec[L.R_TH_E] = c[L.C_TH_E]
    rec[L.R_ID_REF] = c[L.C_ID_REF]
    rec[L.R_IQ_REF] = c[L.C_IQ_REF]
    rec[L.R_TE_EST] = c[L.C_TE_EST]
    c[L.C_K] += 1.0
    st = check_state(x, p, work[_W_AUX])
    if st == L.ST_OK:
        sample_into(x, c, p)  # the sample at t_(k+1): what the observation and next update see
    return st


@njit(cache=True)
def run_lane(x, c, p, comp, ext, rec, work) -> tuple[int, int]:
    """Run n control periods of one drive (n = comp.shape[0]).

    Args:
        x: state (36,), updated in place.
        c: controller state (N_CTRL,), updated in place.
        p: parameters (N_PARAMS,).
        comp: compensation voltage per period (n, 2), V (d, q).
        ext: external torques per period (n, 8), N·m.
        rec: records (n, N_REC), written row by row.
        work: scratch (WORK_SHAPE).

    Returns:
        (periods completed, status). On a non-zero status the rows already written are valid;
        the failing period's row is written too and counted.
    """
    n = comp.shape[0]
    for k in range(n):
        st = step_period(x, c, p, comp[k, 0], comp[k, 1], ext[k], rec[k], work)
        if st != L.ST_OK:
            return k + 1, st
    return n, L.ST_OK


@njit(cache=True, parallel=True)
def run_batch(X, C, P, comp, ext, rec, work, n_done, status) -> None:
    """``run_lane`` over N lanes in parallel; arrays carry a leading lane axis.

    X (N, 36), C (N, N_CTRL), P (N, N_PARAMS), comp (N, n, 2), ext (N, n, 8),
    rec (N, n, N_REC), work (N, *WORK_SHAPE), n_done and status (N,) int64 outputs.
    Lanes with a non-zero status on entry are skipped (they stay terminated).
    """
    for i in prange(X.shape[0]):
        if status[i] != L.ST_OK:
            n_done[i] = 0
            continue
        nd, st = run_lane(X[i], C[i], P[i], comp[i], ext[i], rec[i], work[i])
        n_done[i] = nd
        status[i] = st
