"""Numerical building blocks of the harmonic current controller (HCC), Cui et al. 2025, Sec. 4.1.

Contents:

* QPMR resonant term with delay-compensating phase lead (eq. 24, docs/MODEL.md §7), discretised
  by Tustin with pre-warping at the resonance, in two forms: :func:`resonant_coeffs` (the lead
  from a ``-w0 sin(phi)`` numerator term, docs/MODEL.md §7's form) and
  :func:`resonant_coeffs_zero_dc` (the lead from an ``s^2`` term, zero DC gain). Each is a
  biquad in direct form II transposed, recomputed every sample because the resonance follows
  the measured electrical speed.
* Improved-averaging harmonic current observer (eq. 25-27): a moving average over one electrical
  period ``T = 60 / (P_n n)``, computed with a circular buffer and a running sum.
* Discrete PI with output clamp and anti-windup (also with a leaky integrator), and the fuzzy-PI
  blend ``eta = exp(-K |E|)`` (eq. 30-31). The fuzzy controller itself is in :mod:`baselines.fuzzy`.

The kernels are hand-written numba ``@njit(cache=True)`` functions over float64 scalars and
arrays (no scipy.signal or similar) because they run every control sample inside the
numba-compiled simulation loop. State lives in small caller-owned float64 arrays that are updated
in place, so the kernels allocate nothing. SI units: rad/s, s, A, V.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "OBSERVER_CAPACITY",
    "OBSERVER_STATE_SIZE",
    "RESONANCE_THETA_MAX",
    "TS",
    "biquad_step",
    "blend",
    "blend_eta",
    "make_observer",
    "observer_reset",
    "observer_step",
    "observer_window",
    "pi_step_leaky",
    "resonance_in_range",
    "resonant_coeffs",
    "resonant_coeffs_zero_dc",
]

#: Control sample time [s] (10 kHz FOC).
TS = 1e-4

# --------------------------------------------------------------------------------------------
# QPMR resonant term
# --------------------------------------------------------------------------------------------

#: Largest pre-warping half-angle ``w0 Ts / 2`` [rad] accepted by :func:`resonant_coeffs`:
#: 0.9 * pi/2, i.e. a resonance at up to 90 % of the Nyquist frequency (4.5 kHz at 10 kHz).
#: Closer to Nyquist, ``tan`` diverges and the poles approach ``z = -1``.
RESONANCE_THETA_MAX = 0.45 * math.pi
_THETA_MIN = 1e-9  # below this, w0/tan(w0 Ts/2) is replaced by its limit 2/Ts


@njit(cache=True)
def resonant_coeffs(
    h_we: float, w_c: float, k_r: float, phi: float, ts: float, out: np.ndarray
) -> None:
    """Biquad coefficients of one QPMR resonant term with phase lead.

    The continuous term (eq. 24 with the phase lead of docs/MODEL.md §7) is::

        G_h(s) = 2 K_R w_c (s cos(phi) - w0 sin(phi)) / (s^2 + 2 w_c s + w0^2),  w0 = h w_e

    so that ``G_h(j w0) = K_R exp(j phi)``. It is discretised by Tustin with pre-warping at the
    resonance, ``s -> c (z - 1)/(z + 1)`` with ``c = w0 / tan(w0 Ts / 2)``, which maps ``j w0``
    exactly onto ``exp(j w0 Ts)``. Gain, phase and peak frequency at the resonance are therefore
    preserved.

    Guards: ``w0 = |h_we|``, since a negative electrical speed gives the same real resonance. If
    ``w0 Ts/2 < 1e-9`` (``w0 < 2e-5 rad/s`` at 10 kHz), ``w0`` is taken as 0. The pole-zero pair
    at ``s = 0`` then cancels analytically, and the remaining first-order low-pass
    ``2 K_R w_c cos(phi) / (s + 2 w_c)`` is discretised with plain Tustin (``c = 2/Ts``, the
    limit of the pre-warped constant), with ``b2 = a2 = 0``. If ``w0 Ts/2`` exceeds
    :data:`RESONANCE_THETA_MAX`, ``w0`` is *clamped* to ``2 RESONANCE_THETA_MAX / Ts``, so the
    term then resonates at that frequency and not at the harmonic. Callers that need to know can
    check with :func:`resonance_in_range`.

    Low-speed caution: for ``phi != 0`` the DC gain is ``G(0) = -2 K_R w_c sin(phi) / w0``,
    which grows without bound as ``w0 -> 0`` (and has the opposite sign to ``K_R``). Near
    standstill the term is no longer a narrow resonance. Callers should fade out or disable the
    resonant terms below some speed, e.g. while ``w0`` is not well above ``w_c``. At exactly
    ``w0 = 0`` the ``sin(phi)`` term vanishes, so the response is discontinuous there.

    Args:
        h_we: Resonant frequency ``h * w_e`` [rad/s] (harmonic order times electrical speed).
        w_c: Bandwidth (cut-off) ``w_c`` [rad/s], > 0 for a stable term.
        k_r: Resonant gain ``K_R`` [V/A], the gain at resonance.
        phi: Phase lead ``phi_h`` at the resonance [rad].
        ts: Sample time [s].
        out: Float64 array of length >= 5. Receives ``(b0, b1, b2, a1, a2)`` of
            ``H(z) = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)``.
    """
    w0 = abs(h_we)
    theta = 0.5 * w0 * ts
    if theta > RESONANCE_THETA_MAX:
        theta = RESONANCE_THETA_MAX
        w0 = 2.0 * theta / ts
    if theta < _THETA_MIN:
        # w0 ~ 0: G(s) = 2 K_R w_c cos(phi) s / (s (s + 2 w_c)). Cancel the s = 0 pole-zero pair
        # analytically (left in the biquad it would be a marginal, drifting mode at z = 1) and
        # discretise the first-order rest with plain Tustin, s -> (2/Ts)(z - 1)/(z + 1).
        c = 2.0 / ts
        g = 2.0 * k_r * w_c * math.cos(phi)
        a0 = c + 2.0 * w_c
        out[0] = g / a0
        out[1] = g / a0
        out[2] = 0.0
        out[3] = (2.0 * w_c - c) / a0
        out[4] = 0.0
        return
    c = w0 / math.tan(theta)
    n1 = 2.0 * k_r * w_c * math.cos(phi)  # numerator  n1 s + n0
    n0 = -2.0 * k_r * w_c * w0 * math.sin(phi)
    d1 = 2.0 * w_c  # denominator s^2 + d1 s + d0
    d0 = w0 * w0
    c2 = c * c
    a0 = c2 + d1 * c + d0
    out[0] = (n1 * c + n0) / a0
    out[1] = 2.0 * n0 / a0
    out[2] = (n0 - n1 * c) / a0
    out[3] = 2.0 * (d0 - c2) / a0
    out[4] = (c2 - d1 * c + d0) / a0


@njit(cache=True)
def resonant_coeffs_zero_dc(
    h_we: float, w_c: float, k_r: float, phi: float, ts: float, out: np.ndarray
) -> None:
    """Biquad coefficients of a resonant term with phase lead and *zero* DC gain.

    The lead of :func:`resonant_coeffs` comes from the numerator term ``-w0 sin(phi)``, which
    leaks a gain of ``-2 K_R w_c sin(phi) / w0`` to low frequencies. In a current loop that is a
    negative proportional gain at DC and at the fundamental (for the paper drive with
    ``K_R = 4 V/A`` at the 6th and 12th about -0.05 V/A, a third of the current PI's own
    ``K_p``). It weakens the loop against 1st-order disturbances, and the f_s current grows.
    Here the lead comes from an ``s^2`` term instead::

        G_h(s) = 2 K_R w_c (s cos(phi) + (s^2 / w0) sin(phi)) / (s^2 + 2 w_c s + w0^2)

    so that ``G_h(j w0) = K_R exp(j phi)`` as before, ``G_h(0) = 0``, and the leak goes to high
    frequencies instead: ``G_h(inf) = 2 K_R w_c sin(phi) / w0`` (+0.03 V/A at the 6th,
    +0.016 V/A at the 12th of Condition 1; it grows as ``1/w0`` at low speed, so fade the term
    out near standstill). Tustin with pre-warping at ``w0``, as :func:`resonant_coeffs`,
    including its clamp near Nyquist. For ``w0 Ts / 2 < 1e-9`` the term is set to zero
    (``b = a1 = a2 = 0``: the lead's ``1/w0`` factor has no limit there).

    Args:
        h_we: Resonant frequency ``h * w_e`` [rad/s].
        w_c: Bandwidth ``w_c`` [rad/s], > 0.
        k_r: Resonant gain ``K_R`` [V/A].
        phi: Phase lead at the resonance [rad].
        ts: Sample time [s].
        out: Float64 array of length >= 5, receives ``(b0, b1, b2, a1, a2)``.
    """
    w0 = abs(h_we)
    theta = 0.5 * w0 * ts
    if theta > RESONANCE_THETA_MAX:
        theta = RESONANCE_THETA_MAX
        w0 = 2.0 * theta / ts
    if theta < _THETA_MIN:
        for k in range(5):
            out[k] = 0.0
        return
    c = w0 / math.tan(theta)
    n2 = 2.0 * k_r * w_c * math.sin(phi) / w0  # numerator n2 s^2 + n1 s
    n1 = 2.0 * k_r * w_c * math.cos(phi)
    d1 = 2.0 * w_c
    d0 = w0 * w0
    c2 = c * c
    a0 = c2 + d1 * c + d0
    out[0] = (n2 * c2 + n1 * c) / a0
    out[1] = -2.0 * n2 * c2 / a0
    out[2] = (n2 * c2 - n1 * c) / a0
    out[3] = 2.0 * (d0 - c2) / a0
    out[4] = (c2 - d1 * c + d0) / a0


def resonance_in_range(h_we: float, ts: float = TS) -> bool:
    """Return whether :func:`resonant_coeffs` represents ``h_we`` without clamping (Python side).

    Args:
        h_we: Resonant frequency [rad/s].
        ts: Sample time [s].

    Returns:
        True if ``|h_we| ts / 2 <= RESONANCE_THETA_MAX``.
    """
    return 0.5 * abs(h_we) * ts <= RESONANCE_THETA_MAX


@njit(cache=True)
def biquad_step(x: float, coeffs: np.ndarray, z: np.ndarray) -> float:
    """One sample of a biquad in direct form II transposed.

    ``y = b0 x + z0``, ``z0 <- b1 x - a1 y + z1``, ``z1 <- b2 x - a2 y``. The coefficients may
    change between calls (speed-tracking resonance); the transposed form keeps that smooth.

    Args:
        x: Input sample (for a resonant term: the current error [A]).
        coeffs: ``(b0, b1, b2, a1, a2)``, e.g. from :func:`resonant_coeffs`.
        z: Float64 state array of length 2, updated in place (zeros at reset).

    Returns:
        Output sample (for a resonant term: voltage [V]).
    """
    y = coeffs[0] * x + z[0]
    z[0] = coeffs[1] * x - coeffs[3] * y + z[1]
    z[1] = coeffs[2] * x - coeffs[4] * y
    return y


# --------------------------------------------------------------------------------------------
# Improved-averaging harmonic observer (eq. 25-27)
# --------------------------------------------------------------------------------------------

#: Default ring-buffer capacity [samples]: 0.5 s at 10 kHz. This is one electrical period down to
#: ``60 / (P_n * 0.5 s) = 30 rpm`` with the motor's P_n = 4 pole pairs. Below that the window is
#: capped at the capacity and no longer spans a full period.
OBSERVER_CAPACITY = 5000
#: Length of the observer state array; layout in :func:`observer_step`.
OBSERVER_STATE_SIZE = 4


@njit(cache=True)
def observer_window(speed_rpm: float, pole_pairs: float, ts: float, capacity: int) -> int:
    """Window length N = round(T / Ts) for one electrical period ``T = 60 / (P_n n)`` (eq. 26).

    Args:
        speed_rpm: Mechanical speed n [rpm]; the sign is ignored.
        pole_pairs: Pole pairs P_n.
        ts: Sample time [s].
        capacity: Ring-buffer capacity; the result is clamped to ``[1, capacity]``.

    Returns:
        Window length in samples. Returns ``capacity`` at standstill.
    """
    n = abs(speed_rpm)
    if n * pole_pairs <= 0.0:
        return capacity
    t_period = 60.0 / (pole_pairs * n)
    n_win = t_period / ts
    if n_win >= capacity:
        return capacity
    k = int(round(n_win))
    if k < 1:
        return 1
    return k


@njit(cache=True)
def observer_reset(buf: np.ndarray, state: np.ndarray) -> None:
    """Zero the observer's ring buffer and state.

    Args:
        buf: Ring buffer (float64, length = capacity).
        state: Observer state (float64, length :data:`OBSERVER_STATE_SIZE`).
    """
    buf[:] = 0.0
    state[:] = 0.0


def make_observer(capacity: int = OBSERVER_CAPACITY) -> tuple[np.ndarray, np.ndarray]:
    """Allocate a zeroed observer (Python side): ``(buf, state)`` for :func:`observer_step`.

    Args:
        capacity: Ring-buffer length in samples (the longest window).

    Returns:
        ``buf`` of shape ``(capacity,)`` and ``state`` of shape ``(OBSERVER_STATE_SIZE,)``.
    """
    if capacity < 1:
        raise ValueError("capacity must be >= 1")
    return np.zeros(capacity), np.zeros(OBSERVER_STATE_SIZE)


@njit(cache=True)
def _window_sum(buf: np.ndarray, newest: int, m: int) -> float:
    cap = buf.shape[0]
    s = 0.0
    j = newest
    for _ in range(m):
        s += buf[j]
        j -= 1
        if j < 0:
            j += cap
    return s


@njit(cache=True)
def observer_step(x: float, n_win: int, buf: np.ndarray, state: np.ndarray) -> tuple[float, float]:
    """One sample of the improved-averaging harmonic observer (eq. 25-27).

    ``i_bar = (1/T) * integral over [t-T, t] of i dt`` (eq. 25) is computed as the mean of the
    last ``N = n_win`` samples, and ``i_hat = i - i_bar`` (eq. 27). The ring buffer keeps the last
    ``capacity`` raw samples, so the window can change with speed. A running sum is updated
    incrementally (add the new sample, drop the one leaving the window). It is recomputed
    exactly, in O(N), whenever ``n_win`` changes and whenever the write index wraps, so float
    drift cannot build up. Before ``n_win`` samples have been seen, the mean is over the samples
    seen so far.

    State layout (float64 array, length :data:`OBSERVER_STATE_SIZE`; zeros = reset):

    * ``state[0]``: running sum of the samples in the current window [input unit];
    * ``state[1]``: write index of the next sample in ``buf`` (integer-valued);
    * ``state[2]``: number of valid samples in ``buf``, saturating at the capacity;
    * ``state[3]``: window length used at the previous step (0 after a reset).

    Args:
        x: New sample (one axis current, e.g. i_d [A]).
        n_win: Window length in samples, e.g. from :func:`observer_window`; clamped to
            ``[1, capacity]``.
        buf: Ring buffer, float64, length = capacity (the longest supported window).
        state: Observer state, updated in place.

    Returns:
        ``(mean, harmonic)``: the fundamental (average) component ``i_bar`` and the harmonic
        content ``i_hat = x - i_bar``.
    """
    cap = buf.shape[0]
    n = n_win
    if n > cap:
        n = cap
    if n < 1:
        n = 1
    s = state[0]
    idx = int(state[1])
    count = int(state[2])
    prev = int(state[3])
    if n == prev and count >= n:  # full window: drop the sample that leaves it
        j = idx - n
        if j < 0:
            j += cap
        s -= buf[j]
    buf[idx] = x
    s += x
    newest = idx
    idx += 1
    if idx >= cap:
        idx = 0
    if count < cap:
        count += 1
    m = n if n < count else count
    if n != prev or idx == 0:  # window changed or buffer wrapped: exact recompute
        s = _window_sum(buf, newest, m)
    state[0] = s
    state[1] = idx
    state[2] = count
    state[3] = n
    mean = s / m
    return mean, x - mean


# --------------------------------------------------------------------------------------------
# PI and fuzzy-PI blend (eq. 30-31)
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def pi_step_leaky(
    e: float, kp: float, ki: float, leak: float, ts: float, u_min: float, u_max: float,
    state: np.ndarray,
) -> float:
    """Discrete PI with a forward-Euler leaky integrator, output clamp and integrator-clamp
    anti-windup.

    ``u_k = clip(kp e_k + I_k, u_min, u_max)``, then
    ``I_{k+1} = clip((1 - leak Ts) I_k + ki Ts e_k, u_min, u_max)``: the output uses the
    integrator state before this sample's update, and the integrator is clamped to the output
    range, so it cannot wind up beyond what the output can deliver.

    For a PI on a signal without DC (the FFHC's harmonic current), the integrator's DC is an
    unobservable mode: nothing pulls it back, so start-up transients leave it anywhere up to
    the clamp, eating the compensation's voltage range. The leak (a pole at ``-leak`` rad/s
    instead of 0) lets that DC decay with time constant ``1/leak``; ``leak = 0`` is the plain
    PI.

    Args:
        e: Error [A].
        kp: Proportional gain [V/A].
        ki: Integral gain [V/(A s)].
        leak: Leak rate [1/s], ``0 <= leak < 1/ts``.
        ts: Sample time [s].
        u_min: Lower output limit [V].
        u_max: Upper output limit [V].
        state: Float64 array of length >= 1; ``state[0]`` is the integrator I [V].

    Returns:
        Output voltage [V].
    """
    integ = state[0]
    u = kp * e + integ
    if u > u_max:
        u = u_max
    elif u < u_min:
        u = u_min
    integ = (1.0 - leak * ts) * integ + ki * ts * e
    if integ > u_max:
        integ = u_max
    elif integ < u_min:
        integ = u_min
    state[0] = integ
    return u


@njit(cache=True)
def blend_eta(e: float, k: float) -> float:
    """Adaptive weight ``eta = exp(-K |E|)`` (eq. 30), in ``(0, 1]``.

    Args:
        e: Harmonic current error E [A].
        k: Positive constant K [1/A] (paper: 0.9 for d, 1.26 for q).

    Returns:
        ``eta``. It is 1 (pure PI) at E = 0 and tends to 0 (pure fuzzy) for large |E|.
    """
    return math.exp(-k * abs(e))


@njit(cache=True)
def blend(u_pi: float, u_fuzzy: float, e: float, k: float) -> float:
    """Fuzzy-PI composite output ``dU = eta U_PI + (1 - eta) U_fuzzy`` (eq. 31).

    Args:
        u_pi: PI output [V].
        u_fuzzy: Fuzzy output [V], already in the negative-feedback sign.
        e: Harmonic current error E [A].
        k: Positive constant K [1/A] of eq. 30.

    Returns:
        Compensation voltage [V].
    """
    eta = blend_eta(e, k)
    return eta * u_pi + (1.0 - eta) * u_fuzzy
