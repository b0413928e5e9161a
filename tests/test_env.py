"""Tests of the single Gymnasium environment (ieds_gym.envs.IEDSEnv) and the task layer."""

from __future__ import annotations

import math
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import ieds_gym
from ieds_gym import tasks as T
from ieds_gym.envs import IEDSEnv, max_episode_steps
from ieds_gym.envs import _kernels as K
from ieds_gym.physics import layout as L
from ieds_gym.physics.params import ParameterError
from ieds_gym.physics.simulator import Simulator
from ieds_gym.tasks.scenarios import condition1, condition2

IDS = list(ieds_gym.ENV_IDS)
ZERO = np.zeros(2, np.float32)


def rollout(env: gym.Env, n: int, policy=None, seed: int | None = None):
    """Run n steps (no reset inside); return obs, rewards and infos."""
    obs, _ = env.reset(seed=seed)
    out_obs, rewards, infos = [], [], []
    for _ in range(n):
        a = ZERO if policy is None else policy(obs)
        obs, r, term, trunc, info = env.step(a)
        out_obs.append(obs)
        rewards.append(r)
        infos.append(info)
        if term or trunc:
            break
    return np.array(out_obs), np.array(rewards), infos


def p_gain_policy(obs: np.ndarray, gain_v_per_a: float = 0.2, max_voltage: float = 10.0):
    """Hand-made compensation: a proportional term on the measured current error.

    comp = -g (i_meas - i_ref) in d and q, g = 0.2 V/A: the same sign as the drive's own
    current-PI proportional action (K_p = 0.16 V/A at 200 Hz bandwidth), so it raises the
    current-loop gain at the ripple harmonics (1st at 66.7 Hz, 6th at 400 Hz).
    """
    err = (obs[0:2] - obs[2:4]) * T.CURRENT_SCALE
    return (-gain_v_per_a * err / max_voltage).astype(np.float32)


# ---------------------------------------------------------------------- registration ---
@pytest.mark.parametrize("env_id", IDS)
def test_registered(env_id):
    spec = gym.spec(env_id)
    assert spec.max_episode_steps is None  # the env's own arguments decide (Episode End)
    assert spec.vector_entry_point == "ieds_gym.envs.vector:IEDSVectorEnv"
    env = gym.make(env_id)
    assert not isinstance(env, gym.wrappers.TimeLimit)
    assert env.unwrapped.config.reward_mode == ieds_gym.ENV_IDS[env_id]
    assert env.unwrapped.max_episode_steps == env.spec.max_episode_steps == max_episode_steps()
    assert max_episode_steps() == 5000
    assert env.unwrapped.metadata["control_period"] == 1e-4
    assert env.unwrapped.metadata["dt"] == 10e-6


@pytest.mark.filterwarnings("ignore:.*is out of date:DeprecationWarning")
@pytest.mark.parametrize("env_id", IDS)
def test_v0_ids_are_deprecated_in_favour_of_v1(env_id):
    # the dynamics changed at v1 (Version History): the old id must not silently give v1
    assert env_id.endswith("-v1")
    old = env_id[:-1] + "0"
    with pytest.raises(gym.error.DeprecatedEnv, match=env_id):
        gym.make(old)


def test_version_is_the_installed_package_version():
    from importlib.metadata import version

    assert ieds_gym.__version__ == version("ieds-gym")


def test_signature_is_the_one_list_of_arguments():
    """IEDSEnv(**kwargs) shows EnvArgs' fields and defaults; the docstring table lists them."""
    import dataclasses
    import inspect

    from ieds_gym.envs import EnvArgs, IEDSVectorEnv

    fields = {f.name: f.default for f in dataclasses.fields(EnvArgs)}
    sig = inspect.signature(IEDSEnv)
    assert {k: p.default for k, p in sig.parameters.items()} == fields
    vsig = inspect.signature(IEDSVectorEnv)
    assert list(vsig.parameters)[:3] == ["num_envs", "max_episode_steps", "autoreset_mode"]
    assert {k: vsig.parameters[k].default for k in fields} == fields
    table = re.findall(r"^\s*\| `(\w+)`\s*\|[^|]*\|\s*([^|]+?)\s*\|$", IEDSEnv.__doc__,
                       re.MULTILINE)
    assert tuple(name for name, _ in table) == tuple(fields)
    for name, shown in table:
        if shown in ("set by the id", "see Rewards", "the scenario's"):
            continue
        d = fields[name]
        assert shown.strip('"') == str(d) or (isinstance(d, float) and float(shown) == d), name


