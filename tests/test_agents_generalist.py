"""The generalist agents: each design's config trains (a tiny smoke run) and its export runs
through the one rollout; the ``[env.randomization]`` table is validated; the shipped
generalists reproduce their recorded Condition 1 figure."""

from __future__ import annotations

import copy
import json
import math
import tomllib

import numpy as np
import pytest

from agents.config import CONFIG_DIR, ConfigError, load_config, parse_config
from agents.policy_io import base_config_sha256, load_policy
from agents.registry import MODELS, exported_policy, policies
from agents.train import residual_base, train
from ieds_gym.envs.rollout import rollout
from ieds_gym.evaluation import evaluator, suite
from ieds_gym.evaluation.report import trained_on_label
from ieds_gym.tasks.scenarios import Randomization

GENERALIST_CONFIGS = sorted(CONFIG_DIR.glob("*.generalist-*.toml"))
SHIPPED = sorted(p.parent for p in MODELS.glob("*/policy.json")
                 if json.loads(p.read_text()).get("check"))


def _raw(path) -> dict:
    return tomllib.loads(path.read_text())


def _tiny(raw: dict) -> dict:
    """The design's env and residual settings with a smoke-test budget."""
    raw = copy.deepcopy(raw)
    ap = raw["env"].get("action_period", 1)
    raw["env"]["episode_duration"] = round(10 * ap * 1e-4, 10)  # 10 agent steps
    raw.setdefault("eval_env", {})["episode_duration"] = round(10 * ap * 1e-4, 10)
    raw["ppo"].update({"n_steps": 8, "batch_size": 16, "n_epochs": 1, "net_arch": [8]})
    raw["train"].update({"n_envs": 2, "total_timesteps": 32, "eval_freq": 16,
                         "checkpoint_freq": 0})
    return raw


def test_there_are_generalist_configs():
    names = {p.name.split(".")[1] for p in GENERALIST_CONFIGS}
    assert {"generalist-plain", "generalist-features", "generalist-incremental",
            "generalist-residual_sr", "generalist-residual_sr_fine"} <= names


@pytest.mark.parametrize("path", GENERALIST_CONFIGS, ids=lambda p: p.name)
def test_generalist_config_trains_on_the_distribution(path):
    cfg = load_config(path)
    assert cfg.env["scenario"] == "random" and cfg.env["domain_randomization"] is True
    assert cfg.train["export"] == "final"  # nothing selected on an evaluation of one point
    rnd = cfg.env_kwargs()["domain_randomization"]
    assert isinstance(rnd, Randomization)
    lo, hi = rnd.ranges["sensor.offset_a"]
    assert lo <= -5.0 and hi >= 5.0  # covers the suite's 5 A sensor_offset entry
    assert set(Randomization().ranges) <= set(rnd.ranges)  # the defaults are kept
    assert cfg.env_kwargs(evaluation=True)["domain_randomization"] is False
    assert all(s <= suite.TRAINING_SEED_RANGE[1] for s in cfg.train["seeds"])


@pytest.mark.parametrize("path", GENERALIST_CONFIGS, ids=lambda p: p.name)
def test_smoke_training_of_each_design_exports_a_policy_that_runs(path, tmp_path):
    cfg = parse_config(_tiny(_raw(path)), source=str(path))
    res = train(cfg, tmp_path / "run", progress_bar=False, tensorboard=False, name="smoke")
    pol = load_policy(res.policy_dir)
    assert pol.config["env_kwargs"]["randomization"]["sensor.offset_a"][1] >= 5.0
    assert pol.interface_kwargs.get("action_mode") == cfg.env.get("action_mode", "dq")
    if "observation" in cfg.env:
        assert pol.interface_kwargs["observation"] == cfg.env["observation"]
    if cfg.residual["enabled"]:  # the base's gains at training, to notice a later retuning
        assert pol.residual_base_config_sha256 == base_config_sha256(residual_base(cfg))
    # through the one rollout, as the leaderboard runs it (a residual agent with its base)
    kw = {"reward_mode": "torque_ripple" if "Torque" in cfg.env_id else "bearing_force",
          "scenario": "condition1", "episode_duration": cfg.env["episode_duration"],
          **pol.interface_kwargs}
    run = rollout(exported_policy(res.policy_dir), kw, [10_000, 10_001])
    assert not run.diverged.any()
    assert all(len(r) and np.all(np.isfinite(r)) for r in run.records)


