"""The batched numba kernel behind every baseline policy: observation in, normalised action out.

One call steps all environments of a batch (:func:`hcc_predict_batch`): it decodes the
observation with the public scales of :mod:`ieds_gym.tasks` (passed in as arrays, so the
compiled cache never holds stale constants), runs the enabled parts of the harmonic current
controller on each lane and writes ``comp / max_voltage`` clipped to ``[-1, 1]``. Controller
memory (resonant filters, observer ring buffers, PI integrators) lives in the caller's
``state`` array, one row per environment, and is zeroed on ``episode_start``.

Per lane and control period (Cui 2025 Sec. 4.1, docs/MODEL.md §7):

* QPMR (eq. 24 with phase lead): for each harmonic ``h``, a resonant term at ``h |w_e|`` on the
  current error ``i_ref - i_meas`` of each axis, coefficients recomputed every sample
  (:func:`baselines.hcc_kernels.resonant_coeffs`, Tustin pre-warped at ``T_s``); the lead is
  ``-arg`` of the tabulated path response (:func:`baselines.loop_model.lead_tables`) at the
  present ``(w_e, |i_q,ref|)``. Terms beyond 95 % of Nyquist are off; all fade in between two
  low electrical frequencies.
* FFHC (eq. 25-31): improved-averaging observer over one electrical period on each measured
  axis current, ``E = -i_hat``, ``E_c`` its backward difference, PI and Table-9 fuzzy, blend
  ``eta = exp(-K |E|)``.
* speed-resonant: observer on the measured speed, resonant term at ``h |w_e|`` on
  ``-(omega_m - mean)``, gain ``loop_gain / |H|`` and lead ``-arg H`` from the speed-path row
  of the table, added to the q output.

Layout constants (``G_*`` config indices, ``S_*`` state offsets) are module-level integers, so
they are compile-time constants in the kernels.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .fuzzy import fuzzy_compensation
from .hcc_kernels import (
    RESONANCE_THETA_MAX,
    biquad_step,
    blend,
    observer_step,
    observer_window,
    pi_step_leaky,
    resonant_coeffs,
    resonant_coeffs_zero_dc,
)

__all__ = ["MAX_HARMONICS", "N_CFG", "hcc_lane_step", "hcc_predict_batch", "hcc_reset_lane",
           "state_size"]

#: Most current-loop resonant orders one controller can carry.
MAX_HARMONICS = 4
#: Resonances above this fraction of Nyquist are switched off (the tables stop there too).
NYQUIST_FRACTION = 0.95

# ----------------------------------------------------------------- config vector (G) ---
G_PP = 0  # pole pairs
G_TS = 1  # control period, s
G_VMAX = 2  # max_voltage, V (action scale)
G_CAP = 3  # observer ring-buffer capacity, samples
G_NH = 4  # number of QPMR harmonics
G_H0 = 5  # harmonic orders (MAX_HARMONICS entries)
G_QPMR_ON = 9
G_KR_D, G_KR_Q = 10, 11  # V/A
G_WC = 12  # rad/s
G_LEAD_ON = 13
G_FADE_LO, G_FADE_HI = 14, 15  # electrical rad/s
G_FF_ON = 16
G_FF_KPD, G_FF_KPQ, G_FF_KID, G_FF_KIQ = 17, 18, 19, 20
G_FF_KBD, G_FF_KBQ = 21, 22  # blend K, 1/A
G_FF_EMAX, G_FF_ECMAX, G_FF_UMAX = 23, 24, 25
G_FF_FZ = 26  # fuzzy output scale (1 = paper)
G_SR_ON = 27
G_SR_GAIN, G_SR_WC, G_SR_H = 28, 29, 30
G_SR_FADE_LO, G_SR_FADE_HI = 31, 32
G_TW_MAX, G_TN_W, G_TI0, G_TU_MAX, G_TN_I = 33, 34, 35, 36, 37  # table grid
G_QPMR_FORM = 38  # 0: lead from -w0 sin(phi) (docs/MODEL.md §7), 1: zero-DC form (s^2 sin(phi)/w0)
G_FF_MODE = 39  # 0: fuzzy-PI blend (eq. 30-31), 1: PI alone (eta = 1), 2: fuzzy alone (eta = 0)
G_FF_LEAK = 40  # FFHC PI integrator leak, 1/s
G_FF_BLEND_SCALE = 41  # eta = exp(-K |E| x this): 1 = E in A, 3/e_max = the quantised error
G_SR_UMAX = 42  # output limit of the speed-resonant term, V
N_CFG = 43

# ------------------------------------------------------------------ lane state (S) ---
S_QPMR = 0  # biquad states: (2 r + axis) * 2, r < MAX_HARMONICS
S_FF = S_QPMR + 4 * MAX_HARMONICS  # PI integrators d, q; previous i_hat d, q; have-previous
S_SR = S_FF + 5  # speed-resonant biquad (2)
S_OBS = S_SR + 2  # observer states d, q, speed (3 x 4)
S_BUF = S_OBS + 12  # ring buffers d, q, speed (3 x capacity)

# observation element order expected in ``oidx`` / ``oscale``
OI_ID_M, OI_IQ_M, OI_ID_REF, OI_IQ_REF, OI_W_M = 0, 1, 2, 3, 4
N_OI = 5


def state_size(capacity: int) -> int:
    """Length of one lane's state row for an observer capacity (samples)."""
    return S_BUF + 3 * capacity


