"""A thin Python class around the kernels: validated set-up, state, stepping, records."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import layout as L
from .control import current_references, sample_into, steady_voltage_dq
from .equilibrium import equilibrium, load_torque_at_body
from .integrate import WORK_SHAPE, run_lane
from .linear import max_stable_dt
from .params import IEDSParams, Lowered, ParameterError, substeps

RPM = 2.0 * math.pi / 60.0
SPEED_RANGE_RPM = (50.0, None)  # upper bound: the motor's rated speed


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
    p = params.lower(dt).p
    s1 = params.stage1.stiffness_ratio
    dt_max = max_stable_dt(p, 1.0 + max(s1, params.stage2.stiffness_ratio))
    if dt > dt_max:
        raise ParameterError(
            f"dt = {dt!r} s is outside the RK4 stability region of this drivetrain (stiffest mode "
            f"at peak mesh stiffness, 10 % margin): allowed range (0, {dt_max:.3g}] s")
    return n


def steady_operating_point(params: IEDSParams, speed_rpm: float, torque_nm: float,
                           low: Lowered | None = None) -> tuple[float, float, float, bool]:
    """The FOC's steady state at an operating point: (i_d, i_q) in A from the drive's own
    reference law (``control.current_references``: i_d = 0 or MTPA, field weakening beyond the
    voltage limit), the voltage magnitude (V) it needs with the mean inverter error, and whether
    it is within the drive's voltage and current limits.

    Args:
        params: the drive.
        speed_rpm: rotor speed, rpm.
        torque_nm: motor torque, N·m.
        low: ``params.lower(...)``, to save re-lowering in loops.
    """
    p, ip = params.lower(params.control.T_s) if low is None else low
    w_e = params.motor.pole_pairs * speed_rpm * RPM
    i_d, i_q, ok = current_references(float(torque_nm), w_e, p, ip)
    u_d, u_q = steady_voltage_dq(i_d, i_q, w_e, p)
    return i_d, i_q, math.hypot(u_d, u_q), ok


def check_operating_point(params: IEDSParams, speed_rpm: float, torque_nm: float) -> None:
    """Refuse operating points beyond the drive's speed, current or voltage capability.

    The voltage and current limits act together: beyond the voltage limit the FOC weakens the
    flux (``control.field_weakening``), which costs current, so the torque available falls
    with speed (the drive's torque-speed envelope).

    Raises:
        ParameterError: naming the field, the value and the allowed range (for a point beyond
            the envelope: the largest torque at this speed and the largest speed at this
            torque).
    """
    m, c = params.motor, params.control
    lo, hi = SPEED_RANGE_RPM[0], m.rated_speed_rpm
    if not (isinstance(speed_rpm, (int, float)) and math.isfinite(speed_rpm)
            and lo <= speed_rpm <= hi):
        raise ParameterError(f"speed_rpm = {speed_rpm!r} rpm is outside the allowed range "
                             f"[{lo}, {hi}] rpm")
    if not (isinstance(torque_nm, (int, float)) and math.isfinite(torque_nm)
            and 0.0 <= torque_nm <= m.peak_torque):
        raise ParameterError(f"torque_nm = {torque_nm!r} N·m is outside the drive's current "
                             f"capability [0, {m.peak_torque}] N·m (peak torque)")
    low = params.lower(c.T_s)
    i_d, i_q, u, ok = steady_operating_point(params, speed_rpm, torque_nm, low)
    if ok:
        return
    t_max = max_torque_at_speed(params, speed_rpm, low)
    t_txt = "none at this speed" if t_max is None else f"[0, {t_max:.1f}] N·m at this speed"
    a, b = lo, float(speed_rpm)  # largest feasible speed at this torque
    if not steady_operating_point(params, lo, torque_nm, low)[3]:
        s_txt = "none"
    else:
        for _ in range(40):
            mid = 0.5 * (a + b)
            a, b = (mid, b) if steady_operating_point(params, mid, torque_nm, low)[3] else (a, mid)
        s_txt = f"[{lo}, {a:.0f}] rpm"
    fw = "with field weakening" if c.field_weakening else "no field weakening"
    raise ParameterError(
        f"operating point speed_rpm = {speed_rpm} rpm, torque_nm = {torque_nm} N·m needs "
        f"{u:.1f} V and {math.hypot(i_d, i_q):.1f} A ({fw}: i_d = {i_d:.1f} A, "
        f"i_q = {i_q:.1f} A), beyond the drive's voltage limit {low.p[L.P_UREF]:.1f} V "
        f"({c.voltage_fraction:.0%} of U_dc/sqrt3) and current limit {m.i_max:.1f} A together; "
        f"allowed torque: {t_txt}; allowed speed at this torque: {s_txt}")


def max_torque_at_speed(params: IEDSParams, speed_rpm: float,
                        low: Lowered | None = None) -> float | None:
    """Largest steady motor torque (N·m) the drive reaches at this speed within its voltage and
    current limits (bisection on the reference law), or None if not even zero torque.
    """
    if low is None:
        low = params.lower(params.control.T_s)
    if not steady_operating_point(params, speed_rpm, 0.0, low)[3]:
        return None
    a, b = 0.0, float(params.motor.peak_torque)
    if steady_operating_point(params, speed_rpm, b, low)[3]:
        return b
    for _ in range(40):
        mid = 0.5 * (a + b)
        a, b = (mid, b) if steady_operating_point(params, speed_rpm, mid, low)[3] else (a, mid)
    return a


@dataclass
class RunResult:
    """Records of a run (n, N_REC) in layout.R_* columns, and how it ended."""

    records: np.ndarray
    status: int

    @property
    def ok(self) -> bool:
        """The run ended with status ST_OK."""
        return self.status == L.ST_OK


class Simulator:
    """One drive: validated parameters, equilibrium start, stepping over control periods.

    Args:
        params: drive parameters.
        dt: integration step, s (default 10 us; must divide the 100 us control period and lie
            in RK4's stability region: 20 us is the coarsest accepted for the paper drivetrain).
        integrator: ``"multirate"`` (default: electrical RK4 at 2 dt, mechanics velocity
            Verlet at 2 dt / 3) or ``"rk4"`` (monolithic RK4 on all states at dt), see
            :mod:`ieds_gym.physics.integrate`.
    """

    def __init__(self, params: IEDSParams, dt: float = 10e-6, integrator: str = "multirate"):
        self.params = params
        self.n_sub = check_dt(params, dt)
        self.dt = dt
        self.integrator = integrator
        self.p, self.ip = params.lower(dt, integrator)
        self.T_s = params.control.T_s
        self.x = L.STATE.zeros()
        self.c = L.CTRL.zeros()
        self.ic = L.ICTRL.zeros()
        self.work = np.zeros(WORK_SHAPE)
        self.base_ext = np.zeros(L.N_EXT)
        self.speed_rpm = float("nan")
        self.torque_nm = float("nan")

    def reset(self, speed_rpm: float, torque_nm: float, theta_m: float = 0.0) -> None:
        """Start from static equilibrium at (speed, motor torque); the load acts at the body."""
        check_operating_point(self.params, speed_rpm, torque_nm)
        self.speed_rpm, self.torque_nm = float(speed_rpm), float(torque_nm)
        self.x, self.c, self.ic = equilibrium(self.p, self.ip, speed_rpm * RPM, torque_nm, theta_m)
        sample_into(self.x, self.c, self.p, self.ip)
        self.base_ext = np.zeros(L.N_EXT)
        self.base_ext[7] = -load_torque_at_body(self.p, torque_nm)

    @property
    def time(self) -> float:
        """Scenario time of the next control period, s."""
        return int(self.ic[L.IC_K]) * self.T_s

    def run(self, n_periods: int, comp: np.ndarray | None = None,
            ext: np.ndarray | None = None, raise_on_divergence: bool = True) -> RunResult:
        """Advance n control periods.

        Args:
            n_periods: number of 100 us control periods.
            comp: compensation voltage (n, 2) in V (d, q), or None for zero.
            ext: external inputs (n, layout.N_EXT) added to the steady body load, or None:
                torques in N·m on the 8 torsional DOF, then the torque demand (``E_TFF``).
            raise_on_divergence: raise DivergenceError (with the records so far) instead of
                returning a RunResult with a non-zero status.
        """
        if comp is None:
            comp = np.zeros((n_periods, 2))
        ext_full = np.broadcast_to(self.base_ext, (n_periods, L.N_EXT)).copy()
        if ext is not None:
            ext_full += ext
        rec = np.zeros((n_periods, L.N_REC))
        n_done, status = run_lane(self.x, self.c, self.ic, self.p, self.ip,
                                  np.ascontiguousarray(comp, float), ext_full, rec, self.work)
        rec = rec[:n_done]
        if status != L.ST_OK and raise_on_divergence:
            raise DivergenceError(
                f"simulation diverged at t = {rec[-1, L.R_T]:.6f} s: {L.STATUS_TEXT[status]}",
                rec, status)
        return RunResult(rec, status)
