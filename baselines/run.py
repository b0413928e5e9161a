"""Run a baseline controller on a scenario, closed loop; summarise it as analysis.simulate does.

Three paths, all with the environment's timing and start (the drive pre-rolls with zero
compensation for ``scenario.settle`` from its equilibrium, then the controller starts with fresh
memory; each period the observation is the sample at the end of the last control period, and
the action it gives is added to the current-loop output over the next one; float32 observation
and action, as the env passes them):

* :func:`run_policy_env` -- the policy's ``predict`` through ``gymnasium.make`` (the product's
  path; used by :func:`run_with_controller` when the environment is installed);
* :func:`run_policy_simulator` -- the same ``predict`` calls in a per-period Python loop over
  :class:`~ieds_gym.physics.simulator.Simulator` (the reference, and the fallback);
* :func:`run_config_fast` -- one numba loop over the same kernels (the physics' ``step_period``,
  the task's ``build_observation``, the policy's lane step), for tuning sweeps and the
  ablation; a test shows it equals the per-period path bit for bit.

Each returns a :class:`ieds_gym.analysis.simulate.SimulationResult` built with
``records_to_signals`` and ``summarize``, so the CLI writes the same outputs as for the
uncompensated drive. The records cover the whole scenario from t = 0 (the pre-roll rows are
those of the uncompensated drive, which they equal). The summary window starts
:data:`HCC_CONVERGENCE_S` after the controller starts, so the steady state is measured, not the
controller's convergence; the "without" result of :func:`run_with_controller` is summarised
over the same window.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numba import njit

from ieds_gym import tasks as T
from ieds_gym.analysis.simulate import (
    SimulationResult,
    records_to_signals,
    run_metadata,
    run_scenario,
    summarize,
)
from ieds_gym.physics import layout as L
from ieds_gym.physics.integrate import WORK_SHAPE, step_period
from ieds_gym.physics.simulator import Simulator
from ieds_gym.tasks.scenarios import Scenario

from . import hcc_policy_kernel as K
from .gains import HCCConfig, get_config
from .policies import HCCPolicy, observation_indices

__all__ = ["HCC_CONVERGENCE_S", "metrics_start", "run_config_fast", "run_policy_env",
           "run_policy_simulator", "run_with_controller"]

#: Time allowed for a controller to converge before the summary window starts, s. The QPMR's
#: resonant terms settle in 30-60 ms, the FFHC's in about 50 ms (docs/MODEL.md §7); 0.3 s leaves
#: a wide margin and still gives Condition 1 a 1.0 s window (66 electrical periods).
HCC_CONVERGENCE_S = 0.3


def metrics_start(scenario: Scenario) -> float:
    """Start of the summary window, s: the pre-roll ``scenario.settle`` + HCC_CONVERGENCE_S,
    or half of what follows the pre-roll when the scenario is shorter than 2 x that."""
    return scenario.settle + min(HCC_CONVERGENCE_S, 0.5 * (scenario.duration - scenario.settle))


def _result(scenario: Scenario, rec: np.ndarray, status: int, dt: float, wall: float,
            controller: str, extra: dict[str, Any] | None = None) -> SimulationResult:
    sig = records_to_signals(rec)
    summary: dict[str, Any] = {"status": L.STATUS_TEXT[status], "diverged": status != L.ST_OK}
    if status == L.ST_OK:
        summary.update(summarize(scenario, sig, t_start=metrics_start(scenario)))
    summary.update(run_metadata(scenario, dt, wall))
    summary["controller"] = controller
    if extra:
        summary.update(extra)
    return SimulationResult(scenario, sig, summary, status)


def _preroll(scenario: Scenario, dt: float) -> tuple[Simulator, np.ndarray, np.ndarray, int]:
    """Simulator at the end of the zero-compensation pre-roll; (sim, ext of the whole run,
    pre-roll records, control periods of the whole run)."""
    params = scenario.params()
    sim = Simulator(params, dt)
    sim.reset(scenario.speed_rpm, scenario.torque_nm)
    ts = params.control.T_s
    n_total = int(round(scenario.duration / ts))
    n_pre = int(round(scenario.settle / ts))
    ext = scenario.external_torque(sim.p, np.arange(n_total) * ts)
    pre = sim.run(n_pre, ext=ext[:n_pre], raise_on_divergence=True).records
    return sim, ext, pre, n_total


def run_policy_simulator(scenario: Scenario, policy: HCCPolicy, dt: float = 10e-6,
                         progress: bool = False) -> SimulationResult:
    """Closed loop in a per-period Python loop over the Simulator (the env's timing).

    After the pre-roll, each period: build the observation from ``sim.c``
    (:func:`ieds_gym.tasks.build_observation`, float32), ``policy.predict``, clip and scale the
    action (:func:`ieds_gym.tasks.action_to_voltage`), ``sim.run(1, comp)``.
    """
    sim, ext, pre, n_total = _preroll(scenario, dt)
    n_pre = len(pre)
    rec = np.zeros((n_total, L.N_REC))
    rec[:n_pre] = pre
    obs = np.zeros(T.N_OBS, dtype=np.float32)
    prev = np.zeros(2, dtype=np.float32)
    T.build_observation(sim.c, 0.0, 0.0, obs)
    state = None
    status = L.ST_OK
    n_done = n_pre
    bar = _bar(progress, n_total - n_pre, scenario, policy.name)
    wall0 = time.perf_counter()
    for k in range(n_pre, n_total):
        action, state = policy.predict(obs, state, episode_start=np.array([k == n_pre]))
        comp = T.action_to_voltage(action, policy.max_voltage)
        res = sim.run(1, comp=comp[None, :], ext=ext[k:k + 1], raise_on_divergence=False)
        rec[k] = res.records[0]
        prev = np.clip(action, -1.0, 1.0).astype(np.float32)
        n_done = k + 1
        status = res.status
        if bar is not None and (k - n_pre) % 500 == 0:
            bar.update(min(500, n_total - k))
        if status != L.ST_OK:
            break
        T.build_observation(sim.c, float(prev[0]), float(prev[1]), obs)
    wall = time.perf_counter() - wall0
    if bar is not None:
        bar.close()
    return _result(scenario, rec[:n_done], status, dt, wall, policy.name,
                   {"path": "simulator (per-period predict)"})


def _bar(progress: bool, n_total: int, scenario: Scenario, name: str):
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=n_total, unit="period", desc=f"{name} on {scenario.name}", leave=False)


@njit(cache=True)  # safe: ieds_gym keys the numba cache directory by every kernel source
def _closed_loop(x, c, p, ext, rec, work, state, cfg, tables, rules, oidx, oscale, n):
    """n periods of drive + controller, with the env's float32 observation and action."""
    coef = np.empty(5)
    obs = np.zeros(T.N_OBS, dtype=np.float32)
    vmax = cfg[K.G_VMAX]
    prev_d = np.float32(0.0)
    prev_q = np.float32(0.0)
    for k in range(n):
        T.build_observation(c, float(prev_d), float(prev_q), obs)
        cd, cq = K.hcc_lane_step(
            float(obs[oidx[0]]) * oscale[0], float(obs[oidx[1]]) * oscale[1],
            float(obs[oidx[2]]) * oscale[2], float(obs[oidx[3]]) * oscale[3],
            float(obs[oidx[4]]) * oscale[4], state, cfg, tables, rules, coef)
        a_d = np.float32(min(max(cd / vmax, -1.0), 1.0))
        a_q = np.float32(min(max(cq / vmax, -1.0), 1.0))
        st = step_period(x, c, p, float(a_d) * vmax, float(a_q) * vmax, ext[k], rec[k], work)
        prev_d = a_d
        prev_q = a_q
        if st != L.ST_OK:
            return k + 1, st
    return n, L.ST_OK


def run_config_fast(scenario: Scenario, config: HCCConfig, dt: float = 10e-6,
                    design_params: Any = None) -> SimulationResult:
    """Closed loop of a controller configuration in one numba call (sweeps, ablation).

    Args:
        scenario: what to simulate.
        config: the controller (its gains are designed from ``design_params``).
        dt: integration step [s].
        design_params: drive the gains are designed for (default: the scenario's drive with
            its sensor offsets removed -- the controller cannot know the offset).
    """
    if design_params is None:
        design_params = _nominal(scenario.params())
    lw = config.lower(design_params)
    oidx, oscale = observation_indices()
    sim, ext, pre, n_total = _preroll(scenario, dt)
    n_pre = len(pre)
    ext_full = np.ascontiguousarray(ext[n_pre:] + sim.base_ext[None, :])
    rec = np.zeros((n_total, L.N_REC))
    rec[:n_pre] = pre
    work = np.zeros(WORK_SHAPE)
    state = np.zeros(lw.state_size)
    wall0 = time.perf_counter()
    n_done, status = _closed_loop(sim.x, sim.c, sim.p, ext_full, rec[n_pre:], work, state,
                                  lw.cfg, lw.tables, lw.rules, oidx, oscale, n_total - n_pre)
    wall = time.perf_counter() - wall0
    return _result(scenario, rec[:n_pre + n_done], status, dt, wall, config.name,
                   {"path": "fast (numba closed loop)"})


def _nominal(params):
    """The drive a controller is designed for: the same drive without sensor offsets."""
    return params.with_overrides({"sensor.offset_a": 0.0, "sensor.offset_b": 0.0})


def _env_available() -> bool:
    try:
        import gymnasium as gym

        import ieds_gym  # noqa: F401  (registers the ids)

        return "ieds_gym/TorqueRipple-v0" in gym.registry
    except Exception:  # pragma: no cover - the env is optional for this module
        return False


def make_scenario_env(scenario: Scenario, max_voltage: float, dt: float = 10e-6):
    """``gymnasium.make("ieds_gym/TorqueRipple-v0")`` for one whole scenario: the episode is
    the scenario after its pre-roll, with per-period records in ``info["records"]``."""
    import gymnasium as gym

    import ieds_gym  # noqa: F401  (registers the ids)
    from ieds_gym.envs import max_episode_steps

    duration = scenario.duration - scenario.settle
    ts = scenario.params().control.T_s
    n = max_episode_steps(round(duration / ts) * ts, 1, ts)
    return gym.make("ieds_gym/TorqueRipple-v0", scenario=scenario, episode_duration=n * ts,
                    action_mode="dq", max_voltage=max_voltage, dt=dt, record_periods=True,
                    max_episode_steps=n)


def run_policy_env(scenario: Scenario, policy: HCCPolicy, dt: float = 10e-6, seed: int = 0,
                   progress: bool = False) -> SimulationResult:
    """Closed loop through ``gymnasium.make("ieds_gym/TorqueRipple-v0")``.

    The episode is the scenario after its pre-roll (same drive, operating point, load profile);
    the records of every step come from ``info["records"]``. The pre-roll rows (zero
    compensation from the same equilibrium, which the env does not return) are taken from the
    Simulator, which computes them bit for bit the same.
    """
    env = make_scenario_env(scenario, policy.max_voltage, dt)
    _, _, pre, n_total = _preroll(scenario, dt)
    obs, _ = env.reset(seed=seed)
    state = None
    ep = np.array([True])
    rows = [pre]
    status = L.ST_OK
    n = n_total - len(pre)
    bar = _bar(progress, n, scenario, policy.name)
    wall0 = time.perf_counter()
    for k in range(n):
        action, state = policy.predict(obs, state, episode_start=ep)
        ep = np.array([False])
        obs, _, terminated, truncated, info = env.step(action)
        rows.append(info["records"])
        if bar is not None and k % 500 == 0:
            bar.update(min(500, n - k))
        if terminated:
            status = next((st for st, txt in L.STATUS_TEXT.items()
                           if txt == info.get("termination_reason")), L.ST_NONFINITE)
            break
        if truncated:
            break
    wall = time.perf_counter() - wall0
    if bar is not None:
        bar.close()
    env.close()
    rec = np.concatenate(rows)
    rec = rec[np.isfinite(rec[:, L.R_T])]
    return _result(scenario, rec, status, dt, wall, policy.name, {"path": "env", "seed": seed})


def run_with_controller(scenario: Scenario, controller: str, dt: float = 10e-6, seed: int = 0,
                        progress: bool = False, path: str = "auto",
                        ) -> tuple[SimulationResult, SimulationResult]:
    """Run ``controller`` on ``scenario``; return ``(with, without)`` results.

    Args:
        scenario: the scenario (``ieds_gym.tasks.scenarios``).
        controller: one of :data:`baselines.policies.CONTROLLER_NAMES`.
        dt: integration step [s].
        seed: env seed (the scenarios used here are deterministic; kept for the env path).
        progress: show progress bars.
        path: ``"auto"`` (the env when installed, else the Simulator), ``"env"``,
            ``"simulator"`` or ``"fast"``.

    Returns:
        ``(result_with, result_without)``; "without" is
        :func:`ieds_gym.analysis.simulate.run_scenario`.
    """
    config = get_config(controller)
    params = scenario.params()
    policy = HCCPolicy(config, _nominal(params))
    if path == "auto":
        path = "env" if _env_available() else "simulator"
    if path == "env":
        with_ = run_policy_env(scenario, policy, dt, seed, progress)
    elif path == "simulator":
        with_ = run_policy_simulator(scenario, policy, dt, progress)
    elif path == "fast":
        with_ = run_config_fast(scenario, config, dt)
    else:
        raise ValueError(f"path = {path!r}; allowed: 'auto', 'env', 'simulator', 'fast'")
    without = run_scenario(scenario, dt=dt, progress=progress)
    if without.status == L.ST_OK:  # the same window as the controlled run
        without.summary.update(summarize(scenario, without.signals,
                                         t_start=metrics_start(scenario)))
    return with_, without
