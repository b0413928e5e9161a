"""Fixed-step integration of the coupled model over each control period, with the inverter's
commanded voltage and the external torques held and the inverter error evaluated continuously
from the instantaneous phase currents.

Two schemes (``layout.INTEGRATORS``, chosen by ``ip[IP_INTEGRATOR]``):

* ``"multirate"`` (default): the two electrical states take classical RK4 steps of 2 dt (the
  rotor angle and speed at the stages predicted to second order from the mechanical state at
  the step start); the 34 mechanical states take three velocity-Verlet steps of 2 dt / 3 per
  electrical step (``params.multirate_steps``), with the torque from RK4's third-order dense
  output of the currents. The mesh damping needs the velocity at the new positions: it reads
  the predictor v + h a (second order overall). The sine and cosine of the stage angles and of
  the mesh phases are turned by small increments (:func:`rotate`) instead of evaluated.
  1.5 mechanical and 2 electrical right-hand sides per dt instead of 4 full ones: about 2.7
  times as fast as RK4 at dt, at its accuracy (docs/MODEL.md §9.3).
* ``"rk4"``: classical RK4 on all 36 states at dt (the reference scheme).

``rhs`` has the signature of an ODE right-hand side with held inputs, so
``scipy.integrate.solve_ivp`` can integrate the very same equations as an oracle.
``run_lane`` steps one drive; the batched env (``ieds_gym.envs``) runs the same scalar code
over its lanes in parallel, so every lane equals the single drive bit for bit.

Hand-written numba kernels: this is the hot loop (about 10^5 steps per simulated second).
"""

from __future__ import annotations

import math

from numba import njit

from . import layout as L
from .control import control_update, sample_into
from .drivetrain import mechanical_derivs, mechanical_derivs_at, mesh_sincos
from .motor import electrical_derivs, torque

# The two period kernels compile with numba's numpy error model: every divisor in the physics is
# a validated positive parameter, so Python's zero-division check on each of the ~150 divisions
# per period only costs time (about a quarter of the multirate period); a zero divisor would give
# inf/nan, which check_state reports as a non-finite state. Results are bit-identical.
_FAST = {"cache": True, "error_model": "numpy"}

# rows of the per-lane work array
_W_K1, _W_K2, _W_K3, _W_K4, _W_XT, _W_AUX, _W_AUX0, _W_K1_0 = 0, 1, 2, 3, 4, 5, 6, 7
WORK_SHAPE = (8, L.N_STATE)


@njit(**_FAST)
def _drivetrain(x, te: float, ext, p, ip, dx, aux, s1: float, c1: float, s2: float,
                c2: float) -> None:
    """``drivetrain.mechanical_derivs_at`` as one compiled function, for the once-per-period
    evaluations (an inlined copy at each call site multiplies numba's compile time; the hot
    loops keep theirs inlined: a call with array arguments costs far more than the inlining).
    """
    mechanical_derivs_at(x, te, ext, p, ip, dx, aux, s1, c1, s2, c2)


# Largest increment, rad, that :func:`turn` rotates by; past it the angle is evaluated.
ROTATE_MAX = 0.25


@njit(cache=True, inline="always")
def rotate(s: float, c: float, d: float) -> tuple[float, float]:
    """(sin, cos) of phi + d from s = sin phi, c = cos phi and a small increment |d| <=
    ROTATE_MAX: the angle-addition formulas with sin d and cos d from their Taylor polynomials
    (to d^11 and d^12; the first omitted terms are below 3e-18 at |d| = 0.25, under the
    rounding of the result). Written by hand because it runs in the hot loop, where it replaces
    a sin/cos pair of a large argument (about four times its cost).
    """
    d2 = d * d
    sd = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0) * (
        1.0 - d2 * (1.0 / 42.0) * (1.0 - d2 * (1.0 / 72.0) * (1.0 - d2 * (1.0 / 110.0))))))
    cd = 1.0 - d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0) * (
        1.0 - d2 * (1.0 / 56.0) * (1.0 - d2 * (1.0 / 90.0) * (1.0 - d2 * (1.0 / 132.0))))))
    return s * cd + c * sd, c * cd - s * sd


