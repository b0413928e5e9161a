"""Gains of the harmonic current controllers, as frozen dataclasses designed from IEDSParams.

Every field carries its unit and its source in ``field(metadata=...)``: the paper (Cui et al.
2025, Sec. 4.1), ``docs/MODEL.md`` §7, our design rule, or "assumed" with the reason.
Nothing here reads an env id: gains that depend on the drive (``K_R`` from the current-loop
``K_p``, the FFHC PI from ``L / T_s``, the phase leads from the loop model) are computed from
the :class:`~ieds_gym.physics.params.IEDSParams` handed to :meth:`HCCConfig.lower`.

Controllers (all share one kernel, :mod:`baselines.hcc_policy_kernel`):

* :func:`qpmr_config`: QPMR only, the resonant terms at 6 and 12 ``w_e`` on the current error;
* :func:`ffhc_config`: FFHC only, observer + fuzzy-PI on the harmonic current;
* :func:`qpmr_ffhc_config`: the paper's coordinated strategy, FFHC PI calibrated to the paper's
  45 % (:data:`PAPER_FFHC_GAIN_SCALE`, see ``docs/BASELINES.md``);
* :func:`qpmr_ffhc_tuned_config`: the same structure with gains from the documented search of
  :mod:`baselines.tune` (lowest ripple on the tuning set);
* :func:`speed_resonant_config`: a resonant term at ``w_e`` on the speed error, output on q,
  with the QPMR for the 6th and 12th (the strong reference that reads the speed signal).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ieds_gym.physics.fields import ParameterError, param, validate, with_overrides
from ieds_gym.physics.params import IEDSParams

from . import hcc_policy_kernel as K
from .fuzzy import E_MAX, F_NORM, RULES, RULES_PRINTED, U_MAX
from .hcc_kernels import OBSERVER_CAPACITY
from .loop_model import TABLE_I0, lead_tables

__all__ = [
    "FFHCGains",
    "HCCConfig",
    "LoweredHCC",
    "PAPER_FFHC_GAIN_SCALE",
    "SPEED_TUNED",
    "QPMRGains",
    "SpeedResonantGains",
    "TUNED",
    "ffhc_config",
    "get_config",
    "qpmr_config",
    "qpmr_ffhc_config",
    "qpmr_ffhc_tuned_config",
    "speed_resonant_config",
]


_f = param  # the one parameter-field helper (ieds_gym.physics.fields)


@dataclass(frozen=True)
class QPMRGains:
    """Quasi-proportional multi-resonant terms (Cui 2025 eq. 24, with phase lead).

    ``G(s) = K_p + sum_h 2 K_R w_c (s cos phi_h - h w_e sin phi_h) / (s^2 + 2 w_c s + (h w_e)^2)``
    on the current error ``i_ref - i_meas`` of each axis. ``K_p`` is the drive's own current-PI
    proportional gain (the QPMR shares it, Fig. 16), so the policy outputs only the resonant sum.
    """

    kr_over_kp: float = _f(
        25.0, "-", "paper Sec. 4.1.1: K_R / K_p = 10 000 / 400, with K_p the drive's current-PI "
        "proportional gain w_c L of each axis (the paper's absolute values belong to its own "
        "scaling, docs/MODEL.md §7); gives K_R = 3.1 V/A (d), 4.1 V/A (q) for the paper motor, "
        "beside the prototype's 4 V/A", lo=0.0, hi=1e4)
    w_c: float = _f(10.0, "rad/s", "assumed: docs/MODEL.md §7 (not given; typically 5-20 rad/s)",
        lo=0.0, hi=1e3, lo_open=True)
    harmonics: tuple[int, ...] = _f((6, 12), "-", "paper Sec. 4.1.1 (dominant 6th and 12th)")
    phase_lead: bool = _f(
        True, "-", "docs/MODEL.md §7: lead = -(phase of comp -> measured current at h w_e), from "
        "baselines.loop_model; False is the textbook form, which diverges at the 12th")
    form: str = _f(
        "zero_dc", "-", "our design: 'zero_dc' realises the lead with an s^2 term "
        "(hcc_kernels.resonant_coeffs_zero_dc), 'notes' with docs/MODEL.md §7's -w0 sin(phi) term, "
        "whose low-frequency leak of -2 K_R w_c sin(phi)/w0 cuts the q loop's gain at f_s by "
        "29 % and raises the f_s torque line by 46 % at Condition 1", choices=("zero_dc", "notes"))
    fade_hz: tuple[float, float] = _f(
        (5.0, 15.0), "Hz (electrical)", "assumed: a leaded term's DC ('notes') or high-frequency "
        "('zero_dc') leak grows as 1/w0 near standstill; the resonances fade in linearly "
        "between these electrical frequencies (75-225 rpm for the paper motor)")

    def __post_init__(self) -> None:
        validate(self, "qpmr")
        if not (1 <= len(self.harmonics) <= K.MAX_HARMONICS
                and all(isinstance(h, int) and 1 <= h <= 50 for h in self.harmonics)):
            raise ParameterError(f"qpmr.harmonics = {self.harmonics!r}: 1 to {K.MAX_HARMONICS} "
                                 "integer orders in [1, 50]")
        _fade_check("qpmr.fade_hz", self.fade_hz)

    def k_r(self, params: IEDSParams) -> tuple[float, float]:
        """Resonant gains ``(K_R,d, K_R,q)`` [V/A] = ``kr_over_kp`` x the drive's ``K_p``."""
        kp_d, kp_q, _, _ = params.current_pi_gains
        return self.kr_over_kp * kp_d, self.kr_over_kp * kp_q


