"""Keep numba's on-disk cache consistent with the kernel sources.

numba's ``cache=True`` invalidates a cached function only when its *own* source file changes,
not when a kernel it calls in another file does: after editing ``physics/motor.py`` a cached
``integrate.run_lane`` would silently keep the old motor model. We therefore point numba at a
cache directory keyed by a hash of every kernel source (this package and ``baselines``), so any
edit compiles afresh. Set ``IEDS_GYM_NUMBA_CACHE=off`` to leave numba's configuration alone.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

KEEP = 6  # cache directories of recent source versions kept


def _source_hash() -> str:
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    files = sorted(root.rglob("*.py"))
    base = root.parent / "baselines"
    if base.is_dir():
        files += sorted(base.rglob("*.py"))
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def configure_numba_cache() -> None:
    if os.environ.get("IEDS_GYM_NUMBA_CACHE", "").lower() == "off":
        return
    if os.environ.get("NUMBA_CACHE_DIR"):
        return  # the user chose a directory explicitly
    cache_root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    path = cache_root / "ieds-gym" / f"numba-{_source_hash()}"
    try:
        path.mkdir(parents=True, exist_ok=True)
        os.utime(path)
        old = sorted(path.parent.glob("numba-*"), key=lambda d: d.stat().st_mtime)[:-KEEP]
        for d in old:  # caches of earlier sources
            shutil.rmtree(d, ignore_errors=True)
    except OSError:
        return  # read-only home: fall back to numba's default (beside the sources)
    import numba

    numba.config.CACHE_DIR = str(path)
