"""Training configurations: one versioned TOML file per env id, like the RL Zoo's hyperparameters.

``agents/configs/<Name>-v<k>.toml`` holds everything a training run needs for
``ieds_gym/<Name>-v<k>`` (``<Name>-v<k>.<variant>.toml`` are alternative configs of the same id,
e.g. ``TorqueRipple-v1.residual.toml``; pass them with ``--config``): the env arguments, the
PPO hyperparameters, ``n_envs``, the VecNormalize settings, the evaluation and checkpoint
frequencies, the training seeds and the residual mode. :func:`load_config` reads a file with
the standard library's ``tomllib`` and validates every key: unknown keys, wrong types and
out-of-range values raise :class:`ConfigError`, whose message names the file, the key, the
value and what is allowed.
The env arguments are also checked by the environment's own validation
(:meth:`ieds_gym.envs.EnvConfig.from_kwargs`), so a config that loads builds an env.
``AgentConfig.env`` stays plain data (JSON-able, recorded in manifests and exports);
:meth:`AgentConfig.env_kwargs` gives the ``gymnasium.make`` arguments built from it (the
``randomization`` table becomes a :class:`~ieds_gym.scenarios.Randomization`).

File layout (every key optional unless marked; defaults in :data:`DEFAULTS`)::

    config_version = 1                     # required: revision of this file's hyperparameters
    env_id = "ieds_gym/TorqueRipple-v1"    # required: must match the file name (before any
                                           # ".<variant>")
    description = "..."

    [env]          # gymnasium.make arguments (reward_mode comes from the id)
    [env.randomization]   # dotted parameter name -> [low, high]: widens or adds ranges of
                   # the domain randomisation (needs domain_randomization = true; the other
                   # ranges keep ieds_gym.scenarios.Randomization's defaults)
    [eval_env]     # overrides of [env] for the evaluation env
    [ppo]          # stable_baselines3.PPO arguments; net_arch, activation, log_std_init,
                   # ortho_init go to policy_kwargs; lr_schedule = "constant" | "linear"
                   # (learning_rate decays linearly to 0 over the run); use_sde and
                   # sde_sample_freq: gSDE, exploration noise held as a state-dependent map
                   # for sde_sample_freq steps (-1: once per rollout)
    [train]        # n_envs, total_timesteps, seeds, eval_freq, n_eval_episodes,
                   # checkpoint_freq, export, torch_threads
    [vec_normalize] # enabled, norm_obs, norm_reward, clip_obs, clip_reward, epsilon,
                   # relative_window (0: off; N: each lane's reward divided by a level of
                   # its |reward| in the episode, the running mean over N steps or its lowest
                   # value, relative_mode = "mean" | "floor", to relative_power in (0, 1],
                   # the level capped at relative_cap (0: no cap), before VecNormalize:
                   # agents.wrappers.RelativeRewardVecEnvWrapper)
    [residual]     # enabled, base (name of the base policy the caller passes), gain,
                   # observe_base (the agent also reads the base's action), action = "dq" |
                   # "harmonic" | "harmonic_6_12" | "scale" (the agent's action: the d-q
                   # voltage, harmonic coefficients, or a scale of the base's action;
                   # agents.wrappers)
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import ieds_gym
from ieds_gym.envs import EnvConfig
from ieds_gym.envs.config import ENV_ARGS
from ieds_gym.physics.fields import Spec
from ieds_gym.tasks.scenarios import Randomization

from .policy_io import RESIDUAL_ACTIONS

__all__ = ["CONFIG_DIR", "CONFIG_VERSION", "DEFAULTS", "AgentConfig", "ConfigError",
           "LinearSchedule", "config_path", "load_config", "make_env_kwargs", "parse_config",
           "randomization"]

#: Folder of the shipped configs.
CONFIG_DIR = Path(__file__).resolve().parent / "configs"
#: The config_version values this loader understands.
CONFIG_VERSION = 1

#: Environment arguments a config may set, with their TOML types (reward_mode comes from the
#: env id; render_mode and record_periods are evaluation concerns).
ENV_KEYS: dict[str, tuple[type, ...]] = {
    "scenario": (str,), "episode_duration": (float, int), "action_period": (int,),
    "action_mode": (str,), "max_voltage": (float, int), "reward_weights": (dict,),
    "params": (str, dict), "domain_randomization": (bool,), "bearing_directions": (str,),
    "dt": (float, int), "observation": (str,),
}
#: Env arguments a config may not set (reward_mode comes from the id; the others are
#: evaluation concerns). Every other argument of the env (``ieds_gym.envs.config.ENV_ARGS``)
#: is accepted with any TOML type and checked by the env itself, so a new env option is
#: usable from a config as soon as the env has it.
ENV_KEYS_EXCLUDED = ("reward_mode", "render_mode", "record_periods")
#: The ``[env.randomization]`` table: dotted parameter name -> [low, high].
RANDOMIZATION_KEY = "randomization"


class ConfigError(ValueError):
    """A training config that cannot be used; the message says which key and what is allowed."""


@dataclass(frozen=True)
class _Key:
    """Schema of one key: TOML type(s), range or choices, and a description for errors."""

    types: tuple[type, ...]
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[Any, ...] | None = None
    item: type | None = None  # element type of a list
    min_len: int = 0

    @property
    def range(self) -> Spec:
        """The range and choices as the one parameter-field helper's :class:`Spec`."""
        return Spec(self.lo, self.hi, self.lo_open, self.hi_open, self.choices)

    def allowed(self) -> str:
        """What the key allows, in words (for error messages)."""
        if self.choices is not None:
            return f"one of {list(self.choices)}"
        kind = " or ".join(_type_name(t) for t in self.types)
        if self.item is not None:
            kind += f" of {_type_name(self.item)}"
            if self.min_len:
                kind += f" (at least {self.min_len})"
        if self.lo is None and self.hi is None:
            return kind
        rng = self.range.range_text()
        return f"{kind} {'elements in' if self.item is not None else 'in'} {rng}"


