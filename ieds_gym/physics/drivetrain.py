"""The 17-DOF drivetrain: 8 torsional DOF (eq. 11) and 9 planar DOF (eq. 20).

They are coupled by two helical meshes (eq. 12-19) and supported by bearings (eq. 21).

Sign convention (docs/MODEL.md §4): every angle is positive in its part's own driven direction;
the mesh force resists the driving gear and drives the driven gear; external torques are
positive in the driven direction (a load is negative). Each flank of each mesh uses one
direction vector n for the projection of the shaft displacements (eq. 17) and for the force
components (eq. 18), so the coupling derives from a potential and the stiffness matrix is
symmetric; the coast flank has its own (mirrored pressure angle), and the installation angle is
one rotation of the y-z frame for both stages.

Hand-written numba kernels: they run inside the integrator.
"""

from __future__ import annotations

import math

from numba import njit

from . import layout as L


@njit(cache=True, inline="always")
def mesh_force(x, p, ip, base: int, ibase: int, nc: int, jp: int, jg: int, sp: int, sg: int,
               aux, a_idx: int, s: float, c: float):
    """Dynamic mesh force F (N), its direction (nx, ny, nz) and the mesh deflection (m).

    Eq. 12 (stiffness), 13 (damping), 14 (transmission error), 15 (backlash), 16-17.
    ``base``/``ibase`` are the mesh's blocks in ``p`` and ``ip`` (layout.MESH, IMESH), ``jp``/``jg``
    the torsional DOF indices of driving/driven gear, ``sp``/``sg`` their shafts, ``nc`` the
    parameter index of the coast-flank line of action, ``s``/``c`` the sine and
    cosine of the mesh phase z theta_p (:func:`mesh_sincos`). Each flank has its own line
    of action, used for both the projection and the force (each flank derives from its own
    potential, so the coupling stays symmetric): the drive flank when the deflection along it
    exceeds b (F > 0), the coast flank, with the mirrored pressure angle, when the deflection
    along it is below -b (F < 0); in between the teeth are apart (F = 0). A radial separation
    of the shafts opens the backlash on both flanks, and the radial force of either contact
    pushes the gears apart.

    Returns:
        (F, nx, ny, nz). ``aux[a_idx]`` gets the deflection of the flank in contact, or the
        drive-flank deflection clipped to [-b, b] when neither is (|value| <= b exactly when
        the mesh has lost contact).
    """
    th_p = x[L.X_TH0 + jp]
    w_p = x[L.X_OM0 + jp]
    z = ip[ibase + L.IM_Z]
    km = p[base + L.M_KM] * (1.0 + p[base + L.M_S] * (s * p[base + L.M_CPHI]
                                                       + c * p[base + L.M_SPHI]))
    ea = p[base + L.M_EA]
    e = ea * (s * p[base + L.M_CPHI0] + c * p[base + L.M_SPHI0])
    de = ea * z * w_p * (c * p[base + L.M_CPHI0] - s * p[base + L.M_SPHI0])
    up = L.X_U0 + 3 * sp
    ug = L.X_U0 + 3 * sg
    vp = L.X_V0 + 3 * sp
    vg = L.X_V0 + 3 * sg
    dux = x[up] - x[ug]
    duy = x[up + 1] - x[ug + 1]
    duz = x[up + 2] - x[ug + 2]
    dvx = x[vp] - x[vg]
    dvy = x[vp + 1] - x[vg + 1]
    dvz = x[vp + 2] - x[vg + 2]
    # torsional parts; the sums below keep eq. 17's order of terms (same rounding as before)
    rot = p[base + L.M_RBP] * th_p - p[base + L.M_RBG] * x[L.X_TH0 + jg]
    drot = p[base + L.M_RBP] * w_p - p[base + L.M_RBG] * x[L.X_OM0 + jg]
    b = p[base + L.M_B]
    nx = p[base + L.M_NX]
    ny = p[base + L.M_NY]
    nz = p[base + L.M_NZ]
    delta = rot + nx * dux + ny * duy + nz * duz - e
    if delta > b:
        ddelta = drot + nx * dvx + ny * dvy + nz * dvz - de
        f = km * (delta - b) + p[base + L.M_CCOEF] * math.sqrt(km) * ddelta
        aux[a_idx] = delta
        return f, nx, ny, nz
    nx = p[nc]
    ny = p[nc + 1]
    nz = p[nc + 2]
    delta_c = rot + nx * dux + ny * duy + nz * duz - e
    if delta_c < -b:
        ddelta = drot + nx * dvx + ny * dvy + nz * dvz - de
        f = km * (delta_c + b) + p[base + L.M_CCOEF] * math.sqrt(km) * ddelta
        aux[a_idx] = delta_c
        return f, nx, ny, nz
    # inside the backlash: no contact, no force (damping only in contact)
    aux[a_idx] = max(-b, delta)
    return 0.0, nx, ny, nz


@njit(cache=True, inline="always")
def mesh_sincos(x, ip) -> tuple[float, float, float, float]:
    """Sine and cosine of the two mesh phases z theta_p, (s1, c1, s2, c2): from the driving
    gears' angles, so they stay exact when the speed varies (z: the teeth in ``ip``).
    """
    ph1 = ip[L.IP_MESH1 + L.IM_Z] * x[L.X_TH0 + L.MESH1_P]
    ph2 = ip[L.IP_MESH2 + L.IM_Z] * x[L.X_TH0 + L.MESH2_P]
    return math.sin(ph1), math.cos(ph1), math.sin(ph2), math.cos(ph2)


