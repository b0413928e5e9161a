"""Signal metrics for the IEDS benchmark (numpy and scipy, SI units), and the one summary.

Every function here takes physical signals (seconds, newton-metres, newtons, ...) and
returns physical quantities in the same units. :func:`summarise` is the one summary of a
run's records (``layout.R_*`` columns) that every table of the project reads: the leaderboard
cells, the ``simulate`` summary, the baseline ablation and tuning, the agent benchmarks; a
figure and a leaderboard cell computed on the same records and window are the same number.

Measurement hygiene (docs/MODEL.md §5):

* Means, peak-to-peak and AC RMS are taken over a whole number of electrical periods
  (15 ms at 1000 rpm); use :func:`whole_period_window` to pick the samples.
* Peak-to-peak values are only comparable over equal window lengths.
* Line amplitudes are read with a windowed DFT evaluated at the exact line frequency
  (:func:`line_amplitude`), not by picking the nearest FFT bin; the window is
  ``scipy.signal.get_window``'s periodic Hann.
* Transients (Condition 2's load shock) are measured on their harmonic part: one zero-phase
  Butterworth high-pass at half the electrical frequency (:func:`harmonic_part`).
* Every analysis costs at most O(N log N) in the record length N.

All functions validate their inputs and raise :class:`ValueError` with a message that names
the argument, the offending value and the allowed range; none returns NaN silently.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
from scipy import fft, signal

from ..physics import layout as L

if TYPE_CHECKING:  # pragma: no cover
    from ..tasks.scenarios import Scenario

__all__ = [
    "HIGHPASS_ORDER",
    "WINDOWS",
    "Window",
    "characteristic_frequencies",
    "harmonic_part",
    "line_amplitude",
    "line_amplitudes",
    "line_phasor",
    "mean_pp_acrms",
    "peak_frequencies",
    "peak_frequency",
    "reduction_pct",
    "rmse",
    "scenario_lines",
    "spectrum",
    "summarise",
    "whole_period_window",
]

#: Window functions accepted by :func:`line_amplitude`, :func:`line_amplitudes` and
#: :func:`spectrum`.
WINDOWS: tuple[str, ...] = ("hann", "rect")

#: Largest allowed relative deviation of any sample spacing from ``t[1] - t[0]``.
UNIFORM_RTOL: float = 1e-6

# Tolerance (in periods / samples) absorbing floating-point error in window arithmetic.
_COUNT_TOL: float = 1e-6


# ----------------------------------------------------------------------------- validation


def _as_finite_array(x: npt.ArrayLike, name: str, *, ndim: int | None = None) -> np.ndarray:
    """Converts ``x`` to a non-empty, finite float array, optionally of fixed rank."""
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array; got {type(x).__name__}") from exc
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-D; got shape {arr.shape} (ndim {arr.ndim})")
    if arr.size == 0:
        raise ValueError(f"{name} must be non-empty; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        first = arr[~np.isfinite(arr)].flat[0]
        raise ValueError(f"{name} must be finite; got {bad} non-finite value(s) (first: {first})")
    return arr


def _as_finite_float(value: Any, name: str) -> float:
    """Converts a scalar to a finite float."""
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a finite real number; got {value!r}") from exc
    if not math.isfinite(out):
        raise ValueError(f"{name} must be a finite real number; got {out}")
    return out


def _positive_float(value: Any, name: str) -> float:
    """Converts a scalar to a finite float > 0."""
    out = _as_finite_float(value, name)
    if out <= 0.0:
        raise ValueError(f"{name} must be > 0 (allowed range (0, inf)); got {out}")
    return out


def _positive_int(value: Any, name: str) -> int:
    """Checks that ``value`` is an integer >= 1 (bools rejected)."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{name} must be an integer >= 1; got {value!r}")
    if int(value) < 1:
        raise ValueError(f"{name} must be an integer >= 1 (allowed range [1, inf)); got {value}")
    return int(value)


