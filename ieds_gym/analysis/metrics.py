"""Signal metrics for the IEDS benchmark (pure numpy, SI units).

Every function here takes physical signals (seconds, newton-metres, newtons, ...) and
returns physical quantities in the same units. Nothing depends on the rest of the package.

Measurement hygiene (docs/MODEL.md §5):

* Means, peak-to-peak and AC RMS are taken over a whole number of electrical periods
  (15 ms at 1000 rpm); use :func:`whole_period_window` to pick the samples.
* Peak-to-peak values are only comparable over equal window lengths.
* Line amplitudes are read with a windowed DFT evaluated at the exact line frequency
  (:func:`line_amplitude`), not by picking the nearest FFT bin.

All functions validate their inputs and raise :class:`ValueError` with a message that names
the argument, the offending value and the allowed range; none returns NaN silently.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "WINDOWS",
    "characteristic_frequencies",
    "force_stats",
    "line_amplitude",
    "line_amplitudes",
    "mean_pp_acrms",
    "reduction_pct",
    "ripple_summary",
    "rmse",
    "rmse_per_channel",
    "spectrum",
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
        # Periodic Hann: exact zero leakage between lines whose periods fit the window.
        return 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n)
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
    mean = np.mean(arr, axis=axis)
    pp = np.ptp(arr, axis=axis)
    ac_rms = np.sqrt(np.mean((arr - np.expand_dims(mean, axis)) ** 2, axis=axis))
    if np.ndim(mean) == 0:
        return float(mean), float(pp), float(ac_rms)
    return mean, pp, ac_rms


def force_stats(F: npt.ArrayLike) -> dict[str, float]:
    """Mean, peak-to-peak and AC RMS of a 1-D force signal.

    Args:
        F: Force samples, shape ``(N,)``, N (pass a whole-period window).

    Returns:
        ``{"mean": ..., "pp": ..., "ac_rms": ...}`` in N.

    Raises:
        ValueError: If ``F`` is not 1-D, empty or non-finite.
    """
    arr = _as_finite_array(F, "F", ndim=1)
    mean, pp, ac_rms = mean_pp_acrms(arr)
    return {"mean": float(mean), "pp": float(pp), "ac_rms": float(ac_rms)}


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


def rmse_per_channel(a: npt.ArrayLike, b: npt.ArrayLike, axis: int = 0) -> np.ndarray:
    """Root-mean-square of ``a - b`` along ``axis``, one value per remaining channel.

    Args:
        a: Array, e.g. shape ``(n, c)`` with time along ``axis``, any unit.
        b: Array of the same shape and unit as ``a``.
        axis: Axis to reduce (the sample axis).

    Returns:
        Array of ``a``'s shape with ``axis`` removed (0-d for 1-D inputs), same unit.

    Raises:
        ValueError: If the shapes differ, either array is empty or non-finite, or ``axis`` is
            out of range.
    """
    a_arr, b_arr = _matched_pair(a, b)
    if a_arr.ndim == 0 or not -a_arr.ndim <= axis < a_arr.ndim:
        raise ValueError(
            f"axis must lie in [{-a_arr.ndim}, {a_arr.ndim - 1}] for arrays of shape "
            f"{a_arr.shape}; got {axis}"
        )
    return np.sqrt(np.mean((a_arr - b_arr) ** 2, axis=axis))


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


def _line_amplitude_checked(
    t: np.ndarray, dt: float, x: np.ndarray, w: np.ndarray, freq_hz: float, name: str
) -> float:
    """Core of :func:`line_amplitude` on already validated arrays."""
    f = _as_finite_float(freq_hz, name)
    duration = t.size * dt
    f_min = 1.0 / duration
    f_max = 0.5 / dt
    if not (f_min * (1.0 - _COUNT_TOL) <= f <= f_max * (1.0 + _COUNT_TOL)):
        raise ValueError(
            f"{name} must lie in [1/(N dt), 1/(2 dt)] = [{f_min:.6g}, {f_max:.6g}] Hz "
            f"(>= one period in the {duration:.6g} s record, <= Nyquist); got {f}"
        )
    phase = np.exp(-2j * np.pi * f * (t - t[0]))
    acc = np.sum(w * (x - np.mean(x)) * phase)
    return float(2.0 * np.abs(acc) / np.sum(w))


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
    w = _window_weights(window, t_arr.size)
    out: dict[str, dict[str, float]] = {}
    for name, f in freqs.items():
        f_val = _as_finite_float(f, f"freqs[{name!r}]")
        amp = _line_amplitude_checked(t_arr, dt, x_arr, w, f_val, f"freqs[{name!r}]")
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


# ------------------------------------------------------------------------ torque ripple


def ripple_summary(
    t: npt.ArrayLike,
    Te: npt.ArrayLike,
    f_e: float,
    lines: Mapping[str, float] | None = None,
    t_start: float | None = None,
) -> dict[str, Any]:
    """Torque-ripple summary over the whole electrical periods starting at ``t_start``.

    Args:
        t: Sample times, shape ``(N,)``, s, uniformly spaced.
        Te: Electromagnetic torque, shape ``(N,)``, N*m.
        f_e: Electrical frequency (``f_s``), Hz, > 0.
        lines: Optional mapping line name -> frequency (Hz) to read with
            :func:`line_amplitudes` (Hann window) inside the same window.
        t_start: Window start, s (default ``t[0]``), e.g. after the start-up transient.

    Returns:
        ``{"Te_mean", "Te_pp", "Te_ac_rms"}`` (N*m, floats), ``"lines"`` (the
        :func:`line_amplitudes` dict, empty if ``lines`` is None) and the window used:
        ``"window_s"`` (duration, s) and ``"n_periods"`` (whole electrical periods).

    Raises:
        ValueError: On bad input, see :func:`whole_period_window` and
            :func:`line_amplitude`.
    """
    t_arr, dt = _uniform_time(t)
    te_arr = _signal_like_t(Te, t_arr, "Te")
    f_e = _positive_float(f_e, "f_e")
    sl = whole_period_window(t_arr, f_e, t_start=t_start)
    t_w, te_w = t_arr[sl], te_arr[sl]
    mean, pp, ac_rms = mean_pp_acrms(te_w)
    window_s = te_w.size * dt
    line_dict = {} if lines is None else line_amplitudes(t_w, te_w, lines)
    return {
        "Te_mean": float(mean),
        "Te_pp": float(pp),
        "Te_ac_rms": float(ac_rms),
        "lines": line_dict,
        "window_s": window_s,
        "n_periods": int(round(window_s * f_e)),
    }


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
