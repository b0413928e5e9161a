"""The design side of the baselines: QPMR responses, the zero-DC resonant form, the leaky PI,
the loop model against small-signal injection on the simulator, closed-loop stability, gains."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from baselines import hcc_policy_kernel as K
from baselines.gains import (
    FFHCGains,
    HCCConfig,
    QPMRGains,
    SpeedResonantGains,
    apply_overrides,
    get_config,
    qpmr_config,
)
from baselines.hcc_kernels import (
    TS,
    pi_step_leaky,
    resonant_coeffs,
    resonant_coeffs_zero_dc,
)
from baselines.loop_model import (
    current_loop_response,
    dead_time_jacobian,
    injection_response,
    lead_tables,
    qpmr_closed_loop_radius,
    qpmr_phase_lead,
    speed_path_response,
)
from ieds_gym.physics.params import ParameterError, paper_preset

P = paper_preset()
W_E = 4 * 1000.0 * 2 * math.pi / 60  # Condition 1 electrical speed, rad/s
I_Q = 10.0 / P.motor.K_t  # Condition 1 q current, A


def freq_response(coeffs, w, ts=TS):
    zi = np.exp(-1j * np.asarray(w, dtype=float) * ts)
    b0, b1, b2, a1, a2 = coeffs
    return (b0 + b1 * zi + b2 * zi**2) / (1.0 + a1 * zi + a2 * zi**2)


def zero_dc(w0, phi, k_r=4.0, w_c=10.0):
    out = np.zeros(5)
    resonant_coeffs_zero_dc(w0, w_c, k_r, phi, TS, out)
    return out


# ---------------------------------------------------------------- zero-DC resonant form ---

@pytest.mark.parametrize("f0", [400.0, 800.0, 2000.0])
@pytest.mark.parametrize("phi", [0.0, math.radians(53.0), math.radians(120.0)])
def test_zero_dc_form_gain_phase_at_resonance_and_no_dc(f0, phi):
    w0 = 2 * math.pi * f0
    c = zero_dc(w0, phi)
    h = freq_response(c, w0)
    assert abs(h) == pytest.approx(4.0, rel=0.01)
    assert math.degrees(np.angle(h)) == pytest.approx(math.degrees(phi), abs=1.0)
    assert abs(freq_response(c, 0.0)) < 1e-12  # zero DC gain: no leak to the fundamental
    # the lead's leak goes to high frequency instead: G(inf) = 2 K_R w_c sin(phi) / w0
    assert freq_response(c, math.pi / TS).real == pytest.approx(
        2 * 4.0 * 10.0 * math.sin(phi) / w0, rel=0.05, abs=1e-6)


def test_notes_form_leaks_negative_gain_to_the_fundamental():
    # docs/MODEL.md §7's lead form: DC and f_s gain -2 K_R w_c sin(phi)/w0 (the cause of the f_s
    # rise with the QPMR 'notes' form); the zero-DC form has (almost) none at f_s.
    phi = math.radians(80.0)
    notes = np.zeros(5)
    resonant_coeffs(6 * W_E, 10.0, 4.0, phi, TS, notes)
    g_notes = freq_response(notes, W_E)
    g_zero = freq_response(zero_dc(6 * W_E, phi), W_E)
    assert g_notes.real < -0.025
    assert abs(g_zero) < 0.1 * abs(g_notes)


def test_zero_dc_form_guards():
    c = zero_dc(0.0, 0.5)
    assert not c.any()
    c = zero_dc(1e9, 0.5)
    assert np.all(np.isfinite(c))
    assert np.all(np.abs(np.roots([1.0, c[3], c[4]])) < 1.0)


# ------------------------------------------------------------------------- leaky PI ---

def test_leaky_pi_equals_pi_without_leak_and_decays_with_it():
    s1, integ = np.zeros(1), 0.0
    rng = np.random.default_rng(0)
    for e in 20 * rng.normal(size=200):  # large enough to reach the clamps
        u_ref = min(max(0.3 * e + integ, -10.0), 10.0)  # the plain clamped PI, forward Euler
        integ = min(max(integ + 300.0 * TS * e, -10.0), 10.0)
        assert pi_step_leaky(e, 0.3, 300.0, 0.0, TS, -10, 10, s1) == u_ref
        assert s1[0] == integ
    s = np.array([5.0])
    for _ in range(1000):  # 0.1 s at leak 10 /s: e^-1
        pi_step_leaky(0.0, 0.3, 300.0, 10.0, TS, -10, 10, s)
    assert s[0] == pytest.approx(5.0 * (1 - 10 * TS) ** 1000, rel=1e-12)
    assert s[0] == pytest.approx(5.0 * math.exp(-1.0), rel=1e-3)


# ------------------------------------------------------------ full QPMR (K_p + terms) ---

def _kernel_response(cfg: HCCConfig, axis: int, w: float, amp: float = 0.5,
                     n: int = 40000) -> complex:
    """Voltage out of the policy kernel per current error in, at w (steady state)."""
    lw = cfg.lower(P)
    st = np.zeros(lw.state_size)
    coef = np.zeros(5)
    w_m = W_E / 4
    iq_ref = I_Q
    y = np.empty(n)
    t = np.arange(n) * TS
    for k in range(n):
        e = amp * math.sin(w * t[k])
        i = (-e, 0.0) if axis == 0 else (0.0, iq_ref - e)
        cd, cq = K.hcc_lane_step(i[0], i[1], 0.0, iq_ref, w_m, st, lw.cfg, lw.tables, lw.rules,
                                 coef)
        y[k] = cd if axis == 0 else cq
    m = slice(n - 15000, n)
    ph = np.exp(-1j * w * t[m])
    return complex(2 * np.mean(y[m] * ph) / (2 * np.mean(amp * np.sin(w * t[m]) * ph)))


@pytest.mark.parametrize("axis", [0, 1])
def test_qpmr_full_response_peaks_at_resonances_and_is_kp_elsewhere(axis):
    """G = K_p (the drive's current PI, shared) + the kernel's resonant sum, through the very
    kernel the policies run: K_p + K_R e^{j phi} at 6 and 12 w_e, about K_p far from them."""
    cfg = qpmr_config()
    kp = 2 * math.pi * P.control.current_bandwidth_hz * (P.motor.L_d, P.motor.L_q)[axis]
    kr = QPMRGains().k_r(P)[axis]
    for h in (6, 12):
        g = kp + _kernel_response(cfg, axis, h * W_E)
        phi = qpmr_phase_lead(P, W_E, h, I_Q)[axis]
        assert abs(g - (kp + kr * np.exp(1j * phi))) < 0.05 * kr
        assert abs(g) > 10 * kp
    # zero-DC form: no leak below the resonances (the fundamental keeps the drive's K_p) ...
    for f in (30.0, 66.7):
        g = kp + _kernel_response(cfg, axis, 2 * math.pi * f, n=12000)
        assert abs(g - kp) < 0.05 * kp, f
    # ... and above them a small real leak 2 K_R w_c sin(phi_h) / (h w_e) per term
    leak = sum(2 * kr * 10.0 * math.sin(qpmr_phase_lead(P, W_E, h, I_Q)[axis]) / (h * W_E)
               for h in (6, 12))
    for f in (600.0, 1500.0, 3000.0):
        g = kp + _kernel_response(cfg, axis, 2 * math.pi * f, n=12000)
        assert abs(g - kp) < 0.35 * kp, f
    g = kp + _kernel_response(cfg, axis, 2 * math.pi * 3000.0, n=12000)
    assert abs(g - (kp + leak)) < 0.1 * leak


# ------------------------------------------------------------------------ loop model ---

def test_dead_time_jacobian_is_a_resistance_across_the_current():
    J = dead_time_jacobian(P, I_Q)
    du = P.inverter.deadtime_error
    assert J[0, 0] == pytest.approx(-(4 / math.pi) * du / I_Q, rel=0.02)
    assert abs(J[1, 1]) < 1e-3 * abs(J[0, 0])
    assert abs(J[0, 1]) < 1e-9 and abs(J[1, 0]) < 1e-9


def test_loop_model_low_frequency_limit():
    # far below the current-loop bandwidth the q current follows its reference
    T = current_loop_response(P, W_E, 2 * math.pi * 2.0, source="ref", i_q=I_Q)
    assert abs(T[1, 1] - 1.0) < 0.05


@pytest.mark.parametrize("h", [6, 12])
def test_lead_q_axis_matches_injection(h):
    model = -qpmr_phase_lead(P, W_E, h, I_Q)[1]
    meas = np.angle(injection_response(P, 1000.0, 10.0, axis=1, h=h))
    assert math.degrees(abs(np.angle(np.exp(1j * (model - meas))))) < 5.0


@pytest.mark.parametrize("h", [6, 12])
def test_lead_d_axis_matches_phase_averaged_injection(h):
    """On d the dead time makes the path periodically time-varying (6 zero crossings per
    electrical period): the response to an injection depends on its phase. Averaged over four
    injection phases the mirror term cancels and the LTI part remains, which the describing-
    function model gives."""
    model = -qpmr_phase_lead(P, W_E, h, I_Q)[0]
    g = 0.0
    for k in range(4):
        g += _phase_injection(h, k * math.pi / 4)
    meas = np.angle(g)
    assert math.degrees(abs(np.angle(np.exp(1j * (model - meas))))) < 9.0
    # without the dead-time describing function the model is further off (23 deg at the 6th)
    bare = -qpmr_phase_lead(P, W_E, h, None)[0]
    assert abs(np.angle(np.exp(1j * (bare - meas)))) > abs(np.angle(np.exp(1j * (model - meas))))


def _phase_injection(h: int, phase: float) -> complex:
    from ieds_gym.physics import layout as L
    from ieds_gym.physics.simulator import Simulator

    n = 6000
    t = np.arange(n) * TS
    outs = []
    for amp in (0.0, 0.2):
        comp = np.zeros((n, 2))
        comp[:, 0] = amp * np.cos(h * W_E * t + phase)
        sim = Simulator(P, 20e-6)
        sim.reset(1000.0, 10.0)
        outs.append(sim.run(n, comp=comp).records[:, L.R_ID_M])
    y = outs[1] - outs[0]
    m = slice(n - 3000, n)
    return complex(2 * np.mean(y[m] * np.exp(-1j * h * W_E * t[m])) / (0.2 * np.exp(1j * phase)))


def test_speed_path_matches_injection():
    model = speed_path_response(P, W_E, W_E, I_Q)
    meas = injection_response(P, 1000.0, 10.0, axis=1, h=1, signal="speed", duration=1.0)
    assert abs(meas) == pytest.approx(abs(model), rel=0.05)
    assert math.degrees(abs(np.angle(meas / model))) < 3.0


def test_textbook_qpmr_unstable_leaded_stable():
    kr = QPMRGains().k_r(P)
    assert qpmr_closed_loop_radius(P, W_E, I_Q, kr, 10.0, (12,), phase_lead=False) > 1.0
    assert qpmr_closed_loop_radius(P, W_E, I_Q, kr, 10.0, (6, 12), phase_lead=True) < 1.0
    # and at the rated speed and peak current corners of the table
    for rpm, iq in ((300.0, 12.0), (3000.0, 150.0)):
        we = 4 * rpm * 2 * math.pi / 60
        assert qpmr_closed_loop_radius(P, we, iq, kr, 10.0) < 1.0


def test_lead_table_interpolation_matches_model():
    cfg = qpmr_config()
    lw = cfg.lower(P)
    for rpm, iq in ((1000.0, I_Q), (437.0, 23.0), (2650.0, 140.0)):
        we = 4 * rpm * 2 * math.pi / 60
        for r, h in enumerate((6, 12)):
            leads = qpmr_phase_lead(P, we, h, iq)
            for ax in range(2):
                re, im = K._interp(lw.tables, 2 * r + ax, we, iq, lw.cfg)
                err = np.angle(np.exp(1j * (-math.atan2(im, re) - leads[ax])))
                assert math.degrees(abs(err)) < 3.0, (rpm, iq, h, ax)


def test_lead_tables_shape_and_finite():
    tab = lead_tables(P, (6, 12), 2500.0, n_w=9, n_i=4)
    assert tab.shape == (5, 9, 4, 2)
    assert np.all(np.isfinite(tab))


# ---------------------------------------------------------------------------- gains ---

def test_gains_designed_from_params():
    kd, kq = QPMRGains().k_r(P)
    wc = 2 * math.pi * 200.0
    assert (kd, kq) == pytest.approx((25 * wc * 0.10e-3, 25 * wc * 0.13e-3))
    kpd, kpq, kid, kiq = FFHCGains().pi_gains(P)
    assert kpq == pytest.approx(0.23 * 0.13e-3 / 1e-4)  # 0.3 V/A, the prototype's
    assert kiq == pytest.approx(1000.0 * kpq)
    assert FFHCGains().ec_universe(P) == pytest.approx(10.0 / (0.5 * 0.10e-3))
    assert FFHCGains(ec_max=2000.0).ec_universe(P) == 2000.0
    # a different motor gets different gains
    p2 = P.with_overrides({"motor.L_q": 0.26e-3})
    assert QPMRGains().k_r(p2)[1] == pytest.approx(2 * kq)


def test_every_gain_field_documents_unit_and_source():
    for cls in (QPMRGains, FFHCGains, SpeedResonantGains, HCCConfig):
        for f in dataclasses.fields(cls):
            assert f.metadata.get("unit"), (cls.__name__, f.name)
            assert f.metadata.get("source"), (cls.__name__, f.name)


def test_gain_validation_and_overrides():
    with pytest.raises(ParameterError, match="w_c"):
        QPMRGains(w_c=0.0)
    with pytest.raises(ParameterError, match="mode"):
        FFHCGains(mode="bang-bang")
    with pytest.raises(ParameterError, match="allowed"):
        get_config("pid")
    with pytest.raises(ParameterError, match="fields of 'ffhc'"):
        apply_overrides(get_config("qpmr_ffhc"), {"ffhc.kp": 1.0})
    with pytest.raises(ParameterError, match="on in qpmr"):
        apply_overrides(get_config("qpmr"), {"ffhc.gain_scale": 1.0})
    cfg = apply_overrides(get_config("qpmr_ffhc"), {"ffhc.gain_scale": 0.7})
    assert cfg.ffhc.gain_scale == 0.7
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.ffhc.gain_scale = 1.0  # type: ignore[misc]
