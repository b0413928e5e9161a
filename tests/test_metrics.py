"""Closed-form tests for ieds_gym.analysis.metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ieds_gym.analysis import metrics as m

TWO_PI = 2.0 * np.pi


def _time(n: int, dt: float, t0: float = 0.0) -> np.ndarray:
    return t0 + np.arange(n) * dt


# --------------------------------------------------------------------- whole_period_window


class TestWholePeriodWindow:
    def test_exact_fit_includes_last_interval(self) -> None:
        # 4 periods of 15 ms at dt = 0.1 ms is exactly 600 samples: all of them must be used.
        t = _time(600, 1e-4)
        assert m.whole_period_window(t, 1.0 / 0.015) == slice(0, 600)

    def test_largest_whole_number_of_periods(self) -> None:
        # 0.1 s record, 15 ms period (150 samples): 6 periods = 900 samples.
        t = _time(1000, 1e-4)
        assert m.whole_period_window(t, 1.0 / 0.015) == slice(0, 900)

    def test_t_start_and_t_end(self) -> None:
        t = _time(1000, 1e-4)
        f0 = 1.0 / 0.015
        # From 12.3 ms, 87.7 ms remain: 5 periods = 750 samples.
        assert m.whole_period_window(t, f0, t_start=0.0123) == slice(123, 873)
        # Up to 50 ms: 3 periods = 450 samples.
        assert m.whole_period_window(t, f0, t_end=0.05) == slice(0, 450)
        assert m.whole_period_window(t, f0, t_start=0.01, t_end=0.05) == slice(100, 400)

    def test_non_integer_samples_per_period_rounds(self) -> None:
        t = _time(1000, 1e-3)  # 1 s
        # 7 Hz: 142.857 samples / period; 7 periods = 1000 samples, 3 periods -> 429.
        assert m.whole_period_window(t, 7.0) == slice(0, 1000)
        assert m.whole_period_window(t, 7.0, t_end=0.5) == slice(0, 429)

    def test_offset_time_axis(self) -> None:
        t = _time(600, 1e-4, t0=2.5)
        assert m.whole_period_window(t, 1.0 / 0.015) == slice(0, 600)
        assert m.whole_period_window(t, 1.0 / 0.015, t_start=2.53) == slice(300, 600)

    @pytest.mark.parametrize("f0", [0.0, -1.0, float("nan"), float("inf")])
    def test_bad_f0(self, f0: float) -> None:
        with pytest.raises(ValueError, match="f0"):
            m.whole_period_window(_time(100, 1e-3), f0)

    def test_less_than_one_period(self) -> None:
        with pytest.raises(ValueError, match="less than one period"):
            m.whole_period_window(_time(100, 1e-3), 5.0)  # 0.1 s < 0.2 s

    def test_bad_t_start_t_end(self) -> None:
        t = _time(100, 1e-3)
        with pytest.raises(ValueError, match="t_start"):
            m.whole_period_window(t, 50.0, t_start=-0.01)
        with pytest.raises(ValueError, match="t_start"):
            m.whole_period_window(t, 50.0, t_start=0.2)
        with pytest.raises(ValueError, match="t_end"):
            m.whole_period_window(t, 50.0, t_end=0.5)
        with pytest.raises(ValueError, match="t_end"):
            m.whole_period_window(t, 50.0, t_start=0.05, t_end=0.04)

    def test_bad_t(self) -> None:
        with pytest.raises(ValueError, match="non-empty"):
            m.whole_period_window(np.array([]), 50.0)
        with pytest.raises(ValueError, match="at least 2"):
            m.whole_period_window(np.array([0.0]), 50.0)
        with pytest.raises(ValueError, match="finite"):
            m.whole_period_window(np.array([0.0, np.nan, 2.0]), 50.0)
        with pytest.raises(ValueError, match="1-D"):
            m.whole_period_window(np.zeros((3, 3)), 50.0)
        with pytest.raises(ValueError, match="strictly increasing"):
            m.whole_period_window(np.array([1.0, 0.0]), 50.0)
        t = _time(100, 1e-3)
        t[50] += 1e-8  # relative spacing error 1e-5 > 1e-6
        with pytest.raises(ValueError, match="uniformly sampled"):
            m.whole_period_window(t, 50.0)


# ------------------------------------------------------------------------------ statistics


class TestStatistics:
    def test_sinusoid_mean_pp_acrms(self) -> None:
        amp, offset = 2.0, 3.0
        x = offset + amp * np.sin(TWO_PI * np.arange(500) / 100)  # 5 periods, hits peaks
        mean, pp, ac_rms = m.mean_pp_acrms(x)
        assert isinstance(mean, float)
        assert mean == pytest.approx(offset, abs=1e-12)
        assert pp == pytest.approx(2.0 * amp, abs=1e-12)
        assert ac_rms == pytest.approx(amp / math.sqrt(2.0), rel=1e-12)

    def test_axis(self) -> None:
        x = np.stack([np.sin(TWO_PI * np.arange(400) / 40) * a for a in (1.0, 4.0)], axis=1)
        mean, pp, ac_rms = m.mean_pp_acrms(x, axis=0)
        np.testing.assert_allclose(mean, [0.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(pp, [2.0, 8.0], rtol=1e-12)
        np.testing.assert_allclose(ac_rms, np.array([1.0, 4.0]) / math.sqrt(2.0), rtol=1e-12)
        mean_t, _, _ = m.mean_pp_acrms(x.T)  # default axis=-1
        np.testing.assert_allclose(mean_t, mean, atol=1e-12)

    def test_mean_pp_acrms_errors(self) -> None:
        with pytest.raises(ValueError, match="non-empty"):
            m.mean_pp_acrms(np.array([]))
        with pytest.raises(ValueError, match="finite"):
            m.mean_pp_acrms(np.array([1.0, np.inf]))
        with pytest.raises(ValueError, match="axis"):
            m.mean_pp_acrms(np.zeros((3, 2)), axis=2)

    def test_rmse(self) -> None:
        assert m.rmse([1.0, 2.0, 3.0], [1.0, 2.0, 5.0]) == pytest.approx(math.sqrt(4.0 / 3.0))
        a = np.array([[0.0, 0.0], [0.0, 0.0]])
        b = np.array([[1.0, 3.0], [1.0, 3.0]])
        assert m.rmse(a, b) == pytest.approx(math.sqrt(5.0))

    def test_rmse_errors(self) -> None:
        with pytest.raises(ValueError, match=r"\(3,\).*\(2,\)"):
            m.rmse(np.zeros(3), np.zeros(2))
        with pytest.raises(ValueError, match="non-empty"):
            m.rmse(np.array([]), np.array([]))
        with pytest.raises(ValueError, match="b must be finite"):
            m.rmse(np.zeros(2), np.array([0.0, np.nan]))

    def test_reduction_pct(self) -> None:
        assert m.reduction_pct(10.0, 4.0) == pytest.approx(60.0)
        assert m.reduction_pct(2.0, 3.0) == pytest.approx(-50.0)
        for before in (0.0, -1.0, float("nan")):
            with pytest.raises(ValueError, match="before"):
                m.reduction_pct(before, 1.0)
        with pytest.raises(ValueError, match="after"):
            m.reduction_pct(1.0, float("inf"))


# --------------------------------------------------------------------------------- spectra


class TestLineAmplitude:
    F0 = 400.0
    DT = 1.0 / 20_000.0  # 50 samples per period

    @pytest.mark.parametrize("ratio", [1.3, 0.7])
    @pytest.mark.parametrize("phi", [0.0, 0.7, 2.1])
    def test_whole_period_two_lines(self, ratio: float, phi: float) -> None:
        t = _time(2000, self.DT, t0=0.123)  # 0.1 s record, window of 10 periods of F0
        sl = m.whole_period_window(t, self.F0, t_end=t[0] + 10.0 / self.F0)
        assert sl.stop - sl.start == 500
        amp = 1.7
        x = (
            5.0
            + amp * np.sin(TWO_PI * self.F0 * t + phi)
            + 1.0 * amp * np.sin(TWO_PI * ratio * self.F0 * t + 0.4)
        )
        got = m.line_amplitude(t[sl], x[sl], self.F0)
        assert abs(got / amp - 1.0) < 5e-3
        # On a whole-period window the periodic Hann window has no leakage at all.
        assert got == pytest.approx(amp, rel=1e-9)
        other = m.line_amplitude(t[sl], x[sl], ratio * self.F0)
        assert other == pytest.approx(amp, rel=1e-9)

    @pytest.mark.parametrize("n_periods", [10.0, 10.5, 12.3, 17.77])
    @pytest.mark.parametrize("phi", [0.0, 1.1, 2.5])
    def test_non_whole_window_two_lines(self, n_periods: float, phi: float) -> None:
        n = int(round(n_periods * 50))
        t = _time(n, self.DT)
        amp = 2.0
        # Large DC offset: only the mean subtraction keeps its leakage out of the reading.
        x = (
            100.0
            + amp * np.sin(TWO_PI * self.F0 * t + phi)
            + 0.5 * amp * np.sin(TWO_PI * 1.3 * self.F0 * t + 0.3)
        )
        got = m.line_amplitude(t, x, self.F0)
        assert abs(got / amp - 1.0) < 5e-3

    def test_rect_window_and_leakage_visible(self) -> None:
        t = _time(500, self.DT)
        x = 3.0 * np.cos(TWO_PI * self.F0 * t)
        assert m.line_amplitude(t, x, self.F0, window="rect") == pytest.approx(3.0, rel=1e-9)
        # Off-line frequency half a bin away reads much less than the line (not bin-snapped).
        assert m.line_amplitude(t, x, self.F0 + 20.0, window="rect") < 2.5

    def test_line_amplitudes(self) -> None:
        t = _time(1500, 1e-5)  # 15 ms
        x = 2.0 * np.sin(TWO_PI * 400.0 * t) + 0.5 * np.sin(TWO_PI * 800.0 * t)
        out = m.line_amplitudes(t, x, {"6f_s": 400.0, "12f_s": 800.0})
        assert set(out) == {"6f_s", "12f_s"}
        assert out["6f_s"]["freq_hz"] == 400.0
        assert out["6f_s"]["amplitude"] == pytest.approx(2.0, rel=1e-9)
        assert out["12f_s"]["amplitude"] == pytest.approx(0.5, rel=1e-9)
        assert m.line_amplitudes(t, x, {}) == {}

    def test_line_amplitude_errors(self) -> None:
        t = _time(500, self.DT)
        x = np.sin(TWO_PI * self.F0 * t)
        with pytest.raises(ValueError, match=r"window must be one of \['hann', 'rect'\]"):
            m.line_amplitude(t, x, self.F0, window="hamming")
        with pytest.raises(ValueError, match="freq_hz"):
            m.line_amplitude(t, x, 20_000.0)  # above Nyquist
        with pytest.raises(ValueError, match="freq_hz"):
            m.line_amplitude(t, x, 10.0)  # < one period in 25 ms
        with pytest.raises(ValueError, match="freq_hz"):
            m.line_amplitude(t, x, float("nan"))
        with pytest.raises(ValueError, match="same length"):
            m.line_amplitude(t, x[:-1], self.F0)
        with pytest.raises(ValueError, match="x must be finite"):
            m.line_amplitude(t, np.where(t > 0.01, np.nan, x), self.F0)
        t_bad = t.copy()
        t_bad[10] += 1e-3 * self.DT
        with pytest.raises(ValueError, match="uniformly sampled"):
            m.line_amplitude(t_bad, x, self.F0)
        with pytest.raises(ValueError, match=r"freqs\['bad'\]"):
            m.line_amplitudes(t, x, {"ok": self.F0, "bad": -1.0})
        with pytest.raises(ValueError, match="freqs must be a mapping"):
            m.line_amplitudes(t, x, [self.F0])  # type: ignore[arg-type]


class TestSpectrum:
    @pytest.mark.parametrize("window", ["hann", "rect"])
    @pytest.mark.parametrize("n", [1000, 1001])
    def test_peak_on_bin(self, window: str, n: int) -> None:
        dt = 1e-3
        t = _time(n, dt)
        k = 50
        f_bin = k / (n * dt)  # exactly on bin k (50 Hz for n = 1000)
        x = 0.7 + 1.5 * np.sin(TWO_PI * f_bin * t)
        freqs, amp = m.spectrum(t, x, window=window)
        assert freqs.shape == amp.shape == (n // 2 + 1,)
        assert freqs[1] == pytest.approx(1.0 / (n * dt))
        assert int(np.argmax(amp[1:])) + 1 == k
        assert amp[k] == pytest.approx(1.5, rel=1e-9)
        assert amp[0] == pytest.approx(0.7, rel=1e-9)

    def test_nyquist_bin_not_doubled(self) -> None:
        t = _time(100, 1e-3)
        x = 0.25 * np.cos(np.pi * np.arange(100))  # alternating +-0.25 at Nyquist
        _, amp = m.spectrum(t, x, window="rect")
        assert amp[-1] == pytest.approx(0.25, rel=1e-12)

    def test_spectrum_errors(self) -> None:
        t = _time(100, 1e-3)
        with pytest.raises(ValueError, match="window"):
            m.spectrum(t, np.zeros(100), window="flattop")
        with pytest.raises(ValueError, match="same length"):
            m.spectrum(t, np.zeros(99))
        with pytest.raises(ValueError, match="non-empty"):
            m.spectrum(t, np.array([]))


# --------------------------------------------------------------------------- torque ripple


class TestRipple:
    def test_table8_frequencies(self) -> None:
        f = m.characteristic_frequencies(1000.0, 4, 19, 45, 26)
        assert list(f) == ["f_s", "6f_s", "12f_s", "f_m1", "2f_m1", "f_m2", "2f_m2", "3f_m2"]
        # Table 8 of Cui et al. 2025 (the paper rounds).
        assert f["f_s"] == pytest.approx(66.67, abs=0.005)
        assert f["6f_s"] == pytest.approx(400.0, abs=1e-9)
        assert f["12f_s"] == pytest.approx(800.0, abs=1e-9)
        assert f["f_m1"] == pytest.approx(316.67, abs=0.005)
        assert f["2f_m1"] == pytest.approx(633.3, abs=0.05)
        assert f["f_m2"] == pytest.approx(182.96, abs=0.005)
        assert round(f["f_m2"]) == 183
        assert round(f["2f_m2"]) == 366
        assert round(f["3f_m2"]) == 549
        assert f["3f_m2"] == pytest.approx(3.0 * 26.0 * 19.0 * 1000.0 / 45.0 / 60.0)

    @pytest.mark.parametrize(
        ("args", "name"),
        [
            ((0.0, 4, 19, 45, 26), "speed_rpm"),
            ((float("nan"), 4, 19, 45, 26), "speed_rpm"),
            ((1000.0, 0, 19, 45, 26), "pole_pairs"),
            ((1000.0, 4.5, 19, 45, 26), "pole_pairs"),
            ((1000.0, 4, True, 45, 26), "z1"),
            ((1000.0, 4, 19, -45, 26), "z2"),
            ((1000.0, 4, 19, 45, 0), "z3"),
        ],
    )
    def test_characteristic_frequencies_errors(self, args: tuple, name: str) -> None:
        with pytest.raises(ValueError, match=name):
            m.characteristic_frequencies(*args)


# --------------------------------------------------------------- the one summary


def _records(n: int = 6000, dt: float = 1e-4, t0: float = 0.2) -> np.ndarray:
    """Synthetic records: Te = 10 + 0.8 sin(2 pi f_s t) + 0.3 cos(2 pi 6 f_s t) at
    Condition 1 (f_s = 200/3 Hz), a 5 N sinusoid on the shaft-2 z bearing force, 1 V and 2 V
    of compensation."""
    from ieds_gym.physics import layout as L

    t = t0 + np.arange(n) * dt
    f = 4 * 1000.0 / 60.0
    rec = np.zeros((n, L.N_REC))
    rec[:, L.R_T] = t
    rec[:, L.R_TE] = 10.0 + 0.8 * np.sin(2 * np.pi * f * t) + 0.3 * np.cos(2 * np.pi * 6 * f * t)
    rec[:, L.R_FB0 + 5] = 100.0 + 5.0 * np.sin(2 * np.pi * 3 * f * t)
    rec[:, L.R_SPEED] = 1000.0 * np.pi / 30.0
    rec[:, L.R_COMP_D], rec[:, L.R_COMP_Q] = 1.0, 2.0
    return rec


def test_summarise_reads_closed_forms():
    from ieds_gym.tasks.scenarios import condition1

    s = m.summarise(_records(), condition1(), m.Window(0.3))
    assert s["window_s"][0] == pytest.approx(0.3) and s["n_electrical_periods"] == 33
    assert s["Te_mean"] == pytest.approx(10.0, abs=1e-9)
    assert s["Te_mean_error"] == pytest.approx(0.0, abs=1e-9)
    assert s["lines"]["f_s"]["amplitude"] == pytest.approx(0.8, rel=1e-9)
    assert s["lines"]["6f_s"]["amplitude"] == pytest.approx(0.3, rel=1e-9)
    assert s["lines"]["12f_s"]["amplitude"] < 1e-9
    assert s["Te_ac_rms"] == pytest.approx(math.sqrt((0.8 ** 2 + 0.3 ** 2) / 2), rel=1e-9)
    assert s["F_bearing"]["shaft2_z"]["ac_rms"] == pytest.approx(5 / math.sqrt(2), rel=1e-9)
    assert s["F_bearing"]["shaft2_z"]["mean"] == pytest.approx(100.0)
    assert s["comp_rms_V"] == pytest.approx(math.sqrt(5.0))
    assert s["speed_dip_rpm"] == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ValueError, match="records must have 32 columns"):
        m.summarise(np.zeros((10, 3)), condition1(), m.Window(0.3))


def test_summarise_highpass_keeps_the_lines_and_drops_a_load_step():
    """The harmonic part (Butterworth at f_s / 2, zero phase) of a torque with a smooth
    20 N·m load bump (0.2 s raised cosine, as the speed loop shapes Condition 2's shock): the
    bump no longer sets the p-p, a line at f_s keeps 1 / (1 + 2^-4) of its power gain (the
    forward-backward filter), the mean stays raw."""
    from ieds_gym.physics import layout as L
    from ieds_gym.tasks.scenarios import condition2

    rec = _records(n=8000)
    t = rec[:, L.R_T]
    bump = (t >= 0.5) & (t < 0.7)
    rec[bump, L.R_TE] += 10.0 * (1.0 - np.cos(2 * np.pi * (t[bump] - 0.5) / 0.2))
    raw = m.summarise(rec, condition2(), m.Window(0.5, 0.8))
    hp = m.summarise(rec, condition2(), m.Window(0.5, 0.8, highpass=True))
    assert raw["Te_pp"] > 20.0 and hp["Te_pp"] < 4.0
    assert hp["Te_mean"] == raw["Te_mean"]
    assert hp["lines"]["6f_s"]["amplitude"] == pytest.approx(0.3, rel=0.01)
    assert "i_q_overshoot" in hp and "i_q_overshoot" not in raw
    x = np.sin(2 * np.pi * 66.67 * np.arange(20000) * 1e-4)
    gain = np.std(m.harmonic_part(x, 66.67, 1e4)[5000:-5000]) / np.std(x[5000:-5000])
    assert gain == pytest.approx(1.0 / (1.0 + 2.0 ** -4), rel=2e-3)


def test_peak_frequencies_are_off_grid_from_one_fft(monkeypatch):
    """The peaks of several lines, off every grid, to 2 mHz, from one FFT (O(N log N)); the
    old 0.05 Hz grid scan took one full DFT per grid point (960 at 800 Hz)."""
    t = np.arange(12900) * 1e-4
    f1, f6 = 66.6789, 400.0213
    x = np.sin(2 * np.pi * f1 * t) + 0.3 * np.sin(2 * np.pi * f6 * t + 1.0)
    calls = []
    rfft = np.fft.rfft
    monkeypatch.setattr(np.fft, "rfft", lambda *a, **k: calls.append(1) or rfft(*a, **k))
    peaks = m.peak_frequencies(t, x, {"f_s": 66.67, "6f_s": 400.0})
    assert peaks["f_s"] == pytest.approx(f1, abs=2e-3)
    assert peaks["6f_s"] == pytest.approx(f6, abs=2e-3)
    assert len(calls) == 1
    assert m.peak_frequency(t, x, 66.67) == peaks["f_s"]
    with pytest.raises(ValueError, match="rel must lie in"):
        m.peak_frequency(t, x, 66.67, rel=1.5)


def test_hann_window_is_scipys_periodic_hann():
    from scipy.signal import get_window

    np.testing.assert_array_equal(m._window_weights("hann", 150), get_window("hann", 150))
    w = m._window_weights("hann", 8)
    assert w[0] == 0.0 and w[4] == pytest.approx(1.0)  # periodic: no second zero at the end


def test_figure_lines_keep_every_extreme_with_bounded_points():
    from ieds_gym.analysis.plots import MAX_POINTS, _envelope

    rng = np.random.default_rng(0)
    x = np.arange(120_000) * 1e-4
    y = rng.normal(size=x.size)
    xe, ye = _envelope(x, y)
    assert len(xe) <= MAX_POINTS and np.all(np.diff(xe) >= 0)
    assert ye.max() == y[: len(y) // (MAX_POINTS // 2) * (MAX_POINTS // 2)].max()
    assert ye.min() == y[: len(y) // (MAX_POINTS // 2) * (MAX_POINTS // 2)].min()
    f, a = _envelope(x, np.abs(y), peaks_only=True)
    assert len(f) <= MAX_POINTS and a.max() == np.abs(y)[: len(f) * (len(y) // len(f))].max()
    short = _envelope(x[:100], y[:100])  # short lines are drawn as they are
    np.testing.assert_array_equal(short[1], y[:100])
