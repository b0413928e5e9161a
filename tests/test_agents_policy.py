"""Tests of the shipped-policy format (agents.policy_io) and the residual mode (agents.wrappers)."""

from __future__ import annotations

import json
import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecNormalize

import ieds_gym
from agents.policy_io import (
    AgentPolicy,
    PolicyLoadError,
    export_policy,
    load_policy,
    load_sb3_zip,
)
from agents.sb3_vec_env import make_sb3_vec_env
from agents.wrappers import (
    DEFAULT_RESIDUAL_GAIN,
    RESIDUAL_HARMONIC_ORDERS,
    RelativeRewardVecEnvWrapper,
    ResidualActionWrapper,
    ResidualPolicy,
    ResidualVecEnvWrapper,
    combine_actions,
    residual_action_names,
    residual_voltage,
)
from ieds_gym import tasks as T

IDS = list(ieds_gym.ENV_IDS)
HARMONIC = dict(action_mode="harmonic", action_period=10, max_voltage=2.0,
                episode_duration=0.004)


def _trained(activation=th.nn.Tanh, norm=True, env_kw=HARMONIC, seed=0):
    """A tiny PPO after a few updates, with its (trained) VecNormalize."""
    venv = make_sb3_vec_env(IDS[0], num_envs=2, full_info=False, **env_kw)
    if norm:
        venv = VecNormalize(venv, gamma=0.9)
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=16, n_epochs=2, seed=seed,
                device="cpu", policy_kwargs=dict(net_arch=[16, 8], activation_fn=activation,
                                                 log_std_init=-1.0))
    model.learn(32)
    return model, (venv if norm else None)


def _observations(n: int = 64) -> np.ndarray:
    """Real observations of the env plus random ones inside the observation box."""
    env = gym.make(IDS[0], **HARMONIC)
    obs, _ = env.reset(seed=0)
    rows = [obs]
    rng = np.random.default_rng(0)
    for _ in range(3):
        obs, *_ = env.step(rng.uniform(-0.3, 0.3, 12).astype(np.float32))
        rows.append(obs)
    box = rng.uniform(-1, 1, (n - len(rows), T.N_OBS)).astype(np.float32)
    return np.vstack([np.array(rows), box])


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    model, vn = _trained()
    d = export_policy(model, tmp_path_factory.mktemp("pol") / "ppo", vec_normalize=vn,
                      env_id=IDS[0], env_kwargs=HARMONIC, training={"timesteps": 32})
    return model, vn, d


def test_interface_kwargs_carry_what_the_actions_mean_and_not_the_task(exported, tmp_path):
    """An incremental policy's step size travels with it to evaluation; the scenario does not."""
    _, _, d = exported
    cfg = json.loads((d / "policy.json").read_text())
    cfg["env_kwargs"].update(increment_scale=0.05, scenario="random", episode_duration=0.2)
    shutil.copy(d / "policy.npz", tmp_path / "policy.npz")
    (tmp_path / "policy.json").write_text(json.dumps(cfg))
    kw = load_policy(tmp_path).interface_kwargs
    assert kw["increment_scale"] == 0.05 and kw["action_mode"] == "harmonic"
    assert "scenario" not in kw and "episode_duration" not in kw


# ------------------------------------------------------------------- round trip ---
def test_round_trip_equals_sb3_deterministic_action(exported):
    model, vn, d = exported
    pol = load_policy(d)
    assert isinstance(pol, AgentPolicy)
    assert pol.action_mode == "harmonic" and pol.env_id == IDS[0]
    assert pol.interface_kwargs == {"action_mode": "harmonic", "action_period": 10,
                                    "max_voltage": 2.0}
    obs = _observations()
    ours, state = pol.predict(obs)
    ref, _ = model.predict(vn.normalize_obs(obs), deterministic=True)
    assert state is None and ours.dtype == np.float32 and ours.shape == (len(obs), 12)
    np.testing.assert_allclose(ours, ref, atol=2e-6, rtol=0)
    one, _ = pol.predict(obs[0])
    assert one.shape == (12,)
    np.testing.assert_array_equal(one, ours[0])
    # the files: plain arrays and JSON
    with np.load(d / "policy.npz", allow_pickle=False) as z:
        assert all(z[k].dtype == np.float32 for k in z.files)
    cfg = json.loads((d / "policy.json").read_text())
    assert cfg["architecture"] == {"hidden_sizes": [16, 8], "activation": "tanh",
                                   "output": cfg["architecture"]["output"]}
    assert len(cfg["obs_normalization"]["mean"]) == T.N_OBS
    assert cfg["training"] == {"timesteps": 32}
    assert load_policy(d / "policy.json").name == "ppo"


