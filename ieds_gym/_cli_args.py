"""argparse ``type=`` functions for the command line's numbers.

Each checks its value when the arguments are parsed, before any work starts, so a bad number
ends in argparse's standard error (``usage: ...``, ``PROG: error: argument --seeds: ...``) with
exit status 2, never in a traceback from deep inside a run. The messages name the allowed
range.
"""

from __future__ import annotations

import argparse
import math

__all__ = ["seed", "positive_int", "non_negative_int", "finite_float", "positive_float"]

#: Gymnasium and numpy accept seeds as non-negative integers; the leaderboard's are below 2**32.
MAX_SEED = 2**32 - 1


def _int(text: str, what: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid {what} value: {text!r} (an integer)") \
            from None


def _float(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid {what} value: {text!r} (a number)") \
            from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"invalid {what} value: {text!r} (a finite number)")
    return v


def seed(text: str) -> int:
    """A seed: an integer in [0, 2**32 - 1]."""
    v = _int(text, "seed")
    if not 0 <= v <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"invalid seed value: {text!r} (an integer in "
                                         f"[0, {MAX_SEED}])")
    return v


def positive_int(text: str) -> int:
    """A count: an integer >= 1."""
    v = _int(text, "count")
    if v < 1:
        raise argparse.ArgumentTypeError(f"invalid count value: {text!r} (an integer >= 1)")
    return v


def non_negative_int(text: str) -> int:
    """An integer >= 0."""
    v = _int(text, "non-negative integer")
    if v < 0:
        raise argparse.ArgumentTypeError(f"invalid value: {text!r} (an integer >= 0)")
    return v


def finite_float(text: str) -> float:
    """A finite number (the physical range is checked by the parameter it sets)."""
    return _float(text, "number")


def positive_float(text: str) -> float:
    """A duration or step: a finite number > 0."""
    v = _float(text, "positive number")
    if not v > 0:
        raise argparse.ArgumentTypeError(f"invalid positive number value: {text!r} (a finite "
                                         "number > 0)")
    return v