@njit(cache=True, inline="always")
def turn(s: float, c: float, d: float, phi: float) -> tuple[float, float]:
    """(sin, cos) of ``phi``, the angle whose sine and cosine were s and c before it moved by
    d: :func:`rotate` for |d| <= ROTATE_MAX, else evaluated from ``phi`` itself.
    """
    if abs(d) <= ROTATE_MAX:
        return rotate(s, c, d)
    return math.sin(phi), math.cos(phi)


@njit(cache=True, inline="always")
def _rhs(x, u_a: float, u_b: float, ext, p, ip, dx, aux) -> None:
    """:func:`rhs`, inlined where the RK4 period evaluates it (one call site, a loop over the
    four stages: a call with six array arguments per stage cost about 5 % of the period).
    """
    pp = ip[L.IP_POLE_PAIRS]
    th_e = pp * x[L.X_TH0]
    w_e = pp * x[L.X_OM0]
    i_d = x[L.X_ID]
    i_q = x[L.X_IQ]
    dx[L.X_ID], dx[L.X_IQ] = electrical_derivs(i_d, i_q, u_a, u_b, math.sin(th_e),
                                               math.cos(th_e), w_e, p)
    te = torque(i_d, i_q, p, ip)
    aux[L.A_TE] = te
    mechanical_derivs(x, te, ext, p, ip, dx, aux)


@njit(**_FAST)
def rhs(x, u_a: float, u_b: float, ext, p, ip, dx, aux) -> None:
    """Time derivative of the state, with held alpha-beta command and external torques.

    Args:
        x: state (36,) (layout.X_*), SI.
        u_a: alpha voltage commanded to the inverter, V; the inverter error of the
            instantaneous phase currents adds to it (motor.electrical_derivs).
        u_b: beta voltage commanded, V (likewise).
        ext: external torques on the 8 torsional DOF (8,), N·m.
        p: parameter vector (layout.P_*).
        ip: integer parameters (layout.IP_*).
        dx: output derivative (36,).
        aux: output auxiliaries (layout.N_AUX,): Te, mesh and bearing forces, deflections.
    """
    _rhs(x, u_a, u_b, ext, p, ip, dx, aux)


