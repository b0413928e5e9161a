"""What exists, as tables: env ids, policies, suite entries, scenarios (``ieds-gym list``)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

#: The sections of ``ieds-gym list``, in the order printed without an argument.
SECTIONS: tuple[str, ...] = ("envs", "policies", "entries", "scenarios")
#: Printed only on request (``ieds-gym list observation``): the README's table, in markdown.
EXTRA_SECTIONS: tuple[str, ...] = ("observation",)


def env_rows() -> list[tuple[str, ...]]:
    """(id, reward, what the reward scores) of every registered env id."""
    from .. import ENV_IDS

    what = {"torque_ripple": "electromagnetic torque ripple (true Te about its moving mean)",
            "bearing_force": "dynamic bearing-force fluctuation (z by default)"}
    return [(i, mode, what.get(mode, "")) for i, mode in ENV_IDS.items()]


def policy_rows(specs: Iterable[Any]) -> list[tuple[str, ...]]:
    """(name, kind, source) of PolicySpec-like objects."""
    return [(s.name, s.kind, s.source) for s in specs]


def entry_rows() -> list[tuple[str, ...]]:
    """(name, group, what it runs) of every entry of the frozen suite; quick entries marked."""
    from .suite import default_suite

    quick = {e.name for e in default_suite(quick=True)}
    rows = []
    for e in default_suite():
        sc = e.scenario
        what = sc.description or f"{sc.speed_rpm:g} rpm, {sc.torque_nm:g} N·m steady"
        drawn = sorted(e.randomization.ranges)
        what += f"; per seed: {', '.join(drawn)}" if len(drawn) <= 2 else \
            f"; per seed, the drive: {len(drawn)} parameters ({', '.join(drawn[:3])}, ...)"
        rows.append((e.name, e.group, "yes" if e.name in quick else "", what))
    return rows


def scenario_rows() -> list[tuple[str, ...]]:
    """(name, where it is accepted, description) of the named scenarios."""
    from ..envs.config import RANDOM_TEMPLATE, SCENARIO_NAMES
    from ..tasks.scenarios import SCENARIOS

    rows = [(n, "env, simulate", SCENARIOS[n]().description) for n in SCENARIO_NAMES
            if n in SCENARIOS]
    rows.append(("random", "env", RANDOM_TEMPLATE.description))
    rows.append(("op", "simulate", "any operating point: --speed-rpm N --torque-nm T"))
    return rows


HEADERS: dict[str, tuple[str, ...]] = {
    "envs": ("id", "reward", "scores"),
    "policies": ("name", "kind", "source"),
    "entries": ("name", "group", "quick", "scenario"),
    "scenarios": ("name", "accepted by", "description"),
}


def _g(x: float) -> str:
    return f"{x:g}"


def observation_table() -> str:
    """The observation layout as a markdown table: index, name, unit and scale from
    :mod:`ieds_gym.tasks` (``OBS_NAMES``, ``OBS_UNITS``, ``OBS_SCALES``, ``OBS_LOW/HIGH``),
    the meaning from the env's specification (the ``IEDSEnv`` docstring table, which a test
    keeps equal to the same constants). The README's table is this output.
    """
    from .. import tasks as T
    from ..envs.drive_env import IEDSEnv

    meaning: dict[str, str] = {}
    for ln in (IEDSEnv.__doc__ or "").splitlines():
        cells = [c.strip() for c in ln.strip().strip("|").split("|")]
        if ln.strip().startswith("|") and len(cells) == 7 and cells[1] in T.OBS_NAMES:
            meaning[cells[1]] = cells[6]
    rows = [(str(i), f"`{n}`", T.OBS_UNITS[i], _g(T.OBS_SCALES[i]), _g(T.OBS_LOW[i]),
             _g(T.OBS_HIGH[i]), meaning.get(n, "")) for i, n in enumerate(T.OBS_NAMES)]
    head = ("index", "name", "unit", "scale", "min", "max", "meaning")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)
