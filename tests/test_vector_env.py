"""Tests of the batched env (IEDSVectorEnv) and its stable-baselines3 adapter: every lane equals
the single env exactly, autoresets included."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import ieds_gym
from agents.sb3_vec_env import IEDSSB3VecEnv, make_sb3_vec_env, split_infos
from ieds_gym import tasks as T
from ieds_gym.envs import IEDSEnv, IEDSVectorEnv, max_episode_steps
from ieds_gym.physics import layout as L

IDS = list(ieds_gym.ENV_IDS)


def lane_info(infos: dict, i: int, skip=("final_obs", "final_info")) -> dict:
    """Lane i's info out of a VectorEnv info (arrays with ``_key`` masks)."""
    out = {}
    for key, val in infos.items():
        if key.startswith("_") or key in skip or not infos["_" + key][i]:
            continue
        out[key] = lane_info(val, i) if isinstance(val, dict) else val[i]
    return out


def assert_info_equal(vec: dict, single: dict) -> None:
    assert set(vec) == set(single), (sorted(vec), sorted(single))
    for key, v in single.items():
        if isinstance(v, dict):
            assert_info_equal(vec[key], v)
        elif isinstance(v, np.ndarray):
            np.testing.assert_array_equal(vec[key], v, err_msg=key)
        else:
            assert vec[key] == v, (key, vec[key], v)


class Lockstep:
    """N single envs driven like the lanes of a NEXT_STEP vector env."""

    def __init__(self, n: int, **kw):
        self.envs = [IEDSEnv(**kw) for _ in range(n)]
        self.pending = [False] * n

    def reset(self, seeds):
        return [env.reset(seed=s) for env, s in zip(self.envs, seeds, strict=True)]

    def step(self, i: int, action):
        if self.pending[i]:
            self.pending[i] = False
            obs, info = self.envs[i].reset()
            return obs, 0.0, False, False, info
        res = self.envs[i].step(action)
        self.pending[i] = res[2] or res[3]
        return res


def destabilising(obs: np.ndarray, vmax: float) -> np.ndarray:
    """Positive feedback on the measured current error (see test_env)."""
    return np.clip((obs[..., 0:2] - obs[..., 2:4]) * T.CURRENT_SCALE / vmax, -1.0, 1.0)


# ------------------------------------------------------------------ lane equality ---
@pytest.mark.parametrize("kw", [
    dict(scenario="random", domain_randomization=True, episode_duration=0.002),
    dict(scenario="condition2", action_period=3, episode_duration=0.0024, record_periods=True,
         reward_mode="bearing_force", bearing_directions="xyz"),
    dict(scenario="random", domain_randomization=True, action_mode="harmonic", action_period=7,
         episode_duration=0.0035, record_periods=True),
    dict(scenario="condition2", action_mode="harmonic", action_period=4, max_voltage=3.0,
         episode_duration=0.002),
])
def test_lanes_equal_single_env_next_step(kw):
    n, seed = 3, 40
    venv = IEDSVectorEnv(n, **kw)
    assert venv.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    ref = Lockstep(n, **kw)
    obs, infos = venv.reset(seed=seed)
    for i, (o, info) in enumerate(ref.reset([seed + i for i in range(n)])):
        np.testing.assert_array_equal(obs[i], o)
        assert_info_equal(lane_info(infos, i), info)
    rng = np.random.default_rng(0)
    n_done = 0
    n_act = venv.single_action_space.shape[0]
    assert n_act == T.N_ACTION[kw.get("action_mode", "dq")]
    for _ in range(60):
        acts = rng.uniform(-1.3, 1.3, (n, n_act)).astype(np.float32)
        obs, rew, term, trunc, infos = venv.step(acts)
        for i in range(n):
            o, r, te, tr, info = ref.step(i, acts[i])
            np.testing.assert_array_equal(obs[i], o)
            assert rew[i] == r and term[i] == te and trunc[i] == tr
            assert_info_equal(lane_info(infos, i), info)
        n_done += int(trunc.sum())
    assert n_done >= 2 * n  # autoresets happened in every lane


def test_lane_termination_and_autoreset_equal_single_env():
    kw = dict(params={"control.abort_current_factor": 1.0}, max_voltage=66.0,
              episode_duration=0.05)
    n = 3
    venv = IEDSVectorEnv(n, **kw)
    ref = Lockstep(n, **kw)
    obs, _ = venv.reset(seed=1)
    ref.reset([1, 2, 3])
    terminated_seen = False
    for _ in range(560):
        acts = np.zeros((n, 2), np.float32)
        acts[1] = destabilising(obs[1], 66.0)  # only lane 1 is driven unstable
        obs, rew, term, trunc, infos = venv.step(acts)
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rew))
        for i in range(n):
            o, r, te, tr, info = ref.step(i, acts[i])
            np.testing.assert_array_equal(obs[i], o)
            assert rew[i] == r and term[i] == te and trunc[i] == tr
            assert_info_equal(lane_info(infos, i), info)
        if term[1]:
            terminated_seen = True
            assert infos["termination_reason"][1] == L.STATUS_TEXT[L.ST_OVERCURRENT]
            assert not infos["_termination_reason"][0]
            assert not term[0] and not term[2]
    assert terminated_seen


