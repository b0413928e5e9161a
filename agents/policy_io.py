"""The shipped-policy format: a trained PPO actor as plain arrays and JSON, no pickle.

A policy directory holds

* ``policy.npz``: the deterministic actor's weights, float32 arrays only
  (``hidden_<i>_weight`` (out, in), ``hidden_<i>_bias`` (out,), ``action_weight``,
  ``action_bias``, ``log_std``), read with ``numpy.load(..., allow_pickle=False)``;
* ``policy.json``: format and version, the architecture (hidden sizes, activation), the
  observation normalisation (VecNormalize mean, var, epsilon, clip), the env id and the
  ``gymnasium.make`` arguments it was trained with (action mode, action period, max voltage,
  scenario ...), the residual settings if any (``{"base", "gain"}``, plus ``observe_base``
  and ``action`` when not False / "dq": then the agent reads the base's action after the
  env's observation, and its action is what :data:`RESIDUAL_ACTIONS` names, so its shapes are
  the residual wrapper's, not the env's), the training budget, and the SHA-256 of
  ``policy.npz``.

:func:`export_policy` writes one from a stable-baselines3 ``PPO`` (``MlpPolicy``) and its
``VecNormalize``; :func:`load_policy` reads it into :class:`AgentPolicy`, whose batched
``predict`` is a numpy forward pass equal to ``PPO.predict(normalised obs,
deterministic=True)`` to float32 rounding. Loading runs no code from the files: the JSON is
data, the arrays are plain numbers, and both are checked against each other.

:func:`load_sb3_zip` loads a full SB3 ``.zip`` instead (and a ``vecnormalize.pkl`` beside it).
That path **trusts the file**: SB3 archives and VecNormalize statistics may contain pickled
Python objects, which run code when loaded. :func:`load_policy` therefore refuses ``.zip`` and
``.pkl`` files unless ``trust_pickle=True`` (``--trust-pickle`` on the command line); the safe
route is :func:`export_sb3_archive` (``ieds-gym export MODEL.zip --out DIR``), run once by the
model's owner, which writes the directory format above.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ieds_gym._io import (
    PICKLE_SUFFIXES,
    atomic_open,
    sha256_file,
    untrusted_message,
    write_json,
    write_manifest,
)
from ieds_gym.tasks import HARMONIC_ORDERS

__all__ = ["FORMAT", "FORMAT_VERSION", "PICKLE_SUFFIXES", "AgentPolicy", "PolicyLoadError",
           "SB3ZipPolicy", "UntrustedFileError", "export_policy", "export_sb3_archive",
           "load_policy", "load_sb3_zip"]

FORMAT = "ieds-gym-mlp-policy"
FORMAT_VERSION = 1
WEIGHTS_FILE = "policy.npz"
CONFIG_FILE = "policy.json"
ACTIVATIONS = ("tanh", "relu")
#: The env arguments a policy's evaluation env must share with its training env
#: (``increment_scale``: what one unit of a harmonic_incremental action changes).
INTERFACE_KEYS = ("observation", "action_mode", "action_period", "max_voltage",
                  "increment_scale", "dt")


class PolicyLoadError(ValueError):
    """A policy file that is missing, corrupted or does not fit the env."""


class UntrustedFileError(PolicyLoadError):
    """A model file that can run code when loaded, refused without ``trust_pickle=True``."""


# ------------------------------------------------------------------------------ export ---
def export_policy(model: Any, out_dir: str | Path, *, vec_normalize: Any = None,
                  env_id: str, env_kwargs: Mapping[str, Any], name: str | None = None,
                  training: Mapping[str, Any] | None = None,
                  residual: Mapping[str, Any] | None = None) -> Path:
    """Write ``model``'s deterministic actor to ``out_dir/policy.npz`` + ``policy.json``.

    :param model: a stable-baselines3 ``PPO`` with an ``MlpPolicy`` (Box observations and
        actions, no gSDE, no squashing).
    :param out_dir: directory, created if needed.
    :param vec_normalize: the training ``VecNormalize`` (its observation statistics are
        stored), or None when observations were not normalised.
    :param env_id: the registered id it was trained on.
    :param env_kwargs: the ``gymnasium.make`` arguments of the training env (JSON-able).
    :param name: a short name (default: the directory name).
    :param training: budget and provenance (timesteps, wall time, machine, command ...).
    :param residual: ``{"base": name, "gain": g}`` for a residual agent (with
        ``"observe_base": True`` when it reads the base's action and ``"action"`` when it is
        not ``"dq"``: :func:`residual_export`), else None.
    :return: the directory.
    :raises ValueError: the model is not a plain MLP Gaussian actor.
    """
    import torch as th
    from gymnasium import spaces
    from stable_baselines3.common.torch_layers import FlattenExtractor

    policy = model.policy
    if not isinstance(policy.observation_space, spaces.Box) or \
            len(policy.observation_space.shape) != 1:
        raise ValueError("export_policy needs a flat Box observation space")
    if not isinstance(policy.action_space, spaces.Box) or len(policy.action_space.shape) != 1:
        raise ValueError("export_policy needs a flat Box action space")
    if getattr(policy, "squash_output", False):
        raise ValueError("export_policy supports the Gaussian actor without squashing "
                         "(squash_output=False)")
    if not isinstance(policy.pi_features_extractor, FlattenExtractor):
        raise ValueError("export_policy supports the FlattenExtractor of MlpPolicy only")
    arrays: dict[str, np.ndarray] = {}
    hidden: list[int] = []
    activation: str | None = None
    for mod in policy.mlp_extractor.policy_net:
        if isinstance(mod, th.nn.Linear):
            i = len(hidden)
            arrays[f"hidden_{i}_weight"] = mod.weight.detach().cpu().numpy().astype(np.float32)
            arrays[f"hidden_{i}_bias"] = mod.bias.detach().cpu().numpy().astype(np.float32)
            hidden.append(int(mod.out_features))
        else:
            act = {th.nn.Tanh: "tanh", th.nn.ReLU: "relu"}.get(type(mod))
            if act is None or (activation is not None and act != activation):
                raise ValueError(f"export_policy supports Linear layers with one activation "
                                 f"from {ACTIVATIONS}; found {mod!r}")
            activation = act
    arrays["action_weight"] = policy.action_net.weight.detach().cpu().numpy().astype(np.float32)
    arrays["action_bias"] = policy.action_net.bias.detach().cpu().numpy().astype(np.float32)
    if getattr(policy, "use_sde", False):
        # gSDE ([ppo] use_sde): the exploration noise is latent @ E, E ~ N(0, std^2) per
        # (latent, action) element; the format keeps one std per action, that of a latent of
        # ones, sqrt(sum_j std_jk^2): the export's stochastic predict explores as widely, with
        # independent noise. The deterministic action (the mean) is the same network.
        std = policy.action_dist.get_std(policy.log_std).detach().cpu().numpy()
        log_std = 0.5 * np.log(np.sum(np.asarray(std, np.float64) ** 2, axis=0))
    else:
        log_std = policy.log_std.detach().cpu().numpy()
    arrays["log_std"] = np.asarray(log_std, np.float32)
    out = Path(out_dir)
    wpath = out / WEIGHTS_FILE
    with atomic_open(wpath) as f:
        np.savez(f, **arrays)
    norm = None
    if vec_normalize is not None and getattr(vec_normalize, "norm_obs", False):
        rms = vec_normalize.obs_rms
        norm = {"mean": [float(v) for v in np.asarray(rms.mean, np.float64)],
                "var": [float(v) for v in np.asarray(rms.var, np.float64)],
                "epsilon": float(vec_normalize.epsilon),
                "clip_obs": float(vec_normalize.clip_obs)}
    kw = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in env_kwargs.items()}
    cfg = {
        "format": FORMAT, "format_version": FORMAT_VERSION,
        "name": name or out.name,
        "env_id": env_id, "env_kwargs": kw,
        "action_mode": kw.get("action_mode", "dq"),
        "observation_shape": [int(policy.observation_space.shape[0])],
        "action_shape": [int(policy.action_space.shape[0])],
        "action_low": [float(v) for v in policy.action_space.low],
        "action_high": [float(v) for v in policy.action_space.high],
        "architecture": {"hidden_sizes": hidden, "activation": activation or "tanh",
                         "output": "linear, then clipped to [action_low, action_high]"},
        "obs_normalization": norm,
        "residual": dict(residual) if residual else None,
        "weights": {"file": WEIGHTS_FILE, "sha256": _sha256(wpath),
                    "arrays": {k: list(v.shape) for k, v in arrays.items()}},
        "training": dict(training or {}),
    }
    write_json(out / CONFIG_FILE, cfg, indent=2, newline=True)
    return out


_sha256 = sha256_file


# -------------------------------------------------------------------------------- load ---
class AgentPolicy:
    """A shipped MLP policy with stable-baselines3's batched ``predict`` on raw observations.

    ``predict`` normalises the observation with the stored VecNormalize statistics
    (``clip((obs - mean) / sqrt(var + eps), -clip_obs, clip_obs)``), runs the MLP in float64
    and clips the mean action to the action bounds: SB3's deterministic action. With
    ``deterministic=False`` it samples ``N(mean, exp(log_std))`` from ``self.rng`` before the
    clip. The policy is stateless (``state`` is returned as None).

    Build it with :func:`load_policy`; ``config`` is the parsed ``policy.json`` and
    ``arrays`` the arrays of ``policy.npz``.

    :raises PolicyLoadError: the config and the arrays do not describe one valid MLP.
    """

    def __init__(self, config: Mapping[str, Any], arrays: Mapping[str, np.ndarray],
                 source: str = "<memory>"):
        self.source = source
        self.config = dict(config)
        _validate_config(self.config, source)
        hidden = self.config["architecture"]["hidden_sizes"]
        n_obs = self.config["observation_shape"][0]
        n_act = self.config["action_shape"][0]
        expected: dict[str, tuple[int, ...]] = {}
        prev = n_obs
        for i, h in enumerate(hidden):
            expected[f"hidden_{i}_weight"] = (h, prev)
            expected[f"hidden_{i}_bias"] = (h,)
            prev = h
        expected["action_weight"] = (n_act, prev)
        expected["action_bias"] = (n_act,)
        expected["log_std"] = (n_act,)
        missing = sorted(set(expected) - set(arrays))
        extra = sorted(set(arrays) - set(expected))
        if missing or extra:
            raise PolicyLoadError(f"{source}: the weights do not match the architecture in "
                                  f"{CONFIG_FILE}: missing arrays {missing}, unexpected arrays "
                                  f"{extra}")
        for key, shape in expected.items():
            a = np.asarray(arrays[key])
            if a.shape != shape:
                raise PolicyLoadError(f"{source}: array {key!r} has shape {a.shape}; the "
                                      f"architecture in {CONFIG_FILE} needs {shape}")
            if not np.all(np.isfinite(a)):
                raise PolicyLoadError(f"{source}: array {key!r} holds non-finite values")
        self._layers = [(np.asarray(arrays[f"hidden_{i}_weight"], np.float64).T.copy(),
                         np.asarray(arrays[f"hidden_{i}_bias"], np.float64))
                        for i in range(len(hidden))]
        self._out = (np.asarray(arrays["action_weight"], np.float64).T.copy(),
                     np.asarray(arrays["action_bias"], np.float64))
        self._std = np.exp(np.asarray(arrays["log_std"], np.float64))
        self._tanh = self.config["architecture"]["activation"] == "tanh"
        norm = self.config["obs_normalization"]
        if norm is not None:
            self._mean = np.asarray(norm["mean"], np.float64)
            self._scale = 1.0 / np.sqrt(np.asarray(norm["var"], np.float64) + norm["epsilon"])
            self._clip = float(norm["clip_obs"])
        self._norm = norm is not None
        self._low = np.asarray(self.config["action_low"], np.float64)
        self._high = np.asarray(self.config["action_high"], np.float64)
        self.n_obs, self.n_act = n_obs, n_act
        self.rng = np.random.default_rng(0)

    # ---------------------------------------------------------------- description ---
    @property
    def name(self) -> str:
        return str(self.config["name"])

    @property
    def env_id(self) -> str:
        return str(self.config["env_id"])

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """The ``gymnasium.make`` arguments of the training env."""
        return dict(self.config["env_kwargs"])

    @property
    def action_mode(self) -> str:
        return str(self.config["action_mode"])

    @property
    def interface_kwargs(self) -> dict[str, Any]:
        """The env arguments an evaluation env must share with the training env for the
        observations and actions to mean the same (observation, action mode, action period,
        max voltage, increment scale, dt); the scenario and episode length are free."""
        kw = self.config["env_kwargs"]
        return {k: kw[k] for k in INTERFACE_KEYS if k in kw}

    @property
    def residual_gain(self) -> float | None:
        r = self.config.get("residual")
        return None if not r else float(r["gain"])

    @property
    def residual_observe_base(self) -> bool:
        """Whether the agent reads the base's action appended to the env's observation
        (``[residual] observe_base``; :class:`agents.wrappers.ResidualPolicy` reads it)."""
        r = self.config.get("residual")
        return bool(r and r.get("observe_base", False))

    @property
    def residual_base_config_sha256(self) -> str | None:
        """The digest of the base's configuration at training (:func:`base_config_sha256`);
        None for a plain agent or an export that predates it."""
        r = self.config.get("residual")
        return None if not r else r.get("base_config_sha256")

    @property
    def residual_action(self) -> str | None:
        """The residual agent's action, one of :data:`RESIDUAL_ACTIONS` (``[residual] action``;
        :class:`agents.wrappers.ResidualPolicy` reads it); None for a plain agent."""
        r = self.config.get("residual")
        return None if not r else str(r.get("action", "dq"))

    # ------------------------------------------------------------------- checking ---
    def check_spaces(self, observation_space: Any, action_space: Any) -> None:
        """Raise :class:`PolicyLoadError` unless the env's (single-lane) spaces fit.

        Accepts a ``gymnasium.Env``'s spaces or a vector env's ``single_*`` spaces.
        """
        obs_shape = tuple(getattr(observation_space, "shape", ()) or ())
        act_shape = tuple(getattr(action_space, "shape", ()) or ())
        if obs_shape != (self.n_obs,):
            raise PolicyLoadError(f"policy {self.name!r} ({self.source}) reads observations of "
                                  f"shape ({self.n_obs},); the env gives {obs_shape}")
        if act_shape != (self.n_act,):
            raise PolicyLoadError(
                f"policy {self.name!r} ({self.source}) outputs actions of shape ({self.n_act},) "
                f"(action_mode={self.action_mode!r}); the env expects {act_shape}. Make the "
                f"env with {self.interface_kwargs}")

    def check_env(self, env: Any) -> None:
        """:meth:`check_spaces` on an env, a Gymnasium vector env or an SB3 VecEnv; also
        checks the action interface (mode, period, max voltage) when the env exposes its
        ``config``."""
        base = getattr(env, "unwrapped", env)
        obs_space = getattr(base, "single_observation_space", None) or env.observation_space
        act_space = getattr(base, "single_action_space", None) or env.action_space
        self.check_spaces(obs_space, act_space)
        cfg = getattr(base, "config", None) or getattr(getattr(base, "venv", None), "config",
                                                      None)
        if cfg is not None:
            bad = {k: (getattr(cfg, k), v) for k, v in self.interface_kwargs.items()
                   if hasattr(cfg, k) and getattr(cfg, k) != v}
            if bad:
                raise PolicyLoadError(
                    f"policy {self.name!r} was trained with {self.interface_kwargs}; the env "
                    "differs in " + ", ".join(f"{k} = {e!r} (policy: {p!r})"
                                              for k, (e, p) in bad.items()))

    # -------------------------------------------------------------------- predict ---
    def forward(self, obs: np.ndarray) -> np.ndarray:
        """The mean action (n, n_act) float64, before the clip, for raw observations (n, n_obs)."""
        x = np.asarray(obs, np.float64)
        if self._norm:
            x = np.clip((x - self._mean) * self._scale, -self._clip, self._clip)
        for w, b in self._layers:
            x = x @ w + b
            x = np.tanh(x) if self._tanh else np.maximum(x, 0.0)
        w, b = self._out
        return x @ w + b

    def predict(self, observation: np.ndarray, state: Any = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True,
                ) -> tuple[np.ndarray, None]:
        """Actions for one observation (n_obs,) or a batch (n, n_obs) of raw observations.

        :return: ``(action, None)``, action float32 (n_act,) or (n, n_act) in the action bounds.
        :raises ValueError: the observation has the wrong shape.
        """
        obs = np.asarray(observation)
        single = obs.ndim == 1
        batch = obs[None] if single else obs
        if batch.ndim != 2 or batch.shape[1] != self.n_obs:
            raise ValueError(f"policy {self.name!r} reads observations of shape ({self.n_obs},) "
                             f"or (n_envs, {self.n_obs}); got {obs.shape}")
        a = self.forward(batch)
        if not deterministic:
            a = a + self._std * self.rng.standard_normal(a.shape)
        a = np.clip(a, self._low, self._high).astype(np.float32)
        return (a[0] if single else a), None

    def __repr__(self) -> str:
        return (f"AgentPolicy({self.name!r}, {self.env_id}, action_mode={self.action_mode!r}, "
                f"hidden={self.config['architecture']['hidden_sizes']})")


#: The agent's action in the residual mode (``residual.action`` of policy.json, ``[residual]
#: action`` of a config, :mod:`agents.wrappers`): the d-q voltage, or harmonic coefficients of
#: the orders given here (``"harmonic_6_12"`` leaves the fundamental to the base alone), or a
#: scale of the base's own action (``"scale"``).
RESIDUAL_HARMONIC_ORDERS: dict[str, tuple[int, ...]] = {"harmonic": HARMONIC_ORDERS,
                                                         "harmonic_6_12": (6, 12)}
RESIDUAL_ACTIONS: tuple[str, ...] = ("dq", *RESIDUAL_HARMONIC_ORDERS, "scale")


def _validate_config(cfg: dict[str, Any], source: str) -> None:
    def need(cond: bool, what: str) -> None:
        if not cond:
            raise PolicyLoadError(f"{source}: {CONFIG_FILE} is corrupted or not an ieds-gym "
                                  f"policy: {what}")

    need(cfg.get("format") == FORMAT, f"format = {cfg.get('format')!r}, expected {FORMAT!r}")
    need(cfg.get("format_version") == FORMAT_VERSION,
         f"format_version = {cfg.get('format_version')!r}; this loader reads {FORMAT_VERSION}")
    for key in ("name", "env_id", "env_kwargs", "action_mode", "observation_shape",
                "action_shape", "action_low", "action_high", "architecture",
                "obs_normalization", "weights"):
        need(key in cfg, f"key {key!r} is missing")
    need(isinstance(cfg["env_kwargs"], dict), "env_kwargs must be an object")
    for key in ("observation_shape", "action_shape"):
        v = cfg[key]
        need(isinstance(v, list) and len(v) == 1 and isinstance(v[0], int) and v[0] >= 1,
             f"{key} = {v!r} must be [n] with n >= 1")
    n_act = cfg["action_shape"][0]
    for key in ("action_low", "action_high"):
        v = cfg[key]
        need(isinstance(v, list) and len(v) == n_act
             and all(isinstance(x, (int, float)) and math.isfinite(x) for x in v),
             f"{key} must hold {n_act} finite numbers")
    arch = cfg["architecture"]
    need(isinstance(arch, dict) and isinstance(arch.get("hidden_sizes"), list)
         and all(isinstance(h, int) and h >= 1 for h in arch["hidden_sizes"]),
         "architecture.hidden_sizes must be a list of positive integers")
    need(arch.get("activation") in ACTIVATIONS,
         f"architecture.activation = {arch.get('activation')!r}; allowed {list(ACTIVATIONS)}")
    norm = cfg["obs_normalization"]
    if norm is not None:
        n_obs = cfg["observation_shape"][0]
        need(isinstance(norm, dict), "obs_normalization must be an object or null")
        for key in ("mean", "var"):
            v = norm.get(key)
            need(isinstance(v, list) and len(v) == n_obs
                 and all(isinstance(x, (int, float)) and math.isfinite(x) for x in v),
                 f"obs_normalization.{key} must hold {n_obs} finite numbers")
        need(all(x >= 0 for x in norm["var"]), "obs_normalization.var must be >= 0")
        for key in ("epsilon", "clip_obs"):
            v = norm.get(key)
            need(isinstance(v, (int, float)) and math.isfinite(v) and v > 0,
                 f"obs_normalization.{key} must be a positive number")
    w = cfg["weights"]
    need(isinstance(w, dict) and isinstance(w.get("file"), str)
         and isinstance(w.get("sha256"), str), "weights must give file and sha256")
    need(Path(w["file"]).name == w["file"], "weights.file must be a plain file name")
    res = cfg.get("residual")
    need(res is None or (isinstance(res, dict) and isinstance(res.get("gain"), (int, float))
                         and 0 < res["gain"] <= 1), "residual must be null or give a gain")
    need(res is None or isinstance(res.get("observe_base", False), bool),
         "residual.observe_base must be true or false")
    need(res is None or res.get("action", "dq") in RESIDUAL_ACTIONS,
         f"residual.action must be one of {list(RESIDUAL_ACTIONS)}")
    digest = None if res is None else res.get("base_config_sha256")
    need(digest is None or (isinstance(digest, str) and len(digest) == 64
                            and all(c in "0123456789abcdef" for c in digest)),
         "residual.base_config_sha256 must be 64 lowercase hex digits")


def residual_export(residual: Mapping[str, Any], base: Any = None) -> dict[str, Any]:
    """What an exported policy records of its ``[residual]`` section: the base and the gain,
    ``observe_base`` / ``action`` when not their defaults (absent, they read False and "dq":
    older exports read the same), and with ``base`` given the digest of its configuration
    (:func:`base_config_sha256`, when it has one) so that a later change of the base's gains is
    noticed (:class:`agents.wrappers.ResidualPolicy` warns)."""
    out = {"base": residual["base"], "gain": residual["gain"]}
    if residual.get("observe_base"):
        out["observe_base"] = True
    if residual.get("action", "dq") != "dq":
        out["action"] = residual["action"]
    digest = base_config_sha256(base) if base is not None else None
    if digest is not None:
        out["base_config_sha256"] = digest
    return out


def base_config_sha256(base: Any) -> str | None:
    """SHA-256 of a base policy's configuration: its ``config`` and ``params`` attributes
    where they are dataclasses (a baseline's gains and the drive they are designed for), as
    sorted JSON; None for a base without a dataclass ``config``."""
    config = getattr(base, "config", None)
    if not dataclasses.is_dataclass(config) or isinstance(config, type):
        return None
    parts: dict[str, Any] = {"config": dataclasses.asdict(config)}
    params = getattr(base, "params", None)
    if dataclasses.is_dataclass(params) and not isinstance(params, type):
        parts["params"] = dataclasses.asdict(params)
    text = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def load_policy(path: str | Path, *, trust_pickle: bool = False) -> AgentPolicy | SB3ZipPolicy:
    """Load a policy: a shipped-format directory (or its ``policy.json``), or, with
    ``trust_pickle=True``, an SB3 ``.zip``.

    The directory format runs no code from the files (see the module docstring); a ``.zip``
    goes to :func:`load_sb3_zip`, which trusts the file.

    :param trust_pickle: allow files that may hold pickles (:data:`PICKLE_SUFFIXES`).
    :raises UntrustedFileError: a ``.zip``/``.pkl`` without ``trust_pickle``.
    :raises PolicyLoadError: missing files, a corrupted or mismatched config, weights that do
        not match the config or its checksum.
    """
    p = Path(path)
    if p.suffix in PICKLE_SUFFIXES:
        if not trust_pickle:
            raise UntrustedFileError(untrusted_message(p))
        if p.suffix != ".zip":
            raise PolicyLoadError(f"{p}: a VecNormalize or pickle file is not a policy; pass "
                                  "the SB3 .zip it belongs to")
        return load_sb3_zip(p)
    if p.is_file() and p.name == CONFIG_FILE:
        p = p.parent
    if not p.exists():
        raise PolicyLoadError(f"policy path {str(p)!r} does not exist; pass a directory with "
                              f"{CONFIG_FILE} and {WEIGHTS_FILE} (e.g. agents/models/<name>) "
                              "or an SB3 .zip")
    cfg_path = p / CONFIG_FILE
    if not cfg_path.is_file():
        raise PolicyLoadError(f"{p}: {CONFIG_FILE} is missing (a shipped policy directory "
                              f"holds {CONFIG_FILE} and {WEIGHTS_FILE})")
    try:
        cfg = json.loads(cfg_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise PolicyLoadError(f"{cfg_path}: not valid JSON ({e}); the file is corrupted") \
            from None
    if not isinstance(cfg, dict):
        raise PolicyLoadError(f"{cfg_path}: {CONFIG_FILE} is corrupted: not a JSON object")
    _validate_config(cfg, str(p))
    wpath = p / cfg["weights"]["file"]
    if not wpath.is_file():
        raise PolicyLoadError(f"{p}: the model file {cfg['weights']['file']!r} is missing")
    digest = _sha256(wpath)
    if digest != cfg["weights"]["sha256"]:
        raise PolicyLoadError(f"{wpath}: SHA-256 {digest[:12]}... does not match "
                              f"{cfg['weights']['sha256'][:12]}... in {CONFIG_FILE}: the weights "
                              "are corrupted or belong to another policy")
    try:
        with np.load(wpath, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (ValueError, OSError) as e:
        raise PolicyLoadError(f"{wpath}: not a plain-array .npz ({e})") from None
    return AgentPolicy(cfg, arrays, source=str(p))


class SB3ZipPolicy:
    """A full SB3 model with its VecNormalize statistics, behind the same ``predict`` on raw
    observations. Built by :func:`load_sb3_zip` (which trusts the files)."""

    def __init__(self, model: Any, vec_normalize: Any = None, source: str = "<memory>"):
        self.model = model
        self.vec_normalize = vec_normalize
        self.source = source
        self.name = Path(source).stem
        self.n_obs = int(model.observation_space.shape[0])
        self.n_act = int(model.action_space.shape[0])

    def check_spaces(self, observation_space: Any, action_space: Any) -> None:
        """Raise :class:`PolicyLoadError` unless the env's (single-lane) spaces fit."""
        if tuple(observation_space.shape) != (self.n_obs,) or \
                tuple(action_space.shape) != (self.n_act,):
            raise PolicyLoadError(
                f"{self.source}: the model reads ({self.n_obs},) observations and outputs "
                f"({self.n_act},) actions; the env has {tuple(observation_space.shape)} and "
                f"{tuple(action_space.shape)}")

    def predict(self, observation: np.ndarray, state: Any = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True,
                ) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation)
        if self.vec_normalize is not None:
            obs = self.vec_normalize.normalize_obs(obs)
        return self.model.predict(obs, state=state, episode_start=episode_start,
                                  deterministic=deterministic)