@njit(cache=True)
def hcc_reset_lane(state: np.ndarray) -> None:
    """Zero one lane's controller memory (the start of an episode)."""
    state[:] = 0.0


@njit(cache=True)
def _interp(tables: np.ndarray, row: int, w_e: float, i_abs: float, cfg: np.ndarray
            ) -> tuple[float, float]:
    """Bilinear interpolation of table row ``row`` at ``(w_e, |i_q|)``: (Re, Im)."""
    n_w = tables.shape[1]
    n_i = tables.shape[2]
    w_max = cfg[G_TW_MAX]
    fw = (w_e + w_max) / (2.0 * w_max) * (n_w - 1)
    fw = min(max(fw, 0.0), n_w - 1.0)
    u = math.log1p(i_abs / cfg[G_TI0]) / cfg[G_TU_MAX] * (n_i - 1)
    u = min(max(u, 0.0), n_i - 1.0)
    kw = min(int(fw), n_w - 2)
    ki = min(int(u), n_i - 2)
    tw = fw - kw
    ti = u - ki
    re = ((1.0 - tw) * ((1.0 - ti) * tables[row, kw, ki, 0] + ti * tables[row, kw, ki + 1, 0])
          + tw * ((1.0 - ti) * tables[row, kw + 1, ki, 0] + ti * tables[row, kw + 1, ki + 1, 0]))
    im = ((1.0 - tw) * ((1.0 - ti) * tables[row, kw, ki, 1] + ti * tables[row, kw, ki + 1, 1])
          + tw * ((1.0 - ti) * tables[row, kw + 1, ki, 1] + ti * tables[row, kw + 1, ki + 1, 1]))
    return re, im


@njit(cache=True, inline="always")
def _fade(w: float, lo: float, hi: float) -> float:
    if w <= lo:
        return 0.0
    if w >= hi:
        return 1.0
    return (w - lo) / (hi - lo)