def _type_name(t: type) -> str:
    return {float: "a float", int: "an integer", bool: "true/false", str: "a string",
            list: "a list", dict: "a table"}.get(t, t.__name__)


def _pos(types: tuple[type, ...] = (int,)) -> _Key:
    return _Key(types, lo=0, lo_open=True)


SCHEMA: dict[str, dict[str, _Key]] = {
    "ppo": {
        "learning_rate": _Key((float, int), 0.0, 1.0, lo_open=True),
        "lr_schedule": _Key((str,), choices=("constant", "linear")),
        "n_steps": _Key((int,), 2, 1_000_000),
        "batch_size": _Key((int,), 2, 10_000_000),
        "n_epochs": _Key((int,), 1, 1000),
        "gamma": _Key((float, int), 0.0, 1.0),
        "gae_lambda": _Key((float, int), 0.0, 1.0),
        "clip_range": _Key((float, int), 0.0, 1.0, lo_open=True),
        "ent_coef": _Key((float, int), 0.0, None),
        "vf_coef": _Key((float, int), 0.0, None),
        "max_grad_norm": _Key((float, int), 0.0, None, lo_open=True),
        "target_kl": _Key((float, int), 0.0, None, lo_open=True),
        "net_arch": _Key((list,), 1, 4096, item=int, min_len=1),
        "activation": _Key((str,), choices=("tanh", "relu")),
        "log_std_init": _Key((float, int), -20.0, 2.0),
        "ortho_init": _Key((bool,)),
        "use_sde": _Key((bool,)),
        "sde_sample_freq": _Key((int,), -1, 1_000_000),
    },
    "train": {
        "n_envs": _Key((int,), 1, 4096),
        "total_timesteps": _pos(),
        "seeds": _Key((list,), 0, 2**32 - 1, item=int, min_len=1),
        "eval_freq": _Key((int,), 0, None),
        "n_eval_episodes": _Key((int,), 1, 10_000),
        "checkpoint_freq": _Key((int,), 0, None),
        "export": _Key((str,), choices=("best", "final")),
        "torch_threads": _Key((int,), 1, 256),
    },
    "vec_normalize": {
        "enabled": _Key((bool,)),
        "norm_obs": _Key((bool,)),
        "norm_reward": _Key((bool,)),
        "clip_obs": _Key((float, int), 0.0, None, lo_open=True),
        "clip_reward": _Key((float, int), 0.0, None, lo_open=True),
        "epsilon": _Key((float, int), 0.0, 1.0, lo_open=True),
        "relative_window": _Key((int,), 0, 10_000_000),
        "relative_mode": _Key((str,), choices=("mean", "floor")),
        "relative_power": _Key((float, int), 0.0, 1.0, lo_open=True),
        "relative_cap": _Key((float, int), 0.0, 1e12),
    },
    "residual": {
        "enabled": _Key((bool,)),
        "base": _Key((str,)),
        "gain": _Key((float, int), 0.0, 1.0, lo_open=True),
        "observe_base": _Key((bool,)),
        "action": _Key((str,), choices=RESIDUAL_ACTIONS),
    },
}