def load_sb3_zip(path: str | Path, vec_normalize_path: str | Path | None = None
                 ) -> SB3ZipPolicy:
    """Load a stable-baselines3 PPO ``.zip`` (and ``vecnormalize.pkl``) as a policy.

    **This trusts the files**: SB3 archives may hold pickled objects and VecNormalize
    statistics are a pickle; loading them can run arbitrary code. Load only your own
    training outputs; ship policies with :func:`export_policy` instead.

    :param path: the ``.zip``.
    :param vec_normalize_path: the VecNormalize statistics; default: ``vecnormalize.pkl``
        (or ``<stem>_vecnormalize.pkl``) beside the zip when it exists.
    :raises PolicyLoadError: the file is missing or not an SB3 model.
    """
    from stable_baselines3 import PPO

    p = Path(path)
    if not p.is_file():
        raise PolicyLoadError(f"model file {str(p)!r} does not exist")
    try:
        model = PPO.load(p, device="cpu")
    except Exception as e:  # SB3 raises many types for a bad archive
        raise PolicyLoadError(f"{p}: not a stable-baselines3 PPO model ({type(e).__name__}: "
                              f"{e})") from None
    vn = None
    if vec_normalize_path is None:
        vec_normalize_path = _vecnormalize_beside(p)
    if vec_normalize_path is not None:
        vpath = Path(vec_normalize_path)
        if not vpath.is_file():
            raise PolicyLoadError(f"VecNormalize file {str(vpath)!r} does not exist")
        import pickle

        with open(vpath, "rb") as f:
            vn = pickle.load(f)  # noqa: S301 -- documented: this loader trusts the files
        vn.training = False
    return SB3ZipPolicy(model, vn, source=str(p))