@pytest.mark.parametrize("kw", [
    dict(scenario="random", domain_randomization=True, episode_duration=0.002),
    dict(scenario="random", action_mode="harmonic", action_period=5, episode_duration=0.002),
])
def test_lanes_equal_single_env_same_step(kw):
    n = 2
    venv = IEDSVectorEnv(n, autoreset_mode="SameStep", **kw)
    singles = [IEDSEnv(**kw) for _ in range(n)]
    venv.reset(seed=[5, 9])
    singles[0].reset(seed=5)
    singles[1].reset(seed=9)
    rng = np.random.default_rng(1)
    finals = 0
    n_act = venv.single_action_space.shape[0]
    for _ in range(45 if n_act == 2 else 9):  # two episodes per lane
        acts = rng.uniform(-1, 1, (n, n_act))
        obs, rew, term, trunc, infos = venv.step(acts)
        for i, env in enumerate(singles):
            o, r, te, tr, info = env.step(acts[i])
            assert rew[i] == r and term[i] == te and trunc[i] == tr
            if te or tr:
                finals += 1
                assert infos["_final_obs"][i]
                np.testing.assert_array_equal(infos["final_obs"][i], o)
                assert_info_equal(lane_info(infos["final_info"], i), info)
                o, info = env.reset()
            np.testing.assert_array_equal(obs[i], o)
            assert_info_equal(lane_info(infos, i), info)
    assert finals == 2 * n


def test_disabled_autoreset_and_reset_mask():
    venv = IEDSVectorEnv(2, autoreset_mode=AutoresetMode.DISABLED, episode_duration=0.001)
    obs0, _ = venv.reset(seed=0)
    for _ in range(10):
        obs, rew, term, trunc, _ = venv.step(np.zeros((2, 2)))
    assert trunc.all()
    obs, infos = venv.reset(options={"reset_mask": np.array([True, False])})
    np.testing.assert_array_equal(obs[0], obs0[0])
    assert not np.array_equal(obs[1], obs0[1])
    assert infos["_speed_ref_rpm"].tolist() == [True, False]
    *_, trunc, _ = venv.step(np.zeros((2, 2)))
    assert trunc.tolist() == [False, True]


def test_make_vec_and_spaces():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        venv = gym.make_vec(IDS[1], num_envs=4)
    assert isinstance(venv, IEDSVectorEnv)
    assert venv.config.reward_mode == "bearing_force"
    assert venv.max_episode_steps == 5000
    assert venv.observation_space.shape == (4, T.N_OBS)
    assert venv.action_space.shape == (4, 2)
    obs, infos = venv.reset(seed=0)
    assert venv.observation_space.contains(obs)
    obs, rew, term, trunc, infos = venv.step(venv.action_space.sample())
    assert venv.observation_space.contains(obs)
    assert rew.dtype == np.float64 and term.dtype == np.bool_
    assert infos["F_bearing"].shape == (4, 3, 3)
    assert infos["reward_terms"]["bearing_force"].shape == (4,)


@pytest.mark.parametrize("duration, period", [
    (0.0006, 1), (0.0006, 3), (0.0012, 4), (0.0036, 6), (0.1, 10),
    pytest.param(1.0, 1, marks=pytest.mark.slow)])  # 10000 steps: twice the old fixed limit
def test_make_vec_and_sb3_adapter_end_where_asked(duration, period):
    """episode_duration and action_period alone set the length: no fixed step limit."""
    n = max_episode_steps(duration, period)
    kw = dict(episode_duration=duration, action_period=period)
    zero = np.zeros((2, 2))
    for extra in ({}, {"max_episode_steps": n}):
        venv = gym.make_vec(IDS[0], num_envs=2, **kw, **extra)
        assert venv.max_episode_steps == n
        venv.reset(seed=0)
        for k in range(1, n + 1):
            *_, term, trunc, _ = venv.step(zero)
            assert not term.any() and trunc.tolist() == [k == n] * 2, (k, n)
    sb3 = make_sb3_vec_env(IDS[0], num_envs=2, **kw)
    sb3.reset()
    for k in range(1, n + 1):
        _, _, dones, infos = sb3.step(zero)
        assert dones.tolist() == [k == n] * 2, (k, n)
    assert all(info["TimeLimit.truncated"] for info in infos)
    with pytest.raises(ValueError, match=rf"max_episode_steps = {n + 1} contradicts .* = {n} "):
        gym.make_vec(IDS[0], num_envs=2, max_episode_steps=n + 1, **kw)
    with pytest.raises(ValueError, match=rf"max_episode_steps = {n - 1} contradicts"):
        make_sb3_vec_env(IDS[0], num_envs=2, max_episode_steps=n - 1, **kw)