@njit(cache=True)
def hcc_lane_step(id_m: float, iq_m: float, id_ref: float, iq_ref: float, w_m: float,
                  state: np.ndarray, cfg: np.ndarray, tables: np.ndarray, rules: np.ndarray,
                  coef: np.ndarray) -> tuple[float, float]:
    """One control period of one lane: compensation voltage ``(comp_d, comp_q)`` [V], unclipped.

    Args:
        id_m, iq_m: sampled (offset-corrupted) d-q currents [A].
        id_ref, iq_ref: current references [A].
        w_m: sampled mechanical speed [rad/s].
        state: this lane's state row (``state_size(capacity)``), updated in place.
        cfg: config vector (N_CFG,).
        tables: path-response tables (rows, n_w, n_i, 2).
        rules: (7, 7) fuzzy rule table.
        coef: scratch (5,) for biquad coefficients.
    """
    pp = cfg[G_PP]
    ts = cfg[G_TS]
    cap = int(cfg[G_CAP])
    w_e = pp * w_m
    we_abs = abs(w_e)
    i_op = abs(iq_ref)
    nyq_w = NYQUIST_FRACTION * math.pi / ts
    comp_d = 0.0
    comp_q = 0.0
    if cfg[G_QPMR_ON] != 0.0:
        fade = _fade(we_abs, cfg[G_FADE_LO], cfg[G_FADE_HI])
        ed = id_ref - id_m
        eq = iq_ref - iq_m
        nh = int(cfg[G_NH])
        for r in range(nh):
            w0 = cfg[G_H0 + r] * we_abs
            for ax in range(2):
                z = state[S_QPMR + (2 * r + ax) * 2:S_QPMR + (2 * r + ax) * 2 + 2]
                if fade == 0.0 or w0 >= nyq_w or 0.5 * w0 * ts > RESONANCE_THETA_MAX:
                    z[0] = 0.0
                    z[1] = 0.0
                    continue
                phi = 0.0
                if cfg[G_LEAD_ON] != 0.0:
                    re, im = _interp(tables, 2 * r + ax, w_e, i_op, cfg)
                    phi = -math.atan2(im, re)
                kr = cfg[G_KR_D + ax] * fade
                if cfg[G_QPMR_FORM] != 0.0:
                    resonant_coeffs_zero_dc(w0, cfg[G_WC], kr, phi, ts, coef)
                else:
                    resonant_coeffs(w0, cfg[G_WC], kr, phi, ts, coef)
                if ax == 0:
                    comp_d += biquad_step(ed, coef, z)
                else:
                    comp_q += biquad_step(eq, coef, z)
    need_win = cfg[G_FF_ON] != 0.0 or cfg[G_SR_ON] != 0.0
    n_win = 1
    if need_win:
        n_win = observer_window(w_m * (60.0 / (2.0 * math.pi)), pp, ts, cap)
    if cfg[G_FF_ON] != 0.0:
        have_prev = state[S_FF + 4] != 0.0
        for ax in range(2):
            x = id_m if ax == 0 else iq_m
            b0 = S_BUF + ax * cap
            _, hat = observer_step(x, n_win, state[b0:b0 + cap],
                                   state[S_OBS + 4 * ax:S_OBS + 4 * ax + 4])
            dhat = (hat - state[S_FF + 2 + ax]) / ts if have_prev else 0.0
            state[S_FF + 2 + ax] = hat
            e = -hat  # E = i_hat* - i_hat, target 0 (eq. 27-28)
            u_pi = pi_step_leaky(e, cfg[G_FF_KPD + ax], cfg[G_FF_KID + ax], cfg[G_FF_LEAK], ts,
                                 -cfg[G_FF_UMAX], cfg[G_FF_UMAX], state[S_FF + ax:S_FF + ax + 1])
            u_fz = cfg[G_FF_FZ] * fuzzy_compensation(hat, dhat, cfg[G_FF_EMAX], cfg[G_FF_ECMAX],
                                                     cfg[G_FF_UMAX], rules)
            mode = cfg[G_FF_MODE]
            if mode == 1.0:
                u = u_pi
            elif mode == 2.0:
                u = u_fz
            else:
                u = blend(u_pi, u_fz, e * cfg[G_FF_BLEND_SCALE], cfg[G_FF_KBD + ax])
            if ax == 0:
                comp_d += u
            else:
                comp_q += u
        state[S_FF + 4] = 1.0
    if cfg[G_SR_ON] != 0.0:
        b0 = S_BUF + 2 * cap
        _, w_hat = observer_step(w_m, n_win, state[b0:b0 + cap], state[S_OBS + 8:S_OBS + 12])
        z = state[S_SR:S_SR + 2]
        w0 = cfg[G_SR_H] * we_abs
        fade = _fade(we_abs, cfg[G_SR_FADE_LO], cfg[G_SR_FADE_HI])
        if fade == 0.0 or w0 >= nyq_w:
            z[0] = 0.0
            z[1] = 0.0
        else:
            re, im = _interp(tables, 2 * int(cfg[G_NH]), w_e, i_op, cfg)
            mag = math.sqrt(re * re + im * im)
            kr = fade * cfg[G_SR_GAIN] / max(mag, 1e-9)
            resonant_coeffs(w0, cfg[G_SR_WC], kr, -math.atan2(im, re), ts, coef)
            y = biquad_step(-w_hat, coef, z)
            lim = cfg[G_SR_UMAX]
            if y > lim or y < -lim:
                # clamp, and scale the filter memory with it so that it cannot wind up
                g = lim / abs(y)
                z[0] *= g
                z[1] *= g
                y = lim if y > 0.0 else -lim
            comp_q += y
    return comp_d, comp_q


@njit(cache=True)
def hcc_predict_batch(obs: np.ndarray, state: np.ndarray, episode_start: np.ndarray,
                      cfg: np.ndarray, tables: np.ndarray, rules: np.ndarray, oidx: np.ndarray,
                      oscale: np.ndarray, out: np.ndarray) -> None:
    """Normalised actions for a batch of observations (the whole per-step policy compute).

    Args:
        obs: observations (n_envs, n_obs), float32 or float64, in the env's normalised units.
        state: controller memory (n_envs, state_size), updated in place.
        episode_start: (n_envs,) bool; True zeroes that lane's memory before this step.
        cfg, tables, rules: the lowered controller (:class:`baselines.gains.LoweredHCC`).
        oidx: (5,) int64 observation indices of i_d,meas, i_q,meas, i_d,ref, i_q,ref, omega_m.
        oscale: (5,) float64 scales that turn those elements into A, A, A, A, rad/s.
        out: (n_envs, 2) float32 action ``clip(comp / max_voltage, -1, 1)``.
    """
    coef = np.empty(5)
    vmax = cfg[G_VMAX]
    for i in range(obs.shape[0]):
        if episode_start[i]:
            hcc_reset_lane(state[i])
        o = obs[i]
        cd, cq = hcc_lane_step(
            float(o[oidx[OI_ID_M]]) * oscale[OI_ID_M], float(o[oidx[OI_IQ_M]]) * oscale[OI_IQ_M],
            float(o[oidx[OI_ID_REF]]) * oscale[OI_ID_REF],
            float(o[oidx[OI_IQ_REF]]) * oscale[OI_IQ_REF],
            float(o[oidx[OI_W_M]]) * oscale[OI_W_M], state[i], cfg, tables, rules, coef)
        out[i, 0] = min(max(cd / vmax, -1.0), 1.0)
        out[i, 1] = min(max(cq / vmax, -1.0), 1.0)