@pytest.mark.parametrize("activation, norm", [(th.nn.ReLU, True), (th.nn.Tanh, False)])
def test_round_trip_relu_and_without_normalisation(tmp_path, activation, norm):
    model, vn = _trained(activation, norm, env_kw={"episode_duration": 0.001})
    d = export_policy(model, tmp_path / "p", vec_normalize=vn, env_id=IDS[0],
                      env_kwargs={"episode_duration": 0.001})
    pol = load_policy(d)
    obs = _observations()
    ref, _ = model.predict(vn.normalize_obs(obs) if vn is not None else obs,
                           deterministic=True)
    np.testing.assert_allclose(pol.predict(obs)[0], ref, atol=2e-6, rtol=0)
    assert pol.action_mode == "dq" and pol.predict(obs)[0].shape == (len(obs), 2)


def test_stochastic_predict_samples_around_the_mean(exported):
    _, _, d = exported
    pol = load_policy(d)
    obs = np.repeat(_observations()[:1], 2000, axis=0)
    det = pol.predict(obs)[0]
    sto = pol.predict(obs, deterministic=False)[0]
    assert not np.array_equal(det, sto)
    np.testing.assert_allclose(sto.std(axis=0), np.exp(-1.0), rtol=0.15)


def test_sb3_zip_loader(tmp_path, exported):
    model, vn, _ = exported
    model.save(tmp_path / "m.zip")
    vn.save(str(tmp_path / "vecnormalize.pkl"))
    pol = load_sb3_zip(tmp_path / "m.zip")
    obs = _observations()
    np.testing.assert_array_equal(pol.predict(obs, deterministic=True)[0],
                                  model.predict(vn.normalize_obs(obs), deterministic=True)[0])
    assert load_policy(tmp_path / "m.zip", trust_pickle=True).n_act == 12
    with pytest.raises(PolicyLoadError, match="does not exist"):
        load_sb3_zip(tmp_path / "none.zip")
    (tmp_path / "junk.zip").write_bytes(b"not a zip")
    with pytest.raises(PolicyLoadError, match="not a stable-baselines3 PPO model"):
        load_sb3_zip(tmp_path / "junk.zip")
    with pytest.raises(PolicyLoadError, match="VecNormalize file"):
        load_sb3_zip(tmp_path / "m.zip", tmp_path / "none.pkl")


