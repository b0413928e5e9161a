"""The best constant harmonic-mode action on Condition 1: a least-squares oracle for the agents.

Identifies, with the env itself, how the complex f_s / 6 f_s / 12 f_s lines of the TRUE torque
respond to each of the 12 harmonic-mode coefficients (finite differences around zero, one
electrical period per agent step, 20 periods kept after 10 of settling), solves for the
coefficients that cancel the three lines, refines twice (Newton steps with the same
sensitivity) and prints the resulting Te p-p against no compensation. It bounds what the
shipped harmonic agent (``agents/models/ppo_torque_ripple``) can reach: the rest of the ripple
lies outside orders 1, 6 and 12.

Usage (about 20 s)::

    python benchmarks/harmonic_oracle.py
"""

from __future__ import annotations

import numpy as np

from ieds_gym import tasks as T
from ieds_gym.analysis import metrics
from ieds_gym.envs.rollout import rollout
from ieds_gym.physics import layout as L

PERIOD = 150  # control periods in one electrical period at 1000 rpm
F_S = 1000.0 / 60.0 * 4  # electrical frequency, Hz
MAX_VOLTAGE = 10.0
ENV = {"action_mode": "harmonic", "action_period": PERIOD, "max_voltage": MAX_VOLTAGE,
       "episode_duration": 0.45}


class ConstantActions:
    """Lane i holds ``actions[i]`` for the whole episode."""

    def __init__(self, actions: np.ndarray):
        self.actions = np.asarray(actions, np.float32)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.actions, state


def run(actions: np.ndarray, keep: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """One rollout, a lane per row of ``actions`` (k, 12): the true Te of the last ``keep``
    electrical periods (k, keep * PERIOD) and its complex f_s / 6 f_s / 12 f_s lines (k, 3)."""
    a = np.atleast_2d(actions)
    ro = rollout(ConstantActions(a), ENV, [0] * len(a))
    te = np.stack([r[-keep * PERIOD:, L.R_TE] for r in ro.records])
    t = np.arange(te.shape[1]) * 1e-4
    lines = np.array([[metrics.line_phasor(t, x, h * F_S, window="rect")
                       for h in T.HARMONIC_ORDERS] for x in te])
    return te, lines


def main() -> int:
    (te0,), (z0,) = run(np.zeros((1, 12)))
    print(f"no compensation: Te p-p {np.ptp(te0):.3f} N·m, lines "
          + " / ".join(f"{abs(v):.3f}" for v in z0) + " N·m")
    d = 0.05
    _, z = run(d * np.eye(12))  # the 12 finite differences as the lanes of one rollout
    J = ((z - z0) / d).T
    A = np.vstack([J.real, J.imag])
    a = np.linalg.lstsq(A, -np.concatenate([z0.real, z0.imag]), rcond=None)[0]
    for it in range(3):
        (te,), (z,) = run(a[None])
        print(f"iteration {it}: Te p-p {np.ptp(te):.3f} N·m "
              f"({100 * (1 - np.ptp(te) / np.ptp(te0)):.1f} % reduction), lines "
              + " / ".join(f"{abs(v):.4f}" for v in z) + " N·m")
        a = a + np.linalg.lstsq(A, -np.concatenate([z.real, z.imag]), rcond=None)[0]
    print(f"coefficients at max_voltage {MAX_VOLTAGE:g} V ("
          + ", ".join(f"{n} {v:+.3f}" for n, v in zip(T.HARMONIC_ACTION_NAMES, a, strict=True))
          + ")")
    u = T.harmonic_to_voltage(a, np.linspace(0, 2 * np.pi, 3601), MAX_VOLTAGE)
    print(f"peak synthesised voltage: d {np.abs(u[:, 0]).max():.2f} V, "
          f"q {np.abs(u[:, 1]).max():.2f} V")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
