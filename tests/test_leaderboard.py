"""Leaderboard: evaluator, tiny suite, reproducibility, user policies, bad inputs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ieds_gym.analysis.simulate import run_with_policy
from ieds_gym.cli import main
from ieds_gym.evaluation.evaluator import (
    PolicyError,
    PolicySpec,
    ZeroPolicy,
    evaluate_entry,
    leaderboard_row,
)
from ieds_gym.evaluation.registry import user_policy
from ieds_gym.evaluation.report import run_leaderboard
from ieds_gym.evaluation.suite import (
    EVAL_SEEDS,
    NUISANCE,
    TRAINING_EVAL_SEED_RANGE,
    TRAINING_SEED_RANGE,
    SuiteEntry,
    default_suite,
    get_entries,
)
from ieds_gym.tasks.scenarios import Randomization, condition1, condition2_differential


class PFeedback:
    """A simple stateless feedback policy (for tests): -g (i_meas - i_ref) on d and q."""

    env_kwargs: dict = {}

    def __init__(self, gain: float = 2.0):
        self.gain = gain

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.atleast_2d(observation)
        a = -self.gain * (obs[:, 0:2] - obs[:, 2:4])
        return np.clip(a, -1, 1).astype(np.float32), state


class WrongShape:
    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros((len(observation), 3), np.float32), state


TINY = SuiteEntry("tiny", condition1(), NUISANCE, episode_duration=0.2, metric_start=0.05)
TINY_SHOCK = SuiteEntry("tiny_shock", condition2_differential(), NUISANCE, episode_duration=0.45,
                        metric_start=0.25, metric_end=0.45, highpass=True)


def test_suite_is_versioned_and_seeds_disjoint_from_training():
    names = [e.name for e in default_suite()]
    assert names[:3] == ["condition1", "condition2", "sensor_offset"]
    assert "perturbed" in names and sum(n.startswith("op_") for n in names) == 9
    assert min(EVAL_SEEDS) > TRAINING_SEED_RANGE[1]
    assert min(EVAL_SEEDS) > TRAINING_EVAL_SEED_RANGE[1]
    with pytest.raises(ValueError, match="not in suite v2; allowed"):
        get_entries(["nope"])


def test_evaluate_metrics_are_physical_and_paired():
    rows = evaluate_entry(PolicySpec("none", ZeroPolicy), TINY, [1, 2])
    assert [r["seed"] for r in rows] == [1, 2]
    r = rows[0]
    assert r["Te_mean"] == pytest.approx(10.0, rel=0.01)
    assert 2.0 < r["Te_pp"] < 2.7
    assert r["comp_rms"] == 0.0
    assert r["Te_line_f_s"] == pytest.approx(0.854, rel=0.05)


def test_tiny_leaderboard_is_reproducible_and_ranks(tmp_path):
    pols = [PolicySpec("none", ZeroPolicy, kind="reference"),
            PolicySpec("qpmr_ffhc", PFeedback, kind="classical"),  # stands in as reference
            PolicySpec("weak", lambda: PFeedback(0.5), kind="user")]
    a = run_leaderboard(pols, [TINY], [3, 4], tmp_path / "a", progress=False)
    b = run_leaderboard(pols, [TINY], [3, 4], tmp_path / "b", progress=False)
    assert a["records"] == b["records"]
    assert (tmp_path / "a" / "leaderboard.md").read_text() == \
        (tmp_path / "b" / "leaderboard.md").read_text()
    js = json.loads((tmp_path / "a" / "leaderboard.json").read_text())
    rec = {(r["policy"], r["metric"]): r for r in js["records"]}
    assert rec[("none", "Te_pp_reduction_pct")]["mean"] == 0.0
    assert rec[("qpmr_ffhc", "score")]["mean"] == pytest.approx(1.0)
    red = rec[("qpmr_ffhc", "Te_pp_reduction_pct")]
    assert red["mean"] > 10.0 and red["ci95_low"] <= red["mean"] <= red["ci95_high"]
    assert red["env_id"] == "ieds_gym/TorqueRipple-v1" and red["seeds"] == [3, 4]
    assert "package_version" in red and red["suite_version"] == "v2"
    assert (tmp_path / "a" / "ranking.png").exists()


def test_user_policy_entry_point_and_bad_inputs(tmp_path):
    spec = user_policy("tests.test_leaderboard:PFeedback")
    assert spec.kind == "user" and spec.name == "PFeedback"
    rows = evaluate_entry(spec, TINY, [5])
    assert rows[0]["comp_rms"] > 0
    with pytest.raises(PolicyError, match=r"action of shape \(1, 3\); the env expects \(1, 2\)"):
        evaluate_entry(PolicySpec("bad", WrongShape), TINY, [5])
    with pytest.raises(PolicyError, match="has no .Missing.; candidates"):
        user_policy("tests.test_leaderboard:Missing")
    with pytest.raises(PolicyError, match="unknown policy .*nor an existing model path"):
        user_policy(str(tmp_path / "no_such_model"))
    with pytest.raises(ValueError, match="must include 'none'"):
        run_leaderboard([PolicySpec("x", ZeroPolicy)], [TINY], [1], progress=False)


def test_evaluate_command(tmp_path, capsys):
    rc = main(["evaluate", "--policy", "tests.test_leaderboard:PFeedback", "--scenario",
               "condition1", "--seeds", "20000", "--out", str(tmp_path)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "Te_pp_reduction_pct" in out
    js = json.loads((tmp_path / "evaluate_PFeedback_condition1.json").read_text())
    assert js["per_seed"][0]["Te_pp_reduction_pct"] > 0
    rc = main(["evaluate", "--policy", "nonexistent_thing", "--out", str(tmp_path)])
    assert rc == 2


def test_transient_entry_measures_the_harmonic_part():
    """Condition 2's load step would dominate raw p-p; the high-passed p-p stays near the
    steady ripple and the mean is the raw mean."""
    r = evaluate_entry(PolicySpec("none", ZeroPolicy), TINY_SHOCK, [1])[0]
    assert 1.5 < r["Te_pp"] < 8.0  # the raw p-p through the shock exceeds 14 N·m
    assert r["Te_mean"] > 11.0  # the shock raises the mean torque inside the window (10 N·m)


def test_a_readme_figure_equals_the_leaderboard_cell_of_the_same_run():
    """The simulate / ablation path and the leaderboard read one summary
    (metrics.summarise): on the same run and window their numbers are equal, bit for bit."""
    sc = condition1(duration=0.45)
    entry = SuiteEntry("c1_short", sc, Randomization(ranges={}), episode_duration=0.25,
                       metric_start=0.05)
    row = evaluate_entry(PolicySpec("p", PFeedback), entry, [0])[0]
    r, _ = run_with_policy(sc, PFeedback(), window=entry.window)
    s = r.summary
    assert row["Te_pp"] == s["Te_pp"] and row["comp_rms"] == s["comp_rms_V"] > 0
    assert row["Te_line_6f_s"] == s["lines"]["6f_s"]["amplitude"]
    assert row["Fb2z_ac_rms"] == s["F_bearing"]["shaft2_z"]["ac_rms"]
    assert {k: row[k] for k in leaderboard_row(s)} == leaderboard_row(s)


def test_probability_of_improvement_is_against_the_best_classical_with_seeds_paired():
    from ieds_gym.evaluation.html import ranking_table
    from ieds_gym.evaluation.report import aggregate, improvement, markdown
    from ieds_gym.evaluation.stats import probability_of_improvement

    entries = [TINY, SuiteEntry("tiny_op", condition1(), NUISANCE, group="heldout")]
    seeds = [1, 2, 3, 4]
    level = {"none": 0.0, "qpmr_ffhc": 1.0, "weak": 1.5, "sr": 2.0, "agent": 2.0}
    rng = np.random.default_rng(1)

    def row(name, seed):
        sc = level[name] + (0.05 * rng.standard_normal() if name == "agent" else 0.0)
        return {"seed": seed, "diverged": False, "reason": None, "score": sc,
                "Te_pp_reduction_pct": 10 * sc, "Fb1z_ac_rms": 5 - sc, "Fb2z_ac_rms": 5 - sc,
                "Fb3z_ac_rms": 5 - sc}

    kinds = {"none": "reference", "agent": "agent"}
    pols = [PolicySpec(n, ZeroPolicy, kind=kinds.get(n, "classical")) for n in level]
    per_entry = {e.name: {p.name: [row(p.name, s) for s in seeds] for p in pols}
                 for e in entries}
    per_entry["tiny_op"]["agent"][2] = {"seed": 3, "diverged": True, "reason": "diverged"}
    res = aggregate(per_entry, pols, entries, seeds, "ieds_gym/TorqueRipple-v1")
    assert res["meta"]["p_better_vs"] == {"score": "sr", "bearing_z_paper": "sr",
                                          "bearing_z_heldout": "sr"}
    o = {r["policy"]: r for r in res["overall"]}
    assert "p_better_score" not in o["sr"] and o["weak"]["p_better_score"] == 0.0
    x = [[r.get("score", -np.inf) if not r["diverged"] else -np.inf
          for r in per_entry[e.name]["agent"]] for e in entries]
    y = [[r["score"] for r in per_entry[e.name]["sr"]] for e in entries]
    want = probability_of_improvement(x, y)
    got = tuple(o["agent"][f"p_better_score{k}"] for k in ("", "_ci95_low", "_ci95_high"))
    assert got == want and 0.0 < want[0] < 1.0
    assert improvement(per_entry, entries, "agent", "sr") == want  # what the benchmarks call
    with pytest.raises(ValueError, match=r"what = 'bearing': allowed \['score', "):
        improvement(per_entry, entries, "agent", "sr", "bearing")
    # the bearing force: lower is better, per group; the diverged seed loses there too
    heldout = probability_of_improvement([[-(5 - v) for v in x[1]]], [[-(5 - v) for v in y[1]]])
    assert o["agent"]["p_better_bearing_z_heldout"] == heldout[0]
    md = markdown(res, entries)
    assert "P(better than sr) | diverged |" in md and "P(lower than sr), heldout" in md
    assert f"| {want[0]:.2f} [{want[1]:.2f}, {want[2]:.2f}] | 1 |" in md
    assert "P(better than sr)" in ranking_table(res)


def test_bearing_force_per_group_is_the_iqm_of_the_shaft_mean_over_entry_and_seed():
    from ieds_gym.evaluation.report import aggregate, markdown
    from ieds_gym.evaluation.stats import iqm_ci

    entries = [TINY, SuiteEntry("tiny_op", condition1(), NUISANCE, group="heldout"),
               SuiteEntry("tiny_op2", condition1(), NUISANCE, group="heldout")]
    rng = np.random.default_rng(0)

    def row(seed):
        f = rng.uniform(1.0, 9.0, 3)
        return {"seed": seed, "diverged": False, "reason": None, "Fb1z_ac_rms": f[0],
                "Fb2z_ac_rms": f[1], "Fb3z_ac_rms": f[2]}

    pols = [PolicySpec("a", ZeroPolicy, kind="classical"), PolicySpec("b", ZeroPolicy)]
    per_entry = {e.name: {p.name: [row(s) for s in (1, 2, 3)] for p in pols} for e in entries}
    per_entry["tiny_op2"]["b"][1] = {"seed": 2, "diverged": True, "reason": "diverged"}
    res = aggregate(per_entry, pols, entries, [1, 2, 3], "ieds_gym/TorqueRipple-v1")
    for o in res["overall"]:
        for group in ("paper", "heldout"):
            cells = [[np.mean([r[f"Fb{j}z_ac_rms"] for j in (1, 2, 3)])
                      for r in per_entry[e.name][o["policy"]] if not r["diverged"]]
                     for e in entries if e.group == group]
            want = iqm_ci(cells)
            got = (o[f"bearing_z_{group}_iqm"], o[f"bearing_z_{group}_ci95_low"],
                   o[f"bearing_z_{group}_ci95_high"])
            assert got == pytest.approx(want)
        assert "bearing_z_perturbed_iqm" not in o  # no perturbed entry in this suite
    md = markdown(res, entries)
    assert "## Bearing z-force AC RMS per group [N]" in md
    a = next(o for o in res["overall"] if o["policy"] == "a")
    assert f"| a | classical | - | {a['bearing_z_paper_iqm']:.3f} [" in md
