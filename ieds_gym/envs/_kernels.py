"""The environment's per-step kernel: one agent step of one drive, and its prange batch.

``lane_step`` holds the action for ``n_periods`` control periods, calling the physics kernel
:func:`ieds_gym.physics.integrate.step_period` once per period (in the harmonic action modes it
synthesises each period's compensation voltage from the held Fourier coefficients and the
sampled electrical angle, :func:`ieds_gym.tasks.synthesise_harmonic`), updates the moving means
over one electrical period (and, with ``observation="features"``, the running sums of the
demodulated error features over the same window, :func:`ieds_gym.tasks.feature_products`),
evaluates the reward terms of :mod:`ieds_gym.tasks` and writes the next observation.
``batch_step`` is a ``prange`` loop over the very same ``lane_step``, so every lane of
:class:`~ieds_gym.envs.vector.IEDSVectorEnv` equals :class:`~ieds_gym.envs.drive_env.IEDSEnv`
bit for bit (no fastmath anywhere).

All per-lane data lives in a few flat arrays so that one step is one call with few arguments
(numba's dispatch cost grows with the argument count); as in the physics, real quantities are
float64 and integer ones int64, each array with its declared layout:

* ``s`` (N_LANE,) float64, the lane state: physics state x and controller c (layout.X_*, C_*),
  then the moving-mean sums, previous action, a scratch vector, the held harmonic
  coefficients, and the feature sums and products (indices S_* below);
* ``si`` (N_ILANE,) int64, the lane's integer state: the controller's integer state
  (layout.IC_*), buffer index and fill count, window, ext-segment pointer and count, the
  status, and the periods run and last record row of the last step (IS_*);
* ``k`` (N_CONST,) float64, the lane constants: lowered parameters (layout.P_*), then
  max_voltage, the four reward weights, the nine bearing-channel weights and the increment
  scale (K_*);
* ``ki`` (N_ICONST,) int64, the integer lane constants: lowered integer parameters
  (layout.IP_*), then where the opt-in observation elements go (IK_*);
* ``work`` layout WORK_SHAPE, the physics scratch;
* ``buf`` (N_CH, cap) float64, circular buffers of the last W samples of Te and the 9 bearing
  forces (cap >= W); with the features (``ki[IK_FEATURES] >= 0``) (N_CH + N_FEATURES, cap), the
  rows from N_CH holding the last W feature products;
* ``seg`` (n_seg_max, 1 + N_EXT) float64, the external torque as piecewise-constant segments:
  column 0 the first control period (index k) of the segment, columns 1: the torques (N·m) held
  from there on, steady body load included;
* ``rec`` (cap_rec, N_REC) float64, the records of the periods of the step (layout.R_*);
* ``obs`` (n_obs,) float32, the observation (``tasks.observation_layout``: N_OBS elements,
  then the features, then the held coefficients, as the options ask), overwritten only with
  finite values;
* ``out`` (N_OUT,) float64, the step's reward and its terms (Q_*).

The offsets of ``s``, ``si``, ``k``, ``ki`` and ``out`` are declared layouts (``LANE``,
``ILANE``, ``CONST``, ``ICONST``, ``OUT``, see :class:`ieds_gym.physics.layout.Layout`):
``LANE.view(s)["sums"]`` is ``s[S_SUM:S_SUM + 10]``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..physics import layout as L
from ..physics.integrate import step_period
from ..tasks import (
    N_FEATURES,
    N_HARMONIC_ACTION,
    action_effort_term,
    bearing_force_term,
    build_observation,
    clip_action,
    coefficient_effort_term,
    failure_term,
    feature_products,
    increment_coefficients,
    synthesise_harmonic,
    torque_ripple_term,
    write_features,
)

# ----------------------------------------------------------------------- lane state (S) ---
LANE = L.Layout("lane")
S_X = LANE.add("x", "SI", "physics state (layout.STATE)", L.N_STATE)
S_C = LANE.add("c", "SI", "controller state (layout.CTRL)", L.N_CTRL)
S_SUM = LANE.add("sums", "N·m, N", "10 running sums: Te, then the 9 bearing forces", 10)
# observed previous action, -1..1 (dq: the clipped action; harmonic: the last period's
# synthesised voltage / max_voltage)
S_PREV_D = LANE.add("prev_d", "-", "observed previous action, d")
S_PREV_Q = LANE.add("prev_q", "-", "observed previous action, q")
S_DEV = LANE.add("dev", "N", "scratch: 9 bearing-force deviations", 9)
S_COEF = LANE.add("coef", "-", "harmonic modes: the held coefficients (harmonic: the clipped "
                  "action of the last step; harmonic_incremental: the running sum, 0 at reset)",
                  N_HARMONIC_ACTION)
S_FSUM = LANE.add("feature_sums", "A, rad/s", "features: running sums of the feature products "
                  "over the buffer (tasks.FEATURE_NAMES order)", N_FEATURES)
S_FPROD = LANE.add("feature_products", "A, rad/s", "scratch: the feature products of the "
                   "present sample", N_FEATURES)
N_LANE = LANE.size

# --------------------------------------------------------------- lane integer state (IS) ---
ILANE = L.Layout("lane, integers", np.int64)
IS_IC = ILANE.add("ic", "-", "the controller's integer state (layout.ICTRL)", sub=L.ICTRL)
IS_IDX = ILANE.add("idx", "-", "next write position in the circular buffers")
IS_CNT = ILANE.add("count", "-", "samples in the buffers (<= W)")
IS_W = ILANE.add("window", "-", "window: samples in one electrical period")
IS_SEG = ILANE.add("seg", "-", "current ext segment")
IS_NSEG = ILANE.add("n_seg", "-", "segments in use")
IS_STATUS = ILANE.add("status", "-", "layout.ST_* of the last period run")
IS_NDONE = ILANE.add("n_done", "-", "control periods run by the last step")
IS_LAST = ILANE.add("last", "-", "row of rec holding the last period run by the last step")
N_ILANE = ILANE.size

# --------------------------------------------------------------------- action modes ---
MODE_DQ = 0  # tasks.ACTION_MODES[0]: a = (a_d, a_q)
MODE_HARMONIC = 1  # tasks.ACTION_MODES[1]: a = 12 Fourier coefficients
MODE_HARMONIC_INCREMENTAL = 2  # tasks.ACTION_MODES[2]: a = 12 coefficient increments
#: The kernel code of every ``tasks.ACTION_MODES`` entry.
ACTION_MODE_CODES: dict[str, int] = {"dq": MODE_DQ, "harmonic": MODE_HARMONIC,
                                     "harmonic_incremental": MODE_HARMONIC_INCREMENTAL}

# ------------------------------------------------------------------- lane constants (K) ---
CONST = L.Layout("lane constants")
K_P = CONST.add("p", "SI", "lowered parameters (layout.PARAMS)", sub=L.PARAMS)
K_VMAX = CONST.add("max_voltage", "V", "action scale")
K_W_TR = CONST.add("w_torque_ripple", "-", "reward weights, in tasks.REWARD_TERMS order")
K_W_BF = CONST.add("w_bearing_force", "-", "")
K_W_AE = CONST.add("w_action_effort", "-", "")
K_W_FAIL = CONST.add("w_failure", "-", "")
K_BFW = CONST.add("bearing_weights", "-", "9 bearing-channel weights", 9)
K_INC = CONST.add("increment_scale", "-", "harmonic_incremental: coefficient change per unit "
                  "action per agent step")
N_CONST = CONST.size

# ----------------------------------------------------------- integer lane constants (IK) ---
ICONST = L.Layout("lane constants, integers", np.int64)
IK_IP = ICONST.add("ip", "-", "lowered integer parameters (layout.IPARAMS)", sub=L.IPARAMS)
IK_FEATURES = ICONST.add("features_at", "-", "observation index of the first feature; -1: no "
                         "features (observation='default')")
IK_OBS_COEF = ICONST.add("coefficients_at", "-", "observation index of the first held "
                         "coefficient; -1: none (all modes but harmonic_incremental)")
N_ICONST = ICONST.size

# ------------------------------------------------------------------------- outputs (Q) ---
OUT = L.Layout("step outputs")
Q_REWARD = OUT.add("reward", "-", "the step's reward")
Q_TR = OUT.add("torque_ripple", "-", "reward terms, tasks.REWARD_TERMS order")
Q_BF = OUT.add("bearing_force", "-", "")
Q_AE = OUT.add("action_effort", "-", "")
Q_FAIL = OUT.add("failure", "-", "")
N_OUT = OUT.size

N_CH = 10  # moving-mean channels: Te and the 9 bearing forces
SEG_COLS = 1 + L.N_EXT


@njit(cache=True)
def lane_step(s, si, k, ki, work, buf, seg, rec, a, mode: int, n_periods: int, obs,
              out) -> int:
    """Advance one drive by ``n_periods`` control periods with the action held.

    Args:
        s: the lane state (N_LANE,), updated in place (module docstring for all arrays).
        si: the lane's integer state (N_ILANE,), updated in place.
        k: the lane constants (N_CONST,).
        ki: the integer lane constants (N_ICONST,).
        work: the physics scratch (WORK_SHAPE).
        buf: the circular buffers of the reward's moving means (N_CH, cap).
        seg: the external-torque segments (n_seg, SEG_COLS).
        rec: the per-period records (cap_rec, N_REC), written.
        obs: the observation (N_OBS,) float32, written.
        out: the step's outputs (N_OUT,), written; ``si[IS_STATUS]``, ``si[IS_NDONE]`` and
            ``si[IS_LAST]`` too.
        a: the action, float64, elements in [-1, 1] (clipped here). MODE_DQ: (a_d, a_q), times
            max_voltage = the compensation voltage added to the d and q current-loop outputs,
            V. MODE_HARMONIC: the 12 coefficients of ``tasks.HARMONIC_ACTION_NAMES``; each
            period's voltage is clip(max_voltage x synthesise_harmonic(a, theta_e), +-max_voltage)
            V per axis, theta_e the sampled electrical angle ``c[C_TH_E]`` that the drive's
            current PI uses for the same period. MODE_HARMONIC_INCREMENTAL: 12 increments; the
            held coefficients become clip(coef + k[K_INC] x a, -1, 1)
            (``tasks.increment_coefficients``), then the voltage is synthesised as in
            MODE_HARMONIC.
        mode: MODE_DQ, MODE_HARMONIC or MODE_HARMONIC_INCREMENTAL.
        n_periods: control periods to run (the env's action_period; the pre-roll at reset).
            Records go to ``rec[j % cap_rec]``.

    Returns:
        The status (layout.ST_*). On a failure the step stops after the failing period (its
        record is written and counted), the rows of ``rec`` not run are NaN, and ``obs`` keeps
        its last finite value. A lane whose status is already non-zero is not advanced.
    """
    x = s[S_X:S_X + L.N_STATE]
    c = s[S_C:S_C + L.N_CTRL]
    ic = si[IS_IC:IS_IC + L.N_ICTRL]
    p = k[K_P:K_P + L.N_PARAMS]
    ip = ki[IK_IP:IK_IP + L.N_IPARAMS]
    status = si[IS_STATUS]
    if status != L.ST_OK:
        for i in range(N_OUT):
            out[i] = 0.0
        si[IS_NDONE] = 0
        si[IS_LAST] = 0
        return status
    harmonic = mode == MODE_HARMONIC or mode == MODE_HARMONIC_INCREMENTAL
    vmax = k[K_VMAX]
    coef = s[S_COEF:S_COEF + N_HARMONIC_ACTION]
    if mode == MODE_HARMONIC:
        for i in range(N_HARMONIC_ACTION):
            coef[i] = clip_action(a[i])
    elif mode == MODE_HARMONIC_INCREMENTAL:
        increment_coefficients(coef, a, k[K_INC])
    if harmonic:
        ad = 0.0
        aq = 0.0
    else:
        ad = clip_action(a[0])
        aq = clip_action(a[1])
    comp_d = ad * vmax
    comp_q = aq * vmax
    w = si[IS_W]
    cap = rec.shape[0]
    bfw = k[K_BFW:K_BFW + 9]
    dev = s[S_DEV:S_DEV + 9]
    # observation="features": running sums of the feature products over the same window as
    # the moving means (the rows N_CH.. of buf), O(N_FEATURES) per period. Written out here
    # by hand because they are updated every control period, inside the period loop.
    at_feat = ki[IK_FEATURES]
    feats = at_feat >= 0
    fsum = s[S_FSUM:S_FSUM + N_FEATURES]
    prod = s[S_FPROD:S_FPROD + N_FEATURES]
    acc_tr = 0.0
    acc_bf = 0.0
    nd = 0
    last = 0
    st = L.ST_OK
    for j in range(n_periods):
        # external torque of this period: the segment holding period index ic[IC_K]
        kk = ic[L.IC_K]
        ptr = si[IS_SEG]
        nseg = si[IS_NSEG]
        while ptr + 1 < nseg and seg[ptr + 1, 0] <= kk:
            ptr += 1
        si[IS_SEG] = ptr
        last = j % cap
        r = rec[last]
        if harmonic:
            ud, uq = synthesise_harmonic(coef, c[L.C_TH_E])
            comp_d = min(max(ud * vmax, -vmax), vmax)
            comp_q = min(max(uq * vmax, -vmax), vmax)
        st = step_period(x, c, ic, p, ip, comp_d, comp_q, seg[ptr, 1:], r, work)
        nd += 1
        # moving means over the last w samples (the present one included)
        idx = si[IS_IDX]
        cnt = si[IS_CNT]
        full = cnt >= w
        inv = 1.0 / (w if full else cnt + 1)
        v = r[L.R_TE]
        if full:
            s[S_SUM] += v - buf[0, idx]
        else:
            s[S_SUM] += v
        buf[0, idx] = v
        te_mean = s[S_SUM] * inv
        for ch in range(9):
            v = r[L.R_FB0 + ch]
            if full:
                s[S_SUM + 1 + ch] += v - buf[1 + ch, idx]
            else:
                s[S_SUM + 1 + ch] += v
            buf[1 + ch, idx] = v
            dev[ch] = v - s[S_SUM + 1 + ch] * inv
        acc_tr += torque_ripple_term(r[L.R_TE], te_mean)
        acc_bf += bearing_force_term(dev, bfw)
        if feats:
            # the sample step_period left in c (the one the observation shows)
            feature_products(c, prod)
            for m in range(N_FEATURES):
                v = prod[m]
                if full:
                    fsum[m] += v - buf[N_CH + m, idx]
                else:
                    fsum[m] += v
                buf[N_CH + m, idx] = v
        idx += 1
        if idx >= w:
            idx = 0
            # the buffers are full here: re-sum them so rounding cannot drift over long runs
            for ch in range(N_CH):
                t = 0.0
                for i in range(w):
                    t += buf[ch, i]
                s[S_SUM + ch] = t
            if feats:
                for m in range(N_FEATURES):
                    t = 0.0
                    for i in range(w):
                        t += buf[N_CH + m, i]
                    fsum[m] = t
        si[IS_IDX] = idx
        si[IS_CNT] = min(cnt + 1, w)
        if st != L.ST_OK:
            break
    for j in range(nd, cap):
        for i in range(L.N_REC):
            rec[j, i] = math.nan
    tr = acc_tr / nd if nd > 0 else 0.0
    bf = acc_bf / nd if nd > 0 else 0.0
    if harmonic:
        ae = coefficient_effort_term(coef)
        ad = clip_action(comp_d / vmax)  # the observed previous action: the last period's
        aq = clip_action(comp_q / vmax)  # synthesised voltage
    else:
        ae = action_effort_term(ad, aq)
    fail = failure_term(st)
    out[Q_TR] = tr
    out[Q_BF] = bf
    out[Q_AE] = ae
    out[Q_FAIL] = fail
    out[Q_REWARD] = -(k[K_W_TR] * tr + k[K_W_BF] * bf + k[K_W_AE] * ae + k[K_W_FAIL] * fail)
    si[IS_STATUS] = st
    si[IS_NDONE] = nd
    si[IS_LAST] = last
    s[S_PREV_D] = ad
    s[S_PREV_Q] = aq
    ok = True
    if feats:  # the observation is written whole or not at all (finite values only)
        for m in range(N_FEATURES):
            if not math.isfinite(fsum[m]):
                ok = False
    if ok:
        ok = build_observation(c, ad, aq, obs)
    if ok and feats:
        write_features(fsum, si[IS_CNT], obs, at_feat)
    at_coef = ki[IK_OBS_COEF]
    if ok and at_coef >= 0:
        for i in range(N_HARMONIC_ACTION):
            obs[at_coef + i] = coef[i]
    return st


@njit(cache=True, parallel=True)
def batch_step(S, SI, K, KI, WORK, BUF, SEG, REC, A, mode: int, n_periods: int,
               active, OBS, OUT) -> None:
    """``lane_step`` over the lanes with ``active[i]``, in parallel; arrays carry a lane axis.

    S (N, N_LANE), SI (N, N_ILANE), K (N, N_CONST), KI (N, N_ICONST), WORK (N, *WORK_SHAPE),
    BUF (N, n_rows, cap) (n_rows = N_CH, or N_CH + N_FEATURES with the features),
    SEG (N, n_seg_max, SEG_COLS),
    REC (N, cap_rec, N_REC), A (N, 2) (MODE_DQ) or (N, 12) (the harmonic modes) float64
    actions, active (N,) bool, OBS (N, n_obs) float32, OUT (N, N_OUT).
    Inactive lanes are left untouched.
    """
    for i in prange(S.shape[0]):
        if active[i]:
            lane_step(S[i], SI[i], K[i], KI[i], WORK[i], BUF[i], SEG[i], REC[i], A[i], mode,
                      n_periods, OBS[i], OUT[i])


@njit(cache=True)
def serial_step(S, SI, K, KI, WORK, BUF, SEG, REC, A, mode: int, n_periods: int,
                active, OBS, OUT) -> None:
    """``batch_step`` without threads (the same ``lane_step`` per lane, in order)."""
    for i in range(S.shape[0]):
        if active[i]:
            lane_step(S[i], SI[i], K[i], KI[i], WORK[i], BUF[i], SEG[i], REC[i], A[i], mode,
                      n_periods, OBS[i], OUT[i])


def step_lanes(S, SI, K, KI, WORK, BUF, SEG, REC, A, mode: int, n_periods: int,
               active, OBS, OUT) -> None:
    """One agent step of the lanes (arguments: ``batch_step``): ``batch_step``, or for a single
    lane ``serial_step``. A parallel region over one lane only waits for the pool's threads: on a
    loaded 2-core machine that cost about 9 ms per call against 0.5 ms without threads (a
    training run's one-lane evaluation env made 3000 such calls per evaluation). Results are
    bit-identical either way.
    """
    kernel = serial_step if S.shape[0] == 1 else batch_step
    kernel(S, SI, K, KI, WORK, BUF, SEG, REC, A, mode, n_periods, active, OBS, OUT)


@njit(cache=True)
def all_finite(a) -> bool:
    """True when every element of the action array is finite.

    Cheaper than numpy's ufunc reductions on small arrays.
    """
    for v in a.flat:
        if not math.isfinite(v):
            return False
    return True