def _with_env(**env) -> dict:
    raw = copy.deepcopy(_raw(CONFIG_DIR / "TorqueRipple-v1.generalist-plain.toml"))
    raw["env"].update(env)
    return raw


@pytest.mark.parametrize("table, match", [
    ({"sensor.offset_a": [6.0, -6.0]}, r"\[env.randomization\] 'sensor.offset_a' = "
                                       r"\[6.0, -6.0\]: allowed: a range \[low, high\] of "
                                       r"two finite numbers with low <= high"),
    ({"sensor.offset_a": [1.0]}, r"'sensor.offset_a' = \[1.0\]: allowed: a range"),
    ({"sensor.offset_a": ["a", 1.0]}, r"'sensor.offset_a' = \['a', 1.0\]: allowed"),
    ({"sensor.offset_a": [0.0, math.inf]}, r"'sensor.offset_a' = \[0.0, inf\]: allowed"),
    ({"sensor.offset_z": [0.0, 1.0]}, r"\[env.randomization\] 'sensor.offset_z' = \[0.0, "
                                      r"1.0\]: .*unknown; fields of 'sensor'"),
    ({"motor.R_s": [-1.0, 0.01]}, r"'motor.R_s' = \[-1.0, 0.01\]: .*R_s"),
    ({"sensor.offset_a": 5.0}, r"'sensor.offset_a' = 5.0: allowed: a range"),
])
def test_randomization_table_errors_name_key_value_and_allowed(table, match):
    with pytest.raises(ConfigError, match=match):
        parse_config(_with_env(randomization=table), source="cfg.toml")


def test_randomization_needs_domain_randomization_and_a_table():
    with pytest.raises(ConfigError, match=r"\[env.randomization\] widens the domain "
                                          r"randomisation, but domain_randomization = False"):
        parse_config(_with_env(domain_randomization=False), source="cfg.toml")
    with pytest.raises(ConfigError, match=r"\[env\] randomization = 3 has the wrong type; "
                                          r"allowed: a table"):
        parse_config(_with_env(randomization=3), source="cfg.toml")
    # an [eval_env] that switches the randomisation off ignores the inherited ranges
    cfg = parse_config(_with_env(), source="cfg.toml")
    assert cfg.env_kwargs(evaluation=True)["domain_randomization"] is False
    assert "randomization" not in cfg.env_kwargs(evaluation=True)


def test_env_options_of_the_env_reach_it_and_unknown_ones_are_refused():
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['observaton'\] in \[env\]"):
        parse_config(_with_env(observaton="features"), source="cfg.toml")
    with pytest.raises(ConfigError, match=r"\[env\] is refused by ieds_gym/TorqueRipple-v1"):
        parse_config(_with_env(integrator="euler-ish"), source="cfg.toml")


def test_trained_on_label_reads_specialists_and_generalists_apart():
    assert trained_on_label("") == "-"
    assert trained_on_label("ieds_gym/TorqueRipple-v1, scenario condition1, 400384 steps "
                            "(ieds-gym train --env x)") == "Condition 1"
    assert trained_on_label("ieds_gym/TorqueRipple-v1, scenario random, domain "
                            "randomisation, 3000000 steps (ieds-gym train ...)") == "distribution"
    assert trained_on_label("ieds_gym/TorqueRipple-v1, scenario condition1, domain "
                            "randomisation") == "distribution"


@pytest.mark.parametrize("model", SHIPPED, ids=lambda p: p.name)
def test_shipped_generalist_reproduces_its_condition1_figure(model):
    """The recorded check (policy.json "check": Condition 1, one training-time evaluation seed)
    within 0.5 %, through the leaderboard's own spec of the agent."""
    check = json.loads((model / "policy.json").read_text())["check"]
    assert check["entry"] == "condition1"
    assert all(suite.TRAINING_EVAL_SEED_RANGE[0] <= s <= suite.TRAINING_EVAL_SEED_RANGE[1]
               for s in check["seeds"])
    spec = {s.name: s for s in policies()}[model.name]
    assert trained_on_label(spec.trained_on) == "distribution"
    entry = suite.get_entries(["condition1"])[0]
    rows = evaluator.evaluate_entry(spec, entry, check["seeds"], check["env_id"])
    te_pp = float(np.mean([r["Te_pp"] for r in rows]))
    assert te_pp == pytest.approx(check["Te_pp"], rel=5e-3)
