"""Lane set-up shared by the single and the batched env: one start path for both.

An episode starts in four steps, the same for :class:`~ieds_gym.envs.drive_env.IEDSEnv` (one
lane) and :class:`~ieds_gym.envs.vector.IEDSVectorEnv` (N lanes): :func:`setup_lane` draws the
drive, the operating point and (``load_steps``) the random load step and builds the equilibrium
start; :class:`Lanes` loads it into the lane arrays, pre-rolls it with zero compensation in the
kernel (:func:`~ieds_gym.envs._kernels.batch_step`), redraws the lanes whose pre-roll failed
and, for a deterministic scenario, caches the pre-rolled start once (a random load step starts
after the pre-roll, so it is drawn and laid over the cached start).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import tasks as T
from ..physics import layout as L
from ..physics.control import sample_into
from ..physics.equilibrium import equilibrium, load_torque_at_body
from ..physics.integrate import WORK_SHAPE
from ..physics.params import IEDSParams, Lowered, ParameterError
from ..physics.simulator import RPM, DivergenceError, check_operating_point
from ..tasks.scenarios import RANDOM_SPEED_RPM, RANDOM_TORQUE_NM, LoadStep
from . import _kernels as K
from .config import EnvConfig

#: Redraws of a refused operating point / a pre-roll that failed before giving up.
MAX_REDRAWS = 100
RESET_OPTIONS: tuple[str, ...] = ("speed_rpm", "torque_nm")
RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)


def start_state(low: Lowered, speed_rpm: float, torque_nm: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The static equilibrium at (speed, motor torque), as ``Simulator.reset`` starts it.

    Args:
        low: lowered parameters (``IEDSParams.lower``).
        speed_rpm: rotor speed, rpm.
        torque_nm: motor-side load torque, N·m (it acts at the vehicle body).

    Returns:
        ``(x (N_STATE,), c (N_CTRL,) with the first sample taken, ic (N_ICTRL,),
        base_ext (N_EXT,))``.
    """
    x, c, ic = equilibrium(low.p, low.ip, speed_rpm * RPM, torque_nm, 0.0)
    sample_into(x, c, low.p, low.ip)
    return x, c, ic, steady_ext(low.p, torque_nm)


def steady_ext(p: np.ndarray, torque_nm: float) -> np.ndarray:
    """The steady external inputs (N_EXT,): the body load of a motor torque ``torque_nm``."""
    base_ext = np.zeros(L.N_EXT)
    base_ext[7] = -load_torque_at_body(p, torque_nm)
    return base_ext


@dataclass
class LaneSetup:
    """An episode's start before the pre-roll: lane state, constants, ext segments."""

    s: np.ndarray  # (N_LANE,)
    si: np.ndarray  # (N_ILANE,) int64
    k: np.ndarray  # (N_CONST,)
    ki: np.ndarray  # (N_ICONST,) int64
    seg: np.ndarray  # (n_seg, SEG_COLS)
    window: int
    speed_rpm: float
    torque_nm: float
    overrides: dict[str, float] | None
    load_step: LoadStep | None  # the random load step drawn for the episode (load_steps)