def _fade_check(name: str, fade: tuple[float, float]) -> None:
    if not (len(fade) == 2 and 0.0 <= fade[0] < fade[1] <= 1e3):
        raise ParameterError(f"{name} = {fade!r}: need 0 <= low < high <= 1000 Hz")


FF_MODES = ("fuzzy_pi", "pi", "fuzzy")


@dataclass(frozen=True)
class FFHCGains:
    """Full-frequency harmonic controller (Cui 2025 Sec. 4.1.2, eq. 25-31).

    Observer over one electrical period, fuzzy controller (Table 9, Mamdani max-min,
    weighted-average defuzzification, :mod:`baselines.fuzzy`), PI, blend ``eta = exp(-K|E|)``.
    The PI gains are not in the paper. They are designed from the one-sample-delay limit of a
    proportional gain on the sampled ``L di/dt`` plant, ``K_max = L / T_s`` per axis (1.0 V/A
    on d, 1.3 V/A on q for the paper motor): ``K_p = kp_ratio x gain_scale x L / T_s``,
    ``K_i = w_i x K_p``. ``gain_scale`` is the calibration (see :data:`PAPER_FFHC_GAIN_SCALE`).

    Where this departs from the paper's printed values, the field says why: the E_c universe is
    designed for this motor (``ec_max``), eq. 30 is read on the quantised error
    (``blend_input``), the PI integrator leaks (``leak``). ``mode``, ``rules`` and
    ``fuzzy_scale`` give the variants used in the README's comparison.
    """

    kp_ratio: float = _f(
        0.23, "-", "docs/MODEL.md §7: the prototype's K_p = 0.3 V/A on q (converged in 45 ms; 3x "
        "that was a limit cycle) is 0.23 x L_q / T_s", lo=0.0, hi=10.0)
    w_i: float = _f(1000.0, "1/s", "docs/MODEL.md §7: K_i / K_p = 300 / 0.3 of the prototype",
        lo=0.0, hi=1e5)
    gain_scale: float = _f(1.0, "-", "full design gain; the paper preset calibrates it",
        lo=0.0, hi=100.0)
    leak: float = _f(
        10.0, "1/s", "our design: the PI integrates a DC-free signal, so its DC is an "
        "unobservable mode that start-up transients leave anywhere up to the clamp (6.7 V on d "
        "at Condition 1 without it); a leak 40x below the 1000 rpm fundamental removes it "
        "(2.7 deg of integrator phase at f_s)", lo=0.0, hi=1e3)
    blend_k_d: float = _f(0.9, "1 per unit of the blend input (see blend_input)",
                          "paper Sec. 4.1.2 (K of eq. 30, d axis)", lo=0.0, hi=1e3)
    blend_k_q: float = _f(1.26, "1 per unit of the blend input (see blend_input)",
                          "paper Sec. 4.1.2 (K of eq. 30, q axis)", lo=0.0, hi=1e3)
    e_max: float = _f(E_MAX, "A", "paper Sec. 4.1.2 (universe of E)", lo=0.0, hi=1e4, lo_open=True)
    ec_max: float | None = _f(
        None, "A/s", "None = designed, ec_design_fraction below; the paper's 2000 A/s "
        "(fuzzy.EC_MAX) makes the fuzzy controller a derivative gain U/E_c = 5 mV s/A, 50x the "
        "one-sample-delay limit L_d = 0.1 mH of our motor: a +-10 V limit cycle at f_c/4",
        lo=0.0, hi=1e9, lo_open=True)
    ec_design_fraction: float = _f(
        0.5, "-", "our design: E_c universe = u_max / (fraction x L_d), i.e. the fuzzy's "
        "derivative slope near the origin is this fraction of the delay limit (2e5 A/s for the "
        "paper motor)", lo=0.0, hi=100.0, lo_open=True)
    u_max: float = _f(U_MAX, "V", "paper Sec. 4.1.2 (universe of U; also the PI output limit)",
        lo=0.0, hi=1e3, lo_open=True)
    fuzzy_scale: float = _f(1.0, "-", "1 = the paper's fuzzy controller (output times this)",
        lo=0.0, hi=10.0)
    blend_input: str = _f(
        "quantised", "-", "E in eq. 30: 'quantised' = K_e E, the fuzzy controller's own input "
        "(eq. 28), so that eta falls to 7 % (d) and 2 % (q) at the universe edge; 'amperes' = "
        "E in A, where eta falls to those values at 3 A, a fifth of the universe",
        choices=("amperes", "quantised"))
    mode: str = _f("fuzzy_pi", "-", "'fuzzy_pi': the paper's blend (eq. 30-31); 'pi': PI alone "
                   "(eta = 1, docs/MODEL.md §7's prototype); 'fuzzy': fuzzy alone (eta = 0)",
        choices=FF_MODES)
    rules: str = _f("antisymmetric", "-", "Table 9 with the PS row restored by antisymmetry "
                    "(baselines.fuzzy); 'printed' uses the table as printed",
        choices=("antisymmetric", "printed"))

    def __post_init__(self) -> None:
        validate(self, "ffhc")

    def ec_universe(self, params: IEDSParams) -> float:
        """E_c universe [A/s]: ``ec_max`` if set, else ``u_max / (ec_design_fraction L_d)``.

        Near the origin Table 9 is a pure derivative controller (row ZO: E_c = PS gives NS):
        ``U ~ -(u_max / ec_max) E_c``. On the sampled ``L di/dt`` plant with one period of
        delay a derivative gain ``K_D`` gives ``Delta i[k+1] = -(K_D / L) Delta i[k-1]``, stable
        only for ``K_D < L``; the designed universe puts the slope at a fraction of that.
        """
        if self.ec_max is not None:
            return self.ec_max
        return self.u_max / (self.ec_design_fraction * params.motor.L_d)

    def pi_gains(self, params: IEDSParams) -> tuple[float, float, float, float]:
        """``(K_p,d, K_p,q, K_i,d, K_i,q)`` [V/A, V/A, V/(A s), V/(A s)]."""
        ts = params.control.T_s
        kpd = self.kp_ratio * self.gain_scale * params.motor.L_d / ts
        kpq = self.kp_ratio * self.gain_scale * params.motor.L_q / ts
        return kpd, kpq, self.w_i * kpd, self.w_i * kpq


