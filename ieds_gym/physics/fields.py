"""The one parameter-field helper: unit, source and allowed range per field, dotted overrides.

Used by the drive parameters (:mod:`ieds_gym.physics.params`), the classical controllers' gains
(``baselines.gains``) and the agents' training configs (``agents.config``):

* :func:`param` declares a dataclass field with its unit, source and :class:`Spec` (range or
  choices) in ``field.metadata``;
* :func:`validate` checks every field of a dataclass instance against its spec (call it from
  ``__post_init__``); errors name the field, the value, the unit and the allowed range;
* :func:`with_overrides` returns a copy of a dataclass of dataclasses with dotted overrides such
  as ``{"inverter.dc_error_a": 1.3}``, through :func:`dataclasses.replace` (so validation runs
  again); unknown names raise, listing the allowed ones.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, TypeVar, cast

T = TypeVar("T")


class ParameterError(ValueError):
    """A parameter is outside its allowed range. The message names field, value and range."""


@dataclass(frozen=True)
class Spec:
    """What a field allows: a numeric range (bounds closed unless ``*_open``) or choices."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[Any, ...] | None = None

    def range_text(self) -> str:
        """The range in interval notation, e.g. ``(0, 1000]`` or ``[1, inf)``."""
        lb = "(" if self.lo_open or self.lo is None else "["
        rb = ")" if self.hi_open or self.hi is None else "]"
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return f"{lb}{lo}, {hi}{rb}"

    def contains(self, x: float) -> bool:
        """Whether the real number ``x`` is finite and inside the range."""
        if not math.isfinite(x):
            return False
        if self.lo is not None and (x < self.lo or (self.lo_open and x == self.lo)):
            return False
        return not (self.hi is not None and (x > self.hi or (self.hi_open and x == self.hi)))


def param(value: Any, unit: str, source: str, lo: float | None = None, hi: float | None = None,
          lo_open: bool = False, hi_open: bool = False,
          choices: tuple[Any, ...] | None = None) -> Any:
    """A dataclass field with its unit, source and allowed range (or choices) in its metadata.

    Args:
        value: the default (a tuple default is stored as is: tuples are immutable).
        unit: SI unit, or ``"-"``.
        source: where the value comes from (a paper table, or "assumed: " and the reason).
        lo: lower bound of a number (or of each element of a tuple); None: unbounded.
        hi: upper bound; None: unbounded.
        lo_open: the lower bound is excluded.
        hi_open: the upper bound is excluded.
        choices: the allowed values of a non-numeric field.
    """
    return field(default=value, metadata={
        "unit": unit, "source": source,
        "spec": Spec(lo, hi, lo_open, hi_open, None if choices is None else tuple(choices))})


def spec_of(f: dataclasses.Field) -> Spec | None:
    """The :class:`Spec` of a field declared with :func:`param` (None for others)."""
    return f.metadata.get("spec")


def _numeric(default: Any) -> bool:
    def num(x: Any) -> bool:
        return isinstance(x, (int, float)) and not isinstance(x, bool)

    return num(default) or (isinstance(default, tuple) and all(num(x) for x in default))


def validate(obj: Any, prefix: str) -> None:
    """Check every :func:`param` field of ``obj`` against its spec.

    A field with choices must hold one of them; a numeric field (a range given, or a number or
    tuple of numbers as default) must hold real, finite numbers inside the range; ``None``
    passes where it is the default. Other fields (strings, nested dataclasses) are not checked.

    Raises:
        ParameterError: naming ``prefix.field``, the value, the unit and what is allowed.
    """
    for f in dataclasses.fields(obj):
        spec = spec_of(f)
        if spec is None:
            continue
        v = getattr(obj, f.name)
        name = f"{prefix}.{f.name}"
        unit = f.metadata.get("unit", "")
        if v is None and f.default is None:
            continue
        if spec.choices is not None:
            if v not in spec.choices:
                raise ParameterError(f"{name} = {v!r}; allowed: {list(spec.choices)}")
            continue
        if spec.lo is None and spec.hi is None and not _numeric(f.default):
            continue
        for x in (v if isinstance(v, tuple) else (v,)):
            if not isinstance(x, (int, float)) or isinstance(x, bool):
                raise ParameterError(f"{name} = {x!r}: must be a real number [{unit}]")
            if not math.isfinite(x):
                raise ParameterError(f"{name} = {x!r}: must be finite [{unit}]")
            if not spec.contains(x):
                raise ParameterError(f"{name} = {x!r} {unit} is outside the allowed range "
                                     f"{spec.range_text()}")


def with_overrides(obj: T, overrides: Mapping[str, Any] | None, what: str = "parameter") -> T:
    """A copy of ``obj`` (a dataclass whose fields are dataclasses) with dotted overrides.

    Args:
        obj: e.g. an ``IEDSParams``.
        overrides: ``{"group.field": value}``; empty or None returns ``obj`` itself.
        what: the noun used in error messages.

    Raises:
        ParameterError: a name without a dot, an unknown group or field (the message lists the
            allowed names), or a value the group's validation refuses.
    """
    if not overrides:
        return obj
    groups: dict[str, dict[str, Any]] = {}
    names = sorted(f.name for f in dataclasses.fields(cast(Any, obj))
                   if dataclasses.is_dataclass(getattr(obj, f.name)))
    for key, value in overrides.items():
        if "." not in key:
            raise ParameterError(f"{what} override {key!r}: use 'group.field' with group one "
                                 f"of {names}")
        g, fname = key.split(".", 1)
        if g not in names:
            raise ParameterError(f"{what} group {g!r} (in {key!r}) is unknown; allowed: {names}")
        allowed = sorted(f.name for f in dataclasses.fields(getattr(obj, g)))
        if fname not in allowed:
            raise ParameterError(f"{what} {key!r} is unknown; fields of {g!r}: {allowed}")
        groups.setdefault(g, {})[fname] = value
    new = {g: dataclasses.replace(getattr(obj, g), **kv) for g, kv in groups.items()}
    return dataclasses.replace(cast(Any, obj), **new)


__all__ = ["ParameterError", "Spec", "param", "spec_of", "validate", "with_overrides"]
