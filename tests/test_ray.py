"""Scale-out on Ray: the leaderboard, training seeds and the Tune search under a local Ray of
2 CPUs equal their serial runs; killed workers are retried; failures are reported by name;
the serial path never imports Ray."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray")

from agents.distributed import run_seeds_command  # noqa: E402
from agents.policy_io import load_policy  # noqa: E402
from ieds_gym.cli import main  # noqa: E402
from ieds_gym.evaluation import registry  # noqa: E402
from ieds_gym.evaluation.distributed import (  # noqa: E402
    PARTIAL_FILE,
    RayTaskFailed,
    ray_leaderboard,
)
from ieds_gym.evaluation.evaluator import PolicySpec, ZeroPolicy  # noqa: E402
from ieds_gym.evaluation.report import run_leaderboard  # noqa: E402
from ieds_gym.evaluation.suite import NUISANCE, SuiteEntry  # noqa: E402
from ieds_gym.tasks.scenarios import condition1  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: 0.05 s episodes (3 electrical periods at 1000 rpm), metrics from 0.01 s
TINY = SuiteEntry("tiny", condition1(), NUISANCE, episode_duration=0.05, metric_start=0.01)
SEEDS = [20_000, 20_001]
TINY_CONFIG = (ROOT / "tests" / "test_agents_train.py").read_text() \
    .split('TINY = """')[1].split('"""')[0].format(residual="enabled = false")
TUNE_SECTION = """
[tune]
timesteps = 32
grace_timesteps = 16
reduction_factor = 2
seed = 0

