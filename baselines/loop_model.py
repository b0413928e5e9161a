"""Small-signal model of the drive's loops, for designing the harmonic controllers' phase leads.

The resonant terms of the QPMR (and the speed-resonant reference) need a phase lead that undoes
the phase of the path from the compensation voltage to the signal they read (docs/MODEL.md §7:
the textbook form diverges at the 12th). That path is computed here from the parameter
dataclasses, not measured from an env id:

**Current loop** (comp voltage -> measured current). At constant electrical speed ``w_e`` the
drive is linear time-invariant in the d-q frame, sampled at ``T_s``:

* plant (Cui 2025 eq. 3-5), ``di/dt = A i + B v_dq`` with
  ``A = [[-R/L_d, w_e L_q/L_d], [-w_e L_d/L_q, -R/L_q]]``, ``B = diag(1/L_d, 1/L_q)``;
* the command ``u[k]`` computed from the sample at ``t_k`` is applied over ``[t_(k+1), t_(k+2)]``
  (one-sample computation delay), held constant in the *stationary* frame after rotating it
  ahead by ``delay_angle_comp * w_e T_s``. In the d-q frame the applied voltage over that period
  is ``Rot(phi_c - w_e T_s - w_e tau) u[k]``, ``tau`` in ``[0, T_s]``, so
  ``i[k+1] = Phi i[k] + Gamma u[k-1]`` with ``Phi = exp(A T_s)`` and
  ``Gamma = int_0^Ts exp(A (T_s - tau)) B Rot(phi_c - w_e T_s - w_e tau) d tau`` (one matrix
  exponential of the plant augmented with the rotating held voltage);
* the inverter's dead-time error as a describing function (:func:`dead_time_jacobian`): an
  incremental resistance on the axis across the current vector. The simulator evaluates the
  error from the instantaneous phase currents inside the integrator (docs/MODEL.md §9.2), so
  it enters the continuous-time plant, ``A + B J``, before the discretisation: only the command
  is held over the period (a model of the error held from the period start, ``Phi + G1 J``,
  is 3 deg short of the d-axis lead at the 6th and the 12th at Condition 1);
* the FOC of :mod:`ieds_gym.physics.control`: PI ``K_p e + I``, ``I <- I + K_i T_s e``
  (``K_p = w_c L``, ``K_i = w_c R_s``), decoupling ``-w_e L_q i_q``, ``+w_e L_d i_d`` on the
  sampled currents, and the compensation voltage added to the PI output.

The closed loop has the state ``(i, u[k-1], I)``; its frequency response from ``comp`` to the
sampled current is the 2 x 2 matrix :func:`current_loop_response`. Its diagonal elements give
the phase the resonant terms must lead by (:func:`qpmr_phase_lead`).

**Speed path** (q compensation voltage -> measured mechanical speed), for the speed-resonant
reference: the q current response above, ``T_e = K_t i_q`` (the reluctance term vanishes at
``i_d = 0``), the motor-speed admittance of the linearised 17-DOF drivetrain
(:func:`ieds_gym.physics.linear.linearized_mechanics`, mesh stiffness at its mean) and the
speed PI (``K_p + K_i T_s z/(z-1)`` in torque units, divided by ``K_t``) closing the loop through
the q current reference. The current loop is sampled; the mechanics is evaluated in continuous
time at the same frequency (an approximation of under a degree at the electrical frequency,
where ``w T_s / 2`` is about 1.2 deg at 1000 rpm).

Both paths are checked against a small-signal injection on the full nonlinear simulator
(:func:`injection_response`; ``tests/test_baselines_design.py``).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from ieds_gym.physics import layout as L
from ieds_gym.physics.equilibrium import mean_inverter_error_dq
from ieds_gym.physics.linear import linearized_mechanics
from ieds_gym.physics.params import IEDSParams

__all__ = [
    "current_loop_matrices",
    "current_loop_response",
    "dead_time_jacobian",
    "injection_response",
    "mechanical_admittance",
    "lead_tables",
    "table_current_grid",
    "qpmr_phase_lead",
    "speed_path_response",
    "speed_phase_lead",
]

def _rot(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


def dead_time_jacobian(params: IEDSParams, i_q: float) -> np.ndarray:
    """Incremental d-q inverter error ``d e_dq / d i_dq`` [V/A] at ``(i_d, i_q) = (0, i_q)``.

    The dead-time error is a square wave ``-du sign(i_x)`` per phase (eq. 8-9), whose
    fundamental is a vector of about ``(4/pi) du`` opposing the current. Its magnitude does not
    change with ``|i|`` (q direction: no incremental effect once ``|i|`` is well above
    ``i_threshold``), but it turns with the current vector, so a d-axis perturbation meets an
    incremental resistance ``(4/pi) du / |i|``: 0.17 ohm at Condition 1, 14x ``R_s``. Computed as
    the central difference of the period-averaged error
    (:func:`ieds_gym.physics.equilibrium.mean_inverter_error_dq`), a describing function.
    """
    p = params.lower(params.control.T_s).p
    h = 1e-3
    J = np.zeros((2, 2))
    for j in range(2):
        d = np.zeros(2)
        d[j] = h
        a = mean_inverter_error_dq(p, d[0], i_q + d[1])
        b = mean_inverter_error_dq(p, -d[0], i_q - d[1])
        J[:, j] = (np.array(a) - np.array(b)) / (2.0 * h)
    return J


def _plant_discretisation(params: IEDSParams, w_e: float,
                          J: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """``(Phi, Gamma)`` of the sampled plant, with the inverter error's Jacobian ``J`` in it.

    The simulator evaluates the inverter error from the instantaneous phase currents at every
    right-hand side (docs/MODEL.md §9.2), so its linearisation ``J di`` is part of the
    continuous-time plant: ``di/dt = (A + B J) i + B v``. Only the command is held (in the
    stationary frame) over the period. ``Phi = exp((A + B J) T_s)`` and
    ``G1 = int_0^Ts exp((A + B J)(T_s - tau)) B Rot(-w_e tau) dtau`` come from one matrix
    exponential: a voltage fixed in the stationary frame turns in d-q as ``dv/dtau = -w_e G v``.
    ``Gamma = G1 Rot(phi_c - w_e T_s)``: the command rotated ahead by the delay compensation
    ``phi_c``, applied one period later. ``J`` None leaves the inverter error out.
    """
    m = params.motor
    R, Ld, Lq = m.R_s, m.L_d, m.L_q
    A = np.array([[-R / Ld, w_e * Lq / Ld], [-w_e * Ld / Lq, -R / Lq]])
    B = np.diag([1.0 / Ld, 1.0 / Lq])
    if J is not None:
        A = A + B @ J
    Mx = np.zeros((4, 4))
    Mx[:2, :2] = A
    Mx[:2, 2:] = B
    Mx[2:, 2:] = -w_e * np.array([[0.0, -1.0], [1.0, 0.0]])
    c = params.control
    E = expm(Mx * c.T_s)
    return E[:2, :2], E[:2, 2:] @ _rot((c.delay_angle_comp - 1.0) * w_e * c.T_s)


def current_loop_matrices(params: IEDSParams, w_e: float,
                          i_q: float | None = None) -> tuple[np.ndarray, ...]:
    """Discrete closed current loop at electrical speed ``w_e`` [rad/s] and q current ``i_q``.

    State ``x = (i_d, i_q, u_d[k-1], u_q[k-1], I_d, I_q)`` (A, V, V).

    Args:
        params: drive parameters.
        w_e: electrical speed [rad/s] (held constant: the small-signal operating point).
        i_q: q current of the operating point [A] for the dead-time describing function
            (:func:`dead_time_jacobian`; part of the continuous-time plant, as the simulator
            evaluates the error at every right-hand side); None leaves the inverter error out.

    Returns:
        ``(F, G_comp, G_ref, H)``: ``x[k+1] = F x[k] + G_comp comp[k] + G_ref i_ref[k]``,
        sampled current ``i_m[k] = H x[k]``; shapes (6, 6), (6, 2), (6, 2), (2, 6).
    """
    c = params.control
    ts = c.T_s
    m = params.motor
    Ld, Lq = m.L_d, m.L_q
    J = None if i_q is None else dead_time_jacobian(params, i_q)
    Phi, Gam = _plant_discretisation(params, w_e, J)
    kp_d, kp_q, ki_d, ki_q = params.current_pi_gains
    Kp = np.diag([kp_d, kp_q])
    Ki = np.diag([ki_d, ki_q])
    D = np.array([[0.0, -w_e * Lq], [w_e * Ld, 0.0]])  # decoupling on the sampled currents
    I2, Z2 = np.eye(2), np.zeros((2, 2))
    F = np.block([[Phi, Gam, Z2], [D - Kp, Z2, I2], [-Ki * ts, Z2, I2]])
    G_comp = np.vstack([Z2, I2, Z2])
    G_ref = np.vstack([Z2, Kp, Ki * ts])
    H = np.hstack([I2, Z2, Z2])
    return F, G_comp, G_ref, H


def current_loop_response(params: IEDSParams, w_e: float, w: float, source: str = "comp",
                          i_q: float | None = None) -> np.ndarray:
    """Frequency response of the sampled d-q current to ``comp`` (or ``i_ref``) at ``w``.

    Args:
        params: drive parameters.
        w_e: electrical speed [rad/s] of the operating point.
        w: frequency of the d-q signal [rad/s] (e.g. ``6 w_e``), below Nyquist.
        source: ``"comp"`` (A/V, the compensation-voltage path) or ``"ref"`` (A/A).
        i_q: q current of the operating point [A] (dead-time describing function), or None.

    Returns:
        Complex (2, 2) matrix ``T[out, in]`` with axes (d, q).
    """
    F, Gc, Gr, H = current_loop_matrices(params, w_e, i_q)
    G = {"comp": Gc, "ref": Gr}[source]
    z = np.exp(1j * w * params.control.T_s)
    return H @ np.linalg.solve(z * np.eye(6) - F, G)


def qpmr_phase_lead(params: IEDSParams, w_e: float, h: int,
                    i_q: float | None = None) -> tuple[float, float]:
    """Phase lead [rad] of the ``h``-th resonant term on the d and on the q axis.

    ``phi_h = -arg T_xx(e^{j h w_e T_s})``: the negative phase of the path from the axis'
    compensation voltage to its sampled current at ``h w_e``, so that the resonant term times
    the path is real and positive at its resonance (the loop it closes then has a +-90 deg
    margin against model error there).
    """
    T = current_loop_response(params, w_e, h * w_e, i_q=i_q)
    return -float(np.angle(T[0, 0])), -float(np.angle(T[1, 1]))


def mechanical_admittance(params: IEDSParams, w: float) -> complex:
    """Motor speed per motor torque [rad/s per N·m] of the linearised drivetrain at ``w``."""
    p = params.lower(params.control.T_s).p
    M, C, K = linearized_mechanics(p)
    e0 = np.zeros(M.shape[0])
    e0[0] = 1.0
    x = np.linalg.solve(K - w * w * M + 1j * w * C, e0)
    return complex(1j * w * x[0])


def speed_path_response(params: IEDSParams, w_e: float, w: float,
                        i_q: float | None = None) -> complex:
    """Response of the sampled motor speed to the q compensation voltage [rad/s per V] at ``w``.

    ``H = Y K_t T_c / (1 + Y T_r S)``: ``T_c``, ``T_r`` the q-axis current responses to the
    compensation voltage and to the q current reference, ``Y`` the drivetrain's motor-speed
    admittance, ``S = K_p,w + K_i,w T_s z/(z-1)`` the speed PI in torque units.
    """
    m, c = params.motor, params.control
    Tc = current_loop_response(params, w_e, w, "comp", i_q)[1, 1]
    Tr = current_loop_response(params, w_e, w, "ref", i_q)[1, 1]
    Y = mechanical_admittance(params, w)
    z = np.exp(1j * w * c.T_s)
    S = c.speed_kp + c.speed_ki * c.T_s * z / (z - 1.0)
    return complex(Y * m.K_t * Tc / (1.0 + Y * Tr * S))


def speed_phase_lead(params: IEDSParams, w_e: float, h: int = 1,
                     i_q: float | None = None) -> float:
    """Phase lead [rad] of a resonant term at ``h w_e`` on the speed error (q output).

    The term reads the speed *error* (``-omega_m`` AC), so with this lead its loop through
    :func:`speed_path_response` is negative feedback with zero phase error at the resonance.
    """
    return -float(np.angle(speed_path_response(params, w_e, h * w_e, i_q)))


#: Current grid of the lead tables: ``|i_q| = I0 (exp(u) - 1)``, uniform in ``u``, so that
#: the low currents where the dead-time describing function changes fast get most points.
TABLE_I0 = 2.0


def table_current_grid(i_max: float, n_i: int) -> np.ndarray:
    """The ``|i_q|`` grid [A] of :func:`lead_tables`: ``n_i`` points from 0 to ``i_max``."""
    u = np.linspace(0.0, math.log1p(i_max / TABLE_I0), n_i)
    return TABLE_I0 * np.expm1(u)


def lead_tables(params: IEDSParams, harmonics: tuple[int, ...], w_e_max: float,
                n_w: int = 65, n_i: int = 12, i_max: float | None = None,
                h_speed: int = 1) -> np.ndarray:
    """Path responses tabulated over electrical speed and q current, for online interpolation.

    The kernels take each term's phase lead as ``-arg`` of the interpolated response (and the
    speed-resonant gain schedule from its magnitude).

    Args:
        params: drive parameters.
        harmonics: orders of the current-loop resonant terms (e.g. ``(6, 12)``).
        w_e_max: the grid spans electrical speeds ``[-w_e_max, w_e_max]`` [rad/s].
        n_w: speed grid points (uniform, odd so that 0 is a grid point).
        n_i: current grid points (:func:`table_current_grid`).
        i_max: largest tabulated ``|i_q|`` [A] (default: the peak-torque current).
        h_speed: order of the speed-path row (its frequency is ``h_speed |w_e|``).

    Returns:
        ``(2 len(harmonics) + 1, n_w, n_i, 2)``: real and imaginary parts of the responses,
        rows ``T_dd(h w_e)``, ``T_qq(h w_e)`` [A/V] for each harmonic in order, then the speed
        path ``H(h_speed w_e)`` [rad/s per V] (:func:`speed_path_response`). The kernels
        interpolate them bilinearly and take the angle, so a 2 pi wrap between grid points
        does no harm. Resonances at or beyond 95 % of Nyquist (the kernels switch them off) and
        ``|w_e| < 1 rad/s`` get the nearest valid speed's value.
    """
    if i_max is None:
        i_max = params.motor.i_peak
    nh = len(harmonics)
    w_grid = np.linspace(-w_e_max, w_e_max, n_w)
    i_grid = table_current_grid(i_max, n_i)
    nyq = math.pi / params.control.T_s
    leads = np.full((2 * nh + 1, n_w, n_i), np.nan + 0j)
    Js = [dead_time_jacobian(params, i) for i in i_grid]
    for k, w_e in enumerate(w_grid):
        if abs(w_e) < 1.0:
            continue
        mats = current_loop_matrices(params, w_e, None)
        F0, Gc, Gr, H = mats
        ts = params.control.T_s
        Y1 = mechanical_admittance(params, abs(h_speed * w_e))
        for j, J in enumerate(Js):
            F = _with_dead_time(params, w_e, F0, J)
            for r, h in enumerate(harmonics):
                w = abs(h * w_e)
                if w >= 0.95 * nyq:
                    continue
                z = np.exp(1j * w * ts)
                T = H @ np.linalg.solve(z * np.eye(6) - F, Gc)
                leads[2 * r, k, j] = T[0, 0]
                leads[2 * r + 1, k, j] = T[1, 1]
            w = abs(h_speed * w_e)
            if w >= 0.95 * nyq:
                continue
            z = np.exp(1j * w * ts)
            R = np.linalg.solve(z * np.eye(6) - F, np.hstack([Gc, Gr]))
            Tc, Tr = (H @ R[:, :2])[1, 1], (H @ R[:, 2:])[1, 1]
            c = params.control
            S = c.speed_kp + c.speed_ki * ts * z / (z - 1.0)
            Hs = Y1 * params.motor.K_t * Tc / (1.0 + Y1 * Tr * S)
            leads[2 * nh, k, j] = Hs
    # fill the holes (standstill, beyond Nyquist) from the nearest valid speed
    for r in range(leads.shape[0]):
        for j in range(n_i):
            col = leads[r, :, j]
            ok = np.isfinite(col)
            if not ok.any():
                col[:] = 0.0
                continue
            idx = np.where(ok)[0]
            col[:] = col[idx[np.abs(np.arange(n_w)[:, None] - idx[None, :]).argmin(axis=1)]]
    return np.ascontiguousarray(np.stack([leads.real, leads.imag], axis=-1))


def _with_dead_time(params: IEDSParams, w_e: float, F0: np.ndarray, J: np.ndarray) -> np.ndarray:
    """F of :func:`current_loop_matrices` with the dead-time Jacobian J in its plant."""
    F = F0.copy()
    F[:2, :4] = np.hstack(_plant_discretisation(params, w_e, J))
    return F


def injection_response(params: IEDSParams, speed_rpm: float, torque_nm: float, axis: int,
                       h: float, amplitude: float = 0.2, duration: float = 0.6,
                       settle: float = 0.3, dt: float = 20e-6,
                       signal: str = "current") -> complex:
    """Measure the path response by small-signal injection on the nonlinear simulator.

    Runs the drive twice from the same equilibrium: once without and once with
    ``comp[axis] = amplitude * cos(h w_e t)``; the difference of the sampled signal is read at
    ``h w_e`` over whole periods after ``settle`` (the drive's own harmonics cancel in the
    difference). The electrical speed is the scenario's reference speed.

    Args:
        params: drive parameters.
        speed_rpm: operating speed [rpm]; torque_nm: motor torque [N·m].
        axis: 0 (d) or 1 (q), the injected axis.
        h: harmonic order of the injection (frequency ``h w_e``).
        amplitude: injected voltage amplitude [V].
        duration, settle: run length and discarded start [s].
        dt: integration step [s].
        signal: ``"current"`` (the same axis' sampled current, A/V) or ``"speed"`` (the sampled
            motor speed, rad/s per V).

    Returns:
        Complex response (output phasor / input phasor).
    """
    from ieds_gym.physics.simulator import Simulator

    w_e = params.motor.pole_pairs * speed_rpm * 2.0 * math.pi / 60.0
    ts = params.control.T_s
    n = int(round(duration / ts))
    t = np.arange(n) * ts
    comp = np.zeros((n, 2))
    comp[:, axis] = amplitude * np.cos(h * w_e * t)
    col = {"current": (L.R_ID_M, L.R_IQ_M)[axis], "speed": L.R_SPEED}[signal]
    outs = []
    for cc in (np.zeros((n, 2)), comp):
        sim = Simulator(params, dt)
        sim.reset(speed_rpm, torque_nm)
        # the recorded sample of row k is the one the update of period k used, i.e. the
        # measurement at t_k that comp[k] (computed from the sample at t_k) sees in the env
        outs.append(sim.run(n, comp=cc).records[:, col])
    y = outs[1] - outs[0]
    f = h * w_e / (2.0 * math.pi)
    n_per = int((duration - settle) * f)
    n_win = int(round(n_per / f / ts))
    sl = slice(n - n_win, n)
    ph = np.exp(-1j * h * w_e * t[sl])
    return complex(2.0 * np.mean(y[sl] * ph) / amplitude)


def qpmr_closed_loop_radius(params: IEDSParams, w_e: float, i_q: float,
                            k_r: tuple[float, float], w_c: float,
                            harmonics: tuple[int, ...] = (6, 12), phase_lead: bool = True,
                            form: str = "zero_dc") -> float:
    """Spectral radius of the current loop with the QPMR's resonant terms closed around it.

    The discrete loop of :func:`current_loop_matrices` (with the dead-time describing function
    at ``i_q``) augmented with one biquad per axis and harmonic, each exactly the kernel's
    (:func:`baselines.hcc_kernels.resonant_coeffs` / ``resonant_coeffs_zero_dc``, direct form
    II transposed, input the current error ``-i``, output added to the compensation voltage).
    Below 1: the linearised loop is stable at this operating point.

    Args:
        params: drive parameters.
        w_e: electrical speed [rad/s]; i_q: q current [A].
        k_r: ``(K_R,d, K_R,q)`` [V/A]; w_c: resonant bandwidth [rad/s].
        harmonics: resonant orders.
        phase_lead: with the lead of :func:`qpmr_phase_lead` (True) or the textbook form.
        form: "zero_dc" or "notes" (see :class:`baselines.gains.QPMRGains`).

    Returns:
        ``max |eig|`` of the closed loop.
    """
    from .hcc_kernels import resonant_coeffs, resonant_coeffs_zero_dc

    F, Gc, _, H = current_loop_matrices(params, w_e, i_q)
    nb = 2 * len(harmonics)
    n = 6 + 2 * nb
    A = np.zeros((n, n))
    A[:6, :6] = F
    coef = np.zeros(5)
    ts = params.control.T_s
    for r, h in enumerate(harmonics):
        leads = qpmr_phase_lead(params, w_e, h, i_q) if phase_lead else (0.0, 0.0)
        for ax in range(2):
            fn = resonant_coeffs_zero_dc if form == "zero_dc" else resonant_coeffs
            fn(h * w_e, w_c, k_r[ax], leads[ax], ts, coef)
            b0, b1, b2, a1, a2 = coef
            j = 6 + 2 * (2 * r + ax)
            # input x = -i_ax = -H[ax] s; output y = b0 x + z0 enters comp[ax]
            hx = -H[ax]
            A[:6, :6] += np.outer(Gc[:, ax], b0 * hx)
            A[:6, j] += Gc[:, ax]
            # z0' = b1 x - a1 y + z1 = (b1 - a1 b0) x - a1 z0 + z1 ; z1' = (b2 - a2 b0) x - a2 z0
            A[j, :6] += (b1 - a1 * b0) * hx
            A[j, j] += -a1
            A[j, j + 1] += 1.0
            A[j + 1, :6] += (b2 - a2 * b0) * hx
            A[j + 1, j] += -a2
    return float(np.max(np.abs(np.linalg.eigvals(A))))