def _uniform_time(t: npt.ArrayLike, name: str = "t") -> tuple[np.ndarray, float]:
    """Validates a uniformly sampled, strictly increasing time vector.

    Returns:
        ``(t, dt)`` with ``t`` as a 1-D float array (s) and ``dt = t[1] - t[0]`` (s).
    """
    arr = _as_finite_array(t, name, ndim=1)
    if arr.size < 2:
        raise ValueError(f"{name} must hold at least 2 samples; got {arr.size}")
    dt = float(arr[1] - arr[0])
    if dt <= 0.0:
        raise ValueError(
            f"{name} must be strictly increasing (sample period > 0); got t[1]-t[0] = {dt}"
        )
    rel_err = float(np.max(np.abs(np.diff(arr) - dt))) / dt
    if rel_err > UNIFORM_RTOL:
        raise ValueError(
            f"{name} must be uniformly sampled (relative spacing error <= {UNIFORM_RTOL}); "
            f"got relative spacing error {rel_err:.3g}"
        )
    return arr, dt


def _signal_like_t(x: npt.ArrayLike, t: np.ndarray, name: str = "x") -> np.ndarray:
    """Validates a 1-D signal with one sample per entry of ``t``."""
    arr = _as_finite_array(x, name, ndim=1)
    if arr.shape != t.shape:
        raise ValueError(f"{name} must have the same length as t ({t.size}); got length {arr.size}")
    return arr


def _window_weights(window: str, n: int) -> np.ndarray:
    """Returns the window weights for ``n`` samples (periodic Hann or rectangular)."""
    if window == "hann":
        # Periodic Hann (scipy's default, fftbins=True): exact zero leakage between lines
        # whose periods fit the window.
        return np.asarray(signal.get_window("hann", n), dtype=float)
    if window == "rect":
        return np.ones(n)
    raise ValueError(f"window must be one of {list(WINDOWS)}; got {window!r}")


# ------------------------------------------------------------------------------- windows


def whole_period_window(
    t: npt.ArrayLike,
    f0: float,
    t_start: float | None = None,
    t_end: float | None = None,
) -> slice:
    """Selects the longest whole-period window of a uniformly sampled time vector.

    The window begins at the first sample at or after ``t_start`` and spans the largest whole
    number of periods ``1 / f0`` that fits before ``t_end``. Each sample is taken to cover the
    interval ``[t[i], t[i] + dt)``, so with the defaults the full record of ``N`` samples
    counts as ``N * dt`` seconds. The number of samples is
    ``round(n_periods / f0 / dt)`` (capped to what fits in ``t`` and before ``t_end``).

    Args:
        t: Sample times, shape ``(N,)``, s, uniformly spaced (``dt = t[1] - t[0]``).
        f0: Fundamental frequency whose period tiles the window, Hz, > 0.
        t_start: Window start, s, in ``[t[0], t[-1]]``. Defaults to ``t[0]``.
        t_end: Window end (exclusive), s, in ``(t_start, t[-1] + dt]``. Defaults to
            ``t[-1] + dt``.

    Returns:
        A ``slice`` into ``t`` (and into any signal sampled on ``t``).

    Raises:
        ValueError: If ``t`` is empty, non-finite or non-uniform, ``f0 <= 0``, ``t_start`` /
            ``t_end`` are out of range, or less than one period fits.
    """
    t_arr, dt = _uniform_time(t)
    f0 = _positive_float(f0, "f0")
    n = t_arr.size
    t_last_end = float(t_arr[-1]) + dt
    tol = _COUNT_TOL * dt

    if t_start is None:
        t_start_f = float(t_arr[0])
    else:
        t_start_f = _as_finite_float(t_start, "t_start")
        if not (t_arr[0] - tol <= t_start_f <= t_arr[-1] + tol):
            raise ValueError(
                f"t_start must lie in [t[0], t[-1]] = [{t_arr[0]}, {t_arr[-1]}] s; got {t_start_f}"
            )
    if t_end is None:
        t_end_f = t_last_end
    else:
        t_end_f = _as_finite_float(t_end, "t_end")
        if not (t_start_f < t_end_f <= t_last_end + tol):
            raise ValueError(
                f"t_end must lie in (t_start, t[-1] + dt] = ({t_start_f}, {t_last_end}] s; "
                f"got {t_end_f}"
            )

    i0 = int(math.ceil((t_start_f - float(t_arr[0])) / dt - _COUNT_TOL))
    i0 = min(max(i0, 0), n - 1)
    span = t_end_f - float(t_arr[i0])
    n_periods = int(math.floor(span * f0 + _COUNT_TOL))
    if n_periods < 1:
        raise ValueError(
            f"window [{t_arr[i0]}, {t_end_f}) s = {span:.6g} s holds less than one period of "
            f"f0 = {f0} Hz (1/f0 = {1.0 / f0:.6g} s); need f0 >= {1.0 / span:.6g} Hz "
            "or a longer window"
        )
    n_samples = int(round(n_periods / f0 / dt))
    n_fit = int(math.floor(span / dt + _COUNT_TOL))
    n_samples = min(n_samples, n_fit, n - i0)
    if n_samples < 1:  # pragma: no cover - guarded by n_periods >= 1 and dt <= span
        raise ValueError(f"window for f0 = {f0} Hz holds no samples (dt = {dt} s)")
    return slice(i0, i0 + n_samples)