def test_vector_bad_input():
    venv = IEDSVectorEnv(2)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((2, 2)))
    venv.reset()
    with pytest.raises(ValueError, match=r"shape \(2, 2\)"):
        venv.step(np.zeros(2))
    with pytest.raises(ValueError, match=r"lanes \[1\]"):
        venv.step(np.array([[0.0, 0.0], [np.nan, 0.0]]))
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=[1])
    with pytest.raises(TypeError, match=r"^IEDSVectorEnv\.__init__\(\) got an unexpected keyword "
                                        r"argument 'scenarioo'; allowed"):
        IEDSVectorEnv(2, scenarioo="x")
    with pytest.raises(ValueError, match="autoreset_mode.*allowed"):
        IEDSVectorEnv(2, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="num_envs"):
        IEDSVectorEnv(0)
    harmonic = IEDSVectorEnv(2, action_mode="harmonic")
    harmonic.reset()
    with pytest.raises(ValueError, match=r"shape \(2, 12\) with action_mode='harmonic'"):
        harmonic.step(np.zeros((2, 2)))


def test_vector_render():
    venv = IEDSVectorEnv(2, render_mode="rgb_array")
    venv.reset()
    for _ in range(50):
        venv.step(np.zeros((2, 2)))
    frames = venv.render()
    assert len(frames) == 2 and frames[0].shape == (480, 640, 3)


# --------------------------------------------------------------------- SB3 adapter ---
def test_sb3_adapter_equals_dummy_vec_env():
    from stable_baselines3.common.vec_env import DummyVecEnv

    kw = dict(scenario="random", episode_duration=0.002)
    n = 2
    ours = make_sb3_vec_env(IDS[0], num_envs=n, **kw)
    ref = DummyVecEnv([lambda: gym.make(IDS[0], **kw) for _ in range(n)])
    ours.seed(21)
    ref.seed(21)
    np.testing.assert_array_equal(ours.reset(), ref.reset())
    for a, b in zip(ours.reset_infos, ref.reset_infos, strict=True):
        assert_info_equal(a, b)
    rng = np.random.default_rng(2)
    n_done = 0
    for _ in range(45):
        acts = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        o1, r1, d1, i1 = ours.step(acts)
        o2, r2, d2, i2 = ref.step(acts)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        assert r1.dtype == r2.dtype == np.float32
        for a, b in zip(i1, i2, strict=True):
            assert_info_equal(a, b)
        for a, b in zip(ours.reset_infos, ref.reset_infos, strict=True):
            assert_info_equal(a, b)
        n_done += int(d1.sum())
    assert n_done == 2 * n
    assert i1[0]["TimeLimit.truncated"] is False


def test_sb3_adapter_minimal_info_and_checks():
    venv = make_sb3_vec_env(IDS[0], num_envs=2, full_info=False, episode_duration=0.001)
    venv.reset()
    for _ in range(10):
        obs, rew, dones, infos = venv.step(np.zeros((2, 2)))
    assert dones.all()
    assert set(infos[0]) == {"terminal_observation", "TimeLimit.truncated"}
    assert infos[0]["TimeLimit.truncated"] is True
    assert venv.get_attr("render_mode") == [None, None]
    assert venv.env_is_wrapped(gym.Wrapper) == [False, False]
    with pytest.raises(ValueError, match="SAME_STEP"):
        IEDSSB3VecEnv(IEDSVectorEnv(1))
    with pytest.raises(TypeError, match="IEDSVectorEnv"):
        IEDSSB3VecEnv(gym.make(IDS[0]))
    split = split_infos({"a": np.array([1.0, 2.0]), "_a": np.array([False, True])}, 2)
    assert split == [{}, {"a": 2.0}]


def test_sb3_adapter_harmonic_mode():
    venv = make_sb3_vec_env(IDS[0], num_envs=2, action_mode="harmonic", action_period=10,
                            episode_duration=0.003)
    assert venv.action_space.shape == (12,)
    venv.reset()
    for _ in range(3):
        obs, rew, dones, infos = venv.step(np.full((2, 12), 0.05, np.float32))
    assert dones.all() and obs.shape == (2, T.N_OBS)
    assert np.all(np.abs(obs[:, T.O_PREV_D:]) <= 1.0)


def test_sb3_ppo_on_adapter():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    venv = VecMonitor(make_sb3_vec_env(IDS[0], num_envs=4, episode_duration=0.01))
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0,
                device="cpu")
    model.learn(512)
    obs = venv.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (4, 2)


def test_render_after_a_lane_stepped_zero_periods():
    """A failed lane under Disabled autoreset is stepped but runs 0 periods: the Te history
    keeps its trace and render still draws every lane."""
    kw = dict(params={"control.abort_current_factor": 1.0}, max_voltage=66.0,
              episode_duration=0.05, render_mode="rgb_array")
    venv = IEDSVectorEnv(2, autoreset_mode="Disabled", **kw)
    obs, _ = venv.reset(seed=1)
    for _ in range(500):
        acts = np.zeros((2, 2), np.float32)
        acts[1] = destabilising(obs[1], 66.0)
        obs, _, term, _, _ = venv.step(acts)
        if term[1]:
            break
    assert term[1]
    obs, _, term, _, infos = venv.step(np.zeros((2, 2)))  # lane 1 runs no period
    frames = venv.render()
    assert len(frames) == 2 and all(f.shape == (480, 640, 3) and f.std() > 5 for f in frames)