#: Defaults of every section (SB3's PPO defaults where it has one).
DEFAULTS: dict[str, dict[str, Any]] = {
    "ppo": {"learning_rate": 3e-4, "lr_schedule": "constant", "n_steps": 2048,
            "batch_size": 64, "n_epochs": 10, "gamma": 0.99, "gae_lambda": 0.95,
            "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5,
            "target_kl": None, "net_arch": [64, 64], "activation": "tanh",
            "log_std_init": 0.0, "ortho_init": True, "use_sde": False, "sde_sample_freq": -1},
    "train": {"n_envs": 8, "total_timesteps": 100_000, "seeds": [0], "eval_freq": 10_000,
              "n_eval_episodes": 1, "checkpoint_freq": 0, "export": "best", "torch_threads": 1},
    "vec_normalize": {"enabled": True, "norm_obs": True, "norm_reward": True,
                      "clip_obs": 10.0, "clip_reward": 10.0, "epsilon": 1e-8,
                      "relative_window": 0, "relative_mode": "mean",
                      "relative_power": 1.0, "relative_cap": 0.0},
    "residual": {"enabled": False, "base": "qpmr_ffhc", "gain": 0.2, "observe_base": False,
                 "action": "dq"},
}
#: ``tune``: the search space of ``ieds-gym tune`` (validated by :mod:`agents.tune`; training
#: ignores it).
TOP_KEYS = ("config_version", "env_id", "description", "env", "eval_env", *SCHEMA, "tune")


