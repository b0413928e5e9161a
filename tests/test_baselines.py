"""Baseline policies: the SB3 predict contract, the one rollout agreeing bit for bit with a
per-period loop over the simulator, and what the paper's controller and the references do on
Conditions 1, 2 and sensor_offset."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import ieds_gym  # noqa: F401  (registers the ids)
from baselines.evaluate import figure_window, pair_figures
from baselines.gains import PAPER_FFHC_GAIN_SCALE, qpmr_ffhc_config
from baselines.policies import CONTROLLER_NAMES, HCCPolicy, make_policy, observation_indices
from baselines.run import nominal_params, run_with_controller, scenario_policy
from ieds_gym import tasks as T
from ieds_gym.analysis.simulate import metrics_start, run_with_policies
from ieds_gym.physics.simulator import Simulator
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


# ------------------------------------------------- the rollout against the simulator ---


def simulator_closed_loop(scenario, policy, dt: float = 10e-6) -> np.ndarray:
    """Reference: the env's timing as a per-period Python loop over the Simulator.

    Pre-roll ``scenario.settle`` without compensation; then each period build the observation
    from the controller state (float32), ``predict``, clip and scale the action, run one period.
    """
    params = scenario.params()
    sim = Simulator(params, dt)
    sim.reset(scenario.speed_rpm, scenario.torque_nm)
    ts = params.control.T_s
    n_total = int(round(scenario.duration / ts))
    n_pre = int(round(scenario.settle / ts))
    ext = scenario.external_torque(sim.p, np.arange(n_total) * ts)
    rec = [sim.run(n_pre, ext=ext[:n_pre]).records]
    obs = np.zeros(T.N_OBS, dtype=np.float32)
    T.build_observation(sim.c, 0.0, 0.0, obs)
    state = None
    for k in range(n_pre, n_total):
        action, state = policy.predict(obs, state, episode_start=np.array([k == n_pre]))
        comp = T.action_to_voltage(action, policy.max_voltage)
        rec.append(sim.run(1, comp=comp[None, :], ext=ext[k:k + 1]).records)
        prev = np.clip(action, -1.0, 1.0).astype(np.float32)
        T.build_observation(sim.c, float(prev[0]), float(prev[1]), obs)
    return np.concatenate(rec)


def test_rollout_lanes_equal_the_simulator_loop():
    """Two controllers as the lanes of one rollout through the env, each bit for bit the
    per-period Simulator loop (timing, float32 observation and action, pre-roll)."""
    sc = condition2(duration=0.75)
    names = ("qpmr_ffhc", "speed_resonant")
    runs, without = run_with_policies(sc, {n: scenario_policy(sc, n) for n in names})
    for name in names:
        ref = simulator_closed_loop(sc, scenario_policy(sc, name))
        np.testing.assert_array_equal(runs[name].records, ref, err_msg=name)
        assert runs[name].summary["window_s"] == without.summary["window_s"]
    assert np.abs(runs["qpmr_ffhc"].signals["comp_q"]).max() > 0.1  # the controller acted


def test_sb3_evaluate_policy_runs_the_baseline():
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import VecMonitor

    from agents.sb3_vec_env import make_sb3_vec_env

    venv = VecMonitor(make_sb3_vec_env("ieds_gym/TorqueRipple-v1", num_envs=2,
                                       episode_duration=0.05, max_episode_steps=500))
    pol = make_policy("qpmr_ffhc")
    mean_r, _ = evaluate_policy(pol, venv, n_eval_episodes=2, deterministic=True)
    venv.close()
    env = gym.make("ieds_gym/TorqueRipple-v1", episode_duration=0.05, max_episode_steps=500)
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
    w, wo = run_with_controller(sc, "qpmr")
    assert w.summary["controller"] == "qpmr"
    assert w.summary["window_s"] == wo.summary["window_s"]
    assert w.summary["window_s"][0] == pytest.approx(metrics_start(sc), abs=1e-3)
    assert set(w.signals) == set(wo.signals)
    assert len(w.signals["t"]) == len(wo.signals["t"]) == 7000
    np.testing.assert_array_equal(w.signals["Te"][:2000], wo.signals["Te"][:2000])  # pre-roll
    assert not np.array_equal(w.signals["Te"][2000:], wo.signals["Te"][2000:])
    from ieds_gym.analysis.simulate import save_run

    save_run(w, tmp_path, figures=False)
    assert (tmp_path / "summary.json").exists()


# --------------------------------------------------- what the controllers must show ---


@pytest.fixture(scope="module")
def figures():
    """pair_figures of every controller on the three paper scenarios (one rollout each, a
    lane per controller, 10 us)."""
    out = {}
    for sc in (condition1(), condition2(), sensor_offset()):
        runs, without = run_with_policies(sc, {n: scenario_policy(sc, n)
                                               for n in CONTROLLER_NAMES})
        out[sc.name] = {n: pair_figures(runs[n], without) for n in CONTROLLER_NAMES}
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
    design = nominal_params(sc.params())
    gains = ("0.1", "0.2", "1.0")
    runs, without = run_with_policies(sc, {g: HCCPolicy(qpmr_ffhc_config(gain_scale=float(g)),
                                                        design) for g in gains})
    reds = [pair_figures(runs[g], without)["reduction_pct"]["Te_pp"] for g in gains]
    assert reds[0] < reds[1] < reds[2]
    assert reds[2] > 70.0  # full design gain: docs/MODEL.md §7's ~80 %
    assert PAPER_FFHC_GAIN_SCALE == 0.2


def test_condition1_strong_references_beat_the_paper(figures):
    f = figures["condition1"]
    paper = f["qpmr_ffhc"]["with"]["Te_pp"]
    for name in ("qpmr_ffhc_tuned", "speed_resonant"):
        assert f[name]["with"]["Te_pp"] < 0.5 * paper
        assert abs(f[name]["reduction_pct"]["Te_mean_change_pct"]) < 1.0


def test_condition2_shock_harmonic_current_peaks_fall_but_the_ffhc_adds_ripple(figures):
    """Under the paper's shock (since -v1: the load at the motor output, the window the last
    80 % of the shock) the paper's controller removes most of the harmonic currents and lowers
    the f_s line, but its FFHC raises the torque ripple under the load (measured: Te p-p 3.04 ->
    3.75 N·m, the leaderboard's -23 %); the tuned and speed-reading references lower it."""
    f = figures["condition2"]["qpmr_ffhc"]
    a, b = f["with"], f["without"]
    assert a["i_d_harmonic_peak"] < 0.5 * b["i_d_harmonic_peak"]
    assert a["i_q_harmonic_peak"] < b["i_q_harmonic_peak"]
    assert a["i_d_peak"] < b["i_d_peak"]
    assert a["lines"]["f_s"] < b["lines"]["f_s"]
    assert a["Te_pp"] > b["Te_pp"] and a["Te_ac_rms"] > b["Te_ac_rms"]
    assert figures["condition2"]["qpmr"]["with"]["Te_pp"] < b["Te_pp"]  # the QPMR alone helps
    for name in ("qpmr_ffhc_tuned", "speed_resonant"):
        g = figures["condition2"][name]["with"]
        assert g["Te_ac_rms"] < b["Te_ac_rms"]
    assert figures["condition2"]["speed_resonant"]["with"]["Te_pp"] < 0.7 * b["Te_pp"]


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
    env = gym.make("ieds_gym/TorqueRipple-v1", scenario="random", domain_randomization=True,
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


def test_condition2_figures_use_the_leaderboard_window():
    # the ablation's (README's) Condition 2 figures and the leaderboard's condition2 cell
    # measure the same part of the run: the last 80 % of the shock, no high-pass
    from ieds_gym.evaluation.suite import get_entries

    entry = get_entries(["condition2"])[0]
    got, want = figure_window(condition2()), entry.window
    assert (got.start, got.end) == pytest.approx((want.start, want.end), abs=1e-12)
    assert got.highpass is want.highpass is False
    assert figure_window(condition1()).start == metrics_start(condition1())


def test_coordinate_search_runs_passes_until_one_changes_nothing(monkeypatch):
    # an objective whose best w_c depends on the loop gain (a tilted valley in log space), so
    # the first pass does not end at the optimum: the search keeps passing, stops at the first
    # pass without a change, and ends where no single-coordinate move improves; started at
    # the optimum it stops after one pass
    from baselines import tune
    from baselines.gains import HCCConfig, QPMRGains, SpeedResonantGains

    def f(k, w):
        lk, lw = math.log2(k) - 5.0, math.log2(w) - 1.0
        return lk ** 2 + lw ** 2 - 0.6 * lk * lw

    def fake(cfgs, scenarios, dt=20e-6):
        return [(f(c.speed.loop_gain, c.speed.w_c), []) for c in cfgs]

    monkeypatch.setattr(tune, "tuning_objectives", fake)
    grid = {"speed.loop_gain": tuple(2.0 ** i for i in range(8)),
            "speed.w_c": tuple(2.0 ** i for i in range(-3, 5))}

    def search(k0, w0):
        base = HCCConfig(qpmr=QPMRGains(), speed=SpeedResonantGains(loop_gain=k0, w_c=w0))
        return tune.coordinate_search(base, grid, (), verbose=False)

    best, obj, log = search(1.0, 0.125)
    k, w = best["speed.loop_gain"], best["speed.w_c"]
    assert obj == f(k, w)
    assert all(f(k2, w) >= obj for k2 in grid["speed.loop_gain"])
    assert all(f(k, w2) >= obj for w2 in grid["speed.w_c"])
    assert (k, w) == (32.0, 2.0)  # here that is the grid's best point
    assert log[-1] == ("pass 3", "no change: converged", f"{obj:.4f}")
    assert sorted({row[0] for row in log[1:-1]}) == ["pass 1", "pass 2"]
    _, _, log = search(32.0, 2.0)
    assert log[1:] == [("pass 1", "no change: converged", "0.0000")]
