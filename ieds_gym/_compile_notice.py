"""Say when numba compiles kernels, and how long it took.

The first run of a source version compiles the kernels (about 30 s on a 2-core machine) before
any output; later runs load them from the on-disk cache in well under a second. Without a word
the first run looks hung, and its own timings (``wall = 1.07 s`` of a 34 s command) look wrong.
:func:`install` listens to numba's ``numba:compile`` events, which fire only for a real
compilation (a cache hit fires none): at the first one it prints one line to stderr, and at
exit one line with the compile time in all. Used by the command line; library users can call
it too.
"""

from __future__ import annotations

import atexit
import sys
import time
from typing import Any, TextIO

_state: dict[str, Any] = {"installed": False, "depth": 0, "t0": 0.0, "total": 0.0, "n": 0,
                          "stream": None}


def _write(text: str) -> None:
    stream: TextIO = _state["stream"] or sys.stderr
    try:
        print(text, file=stream, flush=True)
    except (OSError, ValueError):  # a closed stream at exit
        pass


def _report() -> None:
    if _state["n"]:
        _write(f"ieds-gym: compiled {_state['n']} numba kernel(s) in {_state['total']:.1f} s "
               "(first use of this source version; later runs load them from the cache)")


def install(stream: TextIO | None = None) -> None:
    """Print a notice when numba compiles and the compile time at exit (idempotent)."""
    if _state["installed"]:
        return
    from numba.core import event

    class _Listener(event.Listener):
        def on_start(self, ev: Any) -> None:
            if _state["depth"] == 0:
                if _state["n"] == 0:
                    _write("ieds-gym: compiling numba kernels on first use (about 30 s, once "
                           "per source version) ...")
                _state["t0"] = time.perf_counter()
            _state["depth"] += 1

        def on_end(self, ev: Any) -> None:
            _state["depth"] -= 1
            if _state["depth"] == 0:
                _state["total"] += time.perf_counter() - _state["t0"]
                _state["n"] += 1

    event.register("numba:compile", _Listener())
    _state.update(installed=True, stream=stream)
    atexit.register(_report)