def check_reset_options(options: Mapping[str, Any] | None,
                        extra: tuple[str, ...] = ()) -> dict[str, float]:
    """Validate reset options; return the operating-point overrides they hold."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"options = {options!r}: must be None or a dict with keys from "
                         f"{list(RESET_OPTIONS + extra)}")
    bad = sorted(set(options) - set(RESET_OPTIONS) - set(extra))
    if bad:
        raise ValueError(f"reset options {bad} are unknown; allowed: "
                         f"{list(RESET_OPTIONS + extra)}")
    return {k: float(options[k]) for k in RESET_OPTIONS if k in options}


def draw_load_step(cfg: EnvConfig, rng: np.random.Generator, params: IEDSParams,
                   speed_rpm: float, torque_nm: float) -> LoadStep | None:
    """The episode's random load step (``cfg.load_steps``), or None.

    Draws from ``rng``: one uniform against ``probability`` (none when ``load_steps`` is off),
    then ``LoadStepRandomization.draw_step`` (start inside the episode, duration, magnitude,
    sign), redrawn while ``check_operating_point`` refuses the loaded point (the steady
    torque plus the step) of the drive ``params``.

    Raises:
        ParameterError: no admissible step in MAX_REDRAWS draws (the operating point leaves
            no room for the magnitudes of ``load_steps``).
    """
    ls = cfg.load_steps
    if ls is None or not rng.uniform() < ls.probability:
        return None
    t_begin = cfg.n_preroll * cfg.control_period  # the episode's first period
    for _ in range(MAX_REDRAWS):
        step = ls.draw_step(rng, t_begin, cfg.episode_duration)
        try:
            check_operating_point(params, speed_rpm, torque_nm + step.delta_torque_nm)
            return step
        except ParameterError:
            continue
    raise ParameterError(
        f"load_steps: no admissible load step in {MAX_REDRAWS} draws at {speed_rpm:g} rpm, "
        f"{torque_nm:g} N·m: the drive refuses torque_nm +- delta_torque_nm = "
        f"{ls.delta_torque_nm} N·m; allowed: magnitudes that keep the loaded point inside "
        "the envelope (physics.simulator.check_operating_point)")


def ext_segments(cfg: EnvConfig, p: np.ndarray, base_ext: np.ndarray,
                 load_step: LoadStep | None) -> np.ndarray:
    """The external torque of an episode as piecewise-constant segments (n_seg, SEG_COLS).

    Column 0 the first control period of a segment, columns 1: the torques held from there
    on: the steady body load ``base_ext``, the scenario's load steps and the random one.
    """
    sc = cfg.scenario
    steps = sc.load_steps + ((load_step,) if load_step is not None else ())
    if not steps:
        seg = np.empty((1, K.SEG_COLS))
        seg[0, 0] = 0.0
        seg[0, 1:] = base_ext
        return seg
    n = cfg.n_preroll + cfg.n_steps * cfg.action_period + 1
    t = np.arange(n) * cfg.control_period
    ext = base_ext + sc.replace(load_steps=steps).external_torque(p, t)
    starts = np.concatenate([[0], 1 + np.flatnonzero(np.any(ext[1:] != ext[:-1], axis=1))])
    seg = np.empty((len(starts), K.SEG_COLS))
    seg[:, 0] = starts
    seg[:, 1:] = ext[starts]
    return seg


def setup_lane(cfg: EnvConfig, rng: np.random.Generator,
               op: Mapping[str, float] | None = None, load_step: bool = True) -> LaneSetup:
    """Draw an episode's drive and operating point from ``rng`` and build its start state.

    Draw order (the seeding tree): parameter overrides (``Randomization.sample``), then the
    operating point (scenario="random": speed, then torque, redrawn while
    ``check_operating_point`` refuses them), then the random load step (``load_steps``,
    :func:`draw_load_step`). The start is the drive's static equilibrium at scenario time 0
    (:func:`start_state`).

    Args:
        cfg: the env's configuration.
        rng: the env's (or lane's) ``np_random``.
        op: ``speed_rpm`` / ``torque_nm`` overriding the scenario's operating point.
        load_step: draw the random load step (False: the cached start of a deterministic
            scenario, on which :meth:`Lanes.start` draws it).
    """
    overrides = cfg.randomization.sample(rng) if cfg.randomization is not None else None
    params = cfg.params.with_overrides(overrides) if overrides else cfg.params
    op = op or {}
    sc = cfg.scenario
    if cfg.random_operating_point and not ("speed_rpm" in op and "torque_nm" in op):
        for _ in range(MAX_REDRAWS):
            speed = float(rng.uniform(*RANDOM_SPEED_RPM))
            torque = float(rng.uniform(*RANDOM_TORQUE_NM))
            speed = op.get("speed_rpm", speed)
            torque = op.get("torque_nm", torque)
            try:
                check_operating_point(params, speed, torque)
                break
            except ParameterError:
                continue
        else:
            raise ParameterError(f"no admissible operating point in {MAX_REDRAWS} draws over "
                                 f"{RANDOM_SPEED_RPM} rpm x {RANDOM_TORQUE_NM} N·m")
    else:
        speed = op.get("speed_rpm", sc.speed_rpm)
        torque = op.get("torque_nm", sc.torque_nm)
    check_operating_point(params, speed, torque)
    low = params.lower(cfg.dt, cfg.integrator)
    x, c, ic, base_ext = start_state(low, speed, torque)
    window = T.moving_mean_window(params.motor.pole_pairs, speed, cfg.control_period)
    s = K.LANE.zeros()
    s[K.S_X:K.S_X + L.N_STATE] = x
    s[K.S_C:K.S_C + L.N_CTRL] = c
    si = K.ILANE.zeros()
    si[K.IS_IC:K.IS_IC + L.N_ICTRL] = ic
    si[K.IS_W] = window
    step = draw_load_step(cfg, rng, params, speed, torque) if load_step else None
    seg = ext_segments(cfg, low.p, base_ext, step)
    si[K.IS_NSEG] = len(seg)
    k, ki = cfg.constants(low)
    return LaneSetup(s, si, k, ki, seg, window, speed, torque, overrides, step)


def record_info(r: list[float]) -> dict[str, Any]:
    """The physical part of ``info`` from one record row (layout.R_*, as a list of floats)."""
    return {
        "Te": r[L.R_TE], "Te_est": r[L.R_TE_EST], "i_d": r[L.R_ID], "i_q": r[L.R_IQ],
        "F_mesh1": r[L.R_FM1], "F_mesh2": r[L.R_FM2],
        "F_bearing": np.array(r[L.R_FB0:L.R_FB0 + 9]).reshape(3, 3),
        "speed_rpm": r[L.R_SPEED] * RAD_S_TO_RPM, "t": r[L.R_T],
    }


def load_step_info(step: LoadStep) -> dict[str, float]:
    """``info["load_step"]`` at reset: the drawn step's start (scenario time, s), duration (s)
    and motor-side torque (N·m).
    """
    return {"t_start": step.t_start, "duration": step.duration,
            "delta_torque_nm": step.delta_torque_nm}


def _rng(rngs: Sequence[np.random.Generator | None], i: int) -> np.random.Generator:
    rng = rngs[i]
    if rng is None:  # pragma: no cover - the envs seed a lane before they start it
        raise RuntimeError(f"lane {i} has no np_random: seed it before starting it")
    return rng


class Lanes:
    """The per-lane arrays of N drives and the one path that starts episodes in them.

    Arrays carry a lane axis: ``S`` (N, N_LANE), ``SI`` (N, N_ILANE), ``K`` (N, N_CONST),
    ``KI`` (N, N_ICONST), ``WORK``, ``BUF``
    (N, cfg.n_buffer_rows, cap), ``SEG`` (N, n_seg, SEG_COLS), ``REC`` (N, action_period,
    N_REC), ``OBS`` (N, cfg.obs_layout.size) float32, ``OUT`` (N, N_OUT); ``BUF`` and ``SEG``
    grow (new arrays) when a lane needs more room, so take views of them again after
    :meth:`start`.
    """

    def __init__(self, cfg: EnvConfig, n: int):
        self.cfg = cfg
        self.n = n
        self.S = K.LANE.zeros(n)
        self.SI = K.ILANE.zeros(n)
        self.K = K.CONST.zeros(n)
        self.KI = K.ICONST.zeros(n)
        self.WORK = np.zeros((n, *WORK_SHAPE))
        self.BUF = np.zeros((n, cfg.n_buffer_rows, 1))
        self.SEG = np.zeros((n, 1, K.SEG_COLS))
        self.REC = np.zeros((n, cfg.action_period, L.N_REC))
        self.OBS = np.zeros((n, cfg.obs_layout.size), np.float32)
        self.OUT = K.OUT.zeros(n)
        self.ops = np.full((n, 2), np.nan)  # (speed_rpm, torque_nm) of each lane's episode
        self.overrides: list[dict[str, float] | None] = [None] * n
        self.load_steps: list[LoadStep | None] = [None] * n  # each lane's random load step
        self._zero = np.zeros((n, 2))
        self._cache: tuple[np.ndarray, ...] | None = None

    def _set_segments(self, i: int, seg: np.ndarray) -> None:
        if len(seg) > self.SEG.shape[1]:
            grown = np.zeros((self.n, len(seg), K.SEG_COLS))
            grown[:, :self.SEG.shape[1]] = self.SEG
            self.SEG = grown
        self.SEG[i, :len(seg)] = seg
        self.SI[i, K.IS_NSEG] = len(seg)

    def _load(self, i: int, ls: LaneSetup) -> None:
        if ls.window > self.BUF.shape[2]:
            grown = np.zeros((self.n, self.BUF.shape[1], ls.window))
            grown[:, :, :self.BUF.shape[2]] = self.BUF
            self.BUF = grown
        self.S[i] = ls.s
        self.SI[i] = ls.si
        self.K[i] = ls.k
        self.KI[i] = ls.ki
        self._set_segments(i, ls.seg)
        self.BUF[i] = 0.0
        self.ops[i] = (ls.speed_rpm, ls.torque_nm)
        self.overrides[i] = ls.overrides
        self.load_steps[i] = ls.load_step

    def _preroll(self, lanes: np.ndarray) -> None:
        active = np.zeros(self.n, bool)
        active[lanes] = True
        K.step_lanes(self.S, self.SI, self.K, self.KI, self.WORK, self.BUF, self.SEG, self.REC,
                     self._zero, K.MODE_DQ, self.cfg.n_preroll, active, self.OBS, self.OUT)

    def _failure(self, i: int, what: str) -> DivergenceError:
        st = int(self.SI[i, K.IS_STATUS])
        return DivergenceError(f"{what}: {L.STATUS_TEXT[st]}", self.REC[i].copy(), st)

    def start(self, lanes: Sequence[int] | np.ndarray,
              rngs: Sequence[np.random.Generator | None], op: Mapping[str, float]) -> None:
        """Start new episodes in ``lanes``: set-up and pre-roll, or the cached start.

        Args:
            lanes: lane indices.
            rngs: the ``np_random`` of every lane (indexed by lane).
            op: ``speed_rpm`` / ``torque_nm`` overriding the operating point (reset options).

        Raises:
            DivergenceError: the pre-roll of a deterministic start failed, or MAX_REDRAWS
                drawn drives all failed in it.
        """
        cfg = self.cfg
        lanes = np.asarray(lanes, dtype=np.intp)
        if len(lanes) == 0:
            return
        if cfg.deterministic and not op:
            if self._cache is None:
                i = int(lanes[0])
                self._load(i, setup_lane(cfg, _rng(rngs, i), op, load_step=False))
                self._preroll(lanes[:1])
                if self.SI[i, K.IS_STATUS] != L.ST_OK:
                    raise self._failure(i, f"the pre-roll of scenario {cfg.scenario_name!r} "
                                           "failed")
                w = int(self.SI[i, K.IS_W])
                nseg = int(self.SI[i, K.IS_NSEG])
                self._cache = (self.S[i].copy(), self.SI[i].copy(), self.BUF[i, :, :w].copy(),
                               self.SEG[i, :nseg].copy(), self.K[i].copy(), self.KI[i].copy(),
                               self.OBS[i].copy(), self.REC[i].copy(), self.OUT[i].copy(),
                               self.ops[i].copy())
            s, si, buf, seg, k, ki, obs, rec, out, op0 = self._cache
            self.S[lanes] = s
            self.SI[lanes] = si
            self.BUF[lanes, :, :buf.shape[1]] = buf
            self.SEG[lanes, :len(seg)] = seg
            self.K[lanes] = k
            self.KI[lanes] = ki
            self.OBS[lanes] = obs
            self.REC[lanes] = rec
            self.OUT[lanes] = out
            self.ops[lanes] = op0
            for i in lanes:
                self.overrides[i] = None
                self.load_steps[i] = None
            if cfg.load_steps is not None:
                # the step starts after the pre-roll: the cached start holds for it, only the
                # segments change (the pre-roll's segments, all before it, are the same)
                p = k[K.K_P:K.K_P + L.N_PARAMS]
                base = steady_ext(p, float(op0[1]))
                for i in lanes:
                    step = draw_load_step(cfg, _rng(rngs, i), cfg.params, float(op0[0]),
                                          float(op0[1]))
                    if step is not None:
                        self._set_segments(int(i), ext_segments(cfg, p, base, step))
                        self.load_steps[i] = step
            return
        for i in lanes:
            self._load(int(i), setup_lane(cfg, _rng(rngs, i), op))
        pending = lanes
        for attempt in range(MAX_REDRAWS):
            self._preroll(pending)
            pending = pending[self.SI[pending, K.IS_STATUS] != L.ST_OK]
            if len(pending) == 0:
                return
            if cfg.deterministic or op:
                raise self._failure(int(pending[0]), f"the pre-roll of scenario "
                                                     f"{cfg.scenario_name!r} failed")
            if attempt == MAX_REDRAWS - 1:
                break
            for i in pending:
                self._load(int(i), setup_lane(cfg, _rng(rngs, i), op))
        raise self._failure(int(pending[0]), f"{MAX_REDRAWS} drawn drives all failed in the "
                                             "pre-roll")


__all__ = ["MAX_REDRAWS", "RAD_S_TO_RPM", "RESET_OPTIONS", "LaneSetup", "Lanes",
           "check_reset_options", "draw_load_step", "ext_segments", "load_step_info",
           "record_info", "setup_lane", "start_state", "steady_ext"]