@njit(cache=True, inline="always")
def mechanical_derivs(x, te: float, ext, p, ip, dx, aux):
    """Accelerations of the 8 torsional and 9 planar DOF into dx; forces into aux.

    Args:
        x: state (36,), SI.
        te: electromagnetic torque on the rotor, N·m.
        ext: external torques on the 8 torsional DOF (8,), N·m.
        p: parameter vector (layout.P_*).
        ip: integer parameters (layout.IP_*).
        dx: derivative output (36,); entries X_TH0.. and X_U0.. are the velocities.
        aux: auxiliary outputs (N_AUX,).
    """
    s1, c1, s2, c2 = mesh_sincos(x, ip)
    mechanical_derivs_at(x, te, ext, p, ip, dx, aux, s1, c1, s2, c2)


@njit(cache=True, inline="always")
def mechanical_derivs_at(x, te: float, ext, p, ip, dx, aux, s1: float, c1: float, s2: float,
                         c2: float):
    """:func:`mechanical_derivs` with the sine and cosine of the two mesh phases given
    (the multirate integrator advances them by rotation instead of evaluating them).
    """
    for i in range(L.N_MECH):
        dx[L.X_Q0 + i] = x[L.X_QD0 + i]
    th = L.X_TH0
    om = L.X_OM0
    f1, n1x, n1y, n1z = mesh_force(x, p, ip, L.P_MESH1, L.IP_MESH1, L.P_NC1, L.MESH1_P,
                                   L.MESH1_G, 0, 1, aux, L.A_DELTA1, s1, c1)
    f2, n2x, n2y, n2z = mesh_force(x, p, ip, L.P_MESH2, L.IP_MESH2, L.P_NC2, L.MESH2_P,
                                   L.MESH2_G, 1, 2, aux, L.A_DELTA2, s2, c2)
    # shaft torques (spring-damper elements of eq. 11)
    t1 = p[L.P_K1] * (x[th] - x[th + 1]) + p[L.P_C1] * (x[om] - x[om + 1])
    t2 = p[L.P_K2] * (x[th + 2] - x[th + 3]) + p[L.P_C2] * (x[om + 2] - x[om + 3])
    ts1 = p[L.P_KS] * (x[th + 4] - x[th + 5]) + p[L.P_CS] * (x[om + 4] - x[om + 5])
    ts2 = p[L.P_KS] * (x[th + 4] - x[th + 6]) + p[L.P_CS] * (x[om + 4] - x[om + 6])
    tw1 = p[L.P_KW] * (x[th + 5] - x[th + 7]) + p[L.P_CW] * (x[om + 5] - x[om + 7])
    tw2 = p[L.P_KW] * (x[th + 6] - x[th + 7]) + p[L.P_CW] * (x[om + 6] - x[om + 7])
    m1 = L.P_MESH1
    m2 = L.P_MESH2
    J = L.P_J0
    dx[om] = (te - t1 + ext[0]) / p[J]
    dx[om + 1] = (t1 - f1 * p[m1 + L.M_RBP] + ext[1]) / p[J + 1]
    dx[om + 2] = (f1 * p[m1 + L.M_RBG] - t2 + ext[2]) / p[J + 2]
    dx[om + 3] = (t2 - f2 * p[m2 + L.M_RBP] + ext[3]) / p[J + 3]
    dx[om + 4] = (f2 * p[m2 + L.M_RBG] - ts1 - ts2 + ext[4]) / p[J + 4]
    dx[om + 5] = (ts1 - tw1 + ext[5]) / p[J + 5]
    dx[om + 6] = (ts2 - tw2 + ext[6]) / p[J + 6]
    dx[om + 7] = (tw1 + tw2 + ext[7]) / p[J + 7]
    # planar DOF (eq. 20): bearing reaction plus mesh force components (-F n on the driving
    # gear's shaft, +F n on the driven gear's shaft)
    for s in range(3):
        kb = p[L.P_KB0 + s]
        cb = p[L.P_CB0 + s]
        for d in range(3):
            j = 3 * s + d
            fb = kb * x[L.X_U0 + j] + cb * x[L.X_V0 + j]  # eq. 21
            aux[L.A_FB0 + j] = fb
            dx[L.X_V0 + j] = -fb
    dx[L.X_V0 + 0] -= f1 * n1x
    dx[L.X_V0 + 1] -= f1 * n1y
    dx[L.X_V0 + 2] -= f1 * n1z
    dx[L.X_V0 + 3] += f1 * n1x - f2 * n2x
    dx[L.X_V0 + 4] += f1 * n1y - f2 * n2y
    dx[L.X_V0 + 5] += f1 * n1z - f2 * n2z
    dx[L.X_V0 + 6] += f2 * n2x
    dx[L.X_V0 + 7] += f2 * n2y
    dx[L.X_V0 + 8] += f2 * n2z
    for s in range(3):
        inv_m = 1.0 / p[L.P_M0 + s]
        for d in range(3):
            dx[L.X_V0 + 3 * s + d] *= inv_m
    aux[L.A_FM1] = f1
    aux[L.A_FM2] = f2
