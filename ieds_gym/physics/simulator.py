"""A thin Python class around the kernels: validated set-up, state, stepping, records."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import layout as L
from .control import sample_into
from .equilibrium import equilibrium, load_torque_at_body, mean_inverter_error_dq
from .integrate import WORK_SHAPE, run_lane
from .linear import max_stable_dt
from .params import IEDSParams, ParameterError, substeps

RPM = 2.0 * math.pi / 60.0
SPEED_RANGE_RPM = (50.0, None)  # upper bound: the motor's rated speed
VOLTAGE_HEADROOM = 0.95  # steady-state voltage must leave 5 % for the current loop


class DivergenceError(RuntimeError):
    """The simulation left the physical domain; ``records`` holds what ran before it."""

    def __init__(self, message: str, records: np.ndarray, status: int):
        super().__init__(message)
        self.records = records
        self.status = status


def check_dt(params: IEDSParams, dt: float) -> int:
    """Validate the integration step; return sub-steps per control period.

    Raises:
        ParameterError: dt not positive, not dividing the control period, or outside RK4's
            stability region at peak mesh stiffness (with 10 % margin). A too-coarse step does
            not always blow up: the gears rattle through the backlash instead, so it is refused.
    """
    n = substeps(params.control.T_s, dt)
    p = params.lower(dt)
    s1 = params.stage1.stiffness_ratio
    dt_max = max_stable_dt(p, 1.0 + max(s1, params.stage2.stiffness_ratio))
    if dt > dt_max:
        raise ParameterError(
            f"dt = {dt!r} s is outside the RK4 stability region of this drivetrain (stiffest mode "
            f"at peak mesh stiffness, 10 % margin): allowed range (0, {dt_max:.3g}] s")
    return n


def steady_voltage(params: IEDSParams, speed_rpm: float, torque_nm: float) -> float:
    """Magnitude (V) of the d-q voltage command the FOC needs in steady state with i_d = 0,
    including the mean inverter error it must compensate."""
    m = params.motor
    w_e = m.pole_pairs * speed_rpm * RPM
    i_q = torque_nm / m.K_t
    ed, eq = mean_inverter_error_dq(params.lower(params.control.T_s), 0.0, i_q)
    return math.hypot(-w_e * m.L_q * i_q - ed, m.R_s * i_q + w_e * m.psi_f - eq)


def check_operating_point(params: IEDSParams, speed_rpm: float, torque_nm: float) -> None:
    """Refuse operating points beyond the drive's speed, current or voltage capability.

    Raises:
        ParameterError: naming the field, the value and the allowed range.
    """
    m, inv = params.motor, params.inverter
    lo, hi = SPEED_RANGE_RPM[0], m.rated_speed_rpm
    if not (isinstance(speed_rpm, (int, float)) and math.isfinite(speed_rpm)
            and lo <= speed_rpm <= hi):
        raise ParameterError(f"speed_rpm = {speed_rpm!r} rpm is outside the allowed range "
                             f"[{lo}, {hi}] rpm")
    if not (isinstance(torque_nm, (int, float)) and math.isfinite(torque_nm)
            and 0.0 <= torque_nm <= m.peak_torque):
        raise ParameterError(f"torque_nm = {torque_nm!r} N·m is outside the drive's current "
                             f"capability [0, {m.peak_torque}] N·m (peak torque)")
    u_lim = VOLTAGE_HEADROOM * inv.u_max
    u = steady_voltage(params, speed_rpm, torque_nm)
    if u > u_lim:
        a, b = 0.0, float(torque_nm)  # largest feasible torque at this speed
        if steady_voltage(params, speed_rpm, 0.0) > u_lim:
            t_txt = "none at this speed"
        else:
            for _ in range(40):
                mid = 0.5 * (a + b)
                a, b = (mid, b) if steady_voltage(params, speed_rpm, mid) <= u_lim else (a, mid)
            t_txt = f"[0, {a:.1f}] N·m at this speed"
        a, b = lo, float(speed_rpm)  # largest feasible speed at this torque
        for _ in range(40):
            mid = 0.5 * (a + b)
            a, b = (mid, b) if steady_voltage(params, mid, torque_nm) <= u_lim else (a, mid)
        raise ParameterError(
            f"operating point speed_rpm = {speed_rpm} rpm, torque_nm = {torque_nm} N·m needs "
            f"{u:.1f} V, beyond the drive's voltage limit {u_lim:.1f} V ({VOLTAGE_HEADROOM:.0%} "
            f"of U_dc/sqrt3, no field weakening); allowed torque: {t_txt}; allowed speed at "
            f"this torque: [{lo}, {a:.0f}] rpm")


@dataclass
class RunResult:
    """Records of a run (n, N_REC) in layout.R_* columns, and how it ended."""

    records: np.ndarray
    status: int

    @property
    def ok(self) -> bool:
        return self.status == L.ST_OK


class Simulator:
    """One drive: validated parameters, equilibrium start, stepping over control periods.

    Args:
        params: drive parameters.
        dt: integration step, s (default 10 us; must divide the 100 us control period and lie
            in RK4's stability region: 20 us is the coarsest accepted for the paper drivetrain).
    """

    def __init__(self, params: IEDSParams, dt: float = 10e-6):
        self.params = params
        self.n_sub = check_dt(params, dt)
        self.dt = dt
        self.p = params.lower(dt)
        self.T_s = params.control.T_s
        self.x = np.zeros(L.N_STATE)
        self.c = np.zeros(L.N_CTRL)
        self.work = np.zeros(WORK_SHAPE)
        self.base_ext = np.zeros(L.N_EXT)
        self.speed_rpm = float("nan")
        self.torque_nm = float("nan")

    def reset(self, speed_rpm: float, torque_nm: float, theta_m: float = 0.0) -> None:
        """Start from static equilibrium at (speed, motor torque); the load acts at the body."""
        check_operating_point(self.params, speed_rpm, torque_nm)
        self.speed_rpm, self.torque_nm = float(speed_rpm), float(torque_nm)
        self.x, self.c = equilibrium(self.p, speed_rpm * RPM, torque_nm, theta_m)
        sample_into(self.x, self.c, self.p)
        self.base_ext = np.zeros(L.N_EXT)
        self.base_ext[7] = -load_torque_at_body(self.p, torque_nm)

    @property
    def time(self) -> float:
        return self.c[L.C_K] * self.T_s

    def run(self, n_periods: int, comp: np.ndarray | None = None,
            ext: np.ndarray | None = None, raise_on_divergence: bool = True) -> RunResult:
        """Advance n control periods.

        Args:
            n_periods: number of 100 us control periods.
            comp: compensation voltage (n, 2) in V (d, q), or None for zero.
            ext: external torques (n, 8) in N·m added to the steady body load, or None.
            raise_on_divergence: raise DivergenceError (with the records so far) instead of
                returning a RunResult with a non-zero status.
        """
        if comp is None:
            comp = np.zeros((n_periods, 2))
        ext_full = np.broadcast_to(self.base_ext, (n_periods, L.N_EXT)).copy()
        if ext is not None:
            ext_full += ext
        rec = np.zeros((n_periods, L.N_REC))
        n_done, status = run_lane(self.x, self.c, self.p, np.ascontiguousarray(comp, float),
                                  ext_full, rec, self.work)
        rec = rec[:n_done]
        if status != L.ST_OK and raise_on_divergence:
            raise DivergenceError(
                f"simulation diverged at t = {rec[-1, L.R_T]:.6f} s: {L.STATUS_TEXT[status]}",
                rec, status)
        return RunResult(rec, status)