def _vecnormalize_beside(zip_path: Path) -> Path | None:
    """The VecNormalize statistics saved with a model by ``ieds-gym train``: beside a final
    model (``vecnormalize.pkl``), a best model (``best_vecnormalize.pkl``) or a checkpoint
    (``ppo_vecnormalize_<N>_steps.pkl`` for ``ppo_<N>_steps.zip``)."""
    stem = zip_path.stem
    names = [f"{stem}_vecnormalize.pkl"]
    if stem == "best_model":
        names.append("best_vecnormalize.pkl")
    prefix, sep, rest = stem.partition("_")
    if sep and rest.endswith("_steps"):
        names.append(f"{prefix}_vecnormalize_{rest}.pkl")
    names.append("vecnormalize.pkl")
    for name in names:
        if (zip_path.parent / name).is_file():
            return zip_path.parent / name
    return None


def _training_manifest(zip_path: Path) -> dict[str, Any] | None:
    """The ``manifest.json`` of the ``ieds-gym train`` run a model file belongs to (in its
    directory or the one above, for checkpoints), or None."""
    for d in (zip_path.parent, zip_path.parent.parent):
        m = d / "manifest.json"
        if m.is_file():
            try:
                doc = json.loads(m.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError):
                continue
            if isinstance(doc, dict) and isinstance(doc.get("config"), dict):
                return doc
    return None