@njit(**_FAST)
def rk4_period(x, u_a: float, u_b: float, ext, p, ip, n_sub: int, dt: float, work,
               aux0) -> int:
    """Advance x in place by n_sub RK4 steps; aux0 gets the auxiliaries at the period start,
    ``work[_W_K1_0]`` the derivative there, ``work[_W_AUX]`` the auxiliaries at the final
    state (its mesh deflections are what the divergence check reads).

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
    h2 = 0.5 * dt
    h6 = dt / 6.0
    for k in range(n_sub):
        # the four stages in one loop: one inlined copy of the right-hand side
        for st in range(4):
            y = x
            if st > 0:
                h = dt if st == 3 else h2
                kp = work[_W_K1 + st - 1]
                for i in range(n):
                    xt[i] = x[i] + h * kp[i]
                y = xt
            _rhs(y, u_a, u_b, ext, p, ip, work[_W_K1 + st], aux)
            if st == 0:
                if k == 0:
                    for i in range(L.N_AUX):
                        aux0[i] = aux[i]
                    k1_0 = work[_W_K1_0]
                    for i in range(n):
                        k1_0[i] = k1[i]
                if abs(aux[L.A_DELTA1]) <= b1 or abs(aux[L.A_DELTA2]) <= b2:
                    loss += 1
        for i in range(n):
            x[i] += h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
    # the mesh deflections of the final state (the last evaluation above was a stage)
    s1, c1, s2, c2 = mesh_sincos(x, ip)
    _drivetrain(x, torque(x[L.X_ID], x[L.X_IQ], p, ip), ext, p, ip, k1, aux, s1, c1, s2, c2)
    return loss


@njit(**_FAST)
def multirate_period(x, u_a: float, u_b: float, ext, p, ip, work, aux0) -> int:
    """Advance x in place over one control period with the multirate scheme (module
    docstring): ``n_e = ip[IP_NSUB_E]`` electrical RK4 steps, each spanning ``m`` of the
    ``n_m = ip[IP_NSUB_M]`` mechanical velocity-Verlet steps (n_m = n_e m).

    Outputs as :func:`rk4_period`: aux0 and ``work[_W_K1_0]`` at the period start,
    ``work[_W_AUX]`` at the final state; returns the mechanical steps that start with a mesh
    inside its backlash (contact loss).
    """
    dx = work[_W_K1]  # derivative at the present positions: dx[X_QD0:] accelerations
    vh = work[_W_K2]  # velocities after the first half kick (X_QD0.. entries used)
    ke = work[_W_K4]  # the electrical stage derivatives: d in [0:4], q in [4:8]
    aux = work[_W_AUX, :L.N_AUX]
    n_e = ip[L.IP_NSUB_E]
    n_m = ip[L.IP_NSUB_M]
    m = n_m // n_e
    he = p[L.P_TS] / n_e
    h = he / m
    pp = ip[L.IP_POLE_PAIRS]
    b1 = p[L.P_MESH1 + L.M_B]
    b2 = p[L.P_MESH2 + L.M_B]
    # the sine and cosine of the mesh phases: evaluated here, then advanced by rotation with
    # each drift (the phase increment z h v is small; reset every period)
    z1 = ip[L.IP_MESH1 + L.IM_Z]
    z2 = ip[L.IP_MESH2 + L.IM_Z]
    sm1, cm1, sm2, cm2 = mesh_sincos(x, ip)
    # the period start: records, and the acceleration the first kick uses
    te0 = torque(x[L.X_ID], x[L.X_IQ], p, ip)
    _drivetrain(x, te0, ext, p, ip, dx, aux, sm1, cm1, sm2, cm2)
    aux[L.A_TE] = te0
    for i in range(L.N_AUX):
        aux0[i] = aux[i]
    k1_0 = work[_W_K1_0]
    for i in range(x.shape[0]):
        k1_0[i] = dx[i]
    loss = 0
    step = 0
    for _ in range(n_e):
        # electrical RK4 step over he with the rotor at its present speed and acceleration;
        # one loop over the four stages (one inlined copy of the right-hand side: compile
        # time), stages 2 and 3 sharing the mid-step angle, which like the end angle is the
        # start angle turned by the predicted increment
        th0 = pp * x[L.X_TH0]
        w0 = pp * x[L.X_OM0]
        a0 = pp * dx[L.X_OM0]
        i_d = x[L.X_ID]
        i_q = x[L.X_IQ]
        kd = 0.0
        kq = 0.0
        s0 = math.sin(th0)
        c0 = math.cos(th0)
        sn = s0
        cs = c0
        for st in range(4):
            tau = 0.0 if st == 0 else (he if st == 3 else 0.5 * he)
            if st == 1 or st == 3:
                dth = w0 * tau + 0.5 * a0 * tau * tau
                sn, cs = turn(s0, c0, dth, th0 + dth)
            kd, kq = electrical_derivs(i_d + tau * kd, i_q + tau * kq, u_a, u_b, sn, cs,
                                       w0 + a0 * tau, p)
            ke[st] = kd
            ke[4 + st] = kq
        k1d, k2d, k3d, k4d = ke[0], ke[1], ke[2], ke[3]
        k1q, k2q, k3q, k4q = ke[4], ke[5], ke[6], ke[7]
        for s in range(1, m + 1):
            if abs(aux[L.A_DELTA1]) <= b1 or abs(aux[L.A_DELTA2]) <= b2:
                loss += 1  # the mesh state at the start of this mechanical step
            # currents at s h from RK4's third-order dense output (no extra evaluation)
            f = s / m
            c1 = f * (1.0 - f * (1.5 - f * (2.0 / 3.0)))
            c23 = f * f * (1.0 - f * (2.0 / 3.0))
            c4 = f * f * (-0.5 + f * (2.0 / 3.0))
            i_ds = i_d + he * (c1 * k1d + c23 * (k2d + k3d) + c4 * k4d)
            i_qs = i_q + he * (c1 * k1q + c23 * (k2q + k3q) + c4 * k4q)
            # velocity Verlet (kick-drift-kick) on the 17 mechanical coordinates (one block
            # of the state, layout.X_Q0 / X_QD0); the damping at the new positions reads the
            # predicted velocity v_half + h/2 a_old
            for j in range(L.N_MECH):
                a = dx[L.X_QD0 + j]
                v = x[L.X_QD0 + j] + 0.5 * h * a
                vh[L.X_QD0 + j] = v
                x[L.X_Q0 + j] += h * v
                x[L.X_QD0 + j] = v + 0.5 * h * a
            # the mesh phases moved by z h v with the drift
            sm1, cm1 = turn(sm1, cm1, z1 * h * vh[L.X_OM0 + L.MESH1_P],
                            z1 * x[L.X_TH0 + L.MESH1_P])
            sm2, cm2 = turn(sm2, cm2, z2 * h * vh[L.X_OM0 + L.MESH2_P],
                            z2 * x[L.X_TH0 + L.MESH2_P])
            mechanical_derivs_at(x, torque(i_ds, i_qs, p, ip), ext, p, ip, dx, aux, sm1, cm1,
                                 sm2, cm2)
            for j in range(L.N_MECH):
                x[L.X_QD0 + j] = vh[L.X_QD0 + j] + 0.5 * h * dx[L.X_QD0 + j]
            step += 1
        h6 = he / 6.0
        x[L.X_ID] = i_d + h6 * (k1d + 2.0 * (k2d + k3d) + k4d)
        x[L.X_IQ] = i_q + h6 * (k1q + 2.0 * (k2q + k3q) + k4q)
    return loss


# A mesh deflection beyond this many half-backlashes means the gears have diverged (normal
# operation: b + F/k, a few percent above b).
MESH_DIVERGENCE_FACTOR = 20.0


@njit(cache=True)
def check_state(x, p, aux) -> int:
    """Status code (layout.ST_*) of the final state x of a step: finite, current below the
    abort limit, and mesh deflections within 20 half-backlashes. ``aux`` must hold the
    auxiliaries evaluated *at x* (both period kernels leave them in ``work[_W_AUX]``).
    """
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
def step_period(x, c, ic, p, ip, comp_d: float, comp_q: float, ext, rec, work) -> int:
    """One control period: FOC update at its start, then the sub-steps of the scheme named by
    ``ip[IP_INTEGRATOR]`` with the command and the external torques held; ``ic[IC_K]``
    counts the period.

    ``rec`` (N_REC,) receives the signals sampled at the period start (t_k = k T_s): true and
    sampled currents, Te, forces, accelerations. Returns a status code (layout.ST_*).
    """
    c[L.C_TFF] = ext[L.E_TFF]
    control_update(x, c, ic, p, ip, comp_d, comp_q)
    ts = p[L.P_TS]
    dt = p[L.P_DT]
    rec[L.R_ID] = x[L.X_ID]
    rec[L.R_IQ] = x[L.X_IQ]
    aux0 = work[_W_AUX0, :L.N_AUX]
    if ip[L.IP_INTEGRATOR] == L.I_RK4:
        # n_sub: the validated T_s / dt, set once by IEDSParams.lower
        loss = rk4_period(x, c[L.C_UA], c[L.C_UB], ext, p, ip, ip[L.IP_NSUB], dt, work, aux0)
    else:
        loss = multirate_period(x, c[L.C_UA], c[L.C_UB], ext, p, ip, work, aux0)
    k1_0 = work[_W_K1_0]
    rec[L.R_T] = ic[L.IC_K] * ts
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
    ic[L.IC_K] += 1
    st = check_state(x, p, work[_W_AUX])  # the auxiliaries of the final state
    if st == L.ST_OK:
        sample_into(x, c, p, ip)  # the sample at t_(k+1): what the observation and next update see
    return st


@njit(cache=True)
def run_lane(x, c, ic, p, ip, comp, ext, rec, work) -> tuple[int, int]:
    """Run n control periods of one drive (n = comp.shape[0]).

    Args:
        x: state (36,), updated in place.
        c: controller state (N_CTRL,), updated in place.
        ic: the controller's integer state (N_ICTRL,) int64, updated in place.
        p: parameters (N_PARAMS,).
        ip: integer parameters (N_IPARAMS,) int64.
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
        st = step_period(x, c, ic, p, ip, comp[k, 0], comp[k, 1], ext[k], rec[k], work)
        if st != L.ST_OK:
            return k + 1, st
    return n, L.ST_OK