@dataclass(frozen=True)
class SpeedResonantGains:
    """Resonant term at ``h w_e`` on the speed error (``-(omega_m - mean over one period)``),
    output added to the q compensation voltage, with the phase lead and a gain scheduled from
    the speed-path model (:func:`baselines.loop_model.speed_path_response`):
    ``K_R(w_e) = loop_gain / |H(w_e)|`` so that the loop it closes has the same shape at every
    operating point."""

    loop_gain: float = _f(
        4.0, "-", "assumed: K_R |H| at the resonance, the same loop gain as the QPMR's "
        "K_R |T| (about 4 at Condition 1's 12th); decay rate about w_c (1 + loop_gain)",
        lo=0.0, hi=1e3)
    w_c: float = _f(10.0, "rad/s", "assumed: as the QPMR", lo=0.0, hi=1e3, lo_open=True)
    h: int = _f(1, "-", "the offset's rotating error is a 1st-order d-q harmonic (eq. 10)")
    fade_hz: tuple[float, float] = _f((5.0, 15.0), "Hz (electrical)", "assumed: as the QPMR")
    u_max: float = _f(
        3.0, "V", "assumed: output limit (with the filter memory scaled back, no wind-up); the "
        "steady offset/asymmetry compensation needs under 1 V at Condition 1, a load shock "
        "excites the resonance far beyond that", lo=0.0, hi=1e3, lo_open=True)

    def __post_init__(self) -> None:
        validate(self, "speed")
        if not (isinstance(self.h, int) and 1 <= self.h <= 50):
            raise ParameterError(f"speed.h = {self.h!r}: an integer order in [1, 50]")
        _fade_check("speed.fade_hz", self.fade_hz)