# ---------------------------------------------------------------------------- statistics


def mean_pp_acrms(
    x: npt.ArrayLike, axis: int = -1
) -> tuple[float | np.ndarray, float | np.ndarray, float | np.ndarray]:
    """Mean, peak-to-peak and AC RMS of a signal over the given samples.

    Pass a whole-period window (see :func:`whole_period_window`) so that the mean and AC RMS
    are not biased by a partial period.

    Args:
        x: Signal, any shape with at least one sample along ``axis``, any unit.
        axis: Axis holding the samples (time axis).

    Returns:
        ``(mean, pp, ac_rms)``: floats for 1-D ``x``, else arrays of ``x``'s shape with
        ``axis`` removed; same unit as ``x``. ``ac_rms = sqrt(mean((x - mean)**2))``.

    Raises:
        ValueError: If ``x`` is empty or non-finite or ``axis`` is out of range.
    """
    arr = _as_finite_array(x, "x")
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if not -arr.ndim <= axis < arr.ndim:
        raise ValueError(
            f"axis must lie in [{-arr.ndim}, {arr.ndim - 1}] for x of shape {arr.shape}; got {axis}"
        )
    return _mean_pp_acrms(arr, axis)


def _mean_pp_acrms(arr: np.ndarray, axis: int = -1) -> tuple[Any, Any, Any]:
    """Core of :func:`mean_pp_acrms` on a validated array."""
    mean = np.mean(arr, axis=axis)
    pp = np.ptp(arr, axis=axis)
    ac_rms = np.sqrt(np.mean((arr - np.expand_dims(mean, axis)) ** 2, axis=axis))
    if np.ndim(mean) == 0:
        return float(mean), float(pp), float(ac_rms)
    return mean, pp, ac_rms


def rmse(a: npt.ArrayLike, b: npt.ArrayLike) -> float:
    """Root-mean-square of ``a - b`` over all elements.

    Args:
        a: Array, shape ``(n,)`` or ``(n, ...)``, any unit.
        b: Array of the same shape and unit as ``a``.

    Returns:
        ``sqrt(mean((a - b)**2))`` over every element, same unit as the inputs.

    Raises:
        ValueError: If the shapes differ or either array is empty or non-finite.
    """
    a_arr, b_arr = _matched_pair(a, b)
    return float(np.sqrt(np.mean((a_arr - b_arr) ** 2)))