def export_sb3_archive(zip_path: str | Path, out_dir: str | Path, *,
                       vec_normalize_path: str | Path | None = None, env_id: str | None = None,
                       env_kwargs: Mapping[str, Any] | None = None, name: str | None = None
                       ) -> tuple[Path, float]:
    """Convert a stable-baselines3 PPO ``.zip`` (and its VecNormalize) into the safe format.

    Run this on the machine that trained the model: it **loads the pickles** (see
    :func:`load_sb3_zip`). The env id, env arguments and residual settings come from the
    training run's ``manifest.json`` (beside the zip or one directory up) unless given. The
    export is checked against the SB3 model on observations of that env.

    :param zip_path: the SB3 archive (``final_model.zip``, ``best_model.zip``, a checkpoint).
    :param out_dir: the policy directory to write (``policy.npz``, ``policy.json``,
        ``SHA256SUMS``).
    :param vec_normalize_path: default: the statistics saved beside the zip by
        ``ieds-gym train``.
    :param env_id, env_kwargs: the training env (default: from the manifest).
    :param name: the policy's name (default: the output directory's name).
    :return: ``(out_dir, max |exported action - SB3 action|)`` over the check observations.
    :raises PolicyLoadError: the archive, its statistics or the env description are missing,
        or the export does not reproduce the model.
    """
    import gymnasium as gym

    import ieds_gym  # noqa: F401 -- registers the env ids

    zp = Path(zip_path)
    if zp.suffix != ".zip":
        raise PolicyLoadError(f"{zp}: expected a stable-baselines3 .zip archive")
    manifest = _training_manifest(zp)
    cfg = (manifest or {}).get("config", {})
    env_id = env_id or cfg.get("env_id")
    if env_kwargs is None:
        env_kwargs = cfg.get("env")
    if env_id is None or env_kwargs is None:
        raise PolicyLoadError(f"{zp}: no training manifest.json beside it or one directory up; "
                              "give the training env with --env ID and --env-kwargs JSON")
    vpath = Path(vec_normalize_path) if vec_normalize_path is not None \
        else _vecnormalize_beside(zp)
    if vpath is None and cfg.get("vec_normalize", {}).get("enabled"):
        raise PolicyLoadError(f"{zp}: its training config normalised observations, but no "
                              "VecNormalize statistics were found beside it; give them with "
                              "--vecnormalize PATH")
    pol = load_sb3_zip(zp, vpath)
    res = cfg.get("residual") or {}
    residual = residual_export(res) if res.get("enabled") else None
    training = {"exported_from": zp.name,
                "vecnormalize": vpath.name if vpath is not None else None,
                **({k: manifest[k] for k in ("command", "seed", "n_envs", "timesteps_done",
                                             "wall_time_s", "versions") if k in manifest}
                   if manifest else {})}
    from .config import make_env_kwargs

    env = gym.make(env_id, **make_env_kwargs(env_kwargs))
    if residual and (residual.get("observe_base") or residual.get("action", "dq") != "dq"):
        # the agent's spaces are the residual wrapper's; the check below compares the two
        # networks, so a zero base action (no compensation) serves
        from ieds_gym.evaluation import ZeroPolicy

        from .wrappers import ResidualActionWrapper

        env = ResidualActionWrapper(env, ZeroPolicy(int(np.prod(env.action_space.shape or ()))),
                                    residual["gain"], bool(residual.get("observe_base")),
                                    residual.get("action", "dq"))
    try:
        pol.check_spaces(env.observation_space, env.action_space)
        obs = [env.reset(seed=0)[0]]
        env.action_space.seed(0)
        rng = np.random.default_rng(0)
        for _ in range(31):
            o, _, term, trunc, _ = env.step(env.action_space.sample() * 0.3)
            obs.append(o)
            if term or trunc:
                obs.append(env.reset(seed=int(rng.integers(1 << 31)))[0])
    finally:
        env.close()
    out = export_policy(pol.model, out_dir, vec_normalize=pol.vec_normalize, env_id=env_id,
                        env_kwargs=env_kwargs, name=name, training=training, residual=residual)
    safe = load_policy(out)
    batch = np.asarray(obs, np.float32)
    err = float(np.max(np.abs(safe.predict(batch)[0] - pol.predict(batch)[0])))
    if not err <= 1e-4:
        raise PolicyLoadError(f"{zp}: the exported policy differs from the SB3 model by {err:.3g} "
                              "on the check observations; the model is not a plain MlpPolicy")
    write_manifest(out)
    return out, err