@dataclass(frozen=True)
class LoweredHCC:
    """What the numba kernel reads: flat config, lead tables and the fuzzy rule table."""

    cfg: np.ndarray
    tables: np.ndarray
    rules: np.ndarray
    state_size: int


@dataclass(frozen=True)
class HCCConfig:
    """One harmonic current controller: any combination of QPMR, FFHC and speed-resonant."""

    name: str = _f("hcc", "-", "label")
    qpmr: QPMRGains | None = _f(None, "-", "None = off")
    ffhc: FFHCGains | None = _f(None, "-", "None = off")
    speed: SpeedResonantGains | None = _f(None, "-", "None = off")
    max_voltage: float = _f(10.0, "V", "the env's default max_voltage (action scale)",
        lo=0.0, hi=1e3, lo_open=True)
    observer_capacity: int = _f(OBSERVER_CAPACITY, "samples", "hcc_kernels: one electrical "
                                "period down to 30 rpm")
    table_points: tuple[int, int] = _f((65, 12), "-", "assumed: lead-table grid (speed, "
                                       "current); interpolation error < 1 deg at the 12th")

    def __post_init__(self) -> None:
        validate(self, "hcc")
        if not (isinstance(self.observer_capacity, int) and 16 <= self.observer_capacity <= 10**6):
            raise ParameterError(f"observer_capacity = {self.observer_capacity!r}: an integer in "
                                 "[16, 1e6]")

    def replace(self, **kw: Any) -> HCCConfig:
        return dataclasses.replace(self, **kw)

    def lower(self, params: IEDSParams) -> LoweredHCC:
        """Design the drive-dependent gains and pack everything for the kernel."""
        m, c = params.motor, params.control
        cfg = np.zeros(K.N_CFG)
        cfg[K.G_PP] = m.pole_pairs
        cfg[K.G_TS] = c.T_s
        cfg[K.G_VMAX] = self.max_voltage
        cfg[K.G_CAP] = self.observer_capacity
        harmonics = self.qpmr.harmonics if self.qpmr is not None else (6, 12)
        cfg[K.G_NH] = len(harmonics)
        for r, h in enumerate(harmonics):
            cfg[K.G_H0 + r] = h
        if self.qpmr is not None:
            q = self.qpmr
            kd, kq = q.k_r(params)
            cfg[K.G_QPMR_ON] = 1.0
            cfg[K.G_KR_D], cfg[K.G_KR_Q] = kd, kq
            cfg[K.G_WC] = q.w_c
            cfg[K.G_LEAD_ON] = 1.0 if q.phase_lead else 0.0
            cfg[K.G_QPMR_FORM] = 1.0 if q.form == "zero_dc" else 0.0
            cfg[K.G_FADE_LO] = 2.0 * math.pi * q.fade_hz[0]
            cfg[K.G_FADE_HI] = 2.0 * math.pi * q.fade_hz[1]
        if self.ffhc is not None:
            f = self.ffhc
            kpd, kpq, kid, kiq = f.pi_gains(params)
            cfg[K.G_FF_ON] = 1.0
            cfg[K.G_FF_KPD], cfg[K.G_FF_KPQ] = kpd, kpq
            cfg[K.G_FF_KID], cfg[K.G_FF_KIQ] = kid, kiq
            cfg[K.G_FF_KBD], cfg[K.G_FF_KBQ] = f.blend_k_d, f.blend_k_q
            cfg[K.G_FF_EMAX], cfg[K.G_FF_UMAX] = f.e_max, f.u_max
            cfg[K.G_FF_ECMAX] = f.ec_universe(params)
            cfg[K.G_FF_FZ] = f.fuzzy_scale
            cfg[K.G_FF_MODE] = FF_MODES.index(f.mode)
            cfg[K.G_FF_LEAK] = f.leak
            cfg[K.G_FF_BLEND_SCALE] = 1.0 if f.blend_input == "amperes" else F_NORM / f.e_max
        if self.speed is not None:
            s = self.speed
            cfg[K.G_SR_ON] = 1.0
            cfg[K.G_SR_GAIN] = s.loop_gain
            cfg[K.G_SR_WC] = s.w_c
            cfg[K.G_SR_H] = s.h
            cfg[K.G_SR_FADE_LO] = 2.0 * math.pi * s.fade_hz[0]
            cfg[K.G_SR_FADE_HI] = 2.0 * math.pi * s.fade_hz[1]
            cfg[K.G_SR_UMAX] = s.u_max
        n_w, n_i = self.table_points
        w_max = 1.2 * m.pole_pairs * m.rated_speed_rpm * 2.0 * math.pi / 60.0
        i_max = m.i_peak
        cfg[K.G_TW_MAX] = w_max
        cfg[K.G_TN_W] = n_w
        cfg[K.G_TI0] = TABLE_I0
        cfg[K.G_TU_MAX] = math.log1p(i_max / TABLE_I0)
        cfg[K.G_TN_I] = n_i
        tables = _cached_tables(params, tuple(harmonics), w_max, n_w, n_i, i_max,
                                self.speed.h if self.speed is not None else 1)
        rules = RULES if (self.ffhc is None or self.ffhc.rules == "antisymmetric") \
            else RULES_PRINTED
        return LoweredHCC(cfg, tables, np.ascontiguousarray(rules, dtype=np.int64),
                          K.state_size(self.observer_capacity))


