"""Tests of the training configs (agents.config): the shipped files and clear validation errors."""

from __future__ import annotations

import copy
import re
import tomllib

import pytest

import ieds_gym
from agents.config import (
    CONFIG_DIR,
    DEFAULTS,
    ConfigError,
    config_path,
    load_config,
    parse_config,
)
from ieds_gym.envs import IEDSEnv

IDS = list(ieds_gym.ENV_IDS)


def shipped_raw(env_id: str = IDS[0]) -> dict:
    return tomllib.loads(config_path(env_id).read_text())


@pytest.mark.parametrize("env_id", IDS)
def test_shipped_configs_load_and_build_their_env(env_id):
    cfg = load_config(env_id=env_id)
    assert cfg.env_id == env_id
    assert cfg.source == str(CONFIG_DIR / f"{env_id.split('/')[1]}.toml")
    assert len(cfg.sha256) == 64
    assert cfg.config_version == 1
    assert set(cfg.ppo) == set(DEFAULTS["ppo"]) and set(cfg.train) == set(DEFAULTS["train"])
    env = IEDSEnv(reward_mode=ieds_gym.ENV_IDS[env_id], **cfg.env)
    assert env.config.action_mode == cfg.env.get("action_mode", "dq")
    IEDSEnv(reward_mode=ieds_gym.ENV_IDS[env_id], **cfg.eval_env)
    kw = cfg.ppo_kwargs()
    assert set(kw["policy_kwargs"]) == {"net_arch", "activation", "log_std_init", "ortho_init"}
    assert "net_arch" not in kw and kw["n_steps"] == cfg.ppo["n_steps"]
    d = cfg.to_dict()
    assert d["env_id"] == env_id and d["sha256"] == cfg.sha256
    assert cfg.train["seeds"] and cfg.train["torch_threads"] == 1


def test_defaults_fill_missing_sections():
    cfg = parse_config({"config_version": 1, "env_id": IDS[1]})
    assert cfg.ppo == DEFAULTS["ppo"] and cfg.env == {} and cfg.eval_env == {}
    assert cfg.residual["enabled"] is False
    assert "target_kl" not in cfg.ppo_kwargs()


def test_eval_env_overrides_env():
    raw = shipped_raw()
    raw["eval_env"] = {"episode_duration": 0.1, "scenario": "condition2"}
    cfg = parse_config(raw)
    assert cfg.eval_env["scenario"] == "condition2" and cfg.env["scenario"] == "condition1"
    assert cfg.eval_env["action_mode"] == cfg.env["action_mode"]


def _with(section: str | None, key: str, value) -> dict:
    raw = copy.deepcopy(shipped_raw())
    if section is None:
        raw[key] = value
    else:
        raw.setdefault(section, {})[key] = value
    return raw


@pytest.mark.parametrize("section, key, value, match", [
    (None, "hyperparams", {}, r"unknown top-level key\(s\) \['hyperparams'\]; allowed"),
    ("ppo", "learning_rat", 1e-3, r"unknown key\(s\) \['learning_rat'\] in \[ppo\]; allowed.*"
                                  r"'learning_rate'"),
    ("ppo", "n_steps", "64", r"\[ppo\] n_steps = '64' has the wrong type; allowed: an integer"),
    ("ppo", "n_steps", 64.0, r"\[ppo\] n_steps = 64.0 has the wrong type; allowed: an integer"),
    ("ppo", "n_epochs", True, r"\[ppo\] n_epochs = True has the wrong type"),
    ("ppo", "gamma", 1.5, r"\[ppo\] gamma = 1.5 is out of range; allowed: a float or an "
                          r"integer in \[0, 1\]"),
    ("ppo", "learning_rate", 0.0, r"learning_rate = 0.0 is out of range; allowed.*\(0, 1\]"),
    ("ppo", "clip_range", float("nan"), r"clip_range = nan is out of range"),
    ("ppo", "net_arch", [64, 0], r"net_arch = \[64, 0\] has an element out of range \(0\)"),
    ("ppo", "net_arch", [], r"net_arch = \[\] has 0 element"),
    ("ppo", "net_arch", [64.5], r"net_arch = \[64.5\] has an element of the wrong type"),
    ("ppo", "activation", "gelu", r"activation = 'gelu' is not allowed; allowed: one of "
                                  r"\['tanh', 'relu'\]"),
    ("ppo", "batch_size", 100_000, r"batch_size = 100000 is larger than the rollout n_steps x "
                                   r"n_envs"),
    ("train", "n_envs", 0, r"\[train\] n_envs = 0 is out of range; allowed: an integer in "
                           r"\[1, 4096\]"),
    ("train", "seeds", [1, 1], r"seeds = \[1, 1\] has duplicates"),
    ("train", "seeds", [-1], r"seeds = \[-1\] has an element out of range"),
    ("train", "export", "last", r"export = 'last' is not allowed; allowed: one of "
                                r"\['best', 'final'\]"),
    ("vec_normalize", "clip_obs", 0, r"clip_obs = 0 is out of range; allowed.*\(0, inf\)"),
    ("vec_normalize", "norm_obs", 1, r"norm_obs = 1 has the wrong type; allowed: true/false"),
    ("vec_normalize", "relative_mode", "median", r"relative_mode = 'median' is not allowed; "
                                                 r"allowed: one of \['mean', 'floor'\]"),
    ("vec_normalize", "relative_power", 0.0, r"relative_power = 0.0 is out of range; allowed.*"
                                             r"\(0, 1\]"),
    ("vec_normalize", "relative_window", -1, r"relative_window = -1 is out of range"),
    ("residual", "gain", 2.0, r"\[residual\] gain = 2.0 is out of range"),
    ("residual", "action", "fourier", r"\[residual\] action = 'fourier' is not allowed; "
                                      r"allowed: one of \['dq', 'harmonic', 'harmonic_6_12', "
                                      r"'scale'\]"),
    ("residual", "observe_base", 1, r"observe_base = 1 has the wrong type; allowed: true/false"),
    ("env", "reward_mode", "bearing_force", r"unknown key\(s\) \['reward_mode'\] in \[env\].*"
                                            r"reward_mode comes from env_id"),
    ("env", "action_period", 2.5, r"\[env\] action_period = 2.5 has the wrong type; allowed: "
                                  r"an integer"),
    ("env", "action_mode", "fourier", r"\[env\] is refused by ieds_gym/TorqueRipple-v1: "
                                      r"action_mode = 'fourier' is unknown; allowed"),
    ("env", "episode_duration", 0.0512, r"\[env\] is refused.*episode_duration = 0.0512 s is "
                                        r"not a whole number of agent steps"),
    ("eval_env", "scenario", "mars", r"\[eval_env\] is refused.*scenario = 'mars' is unknown"),
    (None, "config_version", 2, r"config_version = 2 is not supported; allowed: 1"),
    (None, "env_id", "ieds_gym/Speed-v0", r"env_id = 'ieds_gym/Speed-v0' is unknown; allowed"),
    ("ppo", "target_kl", -0.1, r"target_kl = -0.1 is out of range"),
    ("ppo", "use_sde", "yes", r"\[ppo\] use_sde = 'yes' has the wrong type; allowed: true/false"),
    ("ppo", "sde_sample_freq", -2, r"\[ppo\] sde_sample_freq = -2 is out of range"),
    ("ppo", "lr_schedule", "cosine", r"lr_schedule = 'cosine' is not allowed; allowed: one of "
                                     r"\['constant', 'linear'\]"),
])
def test_bad_values_name_key_value_and_allowed(section, key, value, match):
    with pytest.raises(ConfigError, match=match):
        parse_config(_with(section, key, value), source="cfg.toml")


