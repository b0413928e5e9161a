"""Cache of evaluation results, one file per (policy, suite entry, seed).

A leaderboard or ``evaluate`` run that is stopped (Ctrl-C, ``SIGKILL``, a lost machine) and
started again with the same arguments computes only the cells that are missing: every finished
cell's per-seed rows are stored as they come, atomically (:mod:`ieds_gym._io`), and read back
bit for bit (JSON keeps every float exactly), so the re-run writes byte-identical outputs.

The key of a row is the SHA-256 of

* the **policy**: its name, kind, source and env arguments, the files its factory points at
  (a model directory or file named by ``source`` or held by the factory), the source code
  of the packages its factory comes from (e.g. a user's module, ``baselines``, ``agents``),
  and the same of every registered policy it ``uses`` (a residual agent's base);
* the **suite version** and the entry's full definition (scenario, randomisation, windows);
* the **seed**, the **env id**, the **package version** and a digest of the ``ieds_gym``
  source, so editing the simulator in a checkout invalidates old rows without a version bump.

A policy that fails (raises, returns NaN) is not cached; a diverged lane is (it is a result).
Unreadable or mismatching cache files are treated as missing and recomputed.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import json
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from .._io import atomic_open, write_json
from .evaluator import PolicyError, PolicySpec
from .registry import get_policy
from .suite import SUITE_VERSION, SuiteEntry

__all__ = ["CACHE_FORMAT", "ResultsCache", "code_digest", "policy_fingerprint", "run_cell"]

CACHE_FORMAT = 1
_PLAIN = (str, int, float, bool, type(None))


@functools.cache
def code_digest(package: str) -> str:
    """SHA-256 over the ``.py`` files of an imported top-level package (or single module),
    sorted by relative path; "" when it has no source file (built-ins, ``__main__``).
    """
    mod = sys.modules.get(package)
    origin = getattr(mod, "__file__", None)
    if not origin or package == "__main__":
        return ""
    path = Path(origin)
    files = sorted(path.parent.rglob("*.py")) if path.name == "__init__.py" else [path]
    h = hashlib.sha256()
    for f in files:
        h.update(f.relative_to(path.parent).as_posix().encode())
        h.update(hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()


def _files_digest(path: Path) -> str:
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    h = hashlib.sha256()
    for f in files:
        h.update(f.relative_to(path).as_posix().encode() if path.is_dir() else b"")
        h.update(hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()


def _referenced(make: Callable[..., Any]) -> list[Any]:
    """What a factory holds: a partial's function and arguments, a function's default
    arguments and closure cells (one level).
    """
    out: list[Any] = []
    if isinstance(make, functools.partial):
        out += [make.func, *make.args, *make.keywords.values()]
        make = make.func
    out += list(getattr(make, "__defaults__", None) or ())
    out += list((getattr(make, "__kwdefaults__", None) or {}).values())
    for cell in getattr(make, "__closure__", None) or ():
        try:
            out.append(cell.cell_contents)
        except ValueError:  # an empty cell
            pass
    return out


def policy_fingerprint(spec: PolicySpec) -> dict[str, Any]:
    """A JSON-able description of what decides a policy's actions (see the module docstring).

    Deterministic across processes: no object ids, only names, plain values, file and source
    digests.
    """
    packages: set[str] = set()
    files: dict[str, str] = {}
    values: list[Any] = []

    def add_code(obj: Any) -> None:
        if isinstance(obj, functools.partial):
            obj = obj.func
        mod = inspect.getmodule(obj if callable(obj) else type(obj))
        if mod is not None:
            packages.add(mod.__name__.split(".")[0])

    def add_path(p: Path) -> None:
        if p.exists():  # by name and content: a moved checkout keeps its cache
            files[p.resolve().name] = _files_digest(p)

    add_code(spec.make)
    for obj in _referenced(spec.make):
        if isinstance(obj, Path):
            add_path(obj)
        elif isinstance(obj, _PLAIN) or isinstance(obj, (list, tuple, dict)):
            values.append(json.loads(json.dumps(obj, sort_keys=True, default=str)))
        else:
            add_code(obj)
    if spec.source:
        add_path(Path(spec.source))
    out = {"name": spec.name, "kind": spec.kind, "source": spec.source,
           "env_kwargs": json.loads(json.dumps(spec.env_kwargs, sort_keys=True, default=str)),
           "values": values, "files": dict(sorted(files.items())),
           "code": {p: code_digest(p) for p in sorted(packages)}}
    if spec.uses:  # e.g. a residual agent's base: its code decides the actions too
        out["uses"] = {n: policy_fingerprint(get_policy(n)) for n in spec.uses}
    return out


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)[:80] or "_"


class ResultsCache:
    """Per-seed evaluation rows (and the first lane's Te trace) under ``directory``.

    Layout: ``<directory>/<policy>/<entry>/seed<seed>-<key16>.json`` (the row and what the key
    was made of) and a ``.npz`` beside it with the trace when one was recorded.

    :param directory: created on the first write.
    """

    def __init__(self, directory: str | Path):
        self.directory = Path(directory)
        self.hits = 0
        self.misses = 0
        self._policy_keys: dict[int, str] = {}

    def _policy_key(self, spec: PolicySpec) -> str:
        k = self._policy_keys.get(id(spec))
        if k is None:
            fp = json.dumps(policy_fingerprint(spec), sort_keys=True)
            k = self._policy_keys[id(spec)] = hashlib.sha256(fp.encode()).hexdigest()
        return k

    def key(self, spec: PolicySpec, entry: SuiteEntry, seed: int, env_id: str) -> str:
        """The SHA-256 key of one row."""
        material = {"format": CACHE_FORMAT, "policy": self._policy_key(spec),
                    "suite_version": SUITE_VERSION, "entry": repr(entry), "seed": int(seed),
                    "env_id": env_id, "package_version": __version__,
                    "ieds_gym_code": code_digest("ieds_gym")}
        return hashlib.sha256(json.dumps(material, sort_keys=True).encode()).hexdigest()

    def _path(self, spec: PolicySpec, entry: SuiteEntry, seed: int, key: str) -> Path:
        return (self.directory / _safe(spec.name) / _safe(entry.name)
                / f"seed{int(seed)}-{key[:16]}.json")

    def get(self, spec: PolicySpec, entry: SuiteEntry, seed: int, env_id: str
            ) -> tuple[dict[str, Any], tuple[np.ndarray, np.ndarray] | None] | None:
        """The cached ``(row, trace or None)``, or None when missing or unreadable."""
        key = self.key(spec, entry, seed, env_id)
        path = self._path(spec, entry, seed, key)
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
            if doc.get("key") != key or doc["row"].get("seed") != int(seed):
                return None
            trace = None
            if doc.get("trace"):
                with np.load(path.with_suffix(".npz"), allow_pickle=False) as z:
                    trace = (z["t"], z["Te"])
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            return None
        return doc["row"], trace

    def put(self, spec: PolicySpec, entry: SuiteEntry, env_id: str, row: dict[str, Any],
            trace: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Store one row (the trace first, so a row never points at a missing trace)."""
        seed = int(row["seed"])
        key = self.key(spec, entry, seed, env_id)
        path = self._path(spec, entry, seed, key)
        if trace is not None:
            with atomic_open(path.with_suffix(".npz")) as f:
                np.savez(f, t=np.asarray(trace[0]), Te=np.asarray(trace[1]))
        write_json(path, {"key": key, "policy": spec.name, "entry": entry.name,
                          "seed": seed, "env_id": env_id, "package_version": __version__,
                          "suite_version": SUITE_VERSION, "trace": trace is not None,
                          "row": row}, indent=1)  # the row's key order kept: callers print it

    def rows(self, compute: Callable[..., list[dict[str, Any]]], spec: PolicySpec,
             entry: SuiteEntry, seeds: Sequence[int], env_id: str,
             traces: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
             trace_name: str | None = None) -> list[dict[str, Any]]:
        """``compute(spec, entry, seeds, env_id, traces=..., trace_name=...)`` for the seeds
        not cached yet, merged with the cached rows in the order of ``seeds``.

        ``compute`` has :func:`ieds_gym.evaluation.evaluator.evaluate_entry`'s signature: it returns
        one row per seed and puts the first seed's (t, Te) into ``traces[trace_name]``. With
        ``traces``, the first seed's trace is served from the cache or recomputed.
        """
        seeds = [int(s) for s in seeds]
        got = {s: self.get(spec, entry, s, env_id) for s in seeds}
        first = got[seeds[0]] if seeds else None
        need_trace = traces is not None and first is not None and first[1] is None \
            and not first[0]["diverged"]
        todo = [s for s in seeds if got[s] is None or (need_trace and s == seeds[0])]
        self.hits += len(seeds) - len(todo)
        self.misses += len(todo)
        name = trace_name or spec.name
        if todo:
            scratch: dict[str, tuple[np.ndarray, np.ndarray]] = {}
            new = compute(spec, entry, todo, env_id, traces=scratch, trace_name=name)
            for i, row in enumerate(new):
                trace = scratch.get(name) if i == 0 else None
                self.put(spec, entry, env_id, row, trace)
                got[int(row["seed"])] = (row, trace)
        done = {s: v for s, v in got.items() if v is not None}
        first_trace = done[seeds[0]][1] if seeds else None
        if traces is not None and first_trace is not None:
            traces[name] = first_trace
        return [done[s][0] for s in seeds]


def failed_rows(seeds: Sequence[int], reason: str) -> list[dict[str, Any]]:
    """The rows of a cell whose policy failed: no metrics, ``failed`` with the reason."""
    return [{"seed": int(s), "diverged": False, "failed": True, "reason": reason}
            for s in seeds]


def run_cell(compute: Callable[..., list[dict[str, Any]]], cache: ResultsCache | None,
             spec: PolicySpec, entry: SuiteEntry, seeds: Sequence[int], env_id: str,
             **kwargs: Any) -> list[dict[str, Any]]:
    """One leaderboard cell: ``compute`` through ``cache`` (None: no cache); a
    :class:`PolicyError` (the policy raised, returned NaN or a wrong shape) marks the cell
    failed with the reason instead of stopping the run.
    """
    try:
        if cache is None:
            return compute(spec, entry, seeds, env_id, **kwargs)
        return cache.rows(compute, spec, entry, seeds, env_id, **kwargs)
    except PolicyError as e:
        return failed_rows(seeds, str(e))