_TABLE_CACHE: dict[Any, np.ndarray] = {}


def _cached_tables(params: IEDSParams, harmonics: tuple[int, ...], w_max: float, n_w: int,
                   n_i: int, i_max: float, h_speed: int) -> np.ndarray:
    """Lead tables, memoised per (params, grid): designing them takes ~0.1 s."""
    key = (params, harmonics, w_max, n_w, n_i, i_max, h_speed)
    tab = _TABLE_CACHE.get(key)
    if tab is None:
        tab = lead_tables(params, harmonics, w_max, n_w, n_i, i_max, h_speed=h_speed)
        if len(_TABLE_CACHE) > 64:
            _TABLE_CACHE.clear()
        _TABLE_CACHE[key] = tab
    return tab


# --------------------------------------------------------------------------- presets ---

#: FFHC PI gain scale of the "paper" QPMR+FFHC: calibrated so that Condition 1 gives the
#: paper's 45 % p-p reduction (``python -m baselines.tune --paper``; sweep in
#: ``docs/BASELINES.md``). The FFHC's PI gain is what decides the figure.
PAPER_FFHC_GAIN_SCALE = 0.2

#: Gains of the tuned QPMR+FFHC, from ``python -m baselines.tune`` (coordinate search on the
#: tuning set, evaluation scenarios held out). Keys are dotted config fields. Kept from the
#: three-pass search on the v0 physics: on the present physics they score 0.389 on the
#: tuning set, the converged search on the same grid 0.375 (docs/BASELINES.md).
TUNED: dict[str, float] = {
    "qpmr.kr_over_kp": 25.0,
    "qpmr.w_c": 5.0,
    "ffhc.gain_scale": 3.0,
    "ffhc.w_i": 300.0,
    "ffhc.leak": 30.0,
    "ffhc.e_max": 15.0,
}


