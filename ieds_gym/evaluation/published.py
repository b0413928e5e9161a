"""The published leaderboard of the current suite, and ranking new policies in it.

``published/leaderboard_<suite>.json`` (package data) is the full leaderboard of the shipped
and classical policies: ``meta`` (env id, suite, package version, seeds, entries), ``overall``,
``records`` and ``per_seed`` (every policy's per-seed rows, as ``per_seed.json``). It is
regenerated with :data:`REGENERATE` whenever the physics, the suite or a shipped policy
changes.

``ieds-gym leaderboard --user-policy ... --against-published`` runs only the new policies on
the published entries and seeds, pairs them with the published rows (reductions and scores
against the same seeds' no-compensation and QPMR+FFHC runs) and ranks them in the published
table. It first checks that the table belongs to this environment: the env id and suite
version must match, and the no-compensation run of the first seed of every entry must
reproduce its published Te peak-to-peak.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .. import __version__
from . import report
from .evaluator import PolicySpec, ZeroPolicy, evaluate_entry
from .suite import SUITE_VERSION, SuiteEntry

PUBLISHED_DIR = Path(__file__).resolve().parent / "published"
#: The command that regenerates the published file (a full leaderboard of the built-in
#: policies on the published seeds; about 3 minutes alone on a 2-core machine).
REGENERATE = "ieds-gym leaderboard --out out/leaderboard_full --publish"
#: Relative tolerance of the physics check (no compensation's Te p-p, published vs now):
#: lanes are deterministic; this leaves room for another CPU's floating-point rounding only.
PHYSICS_RTOL = 1e-6


class PublishedMismatch(ValueError):
    """The published table does not belong to this environment (or is missing)."""


def published_path(suite_version: str = SUITE_VERSION) -> Path:
    """The package's published table of ``suite_version``."""
    return PUBLISHED_DIR / f"leaderboard_{suite_version}.json"


def publish(out_dir: str | Path, path: str | Path | None = None,
            require_full: bool = True) -> Path:
    """Combine ``out_dir/leaderboard.json`` and ``per_seed.json`` into a published table
    (default: the package's, :func:`published_path`).

    Raises:
        PublishedMismatch: with ``require_full``, the run is not the full suite on the
            published seeds; always, it holds a user policy or lacks none or qpmr_ffhc.
    """
    from .suite import EVAL_SEEDS, default_suite

    out = Path(out_dir)
    result = json.loads((out / "leaderboard.json").read_text())
    per_seed = json.loads((out / "per_seed.json").read_text())
    meta = result["meta"]
    full = [e.name for e in default_suite()]
    if require_full and (meta["entries"] != full or meta["seeds"] != list(EVAL_SEEDS)):
        raise PublishedMismatch(f"--publish needs the full suite {SUITE_VERSION} ({len(full)} "
                                f"entries) on the published seeds {EVAL_SEEDS[0]}-"
                                f"{EVAL_SEEDS[-1]}; this run has {len(meta['entries'])} "
                                f"entries and seeds {meta['seeds']}")
    kinds = {o["policy"]: o["kind"] for o in result["overall"]}
    if "user" in kinds.values() or not {"none", "qpmr_ffhc"} <= set(kinds):
        raise PublishedMismatch("--publish takes the built-in policies only (with none and "
                                "qpmr_ffhc); drop --user-policy")
    meta = {k: v for k, v in meta.items() if k != "wall_s"}
    doc = {"meta": meta, "overall": result["overall"], "records": result["records"],
           "per_seed": per_seed, "regenerate": REGENERATE}
    target = Path(path) if path is not None else published_path(meta["suite_version"])
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(target.name + ".tmp")
    tmp.write_text(json.dumps(doc, sort_keys=True, separators=(",", ":")) + "\n")
    tmp.replace(target)
    return target


def load_published(path: str | Path | None = None) -> dict[str, Any]:
    """The published table (default: the package's).

    Raises:
        PublishedMismatch: no such file (the message gives :data:`REGENERATE`).
    """
    p = Path(path) if path is not None else published_path()
    if not p.is_file():
        raise PublishedMismatch(f"no published table at {p}; generate it with: {REGENERATE}")
    return json.loads(p.read_text())


def check_meta(pub: dict[str, Any], env_id: str) -> list[str]:
    """Refuse a table of another env id or suite; the notes to print (package version).

    Raises:
        PublishedMismatch: env id or suite version differ.
    """
    meta = pub["meta"]
    bad = [f"{k} {meta.get(k)!r} (this installation: {v!r})"
           for k, v in (("env_id", env_id), ("suite_version", SUITE_VERSION))
           if meta.get(k) != v]
    if bad:
        raise PublishedMismatch("the published table is for " + ", ".join(bad) + "; run the "
                                "full leaderboard instead (ieds-gym leaderboard --user-policy "
                                "...), or regenerate the table: " + REGENERATE)
    notes = []
    if meta.get("package_version") != __version__:
        notes.append(f"note: the published table was made with ieds-gym "
                     f"{meta.get('package_version')}, this is {__version__}")
    return notes


def check_physics(pub: dict[str, Any], entries: Sequence[SuiteEntry], env_id: str) -> None:
    """No compensation on the first published seed of every entry must reproduce the table.

    Raises:
        PublishedMismatch: a Te p-p differs by more than :data:`PHYSICS_RTOL` (the physics
            changed since the table was made).
    """
    seed = pub["meta"]["seeds"][0]
    none = PolicySpec("none", ZeroPolicy, kind="reference")
    for e in entries:
        row = evaluate_entry(none, e, [seed], env_id)[0]
        ref = next(r for r in pub["per_seed"][e.name]["none"] if r["seed"] == seed)
        now, then = row.get("Te_pp", math.nan), ref.get("Te_pp", math.nan)
        if not math.isclose(now, then, rel_tol=PHYSICS_RTOL):
            raise PublishedMismatch(
                f"the environment's physics differ from the published table's: no "
                f"compensation on {e.name}, seed {seed}, gives Te p-p = {now:.9g} N·m, the "
                f"table {then:.9g} N·m ({now / then - 1:+.2e} relative, allowed "
                f"{PHYSICS_RTOL:g}); regenerate it ({REGENERATE}) or run the full "
                "leaderboard without --against-published")


def published_specs(pub: dict[str, Any]) -> list[PolicySpec]:
    """Stand-ins for the published policies (their rows are taken, never run)."""
    def never() -> Any:
        raise RuntimeError("a published policy is not run again")

    return [PolicySpec(o["policy"], never, kind=o["kind"], source=o.get("source", ""),
                       spec=o.get("spec", ""), hash=o.get("hash", ""),
                       trained_on=o.get("trained_on", ""))
            for o in pub["overall"]]


def best_classical(pub: dict[str, Any]) -> str | None:
    """The classical policy with the highest published score (None without one; the rule of
    :func:`ieds_gym.evaluation.report.best_classical`).
    """
    return report.best_classical(pub["overall"])
