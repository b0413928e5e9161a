"""Linearised mechanics (numpy): mass, damping and stiffness matrices of the 17 DOF.

Used to check the time step against RK4's stability region and, in the tests, that the
kernel's coupling is energy-consistent (symmetric stiffness). Generalised coordinates: the 8
torsional angles then the 9 planar displacements (layout order).
"""

from __future__ import annotations

import numpy as np

from . import layout as L

N_DOF = 17


def mesh_gradient(p: np.ndarray, base: int, ip: int, ig: int, sp: int, sg: int) -> np.ndarray:
    """d(delta)/dq of one mesh (17,): the vector behind projection and force (eq. 17-18)."""
    a = np.zeros(N_DOF)
    a[ip] = p[base + L.M_RBP]
    a[ig] = -p[base + L.M_RBG]
    n = p[base + L.M_NX:base + L.M_NX + 3]  # n_x, n_y, n_z (consecutive in layout.MESH)
    a[8 + 3 * sp:8 + 3 * sp + 3] += n
    a[8 + 3 * sg:8 + 3 * sg + 3] -= n
    return a


def linearized_mechanics(p: np.ndarray, stiffness_factor: float = 1.0):
    """(M, C, K) of the drivetrain in contact, mesh stiffness k_mean * stiffness_factor.

    ``stiffness_factor = 1 + S`` gives the stiffest instant of the mesh cycle.
    """
    v = L.PARAMS.view(p)
    M = np.diag(np.concatenate([v["J"], np.repeat(v["m_shaft"], 3)]))
    K = np.zeros((N_DOF, N_DOF))
    C = np.zeros((N_DOF, N_DOF))

    def spring(i: int, j: int, k: float | np.ndarray, c: float | np.ndarray) -> None:
        for mat, v in ((K, k), (C, c)):
            mat[i, i] += v
            mat[j, j] += v
            mat[i, j] -= v
            mat[j, i] -= v

    spring(0, 1, v["k_1"], v["c_1"])
    spring(2, 3, v["k_2"], v["c_2"])
    spring(4, 5, v["k_s"], v["c_s"])
    spring(4, 6, v["k_s"], v["c_s"])
    spring(5, 7, v["k_w"], v["c_w"])
    spring(6, 7, v["k_w"], v["c_w"])
    for s in range(3):
        for d in range(3):
            i = 8 + 3 * s + d
            K[i, i] += v["k_bearing"][s]
            C[i, i] += v["c_bearing"][s]
    for base, ip, ig, sp, sg in ((L.P_MESH1, L.MESH1_P, L.MESH1_G, 0, 1),
                                 (L.P_MESH2, L.MESH2_P, L.MESH2_G, 1, 2)):
        a = mesh_gradient(p, base, ip, ig, sp, sg)
        km = p[base + L.M_KM] * stiffness_factor
        K += km * np.outer(a, a)
        C += p[base + L.M_CCOEF] * np.sqrt(km) * np.outer(a, a)
    return M, C, K


def state_matrix_eigenvalues(p: np.ndarray, stiffness_factor: float = 1.0) -> np.ndarray:
    """Eigenvalues (1/s) of the first-order mechanical system [[0, I], [-M^-1 K, -M^-1 C]]."""
    M, C, K = linearized_mechanics(p, stiffness_factor)
    Mi = np.diag(1.0 / np.diag(M))
    A = np.block([[np.zeros((N_DOF, N_DOF)), np.eye(N_DOF)], [-Mi @ K, -Mi @ C]])
    return np.linalg.eigvals(A)


def rk4_amplification(z: np.ndarray) -> np.ndarray:
    """|R(z)| of classical RK4, R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24."""
    return np.abs(1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24)


def max_stable_dt(p: np.ndarray, stiffness_factor: float, margin: float = 1.1) -> float:
    """Largest RK4 step (s) for which every mode, sped up by ``margin``, stays stable."""
    lam = state_matrix_eigenvalues(p, stiffness_factor)
    lam = lam[np.abs(lam) > 1.0] * margin  # the rigid-body mode (lambda ~ 0) is marginal anyway
    lo, hi = 0.0, 1e-3
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if np.all(rk4_amplification(lam * mid) <= 1.0 + 1e-12):
            lo = mid
        else:
            hi = mid
    return lo
