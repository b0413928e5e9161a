"""Smoke tests of PPO training (agents.train) through ``run_train``, as ``ieds-gym train``
runs it."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from agents.policy_io import load_policy
from agents.train import add_train_arguments, run_train

TINY = """
config_version = 1
env_id = "ieds_gym/TorqueRipple-v1"
description = "smoke test"

[env]
action_mode = "harmonic"
action_period = 10
episode_duration = 0.002
max_voltage = 2.0

[ppo]
n_steps = 8
batch_size = 16
n_epochs = 1
net_arch = [8]
log_std_init = -1.0

[train]
n_envs = 2
total_timesteps = 1000
seeds = [7]
eval_freq = 16
checkpoint_freq = 32

[residual]
{residual}
"""


def _args(*argv: str) -> argparse.Namespace:
    return add_train_arguments(argparse.ArgumentParser()).parse_args(list(argv))


def _config(tmp_path, residual: str = "enabled = false"):
    p = tmp_path / "TorqueRipple-v1.toml"
    p.write_text(TINY.format(residual=residual))
    return p


def test_train_writes_one_named_policy_checkpoints_logs_and_manifest(tmp_path, capsys):
    cfg = _config(tmp_path)
    out = tmp_path / "run"
    rc = run_train(_args("--env", "ieds_gym/TorqueRipple-v1", "--config", str(cfg),
                         "--timesteps", "64", "--n-envs", "2", "--seed", "3", "--out",
                         str(out), "--name", "mine"))
    assert rc == 0
    err = capsys.readouterr()
    assert "64/64" in err.err  # the tqdm bar reached the end
    assert f"policy to submit: {out / 'policy'} (name 'mine')" in err.out
    last = err.out.strip().splitlines()[-1]
    assert last.startswith("condition1, training-time evaluation seeds [10003]: Te p-p "
                           "reduction mine ") and "QPMR+FFHC" in last
    for name in ("eval/evaluations.npz", "policy/policy.json", "policy/policy.npz",
                 "manifest.json"):
        assert (out / name).is_file(), name
    # one export, no SB3 archives beside it (those are the checkpoints)
    assert sorted(p.name for p in out.iterdir()) == ["checkpoints", "eval", "manifest.json",
                                                     "policy", "tb"]
    assert list((out / "tb").rglob("events.out.tfevents.*"))
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == [
        "ppo_32_steps.json", "ppo_32_steps.zip", "ppo_64_steps.json", "ppo_64_steps.zip"]
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "finished" and m["name"] == "mine" and m["interruptions"] == []
    assert m["seed"] == 3 and m["n_envs"] == 2 and m["timesteps_done"] == 64
    assert m["train_lane_seeds"] == [3, 4] and m["eval_seed"] == 10_003
    assert m["config"]["env"]["action_mode"] == "harmonic"
    assert m["config"]["sha256"] and m["config"]["source"] == str(cfg)
    assert m["versions"]["ieds_gym"] and m["machine"]["cpu_count"] >= 1
    assert m["machine"]["torch_threads"] == 1  # held against numba's OpenMP start
    assert m["wall_time_s"] > 0 and m["exported"] == "best"
    assert m["best_eval"]["timesteps"] in (16, 32, 48, 64)
    fe = m["final_evaluation"]
    assert fe["entry"] == "condition1" and fe["seeds"] == [10_003]
    assert fe["qpmr_ffhc_pct"] > 20  # the paper's controller halves Condition 1's ripple
    pol = load_policy(out / "policy")
    assert pol.name == "mine"
    tr = pol.config["training"]
    assert tr["timesteps"] == 64 and tr["seed"] == 3 and "machine" in tr and tr["command"]
    assert tr["selected_at_timesteps"] == m["best_eval"]["timesteps"]


def test_final_export_equals_the_final_checkpoint(tmp_path):
    """With ``export = "final"`` the exported policy is the final SB3 model with its
    VecNormalize statistics (as the final checkpoint holds them)."""
    from stable_baselines3 import PPO

    cfg = _config(tmp_path)
    cfg.write_text(cfg.read_text().replace("checkpoint_freq = 32",
                                           'checkpoint_freq = 32\nexport = "final"'))
    out = tmp_path / "run"
    assert run_train(_args("--config", str(cfg), "--timesteps", "48", "--out", str(out),
                           "--no-progress")) == 0
    pol = load_policy(out / "policy")
    assert pol.name == "run"  # the run directory's name
    rec = json.loads((out / "checkpoints" / "ppo_48_steps.json").read_text())
    model = PPO.load(out / "checkpoints" / "ppo_48_steps.zip", device="cpu")
    obs = np.random.default_rng(0).uniform(-1, 1, (16, 14)).astype(np.float32)
    rms = rec["vec_normalize"]["obs_rms"]
    norm = np.clip((obs - np.array(rms["mean"])) / np.sqrt(np.array(rms["var"]) + 1e-8),
                   -10, 10).astype(np.float32)
    np.testing.assert_allclose(pol.predict(obs)[0], model.predict(norm, deterministic=True)[0],
                               atol=2e-6)


def test_train_errors_are_clear(tmp_path, capsys):
    assert run_train(_args("--config", str(tmp_path / "none.toml"))) == 2
    assert "does not exist" in capsys.readouterr().err
    cfg = _config(tmp_path, residual='enabled = true\nbase = "bogus"')
    assert run_train(_args("--config", str(cfg), "--out", str(tmp_path / "r"))) == 2
    assert "[residual] base = 'bogus'" in capsys.readouterr().err
    cfg = _config(tmp_path)
    assert run_train(_args("--config", str(cfg), "--n-envs", "1", "--out",
                           str(tmp_path / "s"))) == 2
    assert "batch_size = 16 is larger than the rollout" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:  # argparse refuses it before any work
        _args("--config", str(cfg), "--timesteps", "0")
    assert e.value.code == 2
    assert "argument --timesteps: invalid count value: '0'" in capsys.readouterr().err
    assert run_train(_args("--env", "ieds_gym/BearingForce-v1", "--config", str(cfg))) == 2
    assert "training was asked for 'ieds_gym/BearingForce-v1'" in capsys.readouterr().err


def test_residual_training_with_a_base_policy(tmp_path):
    policies = pytest.importorskip("baselines.policies")
    cfg = _config(tmp_path, residual='enabled = true\nbase = "qpmr_ffhc"\ngain = 0.2')
    text = cfg.read_text().replace('action_mode = "harmonic"', 'action_mode = "dq"') \
        .replace("action_period = 10", "action_period = 1")
    cfg.write_text(text)
    out = tmp_path / "res"
    assert run_train(_args("--config", str(cfg), "--timesteps", "32", "--out", str(out),
                           "--no-progress"), base_policy=policies.make_policy("qpmr_ffhc")) == 0
    pol = load_policy(out / "policy")
    assert pol.residual_gain == 0.2 and pol.action_mode == "dq"
    assert pol.name == "res"  # the run directory's name


def test_same_command_same_policy(tmp_path):
    """Training is deterministic on CPU: the same command gives the same weights, bit for bit."""
    cfg = _config(tmp_path)
    digests = []
    for run in ("a", "b"):
        out = tmp_path / run
        assert run_train(_args("--config", str(cfg), "--timesteps", "48", "--seed", "1",
                               "--out", str(out), "--no-progress")) == 0
        digests.append(json.loads((out / "policy" / "policy.json").read_text())
                       ["weights"]["sha256"])
    assert digests[0] == digests[1]