# ----------------------------------------------------------------------- env checkers ---
@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env(env_id, render_mode):
    env = gym.make(env_id, render_mode=render_mode)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # the raw env, as Gymnasium's checker recommends (it warns on a wrapped env)
        gym_check_env(env.unwrapped)
    # The wrapped env: the only allowed warning is the checker's note that the env is wrapped
    # (TimeLimit, OrderEnforcing, PassiveEnvChecker from gymnasium.make).
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env)
    msgs = [str(w.message) for w in caught]
    unexpected = [m for m in msgs if "is different from the unwrapped version" not in m]
    assert not unexpected, unexpected


@pytest.mark.parametrize("env_id", IDS)
def test_sb3_check_env(env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(gym.make(env_id), warn=True)


def test_passive_checker_silent_over_steps():
    env = gym.make(IDS[0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.reset(seed=0)
        for _ in range(10):
            env.step(env.action_space.sample())


# ------------------------------------------------------------------------ docstring ---
def _doc_table(doc: str, header: str) -> list[list[str]]:
    lines = doc.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.strip().startswith(header))
    rows = []
    for ln in lines[start + 2:]:
        ln = ln.strip()
        if not ln.startswith("|"):
            break
        rows.append([c.strip() for c in ln.strip("|").split("|")])
    return rows


def test_docstring_observation_table_matches_layout():
    rows = _doc_table(IEDSEnv.__doc__, "| Num | Observation")
    assert [int(r[0]) for r in rows] == list(range(T.N_OBS))
    assert tuple(r[1] for r in rows) == T.OBS_NAMES
    assert tuple(r[2] for r in rows) == T.OBS_UNITS
    assert [float(r[3]) for r in rows] == T.OBS_SCALES.tolist()
    assert [float(r[4]) for r in rows] == T.OBS_LOW.tolist()
    assert [float(r[5]) for r in rows] == T.OBS_HIGH.tolist()
    sections = re.findall(r"^\s*## (.+)$", IEDSEnv.__doc__, flags=re.M)
    for s in ("Description", "Action Space", "Observation Space", "Rewards", "Starting State",
              "Episode End", "Arguments", "Version History"):
        assert s in sections


def test_docstring_reward_table_matches_defaults():
    rows = _doc_table(IEDSEnv.__doc__, "| Term")
    assert tuple(r[0] for r in rows) == T.REWARD_TERMS
    for r in rows:
        assert float(r[2]) == T.DEFAULT_REWARD_WEIGHTS["torque_ripple"][r[0]]
        assert float(r[3]) == T.DEFAULT_REWARD_WEIGHTS["bearing_force"][r[0]]
    args = _doc_table(IEDSEnv.__doc__, "| Parameter")
    assert tuple(r[0].strip("`") for r in args) == ieds_gym.envs.ENV_ARGS


# ------------------------------------------------------------------- determinism ---
def _random_actions(seed: int, n: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.2, 1.2, (n, 2)).astype(np.float32)


def test_same_seed_same_trajectory_different_seed_differs():
    acts = _random_actions(0, 300)
    kw = dict(scenario="random", domain_randomization=True)
    runs = []
    for seed in (3, 3, 4):
        env = IEDSEnv(**kw)
        obs0, info0 = env.reset(seed=seed)
        traj = [obs0]
        rew = []
        for a in acts:
            o, r, *_, info = env.step(a)
            traj.append(o)
            rew.append(r)
        runs.append((np.array(traj), np.array(rew), info0, info))
    (o1, r1, i1, f1), (o2, r2, i2, f2), (o3, r3, i3, _) = runs
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)
    assert i1["randomization"] == i2["randomization"]
    assert f1["Te"] == f2["Te"]
    assert not np.array_equal(o1, o3)
    assert i1["speed_ref_rpm"] != i3["speed_ref_rpm"]
    assert i1["randomization"] != i3["randomization"]


def test_seed_none_continues_the_stream():
    env = IEDSEnv(scenario="random")
    _, a = env.reset(seed=11)
    _, b = env.reset()
    _, c = env.reset(seed=11)
    assert a["speed_ref_rpm"] == c["speed_ref_rpm"]
    assert a["speed_ref_rpm"] != b["speed_ref_rpm"]


def test_deterministic_scenario_cached_and_unshared():
    env = IEDSEnv()
    o1, i1 = env.reset(seed=1)
    o1_copy = o1.copy()
    o1[:] = 99.0
    i1["F_bearing"][:] = 0.0
    env.step(ZERO)
    o2, i2 = env.reset(seed=2)  # the seed changes nothing without randomisation
    np.testing.assert_array_equal(o2, o1_copy)
    assert np.all(i2["F_bearing"] != 0.0)
    a, *_ = env.step(ZERO)
    b, *_ = env.step(ZERO)
    assert not np.shares_memory(a, b)
    fresh = IEDSEnv()
    f0, _ = fresh.reset()
    np.testing.assert_array_equal(f0, o1_copy)
    np.testing.assert_array_equal(fresh.step(ZERO)[0], a)  # computed start == cached start


# ---------------------------------------------------------------- finite, in space ---
@pytest.mark.parametrize("kw", [
    dict(scenario="random", domain_randomization=True, episode_duration=0.05),
    dict(scenario="condition2", max_voltage=30.0, action_period=4, episode_duration=0.1),
    dict(scenario="sensor_offset", reward_mode="bearing_force", bearing_directions="xyz"),
])
def test_long_random_rollout_finite_inside_space(kw):
    env = IEDSEnv(**kw)
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    n_ep = 0
    for _ in range(6000):
        assert env.observation_space.contains(obs)
        obs, r, term, trunc, info = env.step(env.action_space.sample() * 1.5)
        assert np.isfinite(r)
        assert all(math.isfinite(v) for v in info["reward_terms"].values())
        if term or trunc:
            assert not term, info.get("termination_reason")
            n_ep += 1
            obs, _ = env.reset()
    assert env.observation_space.contains(obs)
    assert n_ep >= 1


# -------------------------------------------------------------- zero action = plant ---
def _sim_records(scenario, n_periods):
    sim = Simulator(scenario.params())
    sim.reset(scenario.speed_rpm, scenario.torque_nm)
    t = np.arange(n_periods) * sim.T_s
    return sim.run(n_periods, ext=scenario.external_torque(sim.p, t)).records


def test_zero_action_reproduces_condition1():
    env = IEDSEnv(scenario="condition1", record_periods=True)
    _, _, infos = rollout(env, 5000)
    assert len(infos) == 5000
    te = np.array([i["Te"] for i in infos])
    rec = _sim_records(condition1(), 2000 + 5000)[2000:]
    pp_env, pp_sim = np.ptp(te), np.ptp(rec[:, L.R_TE])
    assert abs(pp_env - pp_sim) <= 1e-3 * pp_sim
    assert 2.0 < pp_sim < 2.7  # the calibrated 2.37 N·m of the paper, over 0.5 s here
    # in fact bit for bit: the env runs the simulator's kernel
    np.testing.assert_array_equal(te, rec[:, L.R_TE])
    np.testing.assert_array_equal([i["t"] for i in infos], rec[:, L.R_T])
    np.testing.assert_array_equal(np.array([i["F_bearing"] for i in infos]).reshape(-1, 9),
                                  rec[:, L.R_FB0:L.R_FB0 + 9])
    np.testing.assert_array_equal([i["records"][0] for i in infos], rec)


def test_zero_action_condition2_shock_inside_episode():
    env = IEDSEnv(scenario="condition2")
    _, _, infos = rollout(env, 5000)
    te = np.array([i["Te"] for i in infos])
    t = np.array([i["t"] for i in infos])
    rec = _sim_records(condition2(), 2000 + 5000)[2000:]
    np.testing.assert_array_equal(te, rec[:, L.R_TE])
    assert t[0] == pytest.approx(0.2) and t[-1] == pytest.approx(0.6999)
    before = te[(t > 0.45) & (t < 0.5)].mean()
    during = te[(t >= 0.5) & (t < 0.55)]
    assert before == pytest.approx(10.0, abs=0.2)
    # the shock reaches the motor (through the drivetrain's 8.5 Hz mode: Te peaks ~24 N·m)
    assert during.mean() > 15.0 and during.max() > 20.0


def test_action_period_averages_terms_and_reports_last_period():
    base = IEDSEnv(record_periods=True)
    _, _, inf1 = rollout(base, 50)
    env = IEDSEnv(action_period=5, record_periods=True)
    assert env.max_episode_steps == 1000
    _, rew5, inf5 = rollout(env, 10)
    for j, info in enumerate(inf5):
        periods = inf1[5 * j:5 * j + 5]
        assert info["Te"] == periods[-1]["Te"]
        assert info["records"].shape == (5, L.N_REC)
        np.testing.assert_array_equal(info["records"][:, L.R_TE], [p["Te"] for p in periods])
        assert info["reward_terms"]["torque_ripple"] == pytest.approx(
            np.mean([p["reward_terms"]["torque_ripple"] for p in periods]), rel=1e-12)
    assert np.all(rew5 < 0)


# ------------------------------------------------------------ reward and policies ---
def test_reward_terms_match_moving_mean_oracle():
    """torque_ripple and bearing_force against a direct moving mean over one electrical period
    (W = 150 samples at 1000 rpm) of the simulator's records, pre-roll included."""
    n, w = 600, 150
    env = IEDSEnv(scenario="condition1")
    _, _, infos = rollout(env, n)
    rec = _sim_records(condition1(), 2000 + n)
    te = rec[:, L.R_TE]
    fz = rec[:, [L.R_FB0 + 2, L.R_FB0 + 5, L.R_FB0 + 8]]
    for j in (0, 1, 149, 150, 151, 599):
        k = 2000 + j
        tr = ((te[k] - te[k - w + 1:k + 1].mean()) / T.TORQUE_RIPPLE_SCALE) ** 2
        bf = np.mean(((fz[k] - fz[k - w + 1:k + 1].mean(axis=0)) / T.BEARING_FORCE_SCALE) ** 2)
        assert infos[j]["reward_terms"]["torque_ripple"] == pytest.approx(tr, rel=1e-9,
                                                                           abs=1e-12)
        assert infos[j]["reward_terms"]["bearing_force"] == pytest.approx(bf, rel=1e-9,
                                                                           abs=1e-12)


def test_reward_is_weighted_sum_of_terms():
    w = {"torque_ripple": 2.0, "bearing_force": 0.5, "action_effort": 0.3}
    env = IEDSEnv(reward_weights=w)
    env.reset()
    obs, r, term, trunc, info = env.step(np.array([0.3, -0.4], np.float32))
    terms = info["reward_terms"]
    assert set(terms) == set(T.REWARD_TERMS)
    assert terms["action_effort"] == pytest.approx(0.3 ** 2 + 0.4 ** 2, rel=1e-6)
    assert terms["failure"] == 0.0
    expected = -(2.0 * terms["torque_ripple"] + 0.5 * terms["bearing_force"]
                 + 0.3 * terms["action_effort"] + T.FAILURE_WEIGHT * terms["failure"])
    assert r == pytest.approx(expected, rel=1e-12)
    for key in ("Te", "Te_est", "i_d", "i_q", "F_mesh1", "F_mesh2", "speed_rpm", "t"):
        assert isinstance(info[key], float)
    assert info["F_bearing"].shape == (3, 3)
    assert info["diverged"] is False
    assert obs[T.O_PREV_D] == pytest.approx(0.3) and obs[T.O_PREV_Q] == pytest.approx(-0.4)


def test_bearing_force_mode_uses_bearing_term():
    env = gym.make("ieds_gym/BearingForce-v1")
    env.reset()
    _, r, *_, info = env.step(ZERO)
    assert r == pytest.approx(-info["reward_terms"]["bearing_force"], rel=1e-12)


def test_hand_made_policy_lowers_torque_ripple():
    n = 3000
    _, r0, i0 = rollout(IEDSEnv(), n)
    _, r1, i1 = rollout(IEDSEnv(), n, policy=p_gain_policy)
    tr0 = np.mean([i["reward_terms"]["torque_ripple"] for i in i0])
    tr1 = np.mean([i["reward_terms"]["torque_ripple"] for i in i1])
    assert tr1 < 0.5 * tr0  # about 0.43 -> 0.10
    assert r1.mean() > r0.mean()
    pp0 = np.ptp([i["Te"] for i in i0])
    pp1 = np.ptp([i["Te"] for i in i1])
    assert pp1 < 0.8 * pp0


def test_destabilising_policy_is_terminated_not_nan():
    # Positive feedback on the current error at the full inverter voltage. With the default
    # abort limit (2 x peak current = 1310 A) the drive saturates at about 1150 A, so the test
    # lowers the limit to the peak-torque current (655 A).
    env = IEDSEnv(params={"control.abort_current_factor": 1.0}, max_voltage=66.0)
    obs, _ = env.reset()
    n_steps = 0
    for _ in range(5000):
        err = (obs[0:2] - obs[2:4]) * T.CURRENT_SCALE
        obs, r, term, trunc, info = env.step(np.clip(1.0 * err / 66.0, -1, 1))
        n_steps += 1
        assert np.all(np.isfinite(obs)) and np.isfinite(r)
        assert env.observation_space.contains(obs)
        if term:
            break
    assert term and n_steps < 1000
    assert info["diverged"] is True
    assert info["termination_reason"] == L.STATUS_TEXT[L.ST_OVERCURRENT]
    assert info["reward_terms"]["failure"] == 1.0
    assert r <= -T.FAILURE_WEIGHT
    with pytest.raises(gym.error.ResetNeeded):
        env.step(ZERO)
    env.reset()
    env.step(ZERO)


def test_non_finite_state_is_terminated_with_last_finite_observation():
    # white box: poison the physics state, as a numerical blow-up would
    env = IEDSEnv()
    env.reset()
    obs_before, *_ = env.step(ZERO)
    env._lanes.S[0, K.S_X + L.X_IQ] = np.nan
    obs, r, term, trunc, info = env.step(ZERO)
    assert term and info["diverged"]
    assert info["termination_reason"] == L.STATUS_TEXT[L.ST_NONFINITE]
    np.testing.assert_array_equal(obs, obs_before)  # the last finite observation
    assert np.isfinite(r) and r <= -T.FAILURE_WEIGHT
    assert all(math.isfinite(v) for v in info["reward_terms"].values())


# ------------------------------------------------------------------ harmonic mode ---
def _hand_synthesis(coef: np.ndarray, th: float, vmax: float) -> tuple[float, float]:
    """The documented synthesis written out term by term (Action Space)."""
    c = np.clip(coef.astype(np.float64), -1.0, 1.0)
    ud = (c[0] * math.cos(th) + c[1] * math.sin(th) + c[2] * math.cos(6 * th)
          + c[3] * math.sin(6 * th) + c[4] * math.cos(12 * th) + c[5] * math.sin(12 * th))
    uq = (c[6] * math.cos(th) + c[7] * math.sin(th) + c[8] * math.cos(6 * th)
          + c[9] * math.sin(6 * th) + c[10] * math.cos(12 * th) + c[11] * math.sin(12 * th))
    return (min(max(vmax * ud, -vmax), vmax), min(max(vmax * uq, -vmax), vmax))


def test_harmonic_constant_coefficients_reproduce_hand_computed_voltage():
    vmax, ap = 4.0, 30
    env = gym.make(IDS[0], action_mode="harmonic", action_period=ap, max_voltage=vmax,
                   record_periods=True, episode_duration=0.03)
    assert env.action_space.shape == (T.N_HARMONIC_ACTION,)
    assert env.observation_space.shape == (T.N_OBS,)
    obs, _ = env.reset(seed=0)
    coef = np.array([0.1, -0.2, 0.05, 0.3, -0.1, 0.02, 0.15, 0.4, -0.25, 0.1, 0.05, -0.3],
                    np.float32)
    th_obs = math.atan2(float(obs[T.O_SIN1]), float(obs[T.O_COS1]))
    for step in range(3):
        obs, r, term, trunc, info = env.step(coef)
        rec = info["records"]
        assert rec.shape == (ap, L.N_REC)
        if step == 0:  # the first period uses the angle the agent observed
            assert math.remainder(rec[0, L.R_TH_E] - th_obs, 2 * math.pi) == \
                pytest.approx(0.0, abs=1e-6)
        # the angle advances by omega_e T_s per period: the voltage is synthesised per period
        assert np.ptp(rec[:, L.R_COMP_D]) > 0.1
        for j in range(ap):
            vd, vq = _hand_synthesis(coef, rec[j, L.R_TH_E], vmax)
            assert rec[j, L.R_COMP_D] == pytest.approx(vd, abs=1e-12)
            assert rec[j, L.R_COMP_Q] == pytest.approx(vq, abs=1e-12)
        np.testing.assert_allclose(
            T.harmonic_to_voltage(coef, rec[:, L.R_TH_E], vmax),
            rec[:, [L.R_COMP_D, L.R_COMP_Q]], atol=1e-12)
        # observed previous action: the last period's voltage / max_voltage
        assert obs[T.O_PREV_D] == np.float32(rec[-1, L.R_COMP_D] / vmax)
        assert obs[T.O_PREV_Q] == np.float32(rec[-1, L.R_COMP_Q] / vmax)
        effort = float(np.sum(coef.astype(np.float64) ** 2))
        assert info["reward_terms"]["action_effort"] == pytest.approx(effort, rel=1e-12)
        assert r == pytest.approx(-(info["reward_terms"]["torque_ripple"]
                                    + T.ACTION_EFFORT_WEIGHT * effort), rel=1e-12)


def test_harmonic_voltage_is_clipped_and_coefficients_too():
    env = IEDSEnv(action_mode="harmonic", action_period=40, max_voltage=5.0,
                  record_periods=True, episode_duration=0.004)
    env.reset()
    coef = np.full(12, 3.0)
    _, _, _, _, info = env.step(coef)
    comp = info["records"][:, [L.R_COMP_D, L.R_COMP_Q]]
    assert np.all(np.abs(comp) <= 5.0) and np.isclose(np.abs(comp).max(), 5.0)
    assert info["reward_terms"]["action_effort"] == 12.0  # coefficients clipped to 1


def test_harmonic_zero_coefficients_equal_dq_zero_action():
    kw = dict(action_period=25, episode_duration=0.01, record_periods=True,
              scenario="condition2")
    h, d = IEDSEnv(action_mode="harmonic", **kw), IEDSEnv(**kw)
    oh, _ = h.reset(seed=1)
    od, _ = d.reset(seed=1)
    np.testing.assert_array_equal(oh, od)
    for _ in range(4):
        oh, rh, *_, ih = h.step(np.zeros(12, np.float32))
        od, rd, *_, idq = d.step(ZERO)
        np.testing.assert_array_equal(oh, od)
        np.testing.assert_array_equal(ih["records"], idq["records"])
        assert rh == rd


@pytest.mark.parametrize("env_id", IDS)
def test_harmonic_mode_env_checkers(env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(gym.make(env_id, action_mode="harmonic", action_period=10).unwrapped)
        sb3_check_env(gym.make(env_id, action_mode="harmonic", action_period=10), warn=True)


def test_docstring_harmonic_action_table_matches_tasks():
    header = "| Axis | cos1"
    cols = next(ln for ln in IEDSEnv.__doc__.splitlines() if ln.strip().startswith(header))
    terms = [c.strip() for c in cols.strip().strip("|").split("|")][1:]
    names = {int(num): f"{r[0]}_{term}" for r in _doc_table(IEDSEnv.__doc__, header)
             for term, num in zip(terms, r[1:], strict=True)}
    assert sorted(names) == list(range(T.N_HARMONIC_ACTION))
    assert tuple(names[i] for i in range(T.N_HARMONIC_ACTION)) == T.HARMONIC_ACTION_NAMES
    dq = _doc_table(IEDSEnv.__doc__, "| Num | Action          |")
    assert [r[1] for r in dq] == ["comp_d", "comp_q"]
    assert T.HARMONIC_ORDERS == (1, 6, 12)


def test_harmonic_bad_inputs():
    with pytest.raises(ValueError, match=r"action_mode = 'fourier' is unknown.*'harmonic'"):
        IEDSEnv(action_mode="fourier")
    env = IEDSEnv(action_mode="harmonic")
    env.reset()
    with pytest.raises(ValueError, match=r"shape \(12,\) with action_mode='harmonic'"):
        env.step(np.zeros(2))
    bad = np.zeros(12)
    bad[5] = np.nan
    with pytest.raises(ValueError, match="finite"):
        env.step(bad)
    with pytest.raises(ValueError, match=r"shape \(12,\)"):
        T.harmonic_to_voltage(np.zeros(2), 0.0, 1.0)


# ----------------------------------------------------------------------- bad input ---
@pytest.mark.parametrize("action", [
    np.array([np.nan, 0.0]), np.array([0.0, np.inf]), np.array([-np.inf, 0.0]),
    np.zeros(3), np.zeros((1, 2)), np.zeros(1), [0.0], 0.0,
])
def test_bad_action_raises(action):
    env = IEDSEnv()
    env.reset()
    with pytest.raises(ValueError, match="action"):
        env.step(action)


def test_out_of_range_action_is_clipped():
    a, b = IEDSEnv(), IEDSEnv()
    a.reset()
    b.reset()
    oa, ra, *_ = a.step(np.array([5.0, -3.0]))
    ob, rb, *_ = b.step(np.array([1.0, -1.0]))
    np.testing.assert_array_equal(oa, ob)
    assert ra == rb
    assert list(T.action_to_voltage([5.0, -3.0], 10.0)) == [10.0, -10.0]


@pytest.mark.parametrize("kwargs, match", [
    (dict(scenaro="condition1"), r"^IEDSEnv\.__init__\(\) got an unexpected keyword argument "
                                 r"'scenaro'; allowed: \[.*'scenario'"),
    (dict(scenario="condition3"), r"scenario = 'condition3'.*allowed.*'condition1'"),
    (dict(reward_mode="speed"), r"reward_mode.*allowed.*'torque_ripple'"),
    (dict(reward_weights={"ripple": 1.0}), r"unknown term 'ripple'.*allowed.*'torque_ripple'"),
    (dict(reward_weights={"failure": -1.0}), r"reward_weights\['failure'\].*\[0, inf\)"),
    (dict(max_voltage=100.0), r"max_voltage = 100.0 V.*allowed range \(0, 66.4\]"),
    (dict(max_voltage=0.0), r"max_voltage.*allowed range"),
    (dict(episode_duration=0.00015), r"episode_duration.*whole number.*allowed: multiples"),
    (dict(episode_duration=-1.0), r"episode_duration.*allowed range"),
    (dict(action_period=3), r"episode_duration = 0.5 s is not a whole number"),
    (dict(action_period=0), r"action_period = 0.*allowed"),
    (dict(dt=3e-5), r"dt = 3e-05 s does not divide"),
    (dict(dt=25e-6), r"dt = 2.5e-05 s.*(does not divide|stability)"),
    (dict(params="papr"), r"preset 'papr' is unknown; allowed"),
    (dict(params={"motor.R": 1.0}), r"parameter 'motor.R' is unknown"),
    (dict(params={"motor.R_s": -1.0}), r"motor.R_s = -1.0.*allowed range"),
    (dict(domain_randomization="yes"), r"domain_randomization.*allowed: True, False"),
    (dict(bearing_directions="w"), r"bearing_directions = 'w'.*allowed.*'xyz'"),
    (dict(render_mode="human"), r"render_mode = 'human'.*allowed.*'rgb_array'"),
    (dict(record_periods=1), r"record_periods.*allowed: True or False"),
])
def test_bad_make_arguments(kwargs, match):
    err = TypeError if "scenaro" in kwargs else ValueError
    with pytest.raises(err, match=match):
        IEDSEnv(**kwargs)


def test_bad_make_arguments_through_gymnasium_make():
    with pytest.raises(TypeError, match=r"^IEDSEnv\.__init__\(\) got an unexpected keyword "
                                        r"argument 'foo'; allowed: \['reward_mode'"):
        gym.make(IDS[0], foo=1)
    with pytest.raises(ValueError, match=r"scenario = 'nope'.*allowed"):
        gym.make(IDS[1], scenario="nope")
    with pytest.raises(ParameterError):
        gym.make(IDS[0], scenario=condition1(speed_rpm=20000.0))


def test_reset_options():
    env = IEDSEnv(scenario="condition1")
    _, info = env.reset(options={"speed_rpm": 1500.0, "torque_nm": 5.0})
    assert info["speed_ref_rpm"] == 1500.0 and info["load_torque_nm"] == 5.0
    assert info["speed_rpm"] == pytest.approx(1500.0, rel=1e-2)
    _, info = env.reset()
    assert info["speed_ref_rpm"] == 1000.0
    with pytest.raises(ValueError, match=r"reset options \['speed'\] are unknown; allowed"):
        env.reset(options={"speed": 1.0})
    with pytest.raises(ParameterError, match="speed_rpm"):
        env.reset(options={"speed_rpm": 1e5})


# ------------------------------------------------------------- truncation, render ---
#: (episode_duration s, action_period): each a whole number of agent steps; (1.0, 1) is
#: twice the old fixed TimeLimit of 5000 steps.
LENGTHS = [(0.0006, 1), (0.0006, 2), (0.0006, 3), (0.0012, 4), (0.003, 5), (0.0036, 6),
           (0.1, 10), pytest.param(0.5, 1, marks=pytest.mark.slow),
           pytest.param(1.0, 1, marks=pytest.mark.slow)]


@pytest.mark.parametrize("duration, period", LENGTHS)
def test_make_ends_the_episode_where_asked(duration, period):
    n = max_episode_steps(duration, period)
    assert n == round(duration / (period * 1e-4))
    for kw in ({}, {"max_episode_steps": n}, {"max_episode_steps": -1}):
        env = gym.make(IDS[0], episode_duration=duration, action_period=period, **kw)
        assert env.spec.max_episode_steps == n  # the env's own length, whatever the wrappers
        env.reset()
        for k in range(1, n + 1):
            *_, term, trunc, info = env.step(ZERO)
            assert not term and trunc == (k == n), (k, n)
        assert info["t"] == pytest.approx(0.2 + duration - 1e-4)  # the last period's start


def test_a_contradicting_time_limit_is_an_error():
    env = gym.make(IDS[0], episode_duration=1.0, max_episode_steps=5000)
    with pytest.raises(ValueError, match=r"max_episode_steps = 5000 contradicts "
                                         r"episode_duration = 1 s .* = 10000 steps"):
        env.reset()
    env = gym.make(IDS[0], episode_duration=0.01, action_period=2)
    assert env.unwrapped.max_episode_steps == 50
    env.reset()  # no TimeLimit in the way
    with pytest.raises(ValueError, match=r"max_episode_steps = 7 contradicts"):
        gym.make(IDS[0], max_episode_steps=7).reset()


def test_render_rgb_array():
    env = gym.make(IDS[0], render_mode="rgb_array")
    env.reset()
    for _ in range(600):
        env.step(ZERO)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (480, 640, 3)
    assert frame.std() > 5  # something is drawn
    assert IEDSEnv().render() is None


# ------------------------------------------------------------------- task layer ---
def test_decode_observation_recovers_physical_units():
    env = IEDSEnv(scenario="sensor_offset", max_voltage=5.0)
    env.reset()
    obs, *_ = env.step(np.array([0.5, -0.25]))
    d = T.decode_observation(obs, max_voltage=5.0)
    c = env._lanes.S[0, K.S_C:K.S_C + L.N_CTRL]  # the controller samples behind the observation
    for name, idx in (("i_d_meas", L.C_ID_M), ("i_q_meas", L.C_IQ_M), ("i_q_ref", L.C_IQ_REF),
                      ("omega_m", L.C_W_M), ("Te_est", L.C_TE_EST)):
        assert d[name] == pytest.approx(c[idx], rel=1e-6, abs=1e-4)
    assert d["theta_e"] == pytest.approx(math.remainder(c[L.C_TH_E], 2 * math.pi), abs=1e-5)
    assert d["comp_d"] == pytest.approx(2.5) and d["comp_q"] == pytest.approx(-1.25)
    batch = T.decode_observation(np.stack([obs, obs]))
    assert batch["i_q_meas"].shape == (2,)
    with pytest.raises(ValueError, match="shape"):
        T.decode_observation(np.zeros(5))
    assert len(T.OBS_NAMES) == len(T.OBS_UNITS) == T.N_OBS == T.OBS_SCALES.size


def test_reward_terms_are_pure_functions():
    assert T.torque_ripple_term(11.0, 10.0) == 1.0
    assert T.torque_ripple_term(1e300, 0.0) == T.TERM_CAP
    w = T.bearing_channel_weights("z")
    assert w.sum() == pytest.approx(1.0) and np.count_nonzero(w) == 3
    assert T.bearing_force_term(np.full(9, 10.0), w) == pytest.approx(1.0)
    assert T.action_effort_term(0.5, -0.5) == 0.5
    assert T.failure_term(L.ST_OK) == 0.0 and T.failure_term(L.ST_OVERCURRENT) == 1.0
    assert T.moving_mean_window(4, 1000.0, 1e-4) == 150


# ---------------------------------------------------------------------- SB3 smoke ---
def test_sb3_ppo_on_dummy_vec_env():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: gym.make(IDS[0], episode_duration=0.01)])
    model = PPO("MlpPolicy", venv, n_steps=128, batch_size=64, n_epochs=1, seed=0,
                device="cpu")
    model.learn(256)
    obs = venv.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (1, 2)


@pytest.mark.slow
def test_long_randomised_rollouts_stay_finite_and_inside():
    env = IEDSEnv(scenario="random", domain_randomization=True, episode_duration=0.1,
                  max_voltage=30.0)
    env.action_space.seed(1)
    obs, _ = env.reset(seed=1)
    for _ in range(60_000):
        assert env.observation_space.contains(obs)
        obs, r, term, trunc, _ = env.step(env.action_space.sample())
        assert np.isfinite(r)
        if term or trunc:
            obs, _ = env.reset()