@dataclass(frozen=True)
class AgentConfig:
    """A validated training config (see the module docstring for the file layout).

    Attributes:
        env_id: the registered id it trains on.
        config_version: revision of the hyperparameters (recorded in manifests).
        description: free text.
        env: ``gymnasium.make`` keyword arguments of the training env.
        eval_env: keyword arguments of the evaluation env (``env`` updated by ``[eval_env]``).
        ppo, train, vec_normalize, residual: the sections, defaults filled in.
        source: the file it came from ("<dict>" when parsed from a mapping).
        sha256: hash of the file's bytes (of the canonical repr for a mapping).
    """

    env_id: str
    config_version: int
    description: str
    env: dict[str, Any]
    eval_env: dict[str, Any]
    ppo: dict[str, Any]
    train: dict[str, Any]
    vec_normalize: dict[str, Any]
    residual: dict[str, Any]
    source: str = "<dict>"
    sha256: str = ""
    raw: dict[str, Any] = field(default_factory=dict, repr=False)

    def env_kwargs(self, evaluation: bool = False) -> dict[str, Any]:
        """The ``gymnasium.make`` arguments of the training (or evaluation) env: ``env``
        (``eval_env``) with its ``randomization`` table turned into the
        :class:`~ieds_gym.scenarios.Randomization` the env takes."""
        return make_env_kwargs(self.eval_env if evaluation else self.env)

    def ppo_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``stable_baselines3.PPO`` (policy_kwargs built, no torch
        import here: ``activation`` stays a name, see :func:`agents.train.build_model`)."""
        p = dict(self.ppo)
        policy = {k: p.pop(k) for k in ("net_arch", "activation", "log_std_init", "ortho_init")}
        if p.pop("lr_schedule") == "linear":
            p["learning_rate"] = LinearSchedule(p["learning_rate"])
        if p["target_kl"] is None:
            p.pop("target_kl")
        p["policy_kwargs"] = policy
        return p

    def to_dict(self) -> dict[str, Any]:
        """The resolved config (defaults filled in), JSON-serialisable."""
        return {"config_version": self.config_version, "env_id": self.env_id,
                "description": self.description, "env": _jsonable(self.env),
                "eval_env": _jsonable(self.eval_env), "ppo": dict(self.ppo),
                "train": dict(self.train), "vec_normalize": dict(self.vec_normalize),
                "residual": dict(self.residual), "source": self.source, "sha256": self.sha256}


class LinearSchedule:
    """SB3 learning-rate schedule: ``initial x progress_remaining`` (1 at the start, 0 at the
    end of training), as the RL Zoo's ``lin_<value>``. A class, not a lambda, so that saved
    models show what it was."""

    def __init__(self, initial: float):
        self.initial = float(initial)

    def __call__(self, progress_remaining: float) -> float:
        return self.initial * progress_remaining

    def __repr__(self) -> str:
        return f"LinearSchedule({self.initial!r})"


def _jsonable(d: Mapping[str, Any]) -> dict[str, Any]:
    return {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in d.items()}


def randomization(table: Mapping[str, Any]) -> Randomization:
    """The env's default :class:`~ieds_gym.scenarios.Randomization` with the ranges of
    ``table`` (dotted name -> [low, high]) added or replacing the defaults."""
    ranges = dict(Randomization().ranges)
    ranges.update({k: (float(v[0]), float(v[1])) for k, v in table.items()})
    return Randomization(ranges=ranges)


def make_env_kwargs(env: Mapping[str, Any]) -> dict[str, Any]:
    """``gymnasium.make`` arguments from a config's (or an export's) plain ``[env]`` table: a
    ``randomization`` table becomes ``domain_randomization=Randomization(...)``."""
    kw = dict(env)
    table = kw.pop(RANDOMIZATION_KEY, None)
    if table is not None and kw.get("domain_randomization", False) is not False:
        kw["domain_randomization"] = randomization(table)
    return kw


def config_path(env_id: str, variant: str | None = None) -> Path:
    """The shipped config of ``env_id``: ``agents/configs/<Name>-v<k>[.<variant>].toml``.

    Raises:
        ConfigError: ``env_id`` is not a registered ieds_gym id, or no such variant is shipped.
    """
    if env_id not in ieds_gym.ENV_IDS:
        raise ConfigError(f"env id {env_id!r} is unknown; allowed: {list(ieds_gym.ENV_IDS)}")
    short = env_id.split("/", 1)[1]
    if variant is None:
        return CONFIG_DIR / f"{short}.toml"
    p = CONFIG_DIR / f"{short}.{variant}.toml"
    if not p.is_file():
        have = sorted(f.name.split(".")[1] for f in CONFIG_DIR.glob(f"{short}.*.toml"))
        raise ConfigError(f"no config variant {variant!r} for {env_id}; shipped variants: "
                          f"{have}")
    return p


def load_config(path: str | Path | None = None, env_id: str | None = None) -> AgentConfig:
    """Read and validate a config file.

    Args:
        path: a TOML file; None: the shipped config of ``env_id``.
        env_id: when given, the file's ``env_id`` must equal it.

    Raises:
        ConfigError: missing or unreadable file, invalid TOML, unknown keys, wrong types,
            out-of-range values, an env id that does not match, env arguments the env refuses.
    """
    if path is None:
        if env_id is None:
            raise ConfigError("load_config needs a path or an env_id")
        path = config_path(env_id)
    p = Path(path)
    if not p.is_file():
        shipped = sorted(f.name for f in CONFIG_DIR.glob("*.toml"))
        raise ConfigError(f"config file {str(p)!r} does not exist; the shipped configs are "
                          f"{shipped} in {CONFIG_DIR}")
    data = p.read_bytes()
    try:
        raw = tomllib.loads(data.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"{p}: not valid TOML: {e}") from None
    cfg = parse_config(raw, source=str(p), sha256=hashlib.sha256(data).hexdigest())
    short = cfg.env_id.split("/", 1)[1]
    if p.stem.split(".", 1)[0] != short:
        raise ConfigError(f"{p}: env_id = {cfg.env_id!r} does not match the file name "
                          f"{p.name!r}; name the file {short}.toml or {short}.<variant>.toml")
    if env_id is not None and cfg.env_id != env_id:
        raise ConfigError(f"{p}: env_id = {cfg.env_id!r}, but training was asked for "
                          f"{env_id!r}; pass the config of that id")
    return cfg


def parse_config(raw: Mapping[str, Any], source: str = "<dict>", sha256: str = "") -> AgentConfig:
    """Validate a config given as a mapping (the parsed TOML); see :func:`load_config`."""
    where = source
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{where}: a config is a table of sections; got {type(raw).__name__}")
    unknown = sorted(set(raw) - set(TOP_KEYS))
    if unknown:
        raise ConfigError(f"{where}: unknown top-level key(s) {unknown}; allowed: "
                          f"{list(TOP_KEYS)}")
    for key in ("config_version", "env_id"):
        if key not in raw:
            raise ConfigError(f"{where}: required key {key!r} is missing")
    version = raw["config_version"]
    if isinstance(version, bool) or version != CONFIG_VERSION:
        raise ConfigError(f"{where}: config_version = {version!r} is not supported; allowed: "
                          f"{CONFIG_VERSION}")
    env_id = raw["env_id"]
    if env_id not in ieds_gym.ENV_IDS:
        raise ConfigError(f"{where}: env_id = {env_id!r} is unknown; allowed: "
                          f"{list(ieds_gym.ENV_IDS)}")
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"{where}: description = {description!r}: allowed: a string")
    sections: dict[str, dict[str, Any]] = {}
    for name, schema in SCHEMA.items():
        table = raw.get(name, {})
        if not isinstance(table, Mapping):
            raise ConfigError(f"{where}: [{name}] must be a table; got {table!r}")
        bad = sorted(set(table) - set(schema))
        if bad:
            raise ConfigError(f"{where}: unknown key(s) {bad} in [{name}]; allowed: "
                              f"{sorted(schema)}")
        sec = dict(DEFAULTS[name])
        for key, val in table.items():
            sec[key] = _check(where, name, key, val, schema[key])
        sections[name] = sec
    _check_consistency(where, sections)
    env = _env_table(where, "env", raw.get("env", {}))
    own_eval = _env_table(where, "eval_env", raw.get("eval_env", {}))
    eval_env = {**env, **own_eval}
    for name, kw, own in (("env", env, env), ("eval_env", eval_env, own_eval)):
        # a table that writes [<name>.randomization] must switch the randomisation on; an
        # [eval_env] that switches it off ignores the inherited ranges
        if RANDOMIZATION_KEY in own and kw.get("domain_randomization") is not True:
            raise ConfigError(f"{where}: [{name}.{RANDOMIZATION_KEY}] widens the domain "
                              f"randomisation, but domain_randomization = "
                              f"{kw.get('domain_randomization', False)!r}; allowed: set "
                              f"domain_randomization = true in [{name}]")
        try:
            EnvConfig.from_kwargs(reward_mode=ieds_gym.ENV_IDS[env_id], owner=env_id,
                                  **make_env_kwargs(kw))
        except (TypeError, ValueError) as e:
            raise ConfigError(f"{where}: [{name}] is refused by {env_id}: {e}") from None
    return AgentConfig(env_id=env_id, config_version=int(version), description=description,
                       env=env, eval_env=eval_env, source=source, sha256=sha256,
                       raw=dict(raw), **sections)


def _check(where: str, section: str, key: str, val: Any, spec: _Key) -> Any:
    def fail(problem: str) -> ConfigError:
        return ConfigError(f"{where}: [{section}] {key} = {val!r} {problem}; allowed: "
                           f"{spec.allowed()}")

    if not _type_ok(val, spec.types):
        raise fail("has the wrong type")
    if spec.choices is not None and val not in spec.choices:
        raise fail("is not allowed")
    if isinstance(val, list):
        if len(val) < spec.min_len:
            raise fail(f"has {len(val)} element(s)")
        for v in val:
            if spec.item is not None and not _type_ok(v, (spec.item,)):
                raise fail(f"has an element of the wrong type ({v!r})")
            if not _in_range(v, spec):
                raise fail(f"has an element out of range ({v!r})")
        return list(val)
    if isinstance(val, (int, float)) and not isinstance(val, bool):
        if not _in_range(val, spec):
            raise fail("is out of range")
        return float(val) if float in spec.types else int(val)
    return val


def _type_ok(val: Any, types: tuple[type, ...]) -> bool:
    if isinstance(val, bool):
        return bool in types
    if isinstance(val, int) and not isinstance(val, bool):
        return int in types
    if isinstance(val, float):
        return float in types
    return any(isinstance(val, t) for t in types if t is not bool)


def _in_range(v: float, spec: _Key) -> bool:
    return spec.range.contains(v)


def _check_consistency(where: str, s: dict[str, dict[str, Any]]) -> None:
    rollout = s["ppo"]["n_steps"] * s["train"]["n_envs"]
    if s["ppo"]["batch_size"] > rollout:
        raise ConfigError(
            f"{where}: [ppo] batch_size = {s['ppo']['batch_size']} is larger than the rollout "
            f"n_steps x n_envs = {s['ppo']['n_steps']} x {s['train']['n_envs']} = {rollout}; "
            f"allowed: batch_size <= {rollout}")
    if len(set(s["train"]["seeds"])) != len(s["train"]["seeds"]):
        raise ConfigError(f"{where}: [train] seeds = {s['train']['seeds']!r} has duplicates; "
                          "allowed: distinct integers")


def _env_keys() -> dict[str, tuple[type, ...]]:
    """Every env argument a config may set, with its TOML types (:data:`ENV_KEYS`, then the
    env's other arguments with any type)."""
    keys = dict(ENV_KEYS)
    for name in ENV_ARGS:
        if name not in keys and name not in ENV_KEYS_EXCLUDED:
            keys[name] = (str, int, float, bool, dict, list)
    keys[RANDOMIZATION_KEY] = (dict,)
    return keys


def _env_table(where: str, name: str, table: Any) -> dict[str, Any]:
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: [{name}] must be a table; got {table!r}")
    allowed = _env_keys()
    bad = sorted(set(table) - set(allowed))
    if bad:
        raise ConfigError(f"{where}: unknown key(s) {bad} in [{name}]; allowed: "
                          f"{sorted(allowed)} (reward_mode comes from env_id)")
    out: dict[str, Any] = {}
    for key, val in table.items():
        types = allowed[key]
        if not _type_ok(val, types):
            raise ConfigError(f"{where}: [{name}] {key} = {val!r} has the wrong type; allowed: "
                              + " or ".join(_type_name(t) for t in types))
        if key == RANDOMIZATION_KEY:
            out[key] = _randomization_table(where, f"{name}.{key}", val)
            continue
        declared_float = key in ENV_KEYS and float in types  # e.g. episode_duration = 1
        out[key] = float(val) if declared_float and isinstance(val, int) \
            and not isinstance(val, bool) else (dict(val) if isinstance(val, Mapping) else val)
    return out


def _randomization_table(where: str, name: str, table: Mapping[str, Any]
                         ) -> dict[str, list[float]]:
    """Check ``[env.randomization]``: dotted parameter names of the env's drive, each with a
    range [low, high] of finite numbers, low <= high, both ends accepted by the parameter's
    own validation."""
    from ieds_gym.physics.params import ParameterError, paper_preset

    base = paper_preset()
    out: dict[str, list[float]] = {}
    for key, rng in table.items():
        ok = (isinstance(rng, list) and len(rng) == 2
              and all(_type_ok(v, (float, int)) for v in rng)
              and all(math.isfinite(v) for v in rng) and rng[0] <= rng[1])
        if not ok:
            raise ConfigError(f"{where}: [{name}] {key!r} = {rng!r}: allowed: a range "
                              "[low, high] of two finite numbers with low <= high")
        for v in rng:
            try:
                base.with_overrides({key: float(v)})
            except ParameterError as e:
                raise ConfigError(f"{where}: [{name}] {key!r} = {rng!r}: {e}") from None
        out[key] = [float(rng[0]), float(rng[1])]
    return out