# -------------------------------------------------------------------- bad inputs ---
def _copy(d, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(d, out)
    return out


def _edit_json(d, fn):
    p = d / "policy.json"
    cfg = json.loads(p.read_text())
    fn(cfg)
    p.write_text(json.dumps(cfg))


def test_missing_files(tmp_path, exported):
    with pytest.raises(PolicyLoadError, match=r"does not exist; pass a directory with "
                                              r"policy.json and policy.npz"):
        load_policy(tmp_path / "nothing")
    d = _copy(exported[2], tmp_path)
    (d / "policy.npz").unlink()
    with pytest.raises(PolicyLoadError, match=r"the model file 'policy.npz' is missing"):
        load_policy(d)
    (d / "policy.json").unlink()
    with pytest.raises(PolicyLoadError, match=r"policy.json is missing"):
        load_policy(d)


@pytest.mark.parametrize("edit, match", [
    (lambda c: c.update(format="pickle"), r"corrupted or not an ieds-gym policy: format"),
    (lambda c: c.update(format_version=9), r"format_version = 9"),
    (lambda c: c.pop("architecture"), r"key 'architecture' is missing"),
    (lambda c: c["architecture"].update(activation="gelu"), r"activation = 'gelu'"),
    (lambda c: c["obs_normalization"].update(mean=[0.0]), r"obs_normalization.mean must hold "
                                                          r"14 finite numbers"),
    (lambda c: c["weights"].update(file="../x.npz"), r"plain file name"),
    (lambda c: c.update(action_shape=[2]), r"action_low must hold 2 finite numbers"),
])
def test_corrupted_config(tmp_path, exported, edit, match):
    d = _copy(exported[2], tmp_path)
    _edit_json(d, edit)
    with pytest.raises(PolicyLoadError, match=match):
        load_policy(d)


def test_mismatched_architecture_and_corrupted_weights(tmp_path, exported):
    d = _copy(exported[2], tmp_path)
    _edit_json(d, lambda c: c["architecture"].update(hidden_sizes=[16, 16]))
    with pytest.raises(PolicyLoadError, match=r"'hidden_1_weight' has shape \(8, 16\); the "
                                              r"architecture in policy.json needs \(16, 16\)"):
        load_policy(d)
    d2 = tmp_path / "c2"
    shutil.copytree(exported[2], d2)
    (d2 / "policy.json").write_text("{not json")
    with pytest.raises(PolicyLoadError, match="not valid JSON"):
        load_policy(d2)
    d3 = tmp_path / "c3"
    shutil.copytree(exported[2], d3)
    with open(d3 / "policy.npz", "ab") as f:
        f.write(b"tampered")
    with pytest.raises(PolicyLoadError, match="SHA-256 .* does not match"):
        load_policy(d3)
    # an object array needs pickle: refused even with a matching checksum
    d4 = tmp_path / "c4"
    shutil.copytree(exported[2], d4)
    with np.load(d4 / "policy.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["log_std"] = np.array([object()] * 12, dtype=object)
    np.savez(d4 / "policy.npz", **arrays)
    import hashlib

    digest = hashlib.sha256((d4 / "policy.npz").read_bytes()).hexdigest()
    _edit_json(d4, lambda c: c["weights"].update(sha256=digest))
    with pytest.raises(PolicyLoadError, match="not a plain-array .npz"):
        load_policy(d4)
    with pytest.raises(PolicyLoadError, match=r"missing arrays \['log_std'\]"):
        AgentPolicy(json.loads((exported[2] / "policy.json").read_text()),
                    {k: v for k, v in arrays.items() if k != "log_std"})


def test_policy_with_wrong_action_shape_for_the_env(exported):
    pol = load_policy(exported[2])
    dq_env = gym.make(IDS[0])
    with pytest.raises(PolicyLoadError, match=r"outputs actions of shape \(12,\) "
                                              r"\(action_mode='harmonic'\); the env expects "
                                              r"\(2,\). Make the env with"):
        pol.check_env(dq_env)
    with pytest.raises(PolicyLoadError, match=r"action_period = 5 \(policy: 10\)"):
        pol.check_env(gym.make(IDS[0], **{**HARMONIC, "action_period": 5}))
    pol.check_env(gym.make(IDS[0], **HARMONIC))
    pol.check_env(make_sb3_vec_env(IDS[0], num_envs=2, **HARMONIC))
    pol.check_env(gym.make_vec(IDS[0], num_envs=2, **HARMONIC))
    with pytest.raises(ValueError, match=r"reads observations of shape \(14,\)"):
        pol.predict(np.zeros((3, 5)))


# ---------------------------------------------------------------------- residual ---
class CountingBase:
    """A stateful base policy: action = 0.5 * clip(i_meas) + 0.01 x (steps since the episode
    start); records what it saw."""

    def __init__(self):
        self.seen: list[np.ndarray] = []
        self.starts: list[np.ndarray] = []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        n = obs.shape[0]
        if state is None:
            state = np.zeros(n)
        if episode_start is not None:
            state = np.where(episode_start, 0.0, state)
        self.seen.append(obs.copy())
        self.starts.append(np.asarray(episode_start).copy())
        a = 0.5 * np.clip(obs[:, 0:2], -1, 1) + 0.01 * state[:, None]
        return a.astype(np.float32), state + 1.0


def test_combine_actions():
    out = combine_actions(np.array([0.9, -0.5]), np.array([2.0, -0.5]), 0.2)
    np.testing.assert_allclose(out, [1.0, -0.6], atol=1e-7)
    assert out.dtype == np.float32
    with pytest.raises(ValueError, match="base policy returned actions of shape"):
        combine_actions(np.zeros(2), np.zeros(12), 0.2)


def test_residual_vec_env_wrapper_adds_gain_times_agent_and_resets_base_state():
    kw = dict(episode_duration=0.0005)  # 5 steps per episode
    base = CountingBase()
    venv = ResidualVecEnvWrapper(make_sb3_vec_env(IDS[0], num_envs=2, **kw), base, 0.25)
    ref = make_sb3_vec_env(IDS[0], num_envs=2, **kw)
    ref_base = CountingBase()
    obs, obs_ref = venv.reset(), ref.reset()
    np.testing.assert_array_equal(obs, obs_ref)
    state, start = None, np.ones(2, bool)
    rng = np.random.default_rng(0)
    for step in range(12):
        a = rng.uniform(-1.5, 1.5, (2, 2)).astype(np.float32)
        b, state = ref_base.predict(obs_ref, state, start)
        o_ref, r_ref, d_ref, _ = ref.step(combine_actions(b, a, 0.25))
        obs, r, d, _ = venv.step(a)
        np.testing.assert_array_equal(obs, o_ref)
        np.testing.assert_array_equal(r, r_ref)
        # the wrapper asks the base when an observation arrives (the reset's, then each
        # step's), the reference just before it steps: call k is the same call
        assert len(base.seen) == step + 2
        np.testing.assert_array_equal(base.seen[step], ref_base.seen[step])  # raw observations
        start, obs_ref = d_ref, o_ref
        if step in (0, 5, 10):  # after reset and after each autoreset
            assert base.starts[step].all()
        else:
            assert not base.starts[step].any()


@pytest.mark.parametrize(("mode", "power", "cap"), [("mean", 1.0, 0.0), ("floor", 1.0, 0.0),
                                                    ("floor", 0.5, 0.0), ("floor", 1.0, 0.1)])
def test_relative_reward_divides_by_the_lanes_level_and_restarts_each_episode(mode, power, cap):
    kw = dict(episode_duration=0.0008)  # 8 steps per episode
    window = 3
    venv = RelativeRewardVecEnvWrapper(make_sb3_vec_env(IDS[0], num_envs=2, **kw), window, mode,
                                       power, cap)
    ref = make_sb3_vec_env(IDS[0], num_envs=2, **kw)
    venv.reset(), ref.reset()
    rng = np.random.default_rng(1)
    history: list[list[float]] = [[], []]  # |r| of each lane's current episode
    floors_used = capped = 0
    for _ in range(20):
        a = rng.uniform(-1, 1, (2, 2)).astype(np.float32)
        _, r, d, _ = venv.step(a)
        _, r_ref, d_ref, _ = ref.step(a)
        np.testing.assert_array_equal(d, d_ref)
        for i in range(2):
            h = history[i]
            # the level before this step, written out from its definition
            level = abs(float(r_ref[i]))
            if h:
                means = [h[0]]
                for n, x in enumerate(h[1:], start=2):
                    means.append(means[-1] + (x - means[-1]) / min(n, window))
                level = means[-1]
                if mode == "floor" and len(h) > window:
                    level = min(means[window - 1:])
                    floors_used += level < means[-1]
            if cap and level > cap:
                level, capped = cap, capped + 1
            assert r[i] == pytest.approx(r_ref[i] / (level + 1e-8) ** power, rel=1e-5)
            h.append(abs(float(r_ref[i])))
            if d[i]:
                h.clear()
        assert np.all(r <= 0)
    # two autoresets (after steps 8 and 16): the wrapper's count restarted with each episode
    assert [len(h) for h in history] == [4, 4]
    np.testing.assert_array_equal(venv._n, [4, 4])
    assert (floors_used > 0) == (mode == "floor")
    assert (capped > 0) == (cap > 0)


def test_relative_reward_refuses_bad_arguments():
    with pytest.raises(ValueError, match=r"window = 0 is not allowed; allowed: an integer >= 1"):
        RelativeRewardVecEnvWrapper(make_sb3_vec_env(IDS[0]), 0)
    with pytest.raises(ValueError, match=r"mode = 'max' is not allowed; allowed: \['mean', "):
        RelativeRewardVecEnvWrapper(make_sb3_vec_env(IDS[0]), 5, "max")
    with pytest.raises(ValueError, match=r"power = 0 is not allowed; allowed: \(0, 1\]"):
        RelativeRewardVecEnvWrapper(make_sb3_vec_env(IDS[0]), 5, power=0)
    with pytest.raises(ValueError, match=r"cap = -1.0 is not allowed; allowed: a finite number"):
        RelativeRewardVecEnvWrapper(make_sb3_vec_env(IDS[0]), 5, cap=-1.0)
    with pytest.raises(ValueError, match=r"epsilon = 0.0 is not allowed"):
        RelativeRewardVecEnvWrapper(make_sb3_vec_env(IDS[0]), 5, epsilon=0.0)


def test_residual_action_wrapper_single_env():
    base = CountingBase()
    env = ResidualActionWrapper(gym.make(IDS[0], episode_duration=0.0005), base)
    assert env.residual_gain == DEFAULT_RESIDUAL_GAIN
    ref = gym.make(IDS[0], episode_duration=0.0005)
    obs, _ = env.reset(seed=0)
    o_ref, _ = ref.reset(seed=0)
    ref_base, state = CountingBase(), None
    for step in range(5):
        a = np.array([0.5, -1.0], np.float32)
        b, state = ref_base.predict(o_ref[None], state, np.array([step == 0]))
        o_ref, r_ref, *_ = ref.step(combine_actions(b[0], a, DEFAULT_RESIDUAL_GAIN))
        obs, r, term, trunc, info = env.step(a)
        np.testing.assert_array_equal(obs, o_ref)
        assert r == r_ref
        np.testing.assert_array_equal(info["applied_action"],
                                      combine_actions(b[0], a, DEFAULT_RESIDUAL_GAIN))
    assert trunc
    env.reset()  # the base is asked on the reset's observation, its memory restarted
    assert base.starts[-1].all()
    env.step(np.zeros(2, np.float32))
    assert not base.starts[-1].any()


def test_residual_policy_combines_agent_and_base(exported):
    class Half:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.full((np.asarray(observation).shape[0], 2), 0.5, np.float32), None

    base = CountingBase()
    pol = ResidualPolicy(Half(), base, residual_gain=0.4)
    obs = _observations(4)
    a, state = pol.predict(obs, None, np.ones(4, bool))
    np.testing.assert_allclose(a, np.clip(0.5 * np.clip(obs[:, :2], -1, 1) + 0.2, -1, 1),
                               atol=1e-6)
    a2, state = pol.predict(obs, state, np.zeros(4, bool))
    np.testing.assert_allclose(a2 - a, 0.01, atol=1e-6)  # the base state advanced
    single, _ = pol.predict(obs[0])
    assert single.shape == (2,)
    with pytest.raises(ValueError, match="base policy returned actions of shape"):
        ResidualPolicy(load_policy(exported[2]), CountingBase()).predict(obs)
    with pytest.raises(TypeError, match="predict"):
        ResidualPolicy(Half(), object())
    with pytest.raises(ValueError, match=r"residual_gain = 0.*\(0, 1\]"):
        ResidualVecEnvWrapper(make_sb3_vec_env(IDS[0]), base, 0.0)


def test_residual_with_the_real_baseline():
    policies = pytest.importorskip("baselines.policies")
    venv = ResidualVecEnvWrapper(make_sb3_vec_env(IDS[0], num_envs=2, episode_duration=0.001),
                                 policies.make_policy("qpmr_ffhc"))
    venv.reset()
    for _ in range(15):
        obs, r, d, _ = venv.step(np.zeros((2, 2), np.float32))
    assert np.all(np.isfinite(obs)) and d.shape == (2,)


# ------------------------------------------- residual options: observe_base, harmonic ---
def test_observe_base_appends_the_base_action_to_every_observation_and_terminal_one():
    import copy

    kw = dict(episode_duration=0.0005)  # 5 steps per episode
    venv = ResidualVecEnvWrapper(make_sb3_vec_env(IDS[0], num_envs=2, **kw), CountingBase(),
                                 0.25, observe_base=True)
    ref, ref_base = make_sb3_vec_env(IDS[0], num_envs=2, **kw), CountingBase()
    assert venv.observation_space.shape == (T.N_OBS + 2,)
    np.testing.assert_array_equal(venv.observation_space.low[-2:], [-1, -1])
    np.testing.assert_array_equal(venv.observation_space.high[-2:], [1, 1])
    obs, o_ref = venv.reset(), ref.reset()
    b, state = ref_base.predict(o_ref, None, np.ones(2, bool))
    np.testing.assert_array_equal(obs, np.concatenate([o_ref, b], axis=1))
    rng = np.random.default_rng(1)
    n_done = 0
    for _ in range(12):
        a = rng.uniform(-1, 1, (2, 2)).astype(np.float32)
        o_ref, r_ref, d_ref, info_ref = ref.step(combine_actions(b, a, 0.25))
        obs, r, d, info = venv.step(a)
        np.testing.assert_array_equal(r, r_ref)
        if d_ref.any():  # the base on the terminal observation, from the state before
            last = o_ref.copy()
            for i in np.flatnonzero(d_ref):
                last[i] = info_ref[i]["terminal_observation"]
            b_last, _ = ref_base.predict(last, copy.deepcopy(state), np.zeros(2, bool))
            for i in np.flatnonzero(d_ref):
                n_done += 1
                np.testing.assert_array_equal(info[i]["terminal_observation"],
                                              np.concatenate([last[i], b_last[i]]))
        b, state = ref_base.predict(o_ref, state, d_ref)
        np.testing.assert_array_equal(obs, np.concatenate([o_ref, b], axis=1))
    assert n_done == 4


def test_harmonic_residual_synthesises_the_coefficients_at_the_observed_angle():
    kw = dict(episode_duration=0.0005)
    venv = ResidualVecEnvWrapper(make_sb3_vec_env(IDS[0], num_envs=2, **kw), CountingBase(),
                                 0.25, action="harmonic")
    ref, ref_base = make_sb3_vec_env(IDS[0], num_envs=2, **kw), CountingBase()
    assert venv.action_space.shape == (T.N_HARMONIC_ACTION,)
    assert venv.observation_space == ref.observation_space
    obs, o_ref = venv.reset(), ref.reset()
    state, start = None, np.ones(2, bool)
    rng = np.random.default_rng(2)
    for _ in range(7):
        a = rng.uniform(-1.2, 1.2, (2, T.N_HARMONIC_ACTION)).astype(np.float32)
        o64 = o_ref.astype(np.float64)
        theta = np.arctan2(o64[:, T.O_SIN1], o64[:, T.O_COS1])
        dq = np.stack([T.harmonic_to_voltage(a[i], theta[i], 1.0) for i in range(2)])
        b, state = ref_base.predict(o_ref, state, start)
        o_ref, r_ref, start, _ = ref.step(combine_actions(b, dq, 0.25))
        obs, r, _, _ = venv.step(a)
        np.testing.assert_array_equal(obs, o_ref)
        np.testing.assert_array_equal(r, r_ref)
    # a closed form: only q_cos1 = 1 gives the residual (0, cos theta_e)
    one = np.zeros((1, T.N_HARMONIC_ACTION))
    one[0, T.HARMONIC_ACTION_NAMES.index("q_cos1")] = 1.0
    o = o_ref[:1]
    np.testing.assert_allclose(residual_voltage("harmonic", one, o, np.zeros((1, 2))),
                               [[0.0, o[0, T.O_COS1]]], atol=1e-6)
    # "harmonic_6_12": the 8 coefficients of the orders 6 and 12, the fundamental's are zero
    names = residual_action_names("harmonic_6_12")
    assert len(names) == 8 and not any(n.endswith(("cos1", "sin1")) for n in names)
    assert set(RESIDUAL_HARMONIC_ORDERS["harmonic"]) == set(T.HARMONIC_ORDERS)
    c8 = rng.uniform(-1, 1, (2, 8))
    c12 = np.zeros((2, T.N_HARMONIC_ACTION))
    for j, n in enumerate(names):
        c12[:, T.HARMONIC_ACTION_NAMES.index(n)] = c8[:, j]
    np.testing.assert_allclose(residual_voltage("harmonic_6_12", c8, o_ref, None),
                               residual_voltage("harmonic", c12, o_ref, None), atol=0)
    assert ResidualVecEnvWrapper(make_sb3_vec_env(IDS[0]), CountingBase(),
                                 action="harmonic_6_12").action_space.shape == (8,)
    with pytest.raises(ValueError, match=r"residual action = 'fourier' is unknown; allowed: "
                                         r"\['dq', 'harmonic', 'harmonic_6_12', 'scale'\]"):
        ResidualVecEnvWrapper(make_sb3_vec_env(IDS[0]), CountingBase(), action="fourier")


def test_scale_residual_multiplies_the_base_action():
    kw = dict(episode_duration=0.0005)
    venv = ResidualVecEnvWrapper(make_sb3_vec_env(IDS[0], num_envs=2, **kw), CountingBase(),
                                 0.5, action="scale")
    ref, ref_base = make_sb3_vec_env(IDS[0], num_envs=2, **kw), CountingBase()
    assert venv.action_space.shape == (2,)
    venv.reset()
    o_ref = ref.reset()
    state, start = None, np.ones(2, bool)
    rng = np.random.default_rng(3)
    for _ in range(7):
        a = rng.uniform(-1.5, 1.5, (2, 2)).astype(np.float32)
        b, state = ref_base.predict(o_ref, state, start)
        want = np.clip(b * (1.0 + 0.5 * np.clip(a, -1, 1)), -1, 1)  # base x (1 + gain a)
        b64 = b.astype(np.float64)
        o_ref, r_ref, start, _ = ref.step(combine_actions(b64, np.clip(a, -1, 1) * b64, 0.5))
        obs, r, _, _ = venv.step(a)
        np.testing.assert_allclose(venv._applied, want, atol=1e-6)
        np.testing.assert_array_equal(obs, o_ref)
        np.testing.assert_array_equal(r, r_ref)
    # a zero base stays zero whatever the agent says
    np.testing.assert_array_equal(residual_voltage("scale", np.ones((1, 2)), o_ref[:1],
                                                   np.zeros((1, 2))), np.zeros((1, 2)))


def test_residual_policy_reads_the_base_action_and_synthesises_harmonics():
    seen = []

    class Coef:  # q_cos1 = 0.5, reading whatever it is given
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            seen.append(np.asarray(observation).copy())
            a = np.zeros((np.asarray(observation).shape[0], T.N_HARMONIC_ACTION), np.float32)
            a[:, T.HARMONIC_ACTION_NAMES.index("q_cos1")] = 0.5
            return a, None

    obs = _observations(4)
    pol = ResidualPolicy(Coef(), CountingBase(), residual_gain=0.4, observe_base=True,
                         action="harmonic")
    a, _ = pol.predict(obs, None, np.ones(4, bool))
    b = 0.5 * np.clip(obs[:, :2], -1, 1)
    np.testing.assert_allclose(seen[-1], np.concatenate([obs, b], axis=1), atol=1e-7)
    want = b + 0.4 * np.stack([np.zeros(4), 0.5 * obs[:, T.O_COS1]], axis=1)
    np.testing.assert_allclose(a, np.clip(want, -1, 1), atol=1e-6)
    assert "observe_base=True" in repr(pol) and "action='harmonic'" in repr(pol)


@pytest.mark.parametrize("observe_base, action", [(True, "dq"), (False, "harmonic"),
                                                  (True, "harmonic")])
def test_residual_options_pass_both_env_checkers(observe_base, action):
    import warnings

    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    def make():
        return ResidualActionWrapper(gym.make(IDS[0], episode_duration=0.002), CountingBase(),
                                     observe_base=observe_base, action=action)

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # checking a wrapper is the point here: only the checker's note that it is one is let by
        warnings.filterwarnings("ignore", message=".*different from the unwrapped version")
        gym_check(make(), skip_render_check=True)
        sb3_check(make(), warn=True)
    env = make()
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs.shape == (T.N_OBS + 2 * observe_base,)
    assert env.action_space.shape == ((T.N_HARMONIC_ACTION,) if action == "harmonic" else (2,))


def test_residual_options_survive_export_and_load(tmp_path):
    venv = ResidualVecEnvWrapper(make_sb3_vec_env(IDS[0], num_envs=2, episode_duration=0.002),
                                 CountingBase(), observe_base=True, action="harmonic")
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, seed=0, device="cpu",
                policy_kwargs=dict(net_arch=[8]))
    res = {"base": "speed_resonant", "gain": 0.1, "observe_base": True, "action": "harmonic"}
    out = export_policy(model, tmp_path / "p", env_id=IDS[0],
                        env_kwargs={"episode_duration": 0.002}, residual=res)
    pol = load_policy(out)
    assert pol.residual_observe_base is True and pol.residual_action == "harmonic"
    assert (pol.n_obs, pol.n_act) == (T.N_OBS + 2, T.N_HARMONIC_ACTION)
    wrapped = ResidualPolicy(pol, CountingBase())
    assert wrapped.observe_base and wrapped.action == "harmonic"
    a, _ = wrapped.predict(_observations(6))
    assert a.shape == (6, 2) and np.all(np.abs(a) <= 1)
    _edit_json(out, lambda c: c["residual"].update(action="fourier"))
    with pytest.raises(PolicyLoadError, match="residual.action must be"):
        load_policy(out)


def test_residual_export_records_its_base_configuration_and_a_changed_base_warns(tmp_path):
    # the export names the base and the digest of its gains; wrapping the agent around a base
    # configured otherwise (e.g. after a retuning) warns, around the same one it does not
    import warnings

    from agents.policy_io import base_config_sha256, residual_export
    from baselines.gains import apply_overrides, get_config
    from baselines.policies import HCCPolicy, make_policy

    base = make_policy("speed_resonant")
    retuned = HCCPolicy(apply_overrides(get_config("speed_resonant"), {"speed.loop_gain": 8.0}))
    assert base_config_sha256(base) == base_config_sha256(make_policy("speed_resonant"))
    assert base_config_sha256(retuned) != base_config_sha256(base)
    assert base_config_sha256(CountingBase()) is None  # no configuration to digest
    res = residual_export({"base": "speed_resonant", "gain": 0.1}, base)
    assert res == {"base": "speed_resonant", "gain": 0.1,
                   "base_config_sha256": base_config_sha256(base)}
    venv = make_sb3_vec_env(IDS[0], num_envs=2, episode_duration=0.002)
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, seed=0, device="cpu",
                policy_kwargs=dict(net_arch=[8]))
    out = export_policy(model, tmp_path / "p", env_id=IDS[0],
                        env_kwargs={"episode_duration": 0.002}, residual=res)
    pol = load_policy(out)
    assert pol.residual_base_config_sha256 == base_config_sha256(base)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ResidualPolicy(pol, make_policy("speed_resonant"))
        ResidualPolicy(pol, CountingBase())  # a base without a configuration: nothing to check
    with pytest.warns(UserWarning, match="not configured as when this agent was trained"):
        ResidualPolicy(pol, retuned)
    _edit_json(out, lambda c: c["residual"].update(base_config_sha256="not a digest"))
    with pytest.raises(PolicyLoadError, match="base_config_sha256 must be 64"):
        load_policy(out)


def test_gsde_policy_exports_its_mean_network_and_a_per_action_std(tmp_path):
    venv = make_sb3_vec_env(IDS[0], num_envs=2, full_info=False, episode_duration=0.002)
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, seed=0, device="cpu",
                use_sde=True, sde_sample_freq=4, policy_kwargs=dict(net_arch=[8],
                                                                     log_std_init=-2.0))
    model.learn(32)
    out = export_policy(model, tmp_path / "p", env_id=IDS[0],
                        env_kwargs={"episode_duration": 0.002})
    pol = load_policy(out)
    obs = _observations(16)
    np.testing.assert_allclose(pol.predict(obs)[0],
                               model.predict(obs, deterministic=True)[0], atol=1e-5)
    # the std of a latent of ones: sqrt(sum_j std_jk^2) over the 8 latent elements
    std = model.policy.action_dist.get_std(model.policy.log_std).detach().numpy()
    np.testing.assert_allclose(pol._std, np.sqrt((std.astype(np.float64) ** 2).sum(0)),
                               rtol=1e-6)
    assert std.shape == (8, 2) and np.all(pol._std > std.max(0))