[tune.space]
"ppo.learning_rate" = { loguniform = [1e-4, 1e-2] }
"ppo.net_arch" = { choice = [[8], [16, 16]] }
"""


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    """One local Ray of 2 CPUs for the module; the commands use it as it is."""
    ray.init(address="local", num_cpus=2, include_dashboard=False)
    yield
    ray.shutdown()


class KillOnce(ZeroPolicy):
    """No compensation, but the first predict, anywhere, kills its own process (SIGKILL):
    a worker dying mid-task."""

    def __init__(self, marker: str):
        super().__init__()
        self.marker = marker

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        if not os.path.exists(self.marker):
            Path(self.marker).write_text(str(os.getpid()))
            os.kill(os.getpid(), signal.SIGKILL)
        return super().predict(observation, state, episode_start, deterministic)


class KillAlways(ZeroPolicy):
    """Kills its worker on every attempt: a task that fails for good (retries exhausted)."""

    def __init__(self, marker: str):
        super().__init__()
        self.marker = marker

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        os.kill(os.getpid(), signal.SIGKILL)
        return super().predict(observation, state, episode_start, deterministic)


class Raises(ZeroPolicy):
    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        raise RuntimeError("this policy always fails")


def _same_outputs(a: Path, b: Path) -> None:
    assert (a / "leaderboard.md").read_bytes() == (b / "leaderboard.md").read_bytes()
    assert (a / "per_seed.json").read_bytes() == (b / "per_seed.json").read_bytes()
    ja, jb = (json.loads((d / "leaderboard.json").read_text()) for d in (a, b))
    assert "wall_s" not in ja["meta"] and "wall_s" not in jb["meta"]  # it differs every run
    assert (a / "leaderboard.json").read_bytes() == (b / "leaderboard.json").read_bytes()
    assert not (b / PARTIAL_FILE).exists()


def test_tiny_leaderboard_under_ray_equals_serial_byte_for_byte(tmp_path):
    keep = {"none", "qpmr_ffhc", "ppo_torque_ripple"}  # reference, classical, agent
    specs = [s for s in registry.policies() if s.name in keep]
    run_leaderboard(specs, [TINY], SEEDS, tmp_path / "serial", progress=False)
    ray_leaderboard(specs, [TINY], SEEDS, tmp_path / "ray", progress=False)
    _same_outputs(tmp_path / "serial", tmp_path / "ray")


def test_killed_worker_is_retried_and_failures_are_named(tmp_path):
    marker = tmp_path / "killed_once"
    specs = [PolicySpec("none", ZeroPolicy, kind="reference"),
             PolicySpec("kill_once", lambda: KillOnce(str(marker)), kind="user")]
    ray_leaderboard(specs, [TINY], SEEDS, tmp_path / "ray", progress=False)
    assert marker.is_file()  # the first attempt's worker died
    run_leaderboard(specs, [TINY], SEEDS, tmp_path / "serial", progress=False)  # no kill now
    _same_outputs(tmp_path / "serial", tmp_path / "ray")

    # a policy's own failure is a failed cell, named with its reason, the same as serially;
    # the other cells are kept
    specs[1] = PolicySpec("raises", Raises, kind="user")
    res = ray_leaderboard(specs, [TINY], SEEDS, tmp_path / "failed", progress=False)
    assert [(f["policy"], f["scenario"]) for f in res["failed"]] == [("raises", "tiny")]
    assert "RuntimeError: this policy always fails" in res["failed"][0]["reason"]
    serial = run_leaderboard(specs, [TINY], SEEDS, tmp_path / "failed_serial", progress=False)
    assert serial["failed"] == res["failed"]
    _same_outputs(tmp_path / "failed_serial", tmp_path / "failed")


def test_a_task_that_fails_for_good_is_named_and_the_others_kept(tmp_path):
    marker = tmp_path / "never"
    specs = [PolicySpec("none", ZeroPolicy, kind="reference"),
             PolicySpec("kill_always", lambda: KillAlways(str(marker)), kind="user")]
    with pytest.raises(RayTaskFailed) as e:
        ray_leaderboard(specs, [TINY], SEEDS, tmp_path / "failed", progress=False)
    assert list(e.value.failed) == ["kill_always @ tiny"]
    kept = [json.loads(line) for line in (tmp_path / "failed" / PARTIAL_FILE).open()]
    assert [(c["policy"], c["entry"]) for c in kept] == [("none", "tiny")]
    assert [r["seed"] for r in kept[0]["rows"]] == SEEDS


def test_two_training_seeds_under_ray_equal_serial(tmp_path, capsys):
    cfg = tmp_path / "TorqueRipple-v1.toml"
    cfg.write_text(TINY_CONFIG)
    common = ["--config", str(cfg), "--timesteps", "32", "--seeds", "1", "2", "--no-progress"]
    assert run_seeds_command([*common, "--out", str(tmp_path / "serial")]) == 0
    assert run_seeds_command([*common, "--out", str(tmp_path / "ray"), "--ray"]) == 0
    out = capsys.readouterr().out
    assert "final evaluation reward over 2 seed(s)" in out
    for s in (1, 2):
        runs = [tmp_path / d / f"TorqueRipple-v1_seed{s}" for d in ("serial", "ray")]
        with np.load(runs[0] / "policy" / "policy.npz") as wa, \
                np.load(runs[1] / "policy" / "policy.npz") as wb:
            assert sorted(wa) == sorted(wb)
            for name in wa:
                np.testing.assert_array_equal(wa[name], wb[name], err_msg=f"seed {s} {name}")
        a, b = (load_policy(r / "policy") for r in runs)  # loadable, same interface
        assert a.interface_kwargs == b.interface_kwargs
        ma, mb = (json.loads((r / "manifest.json").read_text()) for r in runs)
        assert ma["seed"] == mb["seed"] == s and ma["timesteps_done"] == mb["timesteps_done"] == 32
        assert f"--seed {s} --out {runs[1]}" in mb["command"]
    summary = json.loads((tmp_path / "ray" / "TorqueRipple-v1_seeds.json").read_text())
    assert [r["seed"] for r in summary["runs"]] == [1, 2] and summary["ray"] == "local"
    assert summary["runs"][0]["eval_seed"] == 10_001 and not summary["failed"]
    serial = json.loads((tmp_path / "serial" / "TorqueRipple-v1_seeds.json").read_text())
    assert summary["final_eval_reward"] == serial["final_eval_reward"]


def test_two_trial_tune_writes_a_config_that_train_accepts(tmp_path):
    cfg = tmp_path / "TorqueRipple-v1.toml"
    cfg.write_text(TINY_CONFIG + TUNE_SECTION)
    out = tmp_path / "tune"
    assert main(["tune", "--config", str(cfg), "--trials", "2", "--out", str(out),
                 "--ray"]) == 0
    res = json.loads((out / "tune_results.json").read_text())
    assert len(res["trials"]) == 2 and not res["failed"]
    assert res["eval_seed"] == 10_007  # the training-time evaluation env, not the leaderboard's
    tuned = out / "TorqueRipple-v1.tuned.toml"
    assert "[tune" not in tuned.read_text()
    rc = main(["train", "--config", str(tuned), "--timesteps", "16", "--out",
               str(tmp_path / "train"), "--no-progress"])
    assert rc == 0
    m = json.loads((tmp_path / "train" / "manifest.json").read_text())
    assert m["config"]["ppo"]["learning_rate"] == pytest.approx(res["best"]["params"]
                                                                ["ppo.learning_rate"])


def test_tune_refuses_leaderboard_seeds_and_bad_spaces(tmp_path, capsys):
    cfg = tmp_path / "TorqueRipple-v1.toml"
    cfg.write_text(TINY_CONFIG.replace("seeds = [7]", "seeds = [10000]") + TUNE_SECTION)
    assert main(["tune", "--config", str(cfg), "--trials", "1", "--out", str(tmp_path)]) == 2
    assert "reaching the leaderboard's (20000 and up)" in capsys.readouterr().err
    cfg.write_text(TINY_CONFIG + TUNE_SECTION.replace("loguniform = [1e-4", "loguniform = [0"))
    assert main(["tune", "--config", str(cfg), "--trials", "1", "--out", str(tmp_path)]) == 2
    assert "ppo.learning_rate = { loguniform = [0" in capsys.readouterr().err


def test_serial_path_does_not_import_ray(tmp_path):
    cfg = tmp_path / "TorqueRipple-v1.toml"
    cfg.write_text(TINY_CONFIG)
    code = f"""
import sys
from ieds_gym.cli import main
from ieds_gym.evaluation import registry
from ieds_gym.evaluation.report import run_leaderboard
from ieds_gym.evaluation.suite import NUISANCE, SuiteEntry
from ieds_gym.tasks.scenarios import condition1
assert "ray" not in sys.modules, "import"
tiny = SuiteEntry("tiny", condition1(), NUISANCE, episode_duration=0.05, metric_start=0.01)
specs = [s for s in registry.policies() if s.name in ("none", "qpmr_ffhc")]
run_leaderboard(specs, [tiny], [20000], {str(tmp_path / "lb")!r}, progress=False)
assert main(["train", "--config", {str(cfg)!r}, "--timesteps", "16", "--out",
             {str(tmp_path / "run")!r}, "--no-progress"]) == 0
assert "ray" not in sys.modules, "serial run"
print("no ray")
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "no ray" in r.stdout
