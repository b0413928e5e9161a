"""Parameters of the integrated electric drive system, as frozen typed dataclasses.

Every field carries its unit and its source in ``field(metadata=...)``: a paper table
(Cui et al., *Actuators* 2025, 14, 386) or ``"assumed"`` with the reason. Values the paper
omits are stated in ``docs/MODEL.md``. Derived quantities are properties.

Override through :func:`dataclasses.replace` (which rejects unknown names) or
:meth:`IEDSParams.with_overrides` (dotted names, e.g. ``"inverter.dc_error_a"``), both of which
re-run validation. :meth:`IEDSParams.lower` packs everything into the two flat vectors the
numba kernels read, the real parameters (float64) and the integer ones (int64), see
:mod:`ieds_gym.physics.layout`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from . import layout as L
from .fields import ParameterError, param, validate, with_overrides

# The generic field machinery (unit, source, range, dotted overrides) is physics.fields,
# shared with the controllers' gains and the agents' configs.
_f = param
_validate = validate


class Lowered(NamedTuple):
    """The parameters as the kernels read them (:meth:`IEDSParams.lower`)."""

    p: np.ndarray  # (N_PARAMS,) float64, layout.PARAMS (indices layout.P_*)
    ip: np.ndarray  # (N_IPARAMS,) int64, layout.IPARAMS (indices layout.IP_*)


@dataclass(frozen=True)
class MotorParams:
    """PMSM in the d-q frame (Cui 2025, eq. 3-7; Table 2)."""

    pole_pairs: int = _f(4, "-", "Table 2", lo=1, hi=50)
    R_s: float = _f(0.012, "ohm",
                    "assumed: docs/MODEL.md §1, fits Table 2 (115 V, 30 N·m, 4775 rpm)",
                    lo=0.0, lo_open=True)
    L_d: float = _f(0.10e-3, "H", "assumed: docs/MODEL.md §1", lo=0.0, lo_open=True)
    L_q: float = _f(0.13e-3, "H", "assumed: docs/MODEL.md §1", lo=0.0, lo_open=True)
    psi_f: float = _f(0.028, "Wb", "assumed: docs/MODEL.md §1 (56 V peak back-EMF at 4775 rpm)",
                      lo=0.0, lo_open=True)
    rated_torque: float = _f(30.0, "N·m", "Table 2", lo=0.0, lo_open=True)
    peak_torque: float = _f(110.0, "N·m", "Table 2", lo=0.0, lo_open=True)
    rated_speed_rpm: float = _f(4775.0, "rpm", "Table 2", lo=0.0, lo_open=True)

    def __post_init__(self) -> None:
        _validate(self, "motor")
        if self.peak_torque < self.rated_torque:
            raise ParameterError(
                f"motor.peak_torque = {self.peak_torque} N·m must be >= motor.rated_torque "
                f"= {self.rated_torque} N·m")

    @property
    def K_t(self) -> float:
        """Torque constant with i_d = 0, N·m/A (eq. 6)."""
        return 1.5 * self.pole_pairs * self.psi_f

    @property
    def i_peak(self) -> float:
        """q-axis current at peak torque, A."""
        return self.peak_torque / self.K_t

    @property
    def i_max(self) -> float:
        """Current limit of the drive, A: the current vector magnitude of the peak torque at
        i_d = 0 (the inverter's rating follows the peak torque).
        """
        return self.i_peak


@dataclass(frozen=True)
class InverterParams:
    """Two-level voltage-source inverter and its non-idealities (Sec. 2.2.1-2.2.4, Table 2).

    The dead-time/device-drop error is a per-phase square wave ``-du * tanh(i_x / i_threshold)``
    (eq. 8-9, modelled as a voltage, docs/MODEL.md §1); the DC errors model an asymmetric leg
    (a real 1st-order d-q current harmonic that the sensors see).
    """

    U_dc: float = _f(115.0, "V", "Table 2", lo=0.0, lo_open=True)
    f_sw: float = _f(10e3, "Hz", "Table 2", lo=1e3, hi=100e3)
    dead_time: float = _f(1.25e-6, "s", "Table 2", lo=0.0, hi=20e-6)
    device_drop: float = _f(0.5, "V", "assumed: typical IGBT/diode drop, docs/MODEL.md §1",
                            lo=0.0, hi=10.0)
    deadtime_error_scale: float = _f(
        1.0, "-", "assumed: multiplies the physical T_d f_sw U_dc + V_device estimate; the paper "
        "preset raises it (docs/MODEL.md §3 calibration)", lo=0.0, hi=20.0)
    i_threshold: float = _f(2.0, "A", "assumed: smoothing of sign(i), PWM ripple scale "
                            "(docs/MODEL.md §1)", lo=0.0, lo_open=True)
    dc_error_a: float = _f(0.0, "V", "assumed: leg asymmetry of phase A (docs/MODEL.md §1)",
                           lo=-20.0, hi=20.0)
    dc_error_b: float = _f(0.0, "V", "assumed: leg asymmetry of phase B", lo=-20.0, hi=20.0)
    dc_error_c: float = _f(0.0, "V", "assumed: leg asymmetry of phase C", lo=-20.0, hi=20.0)

    def __post_init__(self) -> None:
        _validate(self, "inverter")

    @property
    def deadtime_error(self) -> float:
        """Amplitude of the per-phase error voltage du, V (eq. 8: T_d f_sw U_dc + V_device)."""
        return self.deadtime_error_scale * (self.dead_time * self.f_sw * self.U_dc
                                            + self.device_drop)

    @property
    def u_max(self) -> float:
        """Largest phase-voltage amplitude of the linear modulation range, V (U_dc / sqrt 3)."""
        return self.U_dc / math.sqrt(3.0)


@dataclass(frozen=True)
class SensorParams:
    """Current sensing (eq. 10): offsets add to the sampled phase currents A and B."""

    offset_a: float = _f(0.0, "A", "assumed: ideal sensor in the paper preset (docs/MODEL.md §3)",
                         lo=-50.0, hi=50.0)
    offset_b: float = _f(0.0, "A", "assumed: ideal sensor in the paper preset", lo=-50.0, hi=50.0)

    def __post_init__(self) -> None:
        _validate(self, "sensor")


@dataclass(frozen=True)
class ControlParams:
    """The drive's own field-oriented control (not given by the paper; docs/MODEL.md §2)."""

    f_control: float = _f(10e3, "Hz", "Table 2 (sampled at the switching frequency)",
                          lo=1e3, hi=100e3)
    current_bandwidth_hz: float = _f(200.0, "Hz", "assumed: docs/MODEL.md §3 calibration",
                                     lo=1.0, hi=2000.0)
    speed_kp: float = _f(5.0, "N·m·s/rad", "assumed: docs/MODEL.md §2", lo=0.0, hi=1e4)
    speed_ki: float = _f(10.0, "N·m/rad", "assumed: docs/MODEL.md §2", lo=0.0, hi=1e6)
    delay_angle_comp: float = _f(
        1.5, "control periods", "assumed: standard compensation of the one-sample delay plus the "
        "half-period hold in the inverse Park transform", lo=0.0, hi=3.0)
    abort_current_factor: float = _f(
        2.0, "x peak current", "assumed: a current vector above twice the peak-torque current "
        "is a physical failure (the inverter would trip)", lo=1.0, hi=100.0)
    field_weakening: int = _f(
        1, "-", "assumed: an EV drive weakens the flux (i_d < 0) beyond the voltage limit, as "
        "its rated point 4775 rpm / 30 N·m needs (Table 2); 1 on, 0 off", lo=0, hi=1)
    mtpa: int = _f(
        0, "-", "assumed: 0 keeps i_d* = 0 below the voltage limit as the paper's FOC; 1 uses "
        "maximum torque per ampere (reluctance torque, L_d < L_q)", lo=0, hi=1)
    voltage_fraction: float = _f(
        0.95, "x U_dc/sqrt3", "assumed: the steady-state voltage leaves 5 % of the linear "
        "modulation range to the current loop", lo=0.5, hi=1.0)

    def __post_init__(self) -> None:
        _validate(self, "control")

    @property
    def T_s(self) -> float:
        """Control period, s."""
        return 1.0 / self.f_control


@dataclass(frozen=True)
class DrivetrainParams:
    """8-DOF torsional chain (eq. 11; Tables 3-4)."""

    J_m: float = _f(2.50e-2, "kg·m²", "Table 3", lo=0.0, lo_open=True)
    J_1: float = _f(6.18e-5, "kg·m²", "Table 3", lo=0.0, lo_open=True)
    J_2: float = _f(1.56e-3, "kg·m²", "Table 3", lo=0.0, lo_open=True)
    J_3: float = _f(3.68e-4, "kg·m²", "Table 3", lo=0.0, lo_open=True)
    J_4: float = _f(4.67e-2, "kg·m²", "Table 3", lo=0.0, lo_open=True)
    J_w: float = _f(9.15e-1, "kg·m²", "Table 3 (each wheel)", lo=0.0, lo_open=True)
    J_v: float = _f(1.20e2, "kg·m²", "Table 3", lo=0.0, lo_open=True)
    k_1: float = _f(1.37e5, "N·m/rad", "Table 4 (input shaft)", lo=0.0, lo_open=True)
    k_2: float = _f(1.45e6, "N·m/rad", "Table 4 (intermediate shaft)", lo=0.0, lo_open=True)
    k_s: float = _f(2.63e4, "N·m/rad", "Table 4 (each half-shaft)", lo=0.0, lo_open=True)
    k_w: float = _f(4.50e3, "N·m/rad", "Table 4 (each wheel)", lo=0.0, lo_open=True)
    c_1: float = _f(1.32, "N·m·s/rad", "Table 4", lo=0.0)
    c_2: float = _f(2.57, "N·m·s/rad", "Table 4", lo=0.0)
    c_s: float = _f(4.8, "N·m·s/rad", "Table 4", lo=0.0)
    c_w: float = _f(6.65, "N·m·s/rad", "Table 4", lo=0.0)

    def __post_init__(self) -> None:
        _validate(self, "drivetrain")


@dataclass(frozen=True)
class GearStageParams:
    """One helical gear pair (eq. 12-19; Tables 5-6). Driving gear p, driven gear g."""

    z_p: int = _f(19, "-", "Table 5", lo=5, hi=500)
    z_g: int = _f(45, "-", "Table 5", lo=5, hi=500)
    m_n: float = _f(1.88e-3, "m", "Table 5 (normal module)", lo=0.0, lo_open=True)
    alpha_n_deg: float = _f(20.0, "deg", "Table 5", lo=5.0, hi=35.0)
    beta_deg: float = _f(24.5, "deg", "Table 5 (reference helix angle)", lo=0.0, hi=45.0)
    x_p: float = _f(0.2, "-", "Table 5 (profile shift)", lo=-1.0, hi=1.0)
    x_g: float = _f(-0.26, "-", "Table 5 (profile shift)", lo=-1.0, hi=1.0)
    backlash: float = _f(0.12e-3, "m", "Table 5 (full backlash; b = half of it, eq. 15)",
                         lo=0.0)
    k_mean: float = _f(1.591e9, "N/m", "Table 6", lo=0.0, lo_open=True)
    stiffness_ratio: float = _f(0.4, "-", "Sec. 2.3.2 (S in eq. 12)", lo=0.0, hi=0.95)
    zeta: float = _f(0.1, "-", "Sec. 2.3.2 (eq. 13); Table 6's damping values contradict eq. 13",
                     lo=0.0, hi=2.0)
    te_amplitude: float = _f(1e-9, "m", "Table 6 (1e-6 mm)", lo=0.0, hi=1e-3)
    phase: float = _f(0.0, "rad", "assumed: mesh phase not given (docs/MODEL.md §4)",
                      lo=-100.0, hi=100.0)
    te_phase: float = _f(0.0, "rad", "assumed: not given", lo=-100.0, hi=100.0)

    def __post_init__(self) -> None:
        _validate(self, "gear")

    @property
    def alpha_t(self) -> float:
        """Transverse pressure angle, rad: tan a_t = tan a_n / cos b."""
        return math.atan(math.tan(math.radians(self.alpha_n_deg)) / math.cos(self.beta))

    @property
    def beta(self) -> float:
        """Helix angle, rad."""
        return math.radians(self.beta_deg)

    @property
    def beta_b(self) -> float:
        """Base helix angle, rad: tan b_b = tan b cos a_t (Table 5 lists 22.935 and 20.141 deg)."""
        return math.atan(math.tan(self.beta) * math.cos(self.alpha_t))

    @property
    def r_p(self) -> float:
        """Reference radius of the driving gear, m: m_n z / (2 cos b)."""
        return self.m_n * self.z_p / (2.0 * math.cos(self.beta))

    @property
    def r_g(self) -> float:
        """Reference radius of the gear, m."""
        return self.m_n * self.z_g / (2.0 * math.cos(self.beta))

    @property
    def r_bp(self) -> float:
        """Base radius of the driving gear, m."""
        return self.r_p * math.cos(self.alpha_t)

    @property
    def r_bg(self) -> float:
        """Base radius of the gear, m."""
        return self.r_g * math.cos(self.alpha_t)

    @property
    def alpha_wt(self) -> float:
        """Transverse working pressure angle with profile shift, rad (involute equation)."""
        inv = math.tan(self.alpha_t) - self.alpha_t
        inv_w = inv + 2.0 * (self.x_p + self.x_g) * math.tan(math.radians(self.alpha_n_deg)) / (
            self.z_p + self.z_g)
        a = self.alpha_t  # Newton on tan(a) - a = inv_w
        for _ in range(50):
            a -= (math.tan(a) - a - inv_w) / (math.tan(a) ** 2)
        return a

    @property
    def ratio(self) -> float:
        """Speed reduction z_g / z_p."""
        return self.z_g / self.z_p

    @property
    def b(self) -> float:
        """Half backlash, m (eq. 15)."""
        return 0.5 * self.backlash


@dataclass(frozen=True)
class ShaftParams:
    """Planar (x axial, y radial, z tangential) support of the three shafts (eq. 20-21, Table 7)."""

    m_1: float = _f(1.0, "kg", "assumed: gear plus shaft (docs/MODEL.md §4)", lo=0.0, lo_open=True)
    m_2: float = _f(2.5, "kg", "assumed: gears plus shaft", lo=0.0, lo_open=True)
    m_3: float = _f(8.0, "kg", "assumed: gear, differential and shaft", lo=0.0, lo_open=True)
    k_b1: float = _f(0.612e7, "N/m", "Table 7 (62/28, same in x, y, z)", lo=0.0, lo_open=True)
    k_b2: float = _f(3.799e7, "N/m", "Table 7 (6305)", lo=0.0, lo_open=True)
    k_b3: float = _f(13.306e7, "N/m", "Table 7 (6207)", lo=0.0, lo_open=True)
    c_b1: float = _f(0.488e4, "N·s/m", "Table 7", lo=0.0)
    c_b2: float = _f(2.088e4, "N·s/m", "Table 7", lo=0.0)
    c_b3: float = _f(8.945e4, "N·s/m", "Table 7", lo=0.0)
    installation_angle_deg: float = _f(3.5, "deg", "Table 5 (a_a0)", lo=-90.0, hi=90.0)

    def __post_init__(self) -> None:
        _validate(self, "shafts")


@dataclass(frozen=True)
class IEDSParams:
    """All parameters of the drive: motor, inverter, sensing, control and drivetrain."""

    motor: MotorParams = field(default_factory=MotorParams)
    inverter: InverterParams = field(default_factory=InverterParams)
    sensor: SensorParams = field(default_factory=SensorParams)
    control: ControlParams = field(default_factory=ControlParams)
    drivetrain: DrivetrainParams = field(default_factory=DrivetrainParams)
    stage1: GearStageParams = field(default_factory=GearStageParams)
    stage2: GearStageParams = field(default_factory=lambda: GearStageParams(
        z_p=26, z_g=75, beta_deg=21.5, x_p=0.12, x_g=-0.14, backlash=0.15e-3, k_mean=1.804e9))
    shafts: ShaftParams = field(default_factory=ShaftParams)

    @property
    def ratio(self) -> float:
        """Overall reduction motor -> differential, (45/19)(75/26) = 6.832."""
        return self.stage1.ratio * self.stage2.ratio

    @property
    def current_pi_gains(self) -> tuple[float, float, float, float]:
        """The drive's d-q current-PI gains ``(K_p,d, K_p,q, K_i,d, K_i,q)``.

        Units V/A, V/A, V/(A·s), V/(A·s): ``K_p = w_c L``, ``K_i = w_c R_s``,
        ``w_c = 2 pi current_bandwidth_hz`` (docs/MODEL.md §2). The one formula, for the
        kernels, the baselines and their models.
        """
        m = self.motor
        wc = 2.0 * math.pi * self.control.current_bandwidth_hz
        return wc * m.L_d, wc * m.L_q, wc * m.R_s, wc * m.R_s

    def with_overrides(self, overrides: dict[str, float] | None) -> IEDSParams:
        """Return a copy with dotted-name overrides, e.g. ``{"inverter.dc_error_a": 1.3}``.

        Raises:
            ParameterError: unknown group or field (the message lists the allowed names), or a
                value outside its range.
        """
        return with_overrides(self, overrides)

    def as_dict(self) -> dict[str, dict[str, float]]:
        """Every group's fields as nested dicts (for JSON summaries)."""
        return dataclasses.asdict(self)

    def lower(self, dt: float, integrator: str = "multirate") -> Lowered:
        """Pack into the flat vectors read by the kernels: ``(p, ip)``, the real parameters
        (float64, ``layout.PARAMS``) and the integer ones (int64, ``layout.IPARAMS``).

        Args:
            dt: integration step, s; must divide the control period exactly.
            integrator: one of ``layout.INTEGRATORS`` ("multirate", the default, or "rk4").

        Raises:
            ParameterError: dt does not divide the control period, the integrator is unknown,
                or a slot of either layout was left unwritten (every slot starts as the
                marker of ``Layout.full``: NaN, or ``layout.INT_UNSET``).
        """
        p = L.PARAMS.full()
        ip = L.IPARAMS.full()
        m, inv, s, c, d = self.motor, self.inverter, self.sensor, self.control, self.drivetrain
        ip[L.IP_POLE_PAIRS] = _whole("motor.pole_pairs", m.pole_pairs)
        p[L.P_RS], p[L.P_LD], p[L.P_LQ], p[L.P_PSI] = m.R_s, m.L_d, m.L_q, m.psi_f
        p[L.P_UDC] = inv.U_dc
        p[L.P_DU] = inv.deadtime_error
        p[L.P_ITH] = inv.i_threshold
        p[L.P_DCA], p[L.P_DCB], p[L.P_DCC] = inv.dc_error_a, inv.dc_error_b, inv.dc_error_c
        p[L.P_OFFA], p[L.P_OFFB] = s.offset_a, s.offset_b
        p[L.P_KPD], p[L.P_KPQ], p[L.P_KID], p[L.P_KIQ] = self.current_pi_gains
        p[L.P_KPW], p[L.P_KIW] = c.speed_kp, c.speed_ki
        p[L.P_KT] = m.K_t
        p[L.P_TMAX] = m.peak_torque
        p[L.P_TS] = c.T_s
        p[L.P_DT] = dt
        n_sub = substeps(c.T_s, dt)
        ip[L.IP_NSUB] = n_sub
        ip[L.IP_NSUB_E], ip[L.IP_NSUB_M] = multirate_steps(n_sub)
        if integrator not in L.INTEGRATORS:
            raise ParameterError(f"integrator = {integrator!r} is unknown; allowed: "
                                 f"{sorted(L.INTEGRATORS)}")
        ip[L.IP_INTEGRATOR] = L.INTEGRATORS[integrator]
        p[L.P_DELAY_COMP] = c.delay_angle_comp
        p[L.P_IABORT] = c.abort_current_factor * m.i_peak
        p[L.P_IMAX] = m.i_max
        p[L.P_UREF] = c.voltage_fraction * inv.u_max
        # mean d-q inverter error at large current: the fundamental of the per-phase square
        # wave, 4 du / pi, opposing the current vector (control.steady_voltage)
        p[L.P_EINV] = 4.0 * inv.deadtime_error / math.pi
        ip[L.IP_FW] = _whole("control.field_weakening", c.field_weakening)
        ip[L.IP_MTPA] = _whole("control.mtpa", c.mtpa)
        J = (d.J_m, d.J_1, d.J_2, d.J_3, d.J_4, d.J_w, d.J_w, d.J_v)
        p[L.P_J0:L.P_J0 + 8] = J
        p[L.P_K1], p[L.P_K2], p[L.P_KS], p[L.P_KW] = d.k_1, d.k_2, d.k_s, d.k_w
        p[L.P_C1], p[L.P_C2], p[L.P_CS], p[L.P_CW] = d.c_1, d.c_2, d.c_s, d.c_w
        sh = self.shafts
        p[L.P_M0:L.P_M0 + 3] = sh.m_1, sh.m_2, sh.m_3
        p[L.P_KB0:L.P_KB0 + 3] = sh.k_b1, sh.k_b2, sh.k_b3
        p[L.P_CB0:L.P_CB0 + 3] = sh.c_b1, sh.c_b2, sh.c_b3
        a0 = math.radians(sh.installation_angle_deg)
        for k, (g, base, ibase, jp, jg) in enumerate(
                ((self.stage1, L.P_MESH1, L.IP_MESH1, d.J_1, d.J_2),
                 (self.stage2, L.P_MESH2, L.IP_MESH2, d.J_3, d.J_4))):
            cb = math.cos(g.beta_b)
            p[base + L.M_RBP] = g.r_bp * cb  # base radius x cos(beta_b): torsional lever arm
            p[base + L.M_RBG] = g.r_bg * cb
            ip[ibase + L.IM_Z] = _whole(f"stage{k + 1}.z_p", g.z_p)
            p[base + L.M_KM] = g.k_mean
            p[base + L.M_S] = g.stiffness_ratio
            # Eq. 13: c = 2 zeta sqrt(k m_e), m_e = Jp Jg / (Jp Rbg^2 + Jg Rbp^2); sqrt(k_m(t))
            # is applied in the kernel, the constant part here.
            me = jp * jg / (jp * g.r_bg ** 2 + jg * g.r_bp ** 2)
            p[base + L.M_CCOEF] = 2.0 * g.zeta * math.sqrt(me)
            p[base + L.M_EA] = g.te_amplitude
            p[base + L.M_CPHI], p[base + L.M_SPHI] = math.cos(g.phase), math.sin(g.phase)
            p[base + L.M_CPHI0] = math.cos(g.te_phase)
            p[base + L.M_SPHI0] = math.sin(g.te_phase)
            p[base + L.M_B] = g.b
            # One direction vector n per flank for projection and force (energy-consistent,
            # docs/MODEL.md §4): force on the driven gear per unit normal force, in the
            # (x, y, z) frame of the shafts. Stage 1 meshes on the input side of the
            # intermediate shaft, stage 2 on the output side, so the tangential components
            # have opposite signs there and add on shaft 2 (eq. 20: F2t + F3t), while axial
            # and radial ones oppose (F2a - F3a). The coast flank (deflection below -b) mirrors
            # the pressure angle, so its radial component still pushes the gears apart. The
            # installation angle a_a0 is one rotation of the y-z frame, the same for both
            # stages and both flanks (docs/MODEL.md §9.5).
            sb = math.sin(g.beta_b)
            sign_t = 1.0 if k == 0 else -1.0
            for off, sa in ((base + L.M_NX, 1.0), ((L.P_NC1, L.P_NC2)[k], -1.0)):
                ny0 = sa * cb * math.sin(g.alpha_wt)
                nz0 = sign_t * cb * math.cos(g.alpha_wt)
                p[off] = sb
                p[off + 1] = ny0 * math.cos(a0) + nz0 * math.sin(a0)
                p[off + 2] = nz0 * math.cos(a0) - ny0 * math.sin(a0)
        for lay, a in ((L.PARAMS, p), (L.IPARAMS, ip)):
            unset = lay.unset(a)
            if unset:
                raise ParameterError(f"lower(): slots {unset} of layout {lay.name!r} were not "
                                     f"written (or are not finite); every slot must be set")
        return Lowered(p, ip)


def _whole(name: str, v: float) -> int:
    """``v`` as an int for the integer parameters; ParameterError unless it is a whole number."""
    if not float(v).is_integer():
        raise ParameterError(f"{name} = {v!r}: must be a whole number (an integer parameter of "
                             f"the kernels, layout.IPARAMS)")
    return int(v)


def substeps(T_s: float, dt: float) -> int:
    """Integration sub-steps per control period, T_s / dt, checked to be a whole number.

    Raises:
        ParameterError: dt not a positive number, or not dividing T_s.
    """
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ParameterError(f"dt = {dt!r} s: must be a positive number of seconds")
    ratio = T_s / dt
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * ratio:
        raise ParameterError(
            f"dt = {dt!r} s does not divide the control period T_s = {T_s!r} s; allowed: T_s / n "
            f"for integer n >= 1 (e.g. {T_s / 5:.3g}, {T_s / 10:.3g}, {T_s / 20:.3g} s)")
    return n


def multirate_steps(n_sub: int) -> tuple[int, int]:
    """(electrical RK4 steps, mechanical velocity-Verlet steps) per control period of the
    multirate integrator for n_sub RK4 steps of dt: electrical steps of 2 dt spanning three
    mechanical steps of 2 dt / 3 (for odd n_sub: dt and two of dt / 2).

    Electrical steps of 2.5 dt over four mechanical steps of 0.625 dt are 7 % faster and
    within the accuracy budget at 10 N·m, but at the rated point (4775 rpm, 30 N·m, deep field
    weakening) their 12 f_s line is 0.63 % off the ``solve_ivp`` reference, against 0.03 %
    here (docs/MODEL.md §9.3).
    """
    if n_sub % 2 == 0:
        return n_sub // 2, 3 * n_sub // 2
    return n_sub, 2 * n_sub


def paper_preset() -> IEDSParams:
    """The calibrated "paper" preset used for Conditions 1 and 2.

    Its 1st-order source is a DC error in inverter phase A (seen by the sensors), with no sensor
    offset (docs/MODEL.md §3, "closest to the paper's current spectra" calibration): an effective
    dead-time error of about 4x the T_d f_sw U_dc estimate and a 200 Hz current loop. The DC
    error was tuned so that Condition 1 gives the paper's 2.37 N·m peak-to-peak ripple; this is
    a calibration, not a validation (see README).
    """
    return IEDSParams(
        inverter=InverterParams(deadtime_error_scale=PAPER_DEADTIME_SCALE,
                                dc_error_a=PAPER_DC_ERROR_A),
        control=ControlParams(current_bandwidth_hz=200.0),
    )


# Calibration constants of the paper preset (see paper_preset and docs/MODEL.md §3).
PAPER_DEADTIME_SCALE = 7.75 / (1.25e-6 * 10e3 * 115.0 + 0.5)
PAPER_DC_ERROR_A = 1.30

PRESETS = {"paper": paper_preset, "default": IEDSParams}


def get_preset(name: str) -> IEDSParams:
    """Return a named preset; unknown names raise a ParameterError listing the allowed ones."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise ParameterError(f"preset {name!r} is unknown; allowed: {sorted(PRESETS)}") from None