def export_main(argv: list[str] | None = None, prog: str = "ieds-gym export") -> int:
    """``ieds-gym export MODEL.zip --out DIR``: :func:`export_sb3_archive` from the command
    line. Exit status 0, or 2 (with argparse's standard message) for bad arguments or a model
    that cannot be exported."""
    import argparse

    ap = argparse.ArgumentParser(
        prog=prog, description="Convert a stable-baselines3 PPO .zip (and its VecNormalize "
        "statistics) into the safe policy format (policy.npz + policy.json, loaded without "
        "pickle). Loads the pickles: run it on the machine that trained the model.")
    ap.add_argument("model", help="the SB3 .zip (final_model.zip, best_model.zip, a checkpoint)")
    ap.add_argument("--out", required=True, help="the policy directory to write")
    ap.add_argument("--vecnormalize", default=None,
                    help="VecNormalize .pkl (default: the one saved beside the model)")
    ap.add_argument("--env", default=None,
                    help="training env id (default: from the run's manifest.json)")
    ap.add_argument("--env-kwargs", default=None, type=_json_object,
                    help="training env arguments as a JSON object (default: from the manifest)")
    ap.add_argument("--name", default=None, help="policy name (default: the --out directory's)")
    args = ap.parse_args(argv)
    try:
        out, err = export_sb3_archive(args.model, args.out, vec_normalize_path=args.vecnormalize,
                                      env_id=args.env, env_kwargs=args.env_kwargs,
                                      name=args.name)
    except (PolicyLoadError, ValueError, TypeError) as e:
        ap.error(str(e))
    pol = load_policy(out)
    print(f"exported {args.model} -> {out}/ ({CONFIG_FILE}, {WEIGHTS_FILE}, SHA256SUMS): "
          f"{pol!r}; max |action - SB3 action| = {err:.2g} on 32 check observations")
    return 0


def _json_object(text: str) -> dict[str, Any]:
    import argparse

    try:
        v = json.loads(text)
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(f"invalid JSON: {e}") from None
    if not isinstance(v, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return v
