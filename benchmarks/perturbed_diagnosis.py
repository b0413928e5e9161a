"""Why a residual agent's gain over speed_resonant on the perturbed drives varies by drive.

    python benchmarks/perturbed_diagnosis.py [--agent agents/models/ppo_bearing_force_generalist]
                                             [--scales 1.0 1.3]

Training-time evaluation seeds only (the leaderboard's 20000+ are never used here). Prints:

1. the agent's bearing z-force (mean of shafts 1-3) against speed_resonant's on 40 perturbed
   drives (seeds 10110-10149), how many it wins, and the correlation of its relative change
   with each randomised parameter of the drive (``info["randomization"]`` at reset);
2. on four of those drives, speed_resonant's steady f_s torque line (the true torque's
   electrical-fundamental amplitude over the metric window) and the f_s amplitude of its own
   q compensation voltage, and their ratio;
3. speed_resonant's whole action scaled by fixed factors (``--scales``; a diagnostic of what a
   larger loop gain does, not a policy of the leaderboard) on the perturbed drives (20 seeds),
   Condition 1, 600 rpm / 30 N·m and Condition 2 (5 seeds);
4. how much of the bearing z-force on the 40 drives sits at the electrical orders (what a
   compensation voltage can reach) and how much is the rest, for no compensation,
   speed_resonant and the agent: the floor under any policy of the perturbed group.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents.registry import export_spec  # noqa: E402
from ieds_gym.analysis import metrics  # noqa: E402
from ieds_gym.evaluation import evaluator, registry, report, suite  # noqa: E402
from ieds_gym.physics import layout as L  # noqa: E402

ENV_ID = "ieds_gym/BearingForce-v1"
SEEDS = list(range(10_110, 10_150))


class Scaled:
    """speed_resonant with its action multiplied by ``k`` (then clipped to the action range)."""

    def __init__(self, k: float) -> None:
        self.base = registry.get_policy("speed_resonant").make()
        self.k = k
        self.n_obs = getattr(self.base, "n_obs", None)

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        a, s = self.base.predict(obs, state, episode_start, deterministic)
        return np.clip(np.asarray(a) * self.k, -1.0, 1.0).astype(np.float32), s


def line(rec: np.ndarray, col: int, f: float, start: float) -> float:
    """Amplitude of the line at ``f`` of record column ``col`` after ``start`` s of the
    episode (over whole periods, so the rectangular window is exact)."""
    t = rec[:, L.R_T]
    sl = metrics.whole_period_window(t, f, t_start=t[0] + start)
    return metrics.line_amplitude(t[sl], rec[sl, col], f, window="rect")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agent", default=str(ROOT / "agents/models/ppo_bearing_force_generalist"))
    ap.add_argument("--scales", nargs="+", type=float, default=[1.0, 1.3])
    args = ap.parse_args(argv)
    entries = {e.name: e for e in suite.default_suite()}
    pert = entries["perturbed"]
    sr = registry.get_policy("speed_resonant")
    runs = {n: evaluator.run_entry(s, pert, SEEDS, ENV_ID)
            for n, s in (("agent", export_spec(Path(args.agent), "agent")), ("sr", sr))}
    bz = {n: np.array([report.bearing_z(evaluator.lane_metrics(r, pert)) for r in run.records])
          for n, run in runs.items()}
    rel = 100.0 * (bz["agent"] / bz["sr"] - 1.0)
    env = gym.make(ENV_ID, scenario=pert.scenario, domain_randomization=pert.randomization,
                   episode_duration=pert.episode_duration)
    drawn = [env.reset(seed=s)[1]["randomization"] for s in SEEDS]
    env.close()
    print(f"1. perturbed drives, seeds {SEEDS[0]}-{SEEDS[-1]}: agent {bz['agent'].mean():.3f} N, "
          f"speed_resonant {bz['sr'].mean():.3f} N; agent wins {(rel < 0).sum()}/{len(SEEDS)}; "
          "correlation of its relative change with each parameter:")
    print("| parameter | correlation |\n|---|---|")
    for k in drawn[0]:
        x = np.array([d[k] for d in drawn])
        print(f"| {k} | {np.corrcoef(x, rel)[0, 1]:+.2f} |")
    f_s = metrics.scenario_lines(pert.scenario)["f_s"]
    print(f"\n2. speed_resonant's steady f_s line (f_s = {f_s:.2f} Hz, from 0.3 s into the "
          "episode)")
    print("| seed | Te line [N·m] | comp_q line [V] | ratio [N·m/V] |\n|---|---|---|---|")
    for i in (0, 5, 13, 18):
        rec = runs["sr"].records[i]
        te, vq = line(rec, L.R_TE, f_s, 0.3), line(rec, L.R_COMP_Q, f_s, 0.3)
        print(f"| {SEEDS[i]} | {te:.4f} | {vq:.3f} | {te / vq:.4f} |")
    plan = [("perturbed", SEEDS[:20]), ("condition1", SEEDS[:2]), ("op_600rpm_30Nm", SEEDS[:2]),
            ("condition2", SEEDS[:5])]
    print("\n3. speed_resonant's action scaled by k, bearing z-force [N] (mean over the seeds)")
    print("| k | " + " | ".join(f"{n} ({len(s)} seeds)" for n, s in plan) + " |")
    print("|---" * (len(plan) + 1) + "|")
    for k in args.scales:
        spec = evaluator.PolicySpec(f"speed_resonant x {k:g}", lambda k=k: Scaled(k),
                                    sr.env_kwargs, kind="classical")
        cells = []
        for name, seeds in plan:
            rows = evaluator.evaluate_entry(spec, entries[name], seeds, ENV_ID)
            v = evaluator.finite([report.bearing_z(r) for r in rows])
            div = sum(r["diverged"] for r in rows)
            cells.append(f"{np.mean(v):.3f}" + (f" ({div} diverged)" if div else ""))
        print(f"| {k:g} | " + " | ".join(cells) + " |")
    runs["none"] = evaluator.run_entry(registry.NONE, pert, SEEDS, ENV_ID)
    print("\n4. what a voltage can still reach: the bearing z-forces (shafts 1-3, mean over the "
          f"{len(SEEDS)} drives) split into the lines at the electrical orders and the rest "
          "(mesh and structural content), over whole mechanical periods of the metric window")
    print("| policy | AC RMS [N] | at the electrical orders [N] | of them f_s [N] | rest [N] |"
          "\n|---|---|---|---|---|")
    for name in ("none", "sr", "agent"):
        parts = np.array([order_split(rec, pert) for rec in runs[name].records])
        tot, elec, f1 = (np.sqrt(parts[..., i]).mean() for i in range(3))
        rest = np.sqrt(parts[..., 0] - parts[..., 1]).mean()
        print(f"| {name} | {tot:.3f} | {elec:.3f} | {f1:.3f} | {rest:.3f} |")
    return 0


def order_split(rec: np.ndarray, entry: suite.SuiteEntry) -> np.ndarray:
    """Per bearing z channel (shafts 1-3): the AC power, the power at the electrical orders
    (multiples of f_s) and at f_s alone, N^2, from :func:`metrics.spectrum` (rectangular)
    over whole mechanical periods of the entry's window (the electrical and the mesh lines
    then fall on bins)."""
    lines = metrics.scenario_lines(entry.scenario)
    f_m = lines["f_s"] / entry.scenario.params().motor.pole_pairs
    t = rec[:, L.R_T]
    sl = metrics.whole_period_window(t, f_m, t_start=entry.window.start,
                                     t_end=entry.window.end)
    out = []
    for j in range(3):
        f, amp = metrics.spectrum(t[sl], rec[sl, L.R_FB0 + 3 * j + 2], window="rect")
        power = amp ** 2 / 2.0  # a line of peak amplitude A carries A^2 / 2
        if t[sl].size % 2 == 0:
            power[-1] *= 2.0  # the Nyquist bin's amplitude is its whole cosine
        order = np.round(f / lines["f_s"])
        on = (order >= 1) & (np.abs(f - order * lines["f_s"]) < 0.5 * (f[1] - f[0]))
        out.append([power[1:].sum(), power[on].sum(), power[on & (order == 1)].sum()])
    return np.array(out)


if __name__ == "__main__":
    raise SystemExit(main())