def _matched_pair(a: npt.ArrayLike, b: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Validates two finite, non-empty arrays of identical shape."""
    a_arr = _as_finite_array(a, "a")
    b_arr = _as_finite_array(b, "b")
    if a_arr.shape != b_arr.shape:
        raise ValueError(
            f"a and b must have the same shape; got a.shape = {a_arr.shape}, "
            f"b.shape = {b_arr.shape}"
        )
    return a_arr, b_arr


def reduction_pct(before: float, after: float) -> float:
    """Percentage reduction from ``before`` to ``after``.

    Args:
        before: Reference value (e.g. baseline ripple amplitude), > 0.
        after: New value, same unit, finite.

    Returns:
        ``100 * (before - after) / before`` in percent (negative for an increase).

    Raises:
        ValueError: If ``before <= 0`` or either value is non-finite.
    """
    before_f = _positive_float(before, "before")
    after_f = _as_finite_float(after, "after")
    return 100.0 * (before_f - after_f) / before_f


# ------------------------------------------------------------------------------- spectra


def line_amplitude(
    t: npt.ArrayLike, x: npt.ArrayLike, freq_hz: float, window: str = "hann"
) -> float:
    """Peak amplitude of the sinusoidal component of ``x`` at exactly ``freq_hz``.

    Windowed DFT evaluated at the exact frequency (no bin snapping)::

        A = 2 * |sum(w * (x - mean(x)) * exp(-2j*pi*f*t))| / sum(w)

    With the default periodic Hann window and a record of >= 10 periods, the amplitude of
    ``A*sin(2*pi*f*t + phi)`` is recovered to < 0.5 % even with another line 0.3 f away.

    Args:
        t: Sample times, shape ``(N,)``, s, uniformly spaced.
        x: Signal, shape ``(N,)``, any unit.
        freq_hz: Line frequency, Hz, in ``[1 / (N dt), 1 / (2 dt)]`` (at least one period in
            the record, at most Nyquist).
        window: ``"hann"`` (default) or ``"rect"``.

    Returns:
        Peak amplitude, same unit as ``x``.

    Raises:
        ValueError: On empty / non-finite / non-uniform / mismatched input, an unknown
            window or a frequency outside the allowed range.
    """
    t_arr, dt = _uniform_time(t)
    x_arr = _signal_like_t(x, t_arr)
    w = _window_weights(window, t_arr.size)
    return _line_amplitude_checked(t_arr, dt, x_arr, w, freq_hz, "freq_hz")


def line_phasor(
    t: npt.ArrayLike, x: npt.ArrayLike, freq_hz: float, window: str = "hann"
) -> complex:
    """Complex amplitude ``P`` of the line at exactly ``freq_hz``: the component is
    ``Re(P exp(2j*pi*f*(t - t[0])))``, so ``abs(P)`` is :func:`line_amplitude` and
    ``angle(P)`` its phase at ``t[0]`` (rad).

    Args and Raises: as :func:`line_amplitude`.
    """
    t_arr, dt = _uniform_time(t)
    x_arr = _signal_like_t(x, t_arr)
    w = _window_weights(window, t_arr.size)
    return _line_phasor_checked(t_arr, dt, x_arr, w, freq_hz, "freq_hz")


def _line_amplitude_checked(
    t: np.ndarray, dt: float, x: np.ndarray, w: np.ndarray, freq_hz: float, name: str,
    phases: dict[float, np.ndarray] | None = None,
) -> float:
    """Core of :func:`line_amplitude` on already validated arrays."""
    acc = _windowed_dft(t, dt, x, w, freq_hz, name, phases)
    return float(2.0 * np.abs(acc) / np.sum(w))


def _line_phasor_checked(
    t: np.ndarray, dt: float, x: np.ndarray, w: np.ndarray, freq_hz: float, name: str
) -> complex:
    """Core of :func:`line_phasor` on already validated arrays."""
    return complex(2.0 * _windowed_dft(t, dt, x, w, freq_hz, name) / np.sum(w))


def _windowed_dft(
    t: np.ndarray, dt: float, x: np.ndarray, w: np.ndarray, freq_hz: float, name: str,
    phases: dict[float, np.ndarray] | None = None,
) -> complex:
    """``sum(w * (x - mean(x)) * exp(-2j*pi*f*(t - t[0])))`` at an allowed frequency;
    ``phases`` caches the complex exponentials of one time vector by frequency.
    """
    f = _as_finite_float(freq_hz, name)
    duration = t.size * dt
    f_min = 1.0 / duration
    f_max = 0.5 / dt
    if not (f_min * (1.0 - _COUNT_TOL) <= f <= f_max * (1.0 + _COUNT_TOL)):
        raise ValueError(
            f"{name} must lie in [1/(N dt), 1/(2 dt)] = [{f_min:.6g}, {f_max:.6g}] Hz "
            f"(>= one period in the {duration:.6g} s record, <= Nyquist); got {f}"
        )
    phase = None if phases is None else phases.get(f)
    if phase is None:
        phase = np.exp(-2j * np.pi * f * (t - t[0]))
        if phases is not None:
            phases[f] = phase
    return complex(np.sum(w * (x - np.mean(x)) * phase))


def line_amplitudes(
    t: npt.ArrayLike,
    x: npt.ArrayLike,
    freqs: Mapping[str, float],
    window: str = "hann",
) -> dict[str, dict[str, float]]:
    """Amplitudes of several named lines, see :func:`line_amplitude`.

    Args:
        t: Sample times, shape ``(N,)``, s, uniformly spaced.
        x: Signal, shape ``(N,)``, any unit.
        freqs: Mapping line name -> frequency (Hz), e.g. from
            :func:`characteristic_frequencies`.
        window: ``"hann"`` (default) or ``"rect"``.

    Returns:
        ``{name: {"freq_hz": f, "amplitude": A}}`` with ``A`` in the unit of ``x``.

    Raises:
        ValueError: As :func:`line_amplitude`; the message names the offending line.
    """
    if not isinstance(freqs, Mapping):
        raise ValueError(
            f"freqs must be a mapping of line name -> frequency (Hz); got {type(freqs).__name__}"
        )
    t_arr, dt = _uniform_time(t)
    x_arr = _signal_like_t(x, t_arr)
    return _line_amplitudes(t_arr, dt, x_arr, _window_weights(window, t_arr.size), freqs)


def _line_amplitudes(t: np.ndarray, dt: float, x: np.ndarray, w: np.ndarray,
                     freqs: Mapping[str, float], phases: dict[float, np.ndarray] | None = None,
                     ) -> dict[str, dict[str, float]]:
    """Core of :func:`line_amplitudes` on validated arrays and window weights."""
    out: dict[str, dict[str, float]] = {}
    for name, f in freqs.items():
        f_val = _as_finite_float(f, f"freqs[{name!r}]")
        amp = _line_amplitude_checked(t, dt, x, w, f_val, f"freqs[{name!r}]", phases)
        out[name] = {"freq_hz": f_val, "amplitude": amp}
    return out


def spectrum(
    t: npt.ArrayLike, x: npt.ArrayLike, window: str = "hann"
) -> tuple[np.ndarray, np.ndarray]:
    """One-sided amplitude spectrum (for plots).

    The spectrum is amplitude-corrected: a sinusoid of peak amplitude ``A`` whose frequency
    falls on a bin reads ``A`` at that bin, and the DC bin reads the mean. Use
    :func:`line_amplitude` for numbers at frequencies off the bin grid.

    Args:
        t: Sample times, shape ``(N,)``, s, uniformly spaced.
        x: Signal, shape ``(N,)``, any unit.
        window: ``"hann"`` (default) or ``"rect"``.

    Returns:
        ``(freqs_hz, amplitude)``, both shape ``(N // 2 + 1,)``: bin frequencies (Hz,
        spacing ``1 / (N dt)``) and peak amplitudes (unit of ``x``).

    Raises:
        ValueError: On empty / non-finite / non-uniform / mismatched input or an unknown
            window.
    """
    t_arr, dt = _uniform_time(t)
    x_arr = _signal_like_t(x, t_arr)
    n = t_arr.size
    w = _window_weights(window, n)
    amp = np.abs(np.fft.rfft(w * x_arr)) / np.sum(w)
    amp[1:] *= 2.0
    if n % 2 == 0:
        amp[-1] /= 2.0  # Nyquist bin has no negative-frequency twin
    return np.fft.rfftfreq(n, dt), amp


def characteristic_frequencies(
    speed_rpm: float, pole_pairs: int, z1: int, z2: int, z3: int
) -> dict[str, float]:
    """Characteristic excitation frequencies of the motor + two-stage gear drive.

    ``f_s = p n / 60`` (electrical), ``f_m1 = z1 n / 60`` (stage-1 mesh) and
    ``f_m2 = z3 (n z1 / z2) / 60`` (stage-2 mesh, intermediate shaft at ``n z1 / z2``), plus
    the harmonics 6 f_s, 12 f_s, 2 f_m1, 2 f_m2, 3 f_m2 (Table 8 of Cui et al. 2025).

    Args:
        speed_rpm: Motor speed ``n``, rpm, > 0.
        pole_pairs: Pole pairs ``p``, integer >= 1.
        z1: Teeth of the stage-1 pinion (motor shaft), integer >= 1.
        z2: Teeth of the stage-1 wheel, integer >= 1.
        z3: Teeth of the stage-2 pinion (intermediate shaft), integer >= 1.

    Returns:
        Frequencies in Hz under keys ``"f_s", "6f_s", "12f_s", "f_m1", "2f_m1", "f_m2",
        "2f_m2", "3f_m2"``.

    Raises:
        ValueError: If ``speed_rpm <= 0``/non-finite or a count is not an integer >= 1.
    """
    n = _positive_float(speed_rpm, "speed_rpm")
    p = _positive_int(pole_pairs, "pole_pairs")
    z1_i = _positive_int(z1, "z1")
    z2_i = _positive_int(z2, "z2")
    z3_i = _positive_int(z3, "z3")
    f_s = p * n / 60.0
    f_m1 = z1_i * n / 60.0
    f_m2 = z3_i * (n * z1_i / z2_i) / 60.0
    return {
        "f_s": f_s,
        "6f_s": 6.0 * f_s,
        "12f_s": 12.0 * f_s,
        "f_m1": f_m1,
        "2f_m1": 2.0 * f_m1,
        "f_m2": f_m2,
        "2f_m2": 2.0 * f_m2,
        "3f_m2": 3.0 * f_m2,
    }


#: Coarsest FFT bin of :func:`peak_frequencies` (zero padding below it), Hz.
PEAK_BIN_HZ = 0.1


def peak_frequencies(t: npt.ArrayLike, x: npt.ArrayLike, centres: Mapping[str, float],
                     rel: float = 0.03) -> dict[str, float]:
    """Frequency of the largest line of ``x`` within ``f0 (1 +- rel)`` of each centre, Hz.

    O(N log N) for all centres together: one Hann-windowed FFT, zero-padded to bins of at most
    :data:`PEAK_BIN_HZ`, its largest bin inside each band, refined by a parabola through the
    log amplitudes of that bin and its neighbours (the Hann main lobe is close to a Gaussian
    there; the error is below 1 % of a bin, 1 mHz).

    Args:
        t: Sample times, shape ``(N,)``, s, uniformly spaced.
        x: Signal, shape ``(N,)``, any unit.
        centres: Mapping name -> centre frequency f0, Hz, > 0; each band must hold an FFT bin
            below Nyquist.
        rel: Half-width of the bands relative to their centre, in (0, 1).

    Raises:
        ValueError: On bad input or a band without a bin.
    """
    t_arr, dt = _uniform_time(t)
    x_arr = _signal_like_t(x, t_arr)
    rel = _as_finite_float(rel, "rel")
    if not 0.0 < rel < 1.0:
        raise ValueError(f"rel must lie in (0, 1); got {rel}")
    n_min = max(t_arr.size, int(math.ceil(1.0 / (PEAK_BIN_HZ * dt))))
    n_fft = fft.next_fast_len(n_min) or n_min  # (typed Optional; never None for n_min > 0)
    amp = np.abs(np.fft.rfft(_window_weights("hann", t_arr.size) * (x_arr - np.mean(x_arr)),
                             n_fft))
    df = 1.0 / (n_fft * dt)
    out = {}
    for name, f0 in centres.items():
        f0 = _positive_float(f0, f"centres[{name!r}]")
        lo = max(1, int(math.ceil(f0 * (1.0 - rel) / df)))
        hi = min(amp.size - 2, int(math.floor(f0 * (1.0 + rel) / df)))
        if hi < lo:
            raise ValueError(f"the band {f0} Hz (1 +- {rel}) holds no FFT bin below Nyquist "
                             f"(record {t_arr.size * dt:.6g} s, Nyquist {0.5 / dt:.6g} Hz)")
        k = lo + int(np.argmax(amp[lo:hi + 1]))
        a, b, c = np.log(np.maximum(amp[k - 1:k + 2], np.finfo(float).tiny))
        den = a - 2.0 * b + c
        shift = 0.5 * (a - c) / den if den < 0.0 else 0.0
        out[name] = float((k + shift) * df)
    return out


def peak_frequency(t: npt.ArrayLike, x: npt.ArrayLike, f0: float, rel: float = 0.03) -> float:
    """Frequency of the largest line of ``x`` within ``f0 (1 +- rel)``, Hz; see
    :func:`peak_frequencies`.
    """
    return peak_frequencies(t, x, {"f0": f0}, rel)["f0"]


# --------------------------------------------------------------------------- summary


def scenario_lines(scenario: Scenario) -> dict[str, float]:
    """:func:`characteristic_frequencies` of a scenario's drive at its speed, Hz."""
    p = scenario.params()
    return characteristic_frequencies(scenario.speed_rpm, p.motor.pole_pairs, p.stage1.z_p,
                                      p.stage1.z_g, p.stage2.z_p)


#: Order of the Butterworth high-pass of :func:`harmonic_part` (applied forward and backward).
HIGHPASS_ORDER = 2


def harmonic_part(x: npt.ArrayLike, f_e: float, fs: float, axis: int = 0) -> np.ndarray:
    """Harmonic part of ``x``: zero-phase Butterworth high-pass at ``f_e / 2``.

    ``scipy.signal.sosfiltfilt`` of a :data:`HIGHPASS_ORDER`-order Butterworth: keeps the
    electrical lines (f_s and up, 6 % off the f_s amplitude) and removes a load change and the
    slow drivetrain modes, without a phase shift.

    Args:
        x: Signal(s), time along ``axis``, any unit.
        f_e: Electrical frequency, Hz, > 0.
        fs: Sample rate, Hz, > f_e.
        axis: Time axis.
    """
    f_e = _positive_float(f_e, "f_e")
    fs = _positive_float(fs, "fs")
    if not f_e < fs:
        raise ValueError(f"f_e must be below the sample rate fs = {fs} Hz; got {f_e}")
    sos = signal.butter(HIGHPASS_ORDER, 0.5 * f_e, btype="highpass", fs=fs, output="sos")
    return signal.sosfiltfilt(sos, np.asarray(x, dtype=float), axis=axis)


@dataclass(frozen=True)
class Window:
    """The part of a run that :func:`summarise` measures.

    Attributes:
        start: Window start, s of record time (= scenario time); the window holds the whole
            electrical periods from the first sample at or after it.
        end: Window end (exclusive), s; None: the end of the records.
        highpass: Measure the harmonic part (:func:`harmonic_part`, over the whole record) of
            the torque, the mesh and bearing forces and the currents; means stay raw. For
            transients whose load change would otherwise dominate peak-to-peak values.
    """

    start: float
    end: float | None = None
    highpass: bool = False


# (summary key, record column) of the scalar signals summarised with mean / p-p / AC RMS
_STAT_COLS = (("F_mesh1", L.R_FM1), ("F_mesh2", L.R_FM2), ("i_d", L.R_ID), ("i_q", L.R_IQ))
_HIGHPASS_COLS = (L.R_TE, L.R_FM1, L.R_FM2, *range(L.R_FB0, L.R_FB0 + 9), L.R_ID, L.R_IQ)
_ACC_NAMES = ("m", "1", "2", "3", "4")
_CURRENT_LINES = ("f_s", "6f_s", "12f_s")


def summarise(records: npt.ArrayLike, scenario: Scenario, window: Window) -> dict[str, Any]:
    """The summary of a run: every figure the project reports, from the records alone.

    Args:
        records: Per-period records, shape ``(N, layout.N_REC)`` (columns ``layout.R_*``, SI),
            uniformly sampled in time.
        scenario: The run's scenario: electrical frequency (pole pairs x speed), gear teeth
            (the line frequencies), load torque and load steps.
        window: What to measure (:class:`Window`).

    Returns:
        A dict (all floats unless noted; units of the signals):

        * ``window_s`` ``[t0, t1]`` s, ``n_electrical_periods`` (int), ``highpass`` (bool);
        * ``Te_mean`` (raw), ``Te_pp``, ``Te_ac_rms``, ``Te_mean_error`` (mean minus the
          scenario's torque) N·m; ``lines`` ``{name: {"freq_hz", "amplitude"}}`` of Te at the
          :func:`characteristic_frequencies`;
        * ``F_mesh1_mean`` / ``_pp`` / ``_ac_rms``, the same for ``F_mesh2`` (N), ``i_d``,
          ``i_q`` (A); ``i_d_lines``, ``i_q_lines`` (f_s, 6 f_s, 12 f_s); ``i_d_peak``
          (max abs), ``i_q_peak`` (max) A, raw;
        * ``F_bearing`` ``{"shaft{1,2,3}_{x,y,z}": {"mean", "pp", "ac_rms"}}`` N;
        * ``acc_ac_rms`` ``{m, 1, 2, 3, 4}`` rad/s², ``speed_dip_rpm`` (reference minus the
          lowest speed), ``contact_loss_substeps`` (int), ``comp_rms_V`` (RMS of the d-q
          compensation voltage);
        * with ``window.highpass``: ``i_d_harmonic_peak``, ``i_q_harmonic_peak`` (max abs of
          the harmonic part) and, for a scenario with load steps, ``i_q_overshoot`` (``i_q_peak``
          minus the mean i_q over the last half of the first load step).

    Raises:
        ValueError: Records not of shape (N, N_REC), non-finite or non-uniform, or a window
            outside them (see :func:`whole_period_window`).
    """
    rec = _as_finite_array(records, "records", ndim=2)
    if rec.shape[1] != L.N_REC:
        raise ValueError(f"records must have {L.N_REC} columns (layout.R_*); got shape "
                         f"{rec.shape}")
    if not isinstance(window, Window):
        raise ValueError(f"window must be a metrics.Window; got {type(window).__name__}")
    lines = scenario_lines(scenario)
    f_e = lines["f_s"]
    t = rec[:, L.R_T]
    sl = whole_period_window(t, f_e, t_start=window.start, t_end=window.end)
    dt = float(t[1] - t[0])
    # one signal per contiguous row (reductions over strided columns are several times slower)
    raw = np.ascontiguousarray(rec[sl].T)
    if window.highpass:
        cols = list(_HIGHPASS_COLS)
        w = raw.copy()
        w[cols] = harmonic_part(rec[:, cols].T, f_e, 1.0 / dt, axis=1)[:, sl]
    else:
        w = raw
    # the records are validated once above; the cores below skip the per-call checks
    tw = raw[L.R_T]
    hann = _window_weights("hann", tw.size)
    phases: dict[float, np.ndarray] = {}  # the Te and current lines share frequencies
    stats = _mean_pp_acrms

    def amplitudes(x: np.ndarray, names) -> dict[str, dict[str, float]]:
        return _line_amplitudes(tw, dt, x, hann, {n: lines[n] for n in names}, phases)

    te_mean = float(np.mean(raw[L.R_TE]))
    _, te_pp, te_ac = stats(w[L.R_TE])
    out: dict[str, Any] = {
        "window_s": [float(tw[0]), float(tw[-1] + dt)],
        "n_electrical_periods": int(round(tw.size * dt * f_e)),
        "highpass": bool(window.highpass),
        "Te_mean": te_mean, "Te_pp": te_pp, "Te_ac_rms": te_ac,
        "Te_mean_error": te_mean - scenario.torque_nm,
        "lines": amplitudes(w[L.R_TE], lines),
    }
    for key, col in _STAT_COLS:
        _, pp, ac = stats(w[col])
        out[f"{key}_mean"], out[f"{key}_pp"], out[f"{key}_ac_rms"] = \
            float(np.mean(raw[col])), pp, ac
    for key, col in (("i_d", L.R_ID), ("i_q", L.R_IQ)):
        out[f"{key}_lines"] = amplitudes(w[col], _CURRENT_LINES)
    out["i_d_peak"] = float(np.max(np.abs(raw[L.R_ID])))
    out["i_q_peak"] = float(np.max(raw[L.R_IQ]))
    out["F_bearing"] = {}
    for s in range(3):
        for j, d in enumerate("xyz"):
            col = L.R_FB0 + 3 * s + j
            _, pp, ac = stats(w[col])
            out["F_bearing"][f"shaft{s + 1}_{d}"] = {"mean": float(np.mean(raw[col])),
                                                    "pp": pp, "ac_rms": ac}
    out["acc_ac_rms"] = {n: float(np.std(raw[L.R_ACC0 + j])) for j, n in enumerate(_ACC_NAMES)}
    out["speed_dip_rpm"] = float(scenario.speed_rpm - np.min(raw[L.R_SPEED]) * 30.0 / math.pi)
    out["contact_loss_substeps"] = int(np.sum(raw[L.R_CONTACT_LOSS]))
    out["comp_rms_V"] = float(np.sqrt(np.mean(raw[L.R_COMP_D] ** 2 + raw[L.R_COMP_Q] ** 2)))
    if window.highpass:
        out["i_d_harmonic_peak"] = float(np.max(np.abs(w[L.R_ID])))
        out["i_q_harmonic_peak"] = float(np.max(np.abs(w[L.R_IQ])))
        if scenario.load_steps:
            step = scenario.load_steps[0]
            tol = _COUNT_TOL * dt
            m = (t >= step.t_start + 0.5 * step.duration - tol) & \
                (t < step.t_start + step.duration - tol)
            if np.any(m):
                out["i_q_overshoot"] = out["i_q_peak"] - float(np.mean(rec[m, L.R_IQ]))
    return out