def test_missing_required_keys_and_non_tables():
    with pytest.raises(ConfigError, match="required key 'env_id' is missing"):
        parse_config({"config_version": 1})
    with pytest.raises(ConfigError, match=r"\[ppo\] must be a table"):
        parse_config({"config_version": 1, "env_id": IDS[0], "ppo": 3})


def test_file_errors(tmp_path):
    shipped = sorted(p.name for p in CONFIG_DIR.glob("*.toml"))
    assert {"BearingForce-v1.toml", "TorqueRipple-v1.toml"} <= set(shipped)
    with pytest.raises(ConfigError, match=r"does not exist; the shipped configs are "
                                          + re.escape(repr(shipped))):
        load_config(tmp_path / "nope.toml")
    bad = tmp_path / "TorqueRipple-v1.toml"
    bad.write_text("[ppo\nn_steps = 3\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)
    other = tmp_path / "Mine.toml"
    other.write_text(config_path(IDS[0]).read_text())
    with pytest.raises(ConfigError, match=r"does not match the file name 'Mine.toml'; name the "
                                          r"file TorqueRipple-v1.toml or TorqueRipple-v1.<va"):
        load_config(other)
    variant = tmp_path / "TorqueRipple-v1.mine.toml"
    variant.write_text(config_path(IDS[0]).read_text())
    assert load_config(variant, env_id=IDS[0]).env_id == IDS[0]
    with pytest.raises(ConfigError, match=r"training was asked for 'ieds_gym/BearingForce-v1'"):
        load_config(config_path(IDS[0]), env_id=IDS[1])
    with pytest.raises(ConfigError, match=r"env id 'x' is unknown"):
        config_path("x")
    # the message lists every variant file of the id, sorted (the shipped ones among them)
    variants = sorted(p.name.split(".", 1)[1].removesuffix(".toml")
                      for p in CONFIG_DIR.glob("TorqueRipple-v1.*.toml"))
    assert {"dq", "residual", "generalist-residual_sr_fine"} <= set(variants)
    with pytest.raises(ConfigError, match=r"no config variant 'fast'.*shipped variants: "
                                          + re.escape(repr(variants))):
        config_path(IDS[0], "fast")


@pytest.mark.parametrize("variant, mode, residual", [("dq", "dq", False),
                                                      ("residual", "dq", True)])
def test_shipped_variants(variant, mode, residual):
    cfg = load_config(config_path(IDS[0], variant), env_id=IDS[0])
    assert cfg.env["action_mode"] == mode and cfg.residual["enabled"] is residual
    assert cfg.env["action_period"] == 1


def test_linear_learning_rate_schedule():
    cfg = load_config(env_id=IDS[0])
    assert cfg.ppo["lr_schedule"] == "linear"
    lr = cfg.ppo_kwargs()["learning_rate"]
    assert lr(1.0) == cfg.ppo["learning_rate"] and lr(0.5) == 0.5 * cfg.ppo["learning_rate"]
    assert "LinearSchedule" in repr(lr)
    raw = shipped_raw()
    raw["ppo"]["lr_schedule"] = "constant"
    assert parse_config(raw).ppo_kwargs()["learning_rate"] == raw["ppo"]["learning_rate"]
