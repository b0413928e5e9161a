"""The batched environment: N drives stepped in one numba call (prange) per step.

Every lane runs the same start path (:class:`~ieds_gym.envs.lanes.Lanes`) and the same kernel
(:func:`~ieds_gym.envs._kernels.lane_step`) as :class:`~ieds_gym.envs.drive_env.IEDSEnv`, so
lane i equals a single env seeded like it, step for step and bit for bit.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..physics import layout as L
from . import _kernels as K
from .config import RENDER_MODES, EnvConfig, env_signature
from .lanes import RAD_S_TO_RPM, Lanes, check_reset_options, load_step_info
from .render import TeHistory, render_frame

# (info key, record column) of the scalar physical signals
_PHYS_COLS = (("Te", L.R_TE), ("Te_est", L.R_TE_EST), ("i_d", L.R_ID), ("i_q", L.R_IQ),
              ("F_mesh1", L.R_FM1), ("F_mesh2", L.R_FM2))
_TERM_COLS = (("torque_ripple", K.Q_TR), ("bearing_force", K.Q_BF),
              ("action_effort", K.Q_AE), ("failure", K.Q_FAIL))
AUTORESET_MODES = tuple(m.value for m in AutoresetMode)


class IEDSVectorEnv(VectorEnv):
    """N integrated electric drives in one batch: a ``gymnasium.vector.VectorEnv``.

    Same arguments, spaces (per lane), reward, info and episode rules as
    :class:`~ieds_gym.envs.drive_env.IEDSEnv` (its docstring is the spec); one ``step`` is one
    ``prange`` call over the lanes. Lane i under seed s_i and actions a_i equals
    ``IEDSEnv`` under ``reset(seed=s_i)`` and the same actions exactly, autoresets included
    (an autoreset is ``reset()`` without a seed, continuing the lane's ``np_random``).

    Autoreset (``metadata["autoreset_mode"]``, Gymnasium 1.x semantics):

    * ``NEXT_STEP`` (default, Gymnasium's default): the step after a lane's episode ended
      resets that lane and ignores its action; it returns the reset observation, reward 0,
      ``terminated = truncated = False`` and the reset info (``speed_ref_rpm`` ...).
    * ``SAME_STEP``: a finished lane is reset inside the same step; the returned observation
      is the reset one, ``info["final_obs"]`` / ``info["final_info"]`` (masked by
      ``_final_obs``) hold the last observation and info of the finished episode, and the
      top-level info of that lane is its reset info. Used by the SB3 adapter.
    * ``DISABLED``: nothing is reset automatically; call
      ``reset(options={"reset_mask": mask})``. A lane that failed is not advanced until reset.

    Info is a dict of per-lane arrays with ``_key`` masks (``VectorEnv`` convention).

    Args:
        num_envs: number of drives N >= 1.
        max_episode_steps: None (the env's own episode length, from ``episode_duration`` and
            ``action_period``) or that same number; any other value raises ``ValueError``.
        autoreset_mode: an ``AutoresetMode`` or its value ("NextStep", "SameStep",
            "Disabled").
        **env_kwargs: the arguments of ``IEDSEnv`` (reward_mode, scenario, episode_duration,
            action_period, action_mode, max_voltage, reward_weights, params, domain_randomization,
            bearing_directions, dt, render_mode, record_periods).

    Seeding: ``reset(seed=s)`` seeds lane i with s + i, ``reset(seed=[s_0, ..., s_N-1])``
    lane by lane (None keeps that lane's stream).
    """

    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES), "render_fps": 10,
                                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, *, max_episode_steps: int | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 **env_kwargs: Any):
        """See the class docstring (and ``IEDSEnv``'s for the env arguments)."""
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) \
                or num_envs < 1:
            raise ValueError(f"num_envs = {num_envs!r}: allowed: an integer >= 1")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode = {autoreset_mode!r} is unknown; allowed: "
                             f"{list(AUTORESET_MODES)} (gymnasium.vector.AutoresetMode)") from None
        self.config = cfg = EnvConfig.from_kwargs(owner=type(self).__name__, **env_kwargs)
        if max_episode_steps is not None and (
                isinstance(max_episode_steps, bool)
                or not isinstance(max_episode_steps, (int, np.integer))
                or max_episode_steps != cfg.n_steps):
            raise ValueError(
                f"max_episode_steps = {max_episode_steps!r} contradicts episode_duration = "
                f"{cfg.episode_duration:g} s / (action_period = {cfg.action_period} x "
                f"{cfg.control_period:g} s) = {cfg.n_steps} steps: the env truncates at its "
                f"own length; leave max_episode_steps out or pass {cfg.n_steps}")
        n = int(num_envs)
        self.num_envs = n
        self.autoreset_mode = mode
        self.max_episode_steps = cfg.n_steps
        self.render_mode = cfg.render_mode
        self.metadata = {**type(self).metadata, "autoreset_mode": mode,
                         "control_period": cfg.control_period, "dt": cfg.dt,
                         "agent_period": cfg.action_period * cfg.control_period}
        self.single_action_space = spaces.Box(-1.0, 1.0, (cfg.n_action,), np.float32)
        lay = cfg.obs_layout
        self.single_observation_space = spaces.Box(lay.low, lay.high, dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, n)
        self.observation_space = batch_space(self.single_observation_space, n)
        self._ln = Lanes(cfg, n)
        self._TRUE = np.ones(n, bool)
        self._FALSE = np.zeros(n, bool)
        self._lanes = np.arange(n)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._elapsed = np.zeros(n, np.int64)
        self._autoreset = np.zeros(n, bool)
        self._started = False
        self._hist = TeHistory(n) if cfg.render_mode is not None else None

    __init__.__signature__ = env_signature(  # type: ignore[attr-defined]
        inspect.Parameter("num_envs", inspect.Parameter.POSITIONAL_OR_KEYWORD, default=1,
                          annotation="int"),
        inspect.Parameter("max_episode_steps", inspect.Parameter.KEYWORD_ONLY, default=None,
                          annotation="int | None"),
        inspect.Parameter("autoreset_mode", inspect.Parameter.KEYWORD_ONLY,
                          default=AutoresetMode.NEXT_STEP, annotation="AutoresetMode | str"))

    # ------------------------------------------------------------------------ reset ---
    def _lane_seeds(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        n = self.num_envs
        if seed is None:
            return [None] * n
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(n)]
        if isinstance(seed, (list, tuple)) and len(seed) == n and all(
                s is None or (isinstance(s, (int, np.integer)) and not isinstance(s, bool))
                for s in seed):
            return [None if s is None else int(s) for s in seed]
        raise ValueError(f"seed = {seed!r}: allowed: None, an int (lane i gets seed + i) or a "
                         f"list of {n} ints or None")

    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all lanes (or those of ``options["reset_mask"]``).

        Args:
            seed: None, an int (lane i gets seed + i) or one seed (or None) per lane.
            options: ``speed_rpm`` / ``torque_nm`` (operating point of the reset lanes) and
                ``reset_mask`` ((N,) bool, the lanes to reset; default all).

        Returns:
            (observations (N, n_obs) float32 (n_obs = 14 by default, ``config.obs_layout``),
            infos). Lanes outside the mask keep their observation and have no info.
        """
        seeds = self._lane_seeds(seed)
        super().reset(seed=seed if isinstance(seed, (int, np.integer)) else None)
        opts = dict(options) if options is not None else {}
        mask = opts.pop("reset_mask", None)
        op = check_reset_options(opts, extra=("reset_mask",))
        if mask is None:
            lanes = self._lanes
        else:
            m = np.asarray(mask)
            if m.dtype != np.bool_ or m.shape != (self.num_envs,):
                raise ValueError(f"options['reset_mask'] must be a bool array of shape "
                                 f"({self.num_envs},); got {m.dtype} {m.shape}")
            if not self._started and not m.all():
                raise ValueError("the first reset must reset every lane (reset_mask all True)")
            lanes = np.flatnonzero(m)
        for i in lanes:
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(seeds[i])
        reset_mask = np.zeros(self.num_envs, bool)
        reset_mask[lanes] = True
        self._reset_lanes(lanes, op)
        self._started = True
        rows = self._ln.REC[self._lanes, self._ln.SI[:, K.IS_LAST]]
        infos = self._infos(rows, reset_mask, np.zeros(self.num_envs, bool), reset_mask,
                            self._ln.OUT, self._ln.SI[:, K.IS_STATUS], None)
        return self._ln.OBS.copy(), infos

    def _reset_lanes(self, lanes: np.ndarray, op: Mapping[str, float]) -> None:
        """Start new episodes in ``lanes`` (:meth:`Lanes.start`) and clear their counters."""
        self._ln.start(lanes, self._rngs, op)
        self._elapsed[lanes] = 0
        self._autoreset[lanes] = False
        if self._hist is not None:
            self._hist.clear(lanes)

    # ------------------------------------------------------------------------- info ---
    def _infos(self, rows: np.ndarray, phys: np.ndarray, stepped: np.ndarray,
               reset: np.ndarray, out: np.ndarray, status: np.ndarray,
               records: np.ndarray | None) -> dict[str, Any]:
        """Vector info from per-lane record rows (N, N_REC), outputs (N, N_OUT) and status
        (N,) int64.

        ``rows`` must be a fresh array (the info keeps views of it); ``phys``: lanes with
        physical signals; ``stepped``: lanes that stepped (reward_terms, termination);
        ``reset``: lanes that were reset (operating point). The masks are fresh arrays,
        shared between the keys of this one info (built once per step for speed).
        """
        n = self.num_envs
        infos: dict[str, Any] = {}
        if np.count_nonzero(phys) < n:
            rows[~phys] = 0.0
        for key, col in _PHYS_COLS:
            infos[key] = rows[:, col]
            infos["_" + key] = phys
        infos["F_bearing"] = rows[:, L.R_FB0:L.R_FB0 + 9].reshape(n, 3, 3)
        infos["_F_bearing"] = phys
        infos["speed_rpm"] = rows[:, L.R_SPEED] * RAD_S_TO_RPM
        infos["_speed_rpm"] = phys
        infos["t"] = rows[:, L.R_T]
        infos["_t"] = phys
        failed = stepped & (status != L.ST_OK)
        infos["diverged"] = failed
        infos["_diverged"] = phys
        n_stepped = np.count_nonzero(stepped)
        if n_stepped:
            o = out.copy()
            if n_stepped < n:
                o[~stepped] = 0.0
            infos["reward_terms"] = {
                "torque_ripple": o[:, K.Q_TR], "_torque_ripple": stepped,
                "bearing_force": o[:, K.Q_BF], "_bearing_force": stepped,
                "action_effort": o[:, K.Q_AE], "_action_effort": stepped,
                "failure": o[:, K.Q_FAIL], "_failure": stepped}
            infos["_reward_terms"] = stepped
            if np.count_nonzero(failed):
                reason = np.full(n, None, dtype=object)
                for i in np.flatnonzero(failed):
                    reason[i] = L.STATUS_TEXT[int(status[i])]
                infos["termination_reason"] = reason
                infos["_termination_reason"] = failed
                infos["status"] = status.copy()
                infos["_status"] = failed
            if records is not None:
                if n_stepped < n:
                    records[~stepped] = 0.0
                infos["records"] = records
                infos["_records"] = stepped
        n_reset = np.count_nonzero(reset)
        if n_reset:
            ops = self._ln.ops.copy()
            if n_reset < n:
                ops[~reset] = 0.0
            infos["speed_ref_rpm"] = ops[:, 0]
            infos["_speed_ref_rpm"] = reset
            infos["load_torque_nm"] = ops[:, 1]
            infos["_load_torque_nm"] = reset
            rnd = reset & np.array([o is not None for o in self._ln.overrides])
            if rnd.any():
                names = next(o for o in self._ln.overrides if o is not None).keys()
                sub: dict[str, Any] = {}
                for name in names:
                    sub[name] = np.array([o[name] if o is not None and rnd[i] else 0.0
                                          for i, o in enumerate(self._ln.overrides)])
                    sub["_" + name] = rnd
                infos["randomization"] = sub
                infos["_randomization"] = rnd
            if self.config.load_steps is not None:
                self._load_step_infos(infos, reset)
        return infos

    def _load_step_infos(self, infos: dict[str, Any], reset: np.ndarray) -> None:
        """``info["load_step"]`` of the reset lanes that drew a random load step."""
        drew = reset & np.array([st is not None for st in self._ln.load_steps])
        if not drew.any():
            return
        per_lane = [load_step_info(st) if st is not None and drew[i] else None
                    for i, st in enumerate(self._ln.load_steps)]
        sub: dict[str, Any] = {}
        for name in ("t_start", "duration", "delta_torque_nm"):
            sub[name] = np.array([d[name] if d is not None else 0.0 for d in per_lane])
            sub["_" + name] = drew
        infos["load_step"] = sub
        infos["_load_step"] = drew

    # ------------------------------------------------------------------------- step ---
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                 np.ndarray, dict[str, Any]]:
        """Step every lane (see the class docstring for the autoreset of finished lanes).

        Args:
            actions: (N, 2) ("dq": d and q compensation in units of max_voltage) or (N, 12)
                ("harmonic": the coefficients of ``tasks.HARMONIC_ACTION_NAMES``;
                "harmonic_incremental": their increments), in [-1, 1] (clipped).

        Raises:
            ValueError: actions not of shape (N, 2) / (N, 12) or not finite.
        """
        if not self._started:
            raise RuntimeError("call reset() before step()")
        n = self.num_envs
        cfg = self.config
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (n, cfg.n_action):
            what = ("one d, q action per lane" if cfg.action_mode == "dq" else
                    "12 harmonic coefficients per lane" if cfg.action_mode == "harmonic" else
                    "12 harmonic coefficient increments per lane")
            raise ValueError(f"actions must have shape ({n}, {cfg.n_action}) with action_mode="
                             f"{cfg.action_mode!r} ({what}); got shape {a.shape}")
        if not a.flags.c_contiguous:
            a = np.ascontiguousarray(a)
        if not K.all_finite(a):
            bad = np.flatnonzero(~np.isfinite(a).all(axis=1)).tolist()
            raise ValueError(f"actions must be finite; lanes {bad} are not: {a[bad]!r}")
        mode = self.autoreset_mode
        # small-array numpy reductions cost ~1 us each: count_nonzero and preallocated masks
        # keep the per-step Python overhead low
        n_reset = np.count_nonzero(self._autoreset) if mode is AutoresetMode.NEXT_STEP else 0
        if n_reset:
            reset_now = self._autoreset.copy()
            self._reset_lanes(np.flatnonzero(reset_now), {})
            active = ~reset_now
        else:
            reset_now = self._FALSE.copy()
            active = self._TRUE.copy()
        ln = self._ln
        K.step_lanes(ln.S, ln.SI, ln.K, ln.KI, ln.WORK, ln.BUF, ln.SEG, ln.REC, a,
                     cfg.kernel_mode, cfg.action_period, active, self._ln.OBS, self._ln.OUT)
        out = self._ln.OUT
        status = ln.SI[:, K.IS_STATUS]
        rewards = out[:, K.Q_REWARD].copy()
        if n_reset:
            self._elapsed[active] += 1
            rewards[reset_now] = 0.0
            terminated = active & (status != L.ST_OK)
            truncated = active & (self._elapsed >= self.max_episode_steps)
        else:
            self._elapsed += 1
            terminated = status != L.ST_OK
            truncated = self._elapsed >= self.max_episode_steps
        if cfg.action_period == 1:
            rows = self._ln.REC[:, 0, :].copy()
        else:
            rows = self._ln.REC[self._lanes, ln.SI[:, K.IS_LAST]]
        records = self._ln.REC.copy() if cfg.record_periods else None
        if self._hist is not None:
            self._push_history(active)
        done = terminated | truncated
        if mode is AutoresetMode.SAME_STEP and np.count_nonzero(done):
            out_step = out.copy()
            status_step = status.copy()
            final_obs = np.full(n, None, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = self._ln.OBS[i].copy()
            final_info = self._infos(rows.copy(), done, done, self._FALSE.copy(), out_step,
                                     status_step, records.copy() if records is not None else None)
            lanes = np.flatnonzero(done)
            self._reset_lanes(lanes, {})
            rows[lanes] = self._ln.REC[lanes, self._ln.SI[lanes, K.IS_LAST]]
            infos = self._infos(rows, self._TRUE.copy(), active & ~done, done, out_step,
                                status_step, records)
            infos["final_obs"] = final_obs
            infos["_final_obs"] = done.copy()
            infos["final_info"] = final_info
            infos["_final_info"] = done.copy()
        else:
            infos = self._infos(rows, self._TRUE.copy(), active, reset_now, out, status, records)
            if mode is AutoresetMode.NEXT_STEP:
                self._autoreset = done
        return self._ln.OBS.copy(), rewards, terminated, truncated, infos

    # ----------------------------------------------------------------------- render ---
    def _push_history(self, active: np.ndarray) -> None:
        hist = self._hist
        assert hist is not None  # called with rendering on only
        te = self._ln.REC[:, :, L.R_TE]
        for i in np.flatnonzero(active):
            hist.push(int(i), te[i, :int(self._ln.SI[i, K.IS_NDONE])])

    def render(self) -> tuple[np.ndarray, ...] | None:
        """The recent Te trace and its spectrum of every lane as RGB frames.

        Returns:
            render_mode="rgb_array": one (480, 640, 3) uint8 frame per lane; None otherwise.
        """
        if self._hist is None:
            return None
        cfg = self.config
        ops = self._ln.ops
        frames = []
        for i in range(self.num_envs):
            frames.append(render_frame(self._hist.recent(i), cfg.control_period,
                                       float(ops[i, 0]), cfg.params.motor.pole_pairs,
                                       f"lane {i}: {cfg.scenario_name}, {ops[i, 0]:.0f} "
                                       f"rpm, {ops[i, 1]:.1f} N·m"))
        return tuple(frames)

    def __repr__(self) -> str:
        return (f"IEDSVectorEnv({self.config.reward_mode}, {self.config.scenario_name}, "
                f"num_envs={self.num_envs})")


__all__ = ["AUTORESET_MODES", "IEDSVectorEnv"]
