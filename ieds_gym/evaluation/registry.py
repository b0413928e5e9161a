"""The policy registry: the policies the leaderboard, ``evaluate`` and ``simulate`` know by name.

``ieds_gym`` never imports the packages that sit on top of it (``baselines``, ``agents``, a
user's own). They register into it through package entry points, read with
:func:`importlib.metadata.entry_points`:

* group :data:`POLICIES` (``"ieds_gym.policies"``): a zero-argument callable returning an
  iterable of :class:`~ieds_gym.evaluation.evaluator.PolicySpec`; the entry point's name is the
  provider's name;
* group :data:`LOADERS` (``"ieds_gym.policy_loaders"``): a callable ``(path, *,
  trust_pickle=False) -> PolicySpec | None`` that turns a saved model on disk into a spec
  (None: not its format); files that may hold pickles are refused before any loader sees
  them unless ``trust_pickle``;
* group :data:`TRAINERS` (``"ieds_gym.trainers"``): a callable ``(argv: list[str]) -> int``,
  the ``ieds-gym train`` command (its own argument parser);
* group :data:`EXPORTERS` (``"ieds_gym.exporters"``): likewise, ``ieds-gym export``;
* group :data:`TUNERS` (``"ieds_gym.tuners"``): a callable ``(argv: list[str]) -> int``, the
  ``ieds-gym tune`` command (its own argument parser);
* group :data:`RUNNERS` (``"ieds_gym.runners"``): ``closed_loop(scenario, name, dt, seed,
  progress) -> (with, without)``, the closed-loop run of ``ieds-gym simulate --controller``.

A package declares them in its ``pyproject.toml``, e.g.::

    [project.entry-points."ieds_gym.policies"]
    baselines = "baselines.registry:policies"

and a caller asks by name: :func:`get_policy`, :func:`policies`, :func:`select`,
:func:`user_policy`, :func:`trainer`. The reference policy ``"none"`` (no compensation) is
the registry's own. Entry points are package metadata: after adding one, reinstall the
package (``pip install -e .``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from typing import Any

from .._io import PICKLE_SUFFIXES, untrusted_message
from .evaluator import PolicyError, PolicySpec, ZeroPolicy

POLICIES = "ieds_gym.policies"
LOADERS = "ieds_gym.policy_loaders"
TRAINERS = "ieds_gym.trainers"
EXPORTERS = "ieds_gym.exporters"
RUNNERS = "ieds_gym.runners"
TUNERS = "ieds_gym.tuners"
#: Policies every leaderboard holds: the zero and the reference of the normalised score.
REQUIRED: tuple[str, ...] = ("none", "qpmr_ffhc")
#: Table order of the kinds; within a kind, the providers' own order.
KIND_ORDER: tuple[str, ...] = ("reference", "classical", "agent", "user")

NONE = PolicySpec("none", ZeroPolicy, kind="reference", source="no compensation", spec="none")


def _entry_points(group: str) -> list[EntryPoint]:
    return sorted(entry_points(group=group), key=lambda ep: ep.name)


def _load(ep: EntryPoint) -> Callable[..., Any]:
    try:
        return ep.load()
    except (ImportError, AttributeError) as e:
        raise PolicyError(f"entry point {ep.name!r} = {ep.value!r} of group {ep.group!r} "
                          f"cannot be loaded: {e}") from e


def policies(kinds: Sequence[str] | None = None) -> list[PolicySpec]:
    """Every registered policy, ``"none"`` first, then by :data:`KIND_ORDER`.

    Args:
        kinds: keep only these kinds (e.g. ``["classical"]``); None keeps all.

    Raises:
        PolicyError: a provider failed to load, or two providers use the same name.
    """
    specs = [NONE]
    for ep in _entry_points(POLICIES):
        for s in _load(ep)():
            if not isinstance(s, PolicySpec):
                raise PolicyError(f"entry point {ep.name!r} = {ep.value!r} gave {s!r}, not a "
                                  "PolicySpec")
            specs.append(s)
    names = [s.name for s in specs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise PolicyError(f"policy names {dup} are registered twice (entry-point group "
                          f"{POLICIES!r})")
    rank = {k: i for i, k in enumerate(KIND_ORDER)}
    specs.sort(key=lambda s: rank.get(s.kind, len(rank)))
    if kinds is not None:
        specs = [s for s in specs if s.kind in kinds]
    return specs


def names(kinds: Sequence[str] | None = None) -> list[str]:
    """The names of :func:`policies`."""
    return [s.name for s in policies(kinds)]


def get_policy(name: str, kinds: Sequence[str] | None = None) -> PolicySpec:
    """The registered policy called ``name``.

    Raises:
        PolicyError: no such policy (the message lists the registered ones).
    """
    specs = {s.name: s for s in policies(kinds)}
    if name not in specs:
        raise PolicyError(f"unknown policy {name!r}; registered: {sorted(specs)}"
                          + ("" if len(specs) > 1 else
                             f" (nothing in the entry-point group {POLICIES!r}: reinstall the "
                             "project, pip install -e .)"))
    return specs[name]


def select(names: Sequence[str] | None = None, users: Sequence[str] = (),
           trust_pickle: bool = False) -> list[PolicySpec]:
    """The leaderboard's policies.

    Args:
        names: the registered policies to include (all when None); :data:`REQUIRED` are
            always in.
        users: references for :func:`user_policy`, appended after the registered ones.
        trust_pickle: let ``users`` name model files that may hold pickles.
    """
    specs = policies()
    if names:
        known = {s.name for s in specs}
        unknown = [n for n in names if n not in known]
        if unknown:
            raise PolicyError(f"unknown policies {unknown}; registered: {sorted(known)} (use "
                              "--user-policy module:object or a model path for others)")
        keep = set(names) | set(REQUIRED)
        specs = [s for s in specs if s.name in keep]
    out = specs + [user_policy(u, trust_pickle) for u in users]
    taken = [s.name for s in out]
    dup = sorted({n for n in taken if taken.count(n) > 1})
    if dup:
        raise PolicyError(f"more than one policy is named {dup}: name each --user-policy with "
                          "NAME=SPEC, e.g. --user-policy mine_v2=mypkg.ctrl:MyController")
    return out


def user_policy(ref: str, trust_pickle: bool = False) -> PolicySpec:
    """A PolicySpec from a spec as a user types it (:mod:`ieds_gym.evaluation.specs`):
    ``[NAME=]module:object``, ``[NAME=]path/to/file.py:Object`` or ``[NAME=]MODEL_PATH``.

    ``module:object`` is an object with ``predict``, or a zero-argument factory/class returning
    one, with an optional ``env_kwargs`` attribute; a path is handed to the registered loaders
    (group :data:`LOADERS`). The spec records ``spec`` (as typed, without the name), ``hash``
    (SHA-256 of the defining file or of the model's files) and kind ``"user"``. A
    ``module:object`` is code by design (it runs when imported); a model file that may hold
    pickles (:data:`~ieds_gym._io.PICKLE_SUFFIXES`) could run code too and is refused unless
    ``trust_pickle``.

    Raises:
        PolicyError: nothing importable or loadable under ``ref``, or an untrusted pickle.
    """
    import dataclasses

    from . import specs as S

    name, ref = S.split_name(ref)
    path = Path(ref)
    if path.exists() and not S.is_code_spec(ref):
        if path.suffix in PICKLE_SUFFIXES and not trust_pickle:
            raise PolicyError(untrusted_message(path))
        for ep in _entry_points(LOADERS):
            spec = _load(ep)(path, trust_pickle=trust_pickle)
            if spec is not None:
                return dataclasses.replace(spec, name=name or spec.name, spec=ref,
                                           hash=S.sha256_path(path))
        raise PolicyError(f"--policy {ref!r}: no registered loader (entry-point group "
                          f"{LOADERS!r}) reads this model")
    if not S.is_code_spec(ref):
        raise PolicyError(f"unknown policy {ref!r}: not a registered policy ({names()}), nor "
                          "an existing model path, module:object or path/to/file.py:Object")
    obj, origin = S.import_object(ref)
    row = name or ref.rpartition(":")[2].split(".")[-1]

    def make() -> Any:
        return S.instantiate(obj, row)

    return PolicySpec(row, make, dict(getattr(obj, "env_kwargs", {}) or {}), kind="user",
                      source=ref, spec=ref, hash=S.sha256_path(origin) if origin else "")


def _one(group: str, name: str | None, what: str) -> Callable[..., Any]:
    eps = _entry_points(group)
    if name is not None:
        eps = [ep for ep in eps if ep.name == name]
    if not eps:
        raise PolicyError(f"no {what} registered (entry-point group {group!r}"
                          + (f", name {name!r}" if name else "")
                          + "): install the package that provides it (pip install -e .)")
    return _load(eps[0])


def trainer(name: str | None = None) -> Callable[[list[str]], int]:
    """The ``ieds-gym train`` command registered under ``name`` (the first one when None)."""
    return _one(TRAINERS, name, "trainer")


def exporter(name: str | None = None) -> Callable[[list[str]], int]:
    """The ``ieds-gym export`` command registered under ``name`` (the first one when None)."""
    return _one(EXPORTERS, name, "exporter")


def tuner(name: str | None = None) -> Callable[[list[str]], int]:
    """The ``ieds-gym tune`` command registered under ``name`` (the first one when None)."""
    return _one(TUNERS, name, "hyperparameter search")


def runner(name: str = "closed_loop") -> Callable[..., Any]:
    """The closed-loop runner of ``ieds-gym simulate --controller``."""
    return _one(RUNNERS, name, "closed-loop runner")


__all__ = ["EXPORTERS", "KIND_ORDER", "LOADERS", "NONE", "POLICIES", "REQUIRED", "RUNNERS",
           "TRAINERS", "TUNERS", "exporter", "get_policy", "names", "policies", "runner",
           "select", "trainer", "tuner", "user_policy"]
