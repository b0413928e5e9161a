"""Tests of the env's opt-in options: observation="features", action_mode="harmonic_incremental"
and load_steps (single env, batched env, SB3 adapter)."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import ieds_gym
from agents.sb3_vec_env import make_sb3_vec_env
from ieds_gym import tasks as T
from ieds_gym.envs import IEDSEnv, IEDSVectorEnv
from ieds_gym.physics import layout as L
from ieds_gym.physics.params import ParameterError
from ieds_gym.physics.simulator import RPM
from ieds_gym.tasks.scenarios import LoadStepRandomization, condition1, operating_point

from .test_env import _doc_table
from .test_vector_env import test_lanes_equal_single_env_next_step as lanes_equal_next_step
from .test_vector_env import test_lanes_equal_single_env_same_step as lanes_equal_same_step

IDS = list(ieds_gym.ENV_IDS)
F0 = T.N_OBS  # index of the first feature
ALWAYS = LoadStepRandomization(probability=1.0)


def offline_features(rows: np.ndarray, w_ref: float) -> np.ndarray:
    """The documented features, written out in numpy, of the samples held by record rows.

    (2 / n) sum x cos(h theta), (2 / n) sum x sin(h theta) for the d, q current errors and
    the speed error, h = 1, 6, 12, scaled and clipped as the observation is.
    """
    th = rows[:, L.R_TH_E]
    n = len(rows)
    out = []
    for x in (rows[:, L.R_ID_REF] - rows[:, L.R_ID_M], rows[:, L.R_IQ_REF] - rows[:, L.R_IQ_M],
              w_ref - rows[:, L.R_SPEED]):
        for h in (1, 6, 12):
            out += [2.0 / n * np.sum(x * np.cos(h * th)), 2.0 / n * np.sum(x * np.sin(h * th))]
    return np.clip(np.array(out) / T.FEATURE_SCALES, -T.OBS_BOUND, T.OBS_BOUND)


def order1(feat: np.ndarray, signal: int) -> float:
    """Scaled amplitude of the order-1 feature of signal 0 (d), 1 (q) or 2 (speed)."""
    return float(math.hypot(feat[6 * signal], feat[6 * signal + 1]))


# --------------------------------------------------------------------------- features ---
@pytest.mark.parametrize("scenario, n_steps", [
    (condition1(), 320),
    (operating_point(4000, 15), 120),  # field weakening (i_d < 0), W = 38 (37.5 rounded)
])
def test_features_equal_offline_dft(scenario, n_steps):
    """The kernel's running sums equal a direct DFT of the recorded samples over the window.

    The sample behind the observation after step i (taken at the end of its period) is the
    one the next period's record holds (layout.R_* at its start), so obs i is checked against
    the record rows of steps i - W + 2 .. i + 1.
    """
    env = IEDSEnv(scenario=scenario, observation="features", record_periods=True,
                  episode_duration=0.1)
    assert env.observation_space.shape == (T.N_OBS + T.N_FEATURES,)
    obs0, info = env.reset(seed=0)
    w = T.moving_mean_window(4, scenario.speed_rpm, 1e-4)
    w_ref = info["speed_ref_rpm"] * RPM
    rng = np.random.default_rng(0)
    obs, rows = [], []
    for _ in range(n_steps + 1):
        o, *_, info = env.step(rng.uniform(-0.3, 0.3, 2))  # a little injection, any will do
        obs.append(o)
        rows.append(info["records"][0])
    rows = np.array(rows)
    for i in (w - 2, w - 1, w, 2 * w + 3, n_steps - 1):
        expected = offline_features(rows[i - w + 2:i + 2], w_ref)
        np.testing.assert_allclose(obs[i][F0:], expected, rtol=1e-5, atol=2e-6, err_msg=str(i))
    # the reset observation already holds the features of the pre-roll's last period
    assert np.abs(obs0[F0:]).max() > 0.05
    # the plain drive's features are of order 0.1-1 (the scales' purpose)
    amp = np.hypot(obs0[F0::2][:9], obs0[F0 + 1::2][:9])
    assert amp.max() < 2.0 and np.median(amp) > 0.05


def test_features_before_the_buffer_is_full_divide_by_the_count():
    """With a one-period pre-roll the window fills during the episode: sum / count."""
    sc = condition1(settle=1e-4)
    env = IEDSEnv(scenario=sc, observation="features", record_periods=True,
                  episode_duration=0.03)
    obs0, info = env.reset()
    w_ref = info["speed_ref_rpm"] * RPM
    obs, rows = [obs0], []
    for _ in range(200):
        o, *_, info = env.step(np.zeros(2))
        obs.append(o)
        rows.append(info["records"][0])
    rows = np.array(rows)
    # obs0 (after pre-roll period 0) holds the sample in the record of the first step
    np.testing.assert_allclose(obs0[F0:], offline_features(rows[:1], w_ref), rtol=1e-5,
                               atol=2e-6)
    for i in (0, 1, 50, 148, 149, 150, 198):  # obs[i + 1]: after step i, i + 2 samples
        expected = offline_features(rows[max(0, i - 148):i + 2], w_ref)
        np.testing.assert_allclose(obs[i + 1][F0:], expected, rtol=1e-5, atol=2e-6,
                                   err_msg=str(i))


def test_sensor_offset_shows_in_the_speed_not_in_the_measured_currents():
    """A current-sensor offset: the current loop regulates the measured current, so the
    rotating offset term lands in the true current and the speed (docs/MODEL.md §3). The
    paper preset's 1.3 V phase-A DC error, a real first-order current source the sensors do
    see, is switched off here so that the offset is the only first-order source.
    """
    no_dc = {"inverter.dc_error_a": 0.0}
    clean, _ = IEDSEnv(observation="features", params=no_dc).reset()
    offset, _ = IEDSEnv(scenario="sensor_offset", observation="features",
                        params=no_dc).reset()
    f0, f1 = clean[F0:], offset[F0:]
    assert max(order1(f0, 0), order1(f0, 1), order1(f0, 2)) < 0.01  # no first-order source
    # measured: speed 0.98, d current 0.34, q current 0.05 (scaled)
    assert order1(f1, 2) > 0.5  # the speed sees the offset's 0.9 N·m first-order ripple
    assert order1(f1, 0) < 0.5 * order1(f1, 2) and order1(f1, 1) < 0.2 * order1(f1, 2)
    # the 6th and 12th orders (dead time) hardly move
    np.testing.assert_allclose(f1[2:6], f0[2:6], atol=0.05)


def test_features_leave_the_default_elements_and_dynamics_unchanged():
    kw = dict(scenario="condition2", action_period=3, episode_duration=0.06,
              record_periods=True)
    feat, plain = IEDSEnv(observation="features", **kw), IEDSEnv(**kw)
    of, _ = feat.reset(seed=0)
    op, _ = plain.reset(seed=0)
    np.testing.assert_array_equal(of[:F0], op)
    rng = np.random.default_rng(3)
    for _ in range(200):
        a = rng.uniform(-1, 1, 2)
        of, rf, *_, inf_f = feat.step(a)
        op, rp, *_, inf_p = plain.step(a)
        np.testing.assert_array_equal(of[:F0], op)
        np.testing.assert_array_equal(inf_f["records"], inf_p["records"])
        assert rf == rp


def test_decode_observation_and_layout_of_the_options():
    lay = T.observation_layout("features", "harmonic_incremental")
    assert lay.size == T.N_OBS + T.N_FEATURES + T.N_HARMONIC_ACTION == 44
    assert lay.names == T.OBS_NAMES + T.FEATURE_NAMES + T.COEF_OBS_NAMES
    assert (lay.features, lay.coefficients) == (14, 32)
    assert T.observation_layout("default", "harmonic_incremental").coefficients == 14
    assert T.observation_layout().size == T.N_OBS
    assert len(T.FEATURE_NAMES) == len(T.FEATURE_UNITS) == T.FEATURE_SCALES.size == 18
    env = IEDSEnv(observation="features", action_mode="harmonic_incremental", max_voltage=5.0)
    env.reset()
    obs, *_ = env.step(np.full(12, 0.4))
    d = T.decode_observation(obs, max_voltage=5.0, observation="features",
                             action_mode="harmonic_incremental")
    assert d["w_err_cos1"] == pytest.approx(obs[26] * 0.1)
    assert d["iq_err_sin12"] == pytest.approx(obs[25] * 1.0)
    assert d["coef_q_sin12"] == pytest.approx(0.4 * T.INCREMENT_SCALE)
    assert d["i_q_meas"] == pytest.approx(obs[1] * T.CURRENT_SCALE)
    assert set(lay.names) <= set(d)
    batch = T.decode_observation(np.stack([obs, obs]), observation="features",
                                 action_mode="harmonic_incremental")
    assert batch["w_err_sin6"].shape == (2,)
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 44\) with observation='features', "
                                         r"action_mode='harmonic_incremental'"):
        T.decode_observation(obs[:14], observation="features",
                             action_mode="harmonic_incremental")
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 14\)"):
        T.decode_observation(obs)
    # the numpy twin of one signal's features
    th = np.linspace(0.0, 2 * np.pi, 150, endpoint=False)
    x = 3.0 * np.cos(6 * th) - 2.0 * np.sin(th)
    np.testing.assert_allclose(T.demodulate(x, th), [0, -2, 3, 0, 0, 0], atol=1e-12)


def test_docstring_feature_and_coefficient_tables_match_tasks():
    doc = IEDSEnv.__doc__
    header = "| Signal | Unit  | cos1"
    cols = next(ln for ln in doc.splitlines() if ln.strip().startswith(header))
    terms = [c.strip() for c in cols.strip().strip("|").split("|")][2:-1]
    elems = {}  # element number -> (name, unit, scale)
    for r in _doc_table(doc, header):
        scales = [float(v) for v in r[-1].split(",")]
        for j, (term, num) in enumerate(zip(terms, r[2:-1], strict=True)):
            elems[int(num)] = (f"{r[0]}_{term}", r[1], scales[j // 2])
    assert sorted(elems) == list(range(F0, F0 + T.N_FEATURES))
    table = [elems[i] for i in sorted(elems)]
    assert tuple(e[0] for e in table) == T.FEATURE_NAMES
    assert tuple(e[1] for e in table) == T.FEATURE_UNITS
    assert [e[2] for e in table] == T.FEATURE_SCALES.tolist()
    assert f"each element lies in [-{T.OBS_BOUND:g}, {T.OBS_BOUND:g}]" in " ".join(doc.split())
    assert T.COEF_OBS_NAMES == tuple("coef_" + n for n in T.HARMONIC_ACTION_NAMES)
    first, last = T.COEF_OBS_NAMES[0], T.COEF_OBS_NAMES[-1]
    assert f"`tasks.COEF_OBS_NAMES`: `{first}` ... `{last}`" in " ".join(doc.split())


# ---------------------------------------------------------------- incremental mode ---
@pytest.mark.parametrize("observation", ["default", "features"])
def test_incremental_coefficients_are_the_clipped_running_sum(observation):
    env = IEDSEnv(action_mode="harmonic_incremental", observation=observation,
                  action_period=10, record_periods=True, max_voltage=4.0,
                  episode_duration=0.05)
    at = env.config.obs_layout.coefficients
    assert at == (14 if observation == "default" else 32)
    assert env.action_space.shape == (12,)
    assert env.observation_space.shape == (at + 12,)
    obs, _ = env.reset(seed=0)
    assert np.all(obs[at:] == 0.0)
    rng = np.random.default_rng(1)
    bias = np.array([1.0, -1.0, 0.5, -0.5, 0.0, 0.0] * 2)  # drives some into saturation
    coef = np.zeros(12)
    for _ in range(50):
        a = (rng.uniform(-1.5, 1.5, 12) + bias).astype(np.float32)
        coef = np.clip(coef + T.INCREMENT_SCALE * np.clip(a.astype(np.float64), -1, 1), -1, 1)
        obs, r, term, trunc, info = env.step(a)
        np.testing.assert_array_equal(obs[at:], coef.astype(np.float32))
        # the voltage of every period is synthesised from the held coefficients
        rec = info["records"]
        np.testing.assert_allclose(T.harmonic_to_voltage(coef, rec[:, L.R_TH_E], 4.0),
                                   rec[:, [L.R_COMP_D, L.R_COMP_Q]], atol=1e-12)
        assert info["reward_terms"]["action_effort"] == pytest.approx(np.sum(coef ** 2),
                                                                      rel=1e-12)
        if trunc:
            break
    assert coef[0] == 1.0 and coef[1] == -1.0 and coef[6] == 1.0  # saturated
    obs, _ = env.reset()
    assert np.all(obs[at:] == 0.0)  # the held coefficients start at 0 in every episode


def test_incremental_equals_harmonic_with_the_held_coefficients():
    kw = dict(action_period=7, episode_duration=0.0035, record_periods=True,
              scenario="condition2")
    inc = IEDSEnv(action_mode="harmonic_incremental", increment_scale=0.2, **kw)
    har = IEDSEnv(action_mode="harmonic", **kw)
    oi, _ = inc.reset(seed=2)
    oh, _ = har.reset(seed=2)
    np.testing.assert_array_equal(oi[:14], oh)
    rng = np.random.default_rng(5)
    coef = np.zeros(12)
    for _ in range(5):
        a = rng.uniform(-1, 1, 12)
        coef = np.clip(coef + 0.2 * a, -1, 1)
        oi, ri, *_, ii = inc.step(a)
        oh, rh, *_, ih = har.step(coef)
        np.testing.assert_array_equal(oi[:14], oh)
        np.testing.assert_array_equal(ii["records"], ih["records"])
        assert ri == rh


# ------------------------------------------------------------------------ load steps ---
def test_load_steps_reproduce_under_a_seed_and_act():
    # 15 N·m at 10 N·m: a negative step would ask for -5 N·m, refused, so it is redrawn
    ls = LoadStepRandomization(probability=1.0, delta_torque_nm=(15.0, 15.0),
                               duration=(0.03, 0.05))
    kw = dict(episode_duration=0.1, action_period=10)
    env, plain = IEDSEnv(load_steps=ls, **kw), IEDSEnv(**kw)
    steps = []
    for seed in (0, 1, 2, 0):
        _, info = env.reset(seed=seed)
        steps.append(info["load_step"])
    assert steps[0] == steps[3] and steps[0] != steps[1]
    for st in steps:
        assert st["delta_torque_nm"] == 15.0 and 0.03 <= st["duration"] <= 0.05
        assert 0.2 <= st["t_start"] < 0.3
    st = steps[3]
    plain.reset()
    te, te0, t = [], [], []
    for _ in range(env.max_episode_steps):
        *_, info = env.step(np.zeros(2))
        *_, info0 = plain.step(np.zeros(2))
        te.append(info["Te"])
        te0.append(info0["Te"])
        t.append(info["t"])
    te, te0, t = np.array(te), np.array(te0), np.array(t)
    before = t < st["t_start"] - 1e-3
    np.testing.assert_array_equal(te[before], te0[before])  # Condition 1 until the step
    late = (t > st["t_start"] + 0.5 * st["duration"]) & (t < st["t_start"] + st["duration"])
    assert late.sum() >= 10
    assert np.mean(te[late]) == pytest.approx(25.0, abs=1.5)  # 10 + 15 N·m, fed forward


def test_load_steps_probability_and_fixed_scenario_cache():
    env = IEDSEnv(load_steps=True)  # probability 0.5
    drawn = [("load_step" in env.reset(seed=s)[1]) for s in range(40)]
    assert 8 < sum(drawn) < 32
    obs = [env.reset(seed=s)[0] for s in range(3)]
    for o in obs[1:]:  # the step starts after the pre-roll: the cached start is shared
        np.testing.assert_array_equal(o, obs[0])
    off = IEDSEnv(load_steps=LoadStepRandomization(probability=0.0))
    assert all("load_step" not in off.reset(seed=s)[1] for s in range(5))
    signs = {np.sign(IEDSEnv(load_steps=ALWAYS, scenario="random").reset(seed=s)[1]
                     ["load_step"]["delta_torque_nm"]) for s in range(12)}
    assert signs == {-1.0, 1.0}


# -------------------------------------------------------------------- env checkers ---
COMBOS = [dict(observation=o, action_mode=m, load_steps=s)
          for o in T.OBSERVATIONS for m in T.ACTION_MODES for s in (False, True)
          if (o, m, s) != ("default", "dq", False)]


@pytest.mark.parametrize("kw", COMBOS, ids=lambda kw: "-".join(str(v) for v in kw.values()))
def test_env_checkers_on_every_option(kw):
    kw = dict(kw, action_period=1 if kw["action_mode"] == "dq" else 10)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(gym.make(IDS[0], **kw).unwrapped)
        sb3_check_env(gym.make(IDS[1], **kw), warn=True)


# ------------------------------------------------------------ batched env, adapter ---
@pytest.mark.parametrize("kw", [
    dict(observation="features", scenario="random", domain_randomization=True,
         load_steps=True, episode_duration=0.002),
    dict(observation="features", action_mode="harmonic_incremental", action_period=5,
         load_steps=ALWAYS, episode_duration=0.003, record_periods=True),
    dict(action_mode="harmonic_incremental", scenario="condition2", action_period=4,
         increment_scale=0.3, episode_duration=0.002),
])
def test_lanes_equal_single_env(kw):
    venv, env = IEDSVectorEnv(2, **kw), IEDSEnv(**kw)
    assert venv.single_observation_space == env.observation_space
    assert venv.observation_space.shape == (2, *env.observation_space.shape)
    lanes_equal_next_step(kw)  # 3 lanes against 3 single envs, 60 steps, autoresets


def test_lanes_equal_single_env_same_step_with_load_steps():
    lanes_equal_same_step(dict(observation="features", action_mode="harmonic_incremental",
                               action_period=5, load_steps=ALWAYS, episode_duration=0.002))


def test_same_seed_same_trajectory_with_the_options():
    kw = dict(observation="features", action_mode="harmonic_incremental", action_period=10,
              scenario="random", load_steps=ALWAYS, episode_duration=0.02)
    acts = np.random.default_rng(0).uniform(-1, 1, (20, 12))
    runs = []
    for seed in (3, 3, 4):
        env = IEDSEnv(**kw)
        o, info = env.reset(seed=seed)
        traj = [o] + [env.step(a)[0] for a in acts]
        runs.append((np.array(traj), info["load_step"]))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]
    assert not np.array_equal(runs[0][0], runs[2][0]) and runs[0][1] != runs[2][1]


def test_sb3_adapter_and_render_with_the_options():
    kw = dict(observation="features", action_mode="harmonic_incremental", action_period=10,
              load_steps=True, episode_duration=0.003)
    venv = make_sb3_vec_env(IDS[0], num_envs=2, **kw)
    assert venv.observation_space.shape == (44,)
    obs = venv.reset()
    assert obs.shape == (2, 44)
    for _ in range(3):
        obs, rew, dones, infos = venv.step(np.full((2, 12), 0.5, np.float32))
    assert dones.all() and obs.shape == (2, 44)
    assert infos[0]["terminal_observation"].shape == (44,)
    np.testing.assert_allclose(infos[0]["terminal_observation"][32:], 3 * 0.5 * 0.05,
                               rtol=1e-6)
    env = gym.make(IDS[0], render_mode="rgb_array", **kw)
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(12, np.float32))
    assert env.render().shape == (480, 640, 3)
    vr = IEDSVectorEnv(2, render_mode="rgb_array", **kw)
    vr.reset(seed=0)
    vr.step(np.zeros((2, 12)))
    assert len(vr.render()) == 2


# ----------------------------------------------------------------------- bad input ---
@pytest.mark.parametrize("kwargs, match", [
    (dict(observation="pixels"), r"observation = 'pixels' is unknown; allowed: "
                                 r"\['default', 'features'\]"),
    (dict(observation=None), r"observation = None is unknown; allowed"),
    (dict(action_mode="incremental"), r"action_mode = 'incremental' is unknown; allowed: "
                                      r"\['dq', 'harmonic', 'harmonic_incremental'\]"),
    (dict(increment_scale=0.0), r"increment_scale = 0.0 is outside the allowed range \(0, 1\]"),
    (dict(increment_scale=1.5), r"increment_scale = 1.5 is outside the allowed range"),
    (dict(increment_scale=float("nan")), r"increment_scale = nan is outside"),
    (dict(increment_scale=True), r"increment_scale = True is outside"),
    (dict(load_steps="yes"), r"load_steps = 'yes': allowed: True, False or a "
                             r"ieds_gym.tasks.scenarios.LoadStepRandomization"),
    (dict(load_steps=1), r"load_steps = 1: allowed: True, False"),
])
def test_bad_option_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        IEDSEnv(**kwargs)
    with pytest.raises(ValueError, match=match):
        IEDSVectorEnv(2, **kwargs)


@pytest.mark.parametrize("kwargs, match", [
    (dict(probability=1.5), r"probability = 1.5: allowed range \[0, 1\]"),
    (dict(delta_torque_nm=(5.0, 2.0)), r"delta_torque_nm = \(5.0, 2.0\): allowed: a tuple "
                                       r"\(low, high\) N·m with 0 < low <= high"),
    (dict(duration=(0.0, 0.1)), r"duration = \(0.0, 0.1\).*0 < low <= high"),
    (dict(node="axle"), r"node = 'axle' is unknown; allowed: \['body', 'differential'"),
    (dict(feedforward=1), r"feedforward = 1: allowed: True or False"),
])
def test_bad_load_step_ranges(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        LoadStepRandomization(**kwargs)
    assert issubclass(ParameterError, ValueError)


def test_a_load_step_the_drive_cannot_hold_is_refused_by_name():
    # 35-40 N·m more at 4775 rpm, 30 N·m: beyond the envelope either way (and below 0 N·m)
    ls = LoadStepRandomization(probability=1.0, delta_torque_nm=(35.0, 40.0))
    env = IEDSEnv(scenario=operating_point(4775, 30), load_steps=ls)
    with pytest.raises(ParameterError, match=r"load_steps: no admissible load step in 100 "
                                             r"draws at 4775 rpm, 30 N·m"):
        env.reset(seed=0)
