"""Tests of the HCC numba kernels (baselines.hcc_kernels) and the FFHC fuzzy controller."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.fuzzy import (
    E_MAX,
    EC_MAX,
    FUZZY_SIGN,
    RULES,
    RULES_PRINTED,
    U_MAX,
    fuzzy_compensation,
    fuzzy_output,
    mamdani_reference,
)
from baselines.hcc_kernels import (
    OBSERVER_CAPACITY,
    RESONANCE_THETA_MAX,
    TS,
    biquad_step,
    blend,
    blend_eta,
    make_observer,
    observer_reset,
    observer_step,
    observer_window,
    pi_step_leaky,
    resonance_in_range,
    resonant_coeffs,
)

K_R = 4.0  # V/A
W_C = 10.0  # rad/s


def coeffs_for(w0: float, phi: float = 0.0, k_r: float = K_R, w_c: float = W_C) -> np.ndarray:
    out = np.zeros(5)
    resonant_coeffs(w0, w_c, k_r, phi, TS, out)
    return out


def freq_response(coeffs: np.ndarray, w: np.ndarray | float, ts: float = TS) -> np.ndarray:
    """H(e^{j w Ts}) of (b0, b1, b2, a1, a2)."""
    zi = np.exp(-1j * np.asarray(w, dtype=float) * ts)
    b0, b1, b2, a1, a2 = coeffs
    return (b0 + b1 * zi + b2 * zi**2) / (1.0 + a1 * zi + a2 * zi**2)


# ---------------------------------------------------------------------------------------------
# Resonant term
# ---------------------------------------------------------------------------------------------

FREQS_HZ = [300.0, 800.0, 1500.0, 2000.0]
PHIS = [0.0, math.radians(44.0), math.radians(93.0), math.radians(120.0)]


@pytest.mark.parametrize("f0", FREQS_HZ)
@pytest.mark.parametrize("phi", PHIS)
def test_resonant_gain_and_phase_at_resonance(f0, phi):
    w0 = 2 * math.pi * f0
    h = freq_response(coeffs_for(w0, phi), w0)
    assert abs(h) == pytest.approx(K_R, rel=0.01)
    assert math.degrees(np.angle(h)) == pytest.approx(math.degrees(phi), abs=1.0)


@pytest.mark.parametrize("f0", FREQS_HZ)
def test_resonant_peak_is_at_w0(f0):
    # Without pre-warping the 2 kHz peak would sit ~16 % low; pre-warped it is exact.
    w0 = 2 * math.pi * f0
    w = w0 * np.linspace(0.9, 1.1, 40001)
    mag = np.abs(freq_response(coeffs_for(w0), w))
    w_peak = w[int(np.argmax(mag))]
    assert w_peak == pytest.approx(w0, rel=0.005)
    assert mag.max() == pytest.approx(K_R, rel=0.01)


@pytest.mark.parametrize("f0", FREQS_HZ)
@pytest.mark.parametrize("phi", PHIS)
def test_resonant_small_far_from_resonance(f0, phi):
    w0 = 2 * math.pi * f0
    c = coeffs_for(w0, phi)
    far = [w0 / 5]
    if 3 * w0 < math.pi / TS:
        far.append(3 * w0)
    for w in far:
        assert abs(freq_response(c, w)) < 0.1 * K_R


@pytest.mark.parametrize("phi", [0.0, math.radians(93.0)])
def test_resonant_time_domain_amplitude(phi):
    f0 = 500.0  # 20 samples per period
    w0 = 2 * math.pi * f0
    w_c = 50.0  # faster settling (tau = 1/w_c = 20 ms) for a short test
    c = np.zeros(5)
    z = np.zeros(2)
    amp = 0.7
    n = 20000  # 2 s
    y = np.empty(n)
    for k in range(n):
        resonant_coeffs(w0, w_c, K_R, phi, TS, c)  # recomputed every sample, as in the loop
        y[k] = biquad_step(amp * math.sin(w0 * k * TS), c, z)
    t = np.arange(n - 2000, n) * TS  # last 0.2 s = 100 whole periods
    tail = y[-2000:]
    a_sin = 2 * np.mean(tail * np.sin(w0 * t))
    a_cos = 2 * np.mean(tail * np.cos(w0 * t))
    assert math.hypot(a_sin, a_cos) == pytest.approx(K_R * amp, rel=0.01)
    assert math.degrees(math.atan2(a_cos, a_sin)) == pytest.approx(math.degrees(phi), abs=1.0)


@pytest.mark.parametrize("phi", [0.0, math.radians(44.0), math.radians(93.0)])
def test_qpmr_close_to_kp_away_from_resonances(phi):
    kp = 1.0
    w_e = 2 * math.pi * 1000.0 / 60 * 4  # 1000 rpm, 4 pole pairs: f_e = 66.7 Hz
    terms = [coeffs_for(h * w_e, phi) for h in (6, 12)]
    for f in (20.0, 66.7, 600.0, 1500.0, 3000.0):
        w = 2 * math.pi * f
        g = kp + sum(freq_response(c, w) for c in terms)
        assert abs(g) == pytest.approx(kp, rel=0.05), f
    # ...and at a resonance it is Kp + K_R e^{j phi}
    g6 = kp + sum(freq_response(c, 6 * w_e) for c in terms)
    assert abs(g6 - (kp + K_R * np.exp(1j * phi))) < 0.1


def test_resonant_zero_frequency_guard():
    c = coeffs_for(0.0, phi=0.3)
    assert np.all(np.isfinite(c))
    # G(s) = 2 K_R w_c cos(phi) / (s + 2 w_c) at w0 = 0: DC gain K_R cos(phi)
    assert freq_response(c, 0.0).real == pytest.approx(K_R * math.cos(0.3), rel=1e-9)
    assert c[2] == 0.0 and c[4] == 0.0  # the s = 0 pole-zero pair is cancelled
    np.testing.assert_array_equal(coeffs_for(1e-7, phi=0.3), c)
    # the biquad at w0 = 0 is a first-order low-pass: the step response settles at K_R cos(phi)
    z = np.zeros(2)
    for _ in range(20000):  # 40 time constants 1/(2 w_c)
        y = biquad_step(1.0, c, z)
    assert y == pytest.approx(K_R * math.cos(0.3), rel=1e-9)


def test_resonant_low_speed_dc_gain_documented():
    # with a phase lead the DC gain is -2 K_R w_c sin(phi) / w0: large at low speed
    w0, phi = 20.0, math.radians(93.0)
    h_dc = freq_response(coeffs_for(w0, phi), 0.0).real
    assert h_dc == pytest.approx(-2 * K_R * W_C * math.sin(phi) / w0, rel=1e-6)


def test_resonant_clamped_near_nyquist():
    w_max = 2 * RESONANCE_THETA_MAX / TS
    assert resonance_in_range(0.99 * w_max)
    assert not resonance_in_range(1.01 * w_max)
    for w0 in (1.01 * w_max, math.pi / TS, 5 * math.pi / TS, -3 * math.pi / TS):
        c = coeffs_for(w0)
        assert np.all(np.isfinite(c))
        np.testing.assert_allclose(c, coeffs_for(w_max), rtol=1e-12)


def test_resonant_negative_speed_same_as_positive():
    np.testing.assert_array_equal(coeffs_for(-2000.0, 0.5), coeffs_for(2000.0, 0.5))


@pytest.mark.parametrize("f0", [0.0, 1.0, 300.0, 2000.0, 4400.0, 9000.0])
def test_resonant_poles_inside_unit_circle(f0):
    c = coeffs_for(2 * math.pi * f0, phi=1.0)
    poles = np.roots([1.0, c[3], c[4]])
    assert np.all(np.abs(poles) < 1.0)


# ---------------------------------------------------------------------------------------------
# Harmonic observer
# ---------------------------------------------------------------------------------------------


def test_observer_window_length():
    assert observer_window(1000.0, 4.0, TS, OBSERVER_CAPACITY) == 150  # T = 15 ms
    assert observer_window(-1000.0, 4.0, TS, OBSERVER_CAPACITY) == 150
    assert observer_window(30.0, 4.0, TS, OBSERVER_CAPACITY) == 5000  # 0.5 s, the minimum speed
    assert observer_window(10.0, 4.0, TS, OBSERVER_CAPACITY) == OBSERVER_CAPACITY
    assert observer_window(0.0, 4.0, TS, OBSERVER_CAPACITY) == OBSERVER_CAPACITY
    assert observer_window(1e9, 4.0, TS, OBSERVER_CAPACITY) == 1


def test_observer_constant_input():
    buf, state = make_observer()
    for _ in range(500):
        mean, harm = observer_step(3.25, 150, buf, state)
    assert mean == pytest.approx(3.25, abs=1e-12)
    assert abs(harm) < 1e-12


def test_observer_partial_window_is_mean_so_far():
    buf, state = make_observer(64)
    xs = [1.0, 2.0, 6.0]
    for k, x in enumerate(xs):
        mean, harm = observer_step(x, 10, buf, state)
        assert mean == pytest.approx(np.mean(xs[: k + 1]), abs=1e-15)
        assert harm == pytest.approx(x - mean, abs=1e-15)


def test_observer_separates_dc_and_harmonics():
    f_e = 50.0  # T = 20 ms = 200 samples exactly
    n_win = 200
    w = 2 * math.pi * f_e
    dc = 12.0
    buf, state = make_observer()
    err_mean = err_harm = 0.0
    for k in range(3000):
        t = k * TS
        ac = 2.0 * math.sin(w * t + 0.3) + 0.5 * math.sin(6 * w * t) + 0.2 * math.cos(12 * w * t)
        mean, harm = observer_step(dc + ac, n_win, buf, state)
        if k >= n_win:
            err_mean = max(err_mean, abs(mean - dc))
            err_harm = max(err_harm, abs(harm - ac))
    assert err_mean < 1e-9
    assert err_harm < 1e-9


def test_observer_tracks_changing_window_and_does_not_drift():
    rng = np.random.default_rng(1)
    cap = 257
    buf, state = make_observer(cap)
    xs = 1e3 + rng.normal(size=20000)  # large offset: the worst case for running-sum drift
    n_win = 100
    worst = 0.0
    for k, x in enumerate(xs):
        if k % 37 == 0:
            n_win = int(rng.integers(1, cap + 20))  # sometimes beyond the capacity (clamped)
        mean, harm = observer_step(x, n_win, buf, state)
        m = min(n_win, cap, k + 1)
        worst = max(worst, abs(mean - np.mean(xs[k + 1 - m : k + 1])))
        assert harm == x - mean
    assert worst < 1e-9


def test_observer_reset():
    buf, state = make_observer(16)
    for _ in range(40):
        observer_step(5.0, 8, buf, state)
    observer_reset(buf, state)
    assert not buf.any() and not state.any()
    mean, harm = observer_step(-1.0, 8, buf, state)
    assert (mean, harm) == (-1.0, 0.0)


# ---------------------------------------------------------------------------------------------
# PI and blend
# ---------------------------------------------------------------------------------------------


def test_pi_forward_euler():
    state = np.zeros(1)
    kp, ki = 0.3, 300.0
    assert pi_step_leaky(2.0, kp, ki, 0.0, TS, -10.0, 10.0, state) == pytest.approx(0.6)
    assert state[0] == pytest.approx(ki * TS * 2.0)
    assert pi_step_leaky(2.0, kp, ki, 0.0, TS, -10.0, 10.0, state) == pytest.approx(0.6 + 0.06)


def test_pi_clamp_and_anti_windup():
    state = np.zeros(1)
    for _ in range(100000):
        u = pi_step_leaky(50.0, 0.3, 300.0, 0.0, TS, -10.0, 10.0, state)
    assert u == 10.0
    assert state[0] == 10.0  # integrator clamped, not wound up
    # the sign reversal pulls the output out of saturation at once
    assert pi_step_leaky(-5.0, 0.3, 300.0, 0.0, TS, -10.0, 10.0, state) == pytest.approx(10.0 - 1.5)


def test_blend():
    assert blend_eta(0.0, 0.9) == 1.0
    assert blend(3.0, -7.0, 0.0, 0.9) == 3.0  # eta(0) = 1: pure PI
    assert blend(3.0, -7.0, 60.0, 1.26) == pytest.approx(-7.0, abs=1e-12)  # large |E|: fuzzy
    eta = math.exp(-0.9 * 2.0)
    assert blend(3.0, -7.0, -2.0, 0.9) == pytest.approx(eta * 3.0 + (1 - eta) * -7.0)
    assert blend_eta(2.0, 0.9) == blend_eta(-2.0, 0.9)


# ---------------------------------------------------------------------------------------------
# Fuzzy controller
# ---------------------------------------------------------------------------------------------


def fz(e, ec, rules=RULES):
    return fuzzy_output(e, ec, E_MAX, EC_MAX, U_MAX, rules)


def test_rules_antisymmetric_and_match_printed_except_ps():
    for i in range(7):
        for j in range(7):
            assert RULES[6 - i, 6 - j] == 6 - RULES[i, j]
    diff = RULES != RULES_PRINTED
    assert diff[4].any()
    assert not np.delete(diff, 4, axis=0).any()
    # the printed PS row is a copy of the PL row and breaks the antisymmetry
    np.testing.assert_array_equal(RULES_PRINTED[4], RULES_PRINTED[6])
    assert any(
        RULES_PRINTED[6 - i, 6 - j] != 6 - RULES_PRINTED[i, j] for i in range(7) for j in range(7)
    )
    np.testing.assert_array_equal(RULES[4], [5, 4, 3, 3, 2, 1, 0])  # PM PS ZO ZO NS NM NL


def test_fuzzy_origin_is_zero():
    assert fz(0.0, 0.0) == 0.0


def test_fuzzy_at_term_centres_gives_rule_output():
    # e = +15 A, ec = 0: row PL, column ZO -> NM -> -2 * (10/3) V = -6.667 V (Table-9 sign)
    assert fz(15.0, 0.0) == pytest.approx(-20.0 / 3.0, rel=1e-12)
    for rules in (RULES, RULES_PRINTED):
        for i in range(7):
            for j in range(7):
                e = (i - 3) * E_MAX / 3.0
                ec = (j - 3) * EC_MAX / 3.0
                expected = (rules[i, j] - 3) * U_MAX / 3.0
                assert fz(e, ec, rules) == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_fuzzy_saturates_at_universe_edges():
    assert fz(15.0, 2000.0) == pytest.approx(-10.0, rel=1e-12)  # PL, PL -> NL
    assert fz(-15.0, -2000.0) == pytest.approx(10.0, rel=1e-12)
    assert fz(30.0, 4000.0) == fz(15.0, 2000.0)
    assert fz(1e6, 0.0) == fz(15.0, 0.0)
    assert fz(-1e6, 123.0) == fz(-15.0, 123.0)
    assert fz(4.0, -1e9) == fz(4.0, -2000.0)


def test_fuzzy_hand_computed_between_centres():
    # e = 7.5 A -> x = 1.5: mu_PS = mu_PM = 0.5; ec = 500 A/s -> y = 0.75: mu_ZO = .25, mu_PS = .75
    # RULES: (PS,ZO)->ZO 0.25, (PS,PS)->NS 0.5, (PM,ZO)->NM 0.25, (PM,PS)->NM 0.5
    #   w = {ZO: .25, NS: .5, NM: .5} -> (0*.25 - 1*.5 - 2*.5)/1.25 = -1.2 -> * 10/3 = -4 V
    assert fz(7.5, 500.0) == pytest.approx(-4.0, rel=1e-12)
    # RULES_PRINTED: (PS,ZO)->NM .25, (PS,PS)->NL .5, (PM,ZO)->NM .25, (PM,PS)->NM .5
    #   w = {NM: .5, NL: .5} -> -2.5 -> -8.333 V
    assert fz(7.5, 500.0, RULES_PRINTED) == pytest.approx(-25.0 / 3.0, rel=1e-12)


@pytest.mark.parametrize("rules", [RULES, RULES_PRINTED], ids=["antisymmetric", "printed"])
def test_fuzzy_matches_reference_mamdani(rules):
    es = np.linspace(-1.2 * E_MAX, 1.2 * E_MAX, 41)
    ecs = np.linspace(-1.2 * EC_MAX, 1.2 * EC_MAX, 41)
    worst = max(
        abs(fz(e, ec, rules) - mamdani_reference(e, ec, rules=rules)) for e in es for ec in ecs
    )
    assert worst < 1e-12


def test_fuzzy_centroid_variant_is_close_documentation_only():
    # Not the paper's eq. 29; documents that the discretised centroid differs by under ~2 V
    # (it cannot reach the +-10 V ends) and never has the opposite sign on this grid.
    for e in np.linspace(-E_MAX, E_MAX, 13):
        for ec in np.linspace(-EC_MAX, EC_MAX, 13):
            a = fz(e, ec)
            c = mamdani_reference(e, ec, method="centroid")
            assert abs(a - c) < 2.5
            assert a * c >= 0.0


def test_fuzzy_antisymmetric_response():
    es = np.linspace(-1.2 * E_MAX, 1.2 * E_MAX, 41)
    ecs = np.linspace(-1.2 * EC_MAX, 1.2 * EC_MAX, 41)
    for e in es:
        for ec in ecs:
            assert fz(-e, -ec) == pytest.approx(-fz(e, ec), abs=1e-12)
    assert fz(2.5, 0.0, RULES_PRINTED) != -fz(-2.5, 0.0, RULES_PRINTED)  # printed table is not


def fc(i_hat, di_hat_dt, rules=RULES):
    return fuzzy_compensation(i_hat, di_hat_dt, E_MAX, EC_MAX, U_MAX, rules)


def test_fuzzy_compensation_is_negative_feedback():
    assert FUZZY_SIGN == -1.0
    for i_hat in (6.0, 10.0, 15.0, 40.0):
        assert fc(i_hat, 0.0) < 0.0
        assert fc(-i_hat, 0.0) > 0.0
    assert fc(0.0, 1500.0) < 0.0  # a growing harmonic is damped
    assert fc(15.0, 0.0) == pytest.approx(-20.0 / 3.0, rel=1e-12)
    # with the antisymmetric table the compensation is Table 9 fed with E = i_hat
    for i_hat, d in ((3.0, -800.0), (9.0, 300.0), (-12.0, 1700.0)):
        assert fc(i_hat, d) == pytest.approx(fz(i_hat, d), abs=1e-12)


def test_fuzzy_compensation_closed_loop_sign():
    # L di/dt = -R i + u + d with a 2 V disturbance: open loop i -> 167 A. Added to the plant
    # voltage, the compensation must hold the current near the fuzzy dead band (|E| < ~10 A).
    # The opposite sign runs away to the +-10 V limit (~1000 A).
    r, ind = 0.012, 1e-3

    def run(sign):
        i = i_prev = 0.0
        peak = 0.0
        for k in range(4000):
            u = sign * fc(i, (i - i_prev) / TS)
            i_prev, i = i, i + TS / ind * (-r * i + u + 2.0)
            if k > 3000:
                peak = max(peak, abs(i))
        return peak

    assert run(1.0) < 15.0
    assert run(-1.0) > 100.0
