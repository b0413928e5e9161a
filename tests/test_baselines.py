"""Baseline policies: the SB3 predict contract, the env/simulator/fast paths agreeing bit for bit,
and what the paper's controller and the references do on Conditions 1, 2 and sensor_offset."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import ieds_gym  # noqa: F401  (registers the ids)
from baselines.evaluate import pair_figures
from baselines.gains import PAPER_FFHC_GAIN_SCALE, get_config, qpmr_ffhc_config
from baselines.policies import CONTROLLER_NAMES, HCCPolicy, make_policy, observation_indices
from baselines.run import (
    metrics_start,
    run_config_fast,
    run_policy_env,
    run_policy_simulator,
    run_with_controller,
)
from ieds_gym import tasks as T
from ieds_gym.analysis.simulate import run_scenario, summarize
from ieds_gym.physics import layout as L
from ieds_gym.tasks.scenarios import condition1, condition2, sensor_offset

# ------------------------------------------------------------------- policy contract ---


def _obs_batch(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    obs = np.zeros((n, T.N_OBS), dtype=np.float32)
    obs[:, T.O_IQ_M] = 0.595 + 0.05 * rng.normal(size=n)
    obs[:, T.O_ID_M] = 0.05 * rng.normal(size=n)
    obs[:, T.O_IQ_REF] = 0.595
    obs[:, T.O_W_M] = 104.72 / T.SPEED_SCALE
    return obs


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_predict_contract(name):
    pol = make_policy(name)
    obs = _obs_batch(3)
    a, st = pol.predict(obs)
    assert a.shape == (3, 2) and a.dtype == np.float32
    assert np.all(np.abs(a) <= 1.0)
    a1, st1 = pol.predict(obs[0])
    assert a1.shape == (2,) and st1.shape == (1, pol.lowered.state_size)
    a2, st = pol.predict(obs, st, episode_start=np.zeros(3, bool), deterministic=False)
    assert st.shape == (3, pol.lowered.state_size)


def test_predict_batched_equals_single_and_resets_on_episode_start():
    pol = make_policy("speed_resonant")
    n = 4
    obs_seq = [_obs_batch(n, seed=k) for k in range(300)]
    state = None
    singles = [None] * n
    ep = np.ones(n, bool)
    for k, obs in enumerate(obs_seq):
        a, state = pol.predict(obs, state, episode_start=ep)
        for i in range(n):
            ai, singles[i] = pol.predict(obs[i][None], singles[i],
                                         episode_start=np.array([k == 0]))
            np.testing.assert_array_equal(a[i], ai[0])
        ep = np.zeros(n, bool)
    # episode_start zeroes a lane: it then acts like a fresh policy
    ep = np.array([False, True, False, False])
    a, state = pol.predict(obs_seq[0], state, episode_start=ep)
    fresh, _ = pol.predict(obs_seq[0][1])
    np.testing.assert_array_equal(a[1], fresh)
    assert not np.array_equal(a[0], fresh) or not np.array_equal(a[2], fresh)


def test_predict_rejects_bad_input():
    pol = make_policy("qpmr")
    with pytest.raises(ValueError, match="shape"):
        pol.predict(np.zeros(5))
    a, st = pol.predict(_obs_batch(2))
    with pytest.raises(ValueError, match="state"):
        pol.predict(_obs_batch(3), st)


def test_policy_reads_the_observation_as_tasks_decodes_it():
    oidx, oscale = observation_indices()
    obs = _obs_batch(5)
    dec = T.decode_observation(obs)
    for j, key in enumerate(("i_d_meas", "i_q_meas", "i_d_ref", "i_q_ref", "omega_m")):
        np.testing.assert_allclose(obs[:, oidx[j]].astype(np.float64) * oscale[j], dec[key],
                                   rtol=0, atol=0)


def test_action_scaling_follows_max_voltage():
    obs = _obs_batch(1)
    obs[0, T.O_IQ_M] = 0.3  # a large error: the first outputs are pure proportional parts
    a10, _ = make_policy("ffhc", max_voltage=10.0).predict(obs)
    a5, _ = make_policy("ffhc", max_voltage=5.0).predict(obs)
    np.testing.assert_allclose(a5, np.clip(2 * a10, -1, 1), rtol=1e-6)


# ---------------------------------------------------------------- paths agree exactly ---


@pytest.fixture(scope="module")
def short_c2():
    return condition2(duration=0.75)


@pytest.mark.parametrize("name", ["qpmr_ffhc", "speed_resonant"])
def test_env_simulator_and_fast_paths_are_identical(short_c2, name):
    cfg = get_config(name)
    pol = HCCPolicy(cfg, short_c2.params())
    a = run_config_fast(short_c2, cfg)
    b = run_policy_simulator(short_c2, pol)
    c = run_policy_env(short_c2, pol)
    for key in ("Te", "i_d_meas", "i_q_meas", "comp_d", "comp_q", "F_mesh2", "F_bearing"):
        np.testing.assert_array_equal(a.signals[key], b.signals[key], err_msg=key)
        np.testing.assert_array_equal(a.signals[key], c.signals[key], err_msg=key)
    assert a.summary["Te_pp"] == c.summary["Te_pp"]
    assert np.abs(a.signals["comp_q"]).max() > 0.1  # the controller acted


def test_sb3_evaluate_policy_runs_the_baseline():
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import VecMonitor

    from agents.sb3_vec_env import make_sb3_vec_env

    venv = VecMonitor(make_sb3_vec_env("ieds_gym/TorqueRipple-v0", num_envs=2,
                                       episode_duration=0.05, max_episode_steps=500))
    pol = make_policy("qpmr_ffhc")
    mean_r, _ = evaluate_policy(pol, venv, n_eval_episodes=2, deterministic=True)
    venv.close()
    env = gym.make("ieds_gym/TorqueRipple-v0", episode_duration=0.05, max_episode_steps=500)
    zero_r = 0.0
    env.reset(seed=0)
    for _ in range(500):
        _, r, term, trunc, _ = env.step(np.zeros(2, np.float32))
        zero_r += r
    env.close()
    assert math.isfinite(mean_r)
    assert mean_r > zero_r  # less torque ripple than the plain drive, even in 50 ms


def test_run_with_controller_returns_with_and_without(tmp_path):
    sc = condition1(duration=0.7)
    w, wo = run_with_controller(sc, "qpmr", path="auto")
    assert w.summary["path"] == "env"
    assert w.summary["window_s"] == wo.summary["window_s"]
    assert w.summary["window_s"][0] == pytest.approx(metrics_start(sc), abs=1e-3)
    assert set(w.signals) == set(wo.signals)
    assert len(w.signals["t"]) == len(wo.signals["t"]) == 7000
    np.testing.assert_array_equal(w.signals["Te"][:2000], wo.signals["Te"][:2000])  # pre-roll
    from ieds_gym.analysis.simulate import save_run

    save_run(w, tmp_path, figures=False)
    assert (tmp_path / "summary.json").exists()


# --------------------------------------------------- what the controllers must show ---


@pytest.fixture(scope="module")
def figures():
    """pair_figures of every controller on the three paper scenarios (fast path, 10 us)."""
    out = {}
    for sc in (condition1(), condition2(), sensor_offset()):
        without = run_scenario(sc)
        without.summary.update(summarize(sc, without.signals, t_start=metrics_start(sc)))
        out[sc.name] = {n: pair_figures(run_config_fast(sc, get_config(n)), without)
                        for n in CONTROLLER_NAMES}
    return out


def test_condition1_paper_controller_reproduces_45_percent(figures):
    f = figures["condition1"]["qpmr_ffhc"]
    red = f["reduction_pct"]
    assert f["without"]["Te_pp"] == pytest.approx(2.37, rel=0.02)
    assert 40.0 <= red["Te_pp"] <= 50.0  # paper: 2.37 -> 1.30 N·m, 45.1 %
    assert abs(red["Te_mean_change_pct"]) < 1.0
    for line in ("f_s", "6f_s", "12f_s"):
        assert red[f"line_{line}"] > 10.0
    assert min(red["line_6f_s"], red["line_12f_s"]) > red["line_f_s"]  # as the paper reports
    for j in (1, 2, 3):
        assert red[f"bearing_z{j}"] > 10.0
    a, b = f["with"], f["without"]
    # d-axis ripple falls more than q-axis ripple (paper Fig. 21)
    assert a["i_d_pp"] / b["i_d_pp"] < a["i_q_pp"] / b["i_q_pp"]


def test_condition1_ffhc_gain_decides_the_figure():
    sc = condition1(duration=1.0)
    without = run_scenario(sc)
    without.summary.update(summarize(sc, without.signals, t_start=metrics_start(sc)))
    reds = [pair_figures(run_config_fast(sc, qpmr_ffhc_config(gain_scale=g)),
                         without)["reduction_pct"]["Te_pp"] for g in (0.1, 0.2, 1.0)]
    assert reds[0] < reds[1] < reds[2]
    assert reds[2] > 70.0  # full design gain: docs/MODEL.md §7's ~80 %
    assert PAPER_FFHC_GAIN_SCALE == 0.2


def test_condition1_strong_references_beat_the_paper(figures):
    f = figures["condition1"]
    paper = f["qpmr_ffhc"]["with"]["Te_pp"]
    for name in ("qpmr_ffhc_tuned", "speed_resonant"):
        assert f[name]["with"]["Te_pp"] < 0.5 * paper
        assert abs(f[name]["reduction_pct"]["Te_mean_change_pct"]) < 1.0


def test_condition2_shock_lower_ripple_and_harmonic_current_peaks(figures):
    f = figures["condition2"]["qpmr_ffhc"]
    a, b = f["with"], f["without"]
    assert a["Te_ac_rms"] < b["Te_ac_rms"] and a["Te_pp"] < b["Te_pp"]
    assert a["i_d_harmonic_peak"] < b["i_d_harmonic_peak"]
    assert a["i_q_harmonic_peak"] < b["i_q_harmonic_peak"]
    assert a["i_d_peak"] < b["i_d_peak"]
    for name in ("qpmr_ffhc_tuned", "speed_resonant"):
        g = figures["condition2"][name]["with"]
        assert g["Te_ac_rms"] < b["Te_ac_rms"]


def test_sensor_offset_measured_current_controllers_cannot_remove_it(figures):
    f = figures["sensor_offset"]
    none = f["qpmr_ffhc"]["without"]["lines"]["f_s"]
    # driving the measured f_s to zero puts the offset's rotating term into the true current
    for name in ("ffhc", "qpmr_ffhc", "qpmr_ffhc_tuned"):
        assert f[name]["with"]["lines"]["f_s"] > none
    # the QPMR leaves f_s alone (zero-DC form) and removes only the 6th and 12th
    assert f["qpmr"]["with"]["lines"]["f_s"] == pytest.approx(none, rel=0.05)
    # reading the speed removes it
    sr = f["speed_resonant"]
    assert sr["reduction_pct"]["Te_pp"] > 80.0
    assert sr["with"]["lines"]["f_s"] < 0.2 * none


def test_no_controller_diverges_or_saturates(figures):
    for sc, rows in figures.items():
        for name, fig in rows.items():
            assert "with" in fig, (sc, name)


@pytest.mark.slow
@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_random_operating_points_stay_stable(name):
    """Across the env's random operating-point range and randomised drives the baselines keep
    the loop stable and do not make the ripple much worse than the plain drive."""
    env = gym.make("ieds_gym/TorqueRipple-v0", scenario="random", domain_randomization=True,
                   episode_duration=0.4, max_episode_steps=4000)
    pol = make_policy(name)
    worse = 0
    for seed in range(6):
        obs, info = env.reset(seed=100 + seed)
        state, ep = None, np.array([True])
        te_c, te_0 = [], []
        for _ in range(4000):
            a, state = pol.predict(obs, state, episode_start=ep)
            ep = np.array([False])
            obs, _, term, trunc, info = env.step(a)
            assert not term, (name, seed, info.get("termination_reason"))
            te_c.append(info["Te"])
        env.reset(seed=100 + seed)
        for _ in range(4000):
            _, _, _, _, info = env.step(np.zeros(2, np.float32))
            te_0.append(info["Te"])
        pp_c = np.ptp(te_c[2000:])
        pp_0 = np.ptp(te_0[2000:])
        worse += pp_c > 1.5 * pp_0
    env.close()
    assert worse <= 1, name


@pytest.mark.slow
def test_env_path_full_condition1_equals_fast_path():
    sc = condition1()
    cfg = get_config("qpmr_ffhc")
    a = run_config_fast(sc, cfg)
    c = run_policy_env(sc, HCCPolicy(cfg, sc.params()))
    np.testing.assert_array_equal(a.signals["Te"], c.signals["Te"])
    assert c.status == L.ST_OK
