"""The frozen, versioned evaluation suite of the leaderboard.

Every policy runs the same entries under the same published seeds. A seed fixes the draws of
the entry's randomisation (mesh phases for the paper scenarios, the whole perturbed drive for
``perturbed``), so confidence intervals cover what a policy cannot know in advance. Any change
to an entry, its seeds or its metric window bumps ``SUITE_VERSION``.

Training seeds: the shipped agents train with seeds 0-999 and monitor training on evaluation
envs seeded 10 000-10 999 (``agents/configs``); leaderboard seeds are ``EVAL_SEEDS``
(20 000 and up), so none of them overlap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..tasks.scenarios import (
    Randomization,
    Scenario,
    condition1,
    condition2,
    operating_point,
    sensor_offset,
)

SUITE_VERSION = "v2"
#: v2 (issue 9): condition2 is the paper's shock (load at the motor output answered by the torque
#: demand; v1's step at the differential is the scenario condition2_differential); the held-out
#: points span the field-weakening region (v1: 600/1500/2500 rpm x 5/15/25 N·m); every entry's
#: mesh and bearing forces follow the corrected force directions (one frame rotation, coast flank).
#: Published evaluation seeds (disjoint from training seeds and training-time evaluation seeds).
EVAL_SEEDS: tuple[int, ...] = tuple(range(20_000, 20_010))
QUICK_SEEDS: tuple[int, ...] = EVAL_SEEDS[:3]
TRAINING_SEED_RANGE = (0, 999)
TRAINING_EVAL_SEED_RANGE = (10_000, 10_999)

#: Nuisance randomisation of the paper scenarios: the mesh phases (not given by the paper).
NUISANCE = Randomization(ranges={"stage1.phase": (-math.pi, math.pi),
                                 "stage2.phase": (-math.pi, math.pi)})
#: Held-out operating points: speeds x motor torques away from Condition 1 (1000 rpm, 10 N·m),
#: inside the drive's envelope; 4000 rpm at 15 and 30 N·m runs in field weakening.
HELDOUT_SPEEDS_RPM = (600.0, 2500.0, 4000.0)
HELDOUT_TORQUES_NM = (5.0, 15.0, 30.0)
#: The held-out point of the quick suite.
QUICK_HELDOUT = (2500.0, 15.0)


@dataclass(frozen=True)
class SuiteEntry:
    """One evaluation case.

    Attributes:
        name: identifier used in the tables.
        scenario: the drive, operating point and load profile.
        randomization: what a seed draws (uniform ranges of dotted parameters).
        episode_duration: agent-visible time, s (after the env's 0.2 s equilibrium pre-roll).
        metric_start: metrics start this long into the episode, s (the classical controllers
            converge within 0.3 s; whole electrical periods from there to ``metric_end``).
        metric_end: end of the metric window into the episode, s (None: the episode's end).
        group: "paper", "heldout" or "perturbed" (for aggregated scores).
        highpass: measure the harmonic part only (zero-phase high-pass at f_s / 2), for
            transients whose load change would otherwise dominate peak-to-peak values.
    """

    name: str
    scenario: Scenario
    randomization: Randomization
    episode_duration: float = 0.8
    metric_start: float = 0.3
    metric_end: float | None = None
    group: str = "paper"
    highpass: bool = False


def default_suite(quick: bool = False) -> list[SuiteEntry]:
    """The suite (``SUITE_VERSION``).

    ``quick`` keeps Conditions 1-2, sensor_offset, one held-out point and the perturbed drives
    (for the README's main command and CI-sized checks).
    """
    entries = [
        SuiteEntry("condition1", condition1(), NUISANCE),
        # the shock acts at 0.5-0.6 s of simulation time = 0.3-0.4 s into the episode; the
        # window is its last 80 % (0.52-0.6 s of simulation time), where the motor torque
        # holds 30 N·m: the ripple under the shock load (a high-pass would smear the torque
        # step's edges into the window)
        SuiteEntry("condition2", condition2(), NUISANCE, episode_duration=0.6,
                   metric_start=0.32, metric_end=0.4),
        SuiteEntry("sensor_offset", sensor_offset(), NUISANCE),
    ]
    points = [(s, t) for s in HELDOUT_SPEEDS_RPM for t in HELDOUT_TORQUES_NM]
    if quick:
        points = [QUICK_HELDOUT]
    for s, t in points:
        entries.append(SuiteEntry(f"op_{s:g}rpm_{t:g}Nm", operating_point(s, t), NUISANCE,
                                  group="heldout"))
    entries.append(SuiteEntry("perturbed", condition1().replace(name="perturbed"),
                              Randomization(), group="perturbed"))
    return entries


def get_entries(names: list[str] | None, quick: bool = False) -> list[SuiteEntry]:
    """Entries by name (None: all); unknown names raise a ValueError listing the allowed ones."""
    suite = default_suite(quick=quick)
    if not names:
        return suite
    full = {e.name: e for e in default_suite(quick=False)}
    out = []
    for n in names:
        if n not in full:
            raise ValueError(f"scenario {n!r} is not in suite {SUITE_VERSION}; allowed: "
                             f"{sorted(full)}")
        out.append(full[n])
    return out