#: Gains of the speed-resonant reference, from ``python -m baselines.tune --controller
#: speed_resonant`` (same procedure, its tuning set includes a sensor-offset drive; the
#: search run to convergence on the grid of 2026-12-20, whose narrower resonances and higher
#: loop gains the earlier grid lacked: objective 0.136 against 0.181 of the earlier gains).
SPEED_TUNED: dict[str, float] = {
    "qpmr.kr_over_kp": 100.0,
    "qpmr.w_c": 0.5,
    "speed.loop_gain": 32.0,
    "speed.w_c": 0.5,
    "speed.u_max": 3.0,
}


def qpmr_config(**kw: Any) -> HCCConfig:
    """QPMR only (paper Sec. 4.1.1), designed gains."""
    return HCCConfig(name="qpmr", qpmr=QPMRGains(), **kw)


def ffhc_config(gain_scale: float | None = None, **kw: Any) -> HCCConfig:
    """FFHC only (paper Sec. 4.1.2), the same FFHC as in :func:`qpmr_ffhc_config` (an
    ablation of the coordinated strategy: PI gain :data:`PAPER_FFHC_GAIN_SCALE` unless given)."""
    g = PAPER_FFHC_GAIN_SCALE if gain_scale is None else gain_scale
    return HCCConfig(name="ffhc", ffhc=FFHCGains(gain_scale=g), **kw)


def qpmr_ffhc_config(gain_scale: float | None = None, **kw: Any) -> HCCConfig:
    """The paper's coordinated QPMR+FFHC; FFHC PI gain calibrated to the paper's 45 %."""
    g = PAPER_FFHC_GAIN_SCALE if gain_scale is None else gain_scale
    return HCCConfig(name="qpmr_ffhc", qpmr=QPMRGains(), ffhc=FFHCGains(gain_scale=g), **kw)


def apply_overrides(cfg: HCCConfig, overrides: dict[str, float]) -> HCCConfig:
    """Copy of ``cfg`` with dotted overrides such as ``{"ffhc.gain_scale": 0.8}``."""
    for key in overrides:
        g = key.partition(".")[0]
        if g not in ("qpmr", "ffhc", "speed") or getattr(cfg, g) is None:
            raise ParameterError(f"override {key!r}: group must be one that is on in {cfg.name} "
                                 f"(qpmr, ffhc or speed)")
    return with_overrides(cfg, overrides, what="override")


def qpmr_ffhc_tuned_config(**kw: Any) -> HCCConfig:
    """QPMR+FFHC with the gains of the documented tuning (:data:`TUNED`)."""
    base = HCCConfig(name="qpmr_ffhc_tuned", qpmr=QPMRGains(), ffhc=FFHCGains(), **kw)
    return apply_overrides(base, TUNED)


def speed_resonant_config(**kw: Any) -> HCCConfig:
    """Speed-resonant reference: resonant term at w_e on the speed error (q), plus the QPMR
    for the 6th and 12th, gains from :data:`SPEED_TUNED`. No FFHC: on a sensor offset it
    would drive the *measured* f_s to zero against the speed term (docs/MODEL.md §3)."""
    base = HCCConfig(name="speed_resonant", qpmr=QPMRGains(), speed=SpeedResonantGains(), **kw)
    return apply_overrides(base, SPEED_TUNED)


CONFIGS = {"qpmr": qpmr_config, "ffhc": ffhc_config, "qpmr_ffhc": qpmr_ffhc_config,
           "qpmr_ffhc_tuned": qpmr_ffhc_tuned_config, "speed_resonant": speed_resonant_config}


def get_config(name: str, **kw: Any) -> HCCConfig:
    """A named controller configuration (the CLI's ``--controller`` names)."""
    try:
        return CONFIGS[name](**kw)
    except KeyError:
        raise ParameterError(f"controller {name!r} is unknown; allowed: {sorted(CONFIGS)}") \
            from None
