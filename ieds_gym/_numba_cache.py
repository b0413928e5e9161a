"""Keep numba's on-disk cache of this project consistent with the kernel sources.

numba's ``cache=True`` invalidates a cached function only when its *own* source file changes,
not when a kernel it calls in another file does: after editing ``physics/motor.py`` a cached
``integrate.run_lane`` would silently keep the old motor model. The kernels of this package (and
of ``baselines`` beside it, whose kernels call ours) are therefore cached in a directory keyed by
a hash of every one of their sources, so any edit compiles afresh.

Only our own files are redirected: a cache locator placed first in numba's list claims the
functions defined under these folders and declines every other, which numba then places as
usual (numba's process-wide ``CACHE_DIR`` is left alone, so a user's own caches do not move).
An explicit ``NUMBA_CACHE_DIR`` wins for our kernels too; ``IEDS_GYM_NUMBA_CACHE=off`` turns the
keyed cache off.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from functools import cache
from pathlib import Path

KEEP = 6  # cache directories of recent source versions kept
ROOTS: tuple[Path, ...] = tuple(
    p for p in (Path(__file__).resolve().parent, Path(__file__).resolve().parent.parent
                / "baselines") if p.is_dir())


def _source_hash() -> str:
    h = hashlib.sha256()
    for root in ROOTS:
        for f in sorted(root.rglob("*.py")):
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


@cache
def cache_dir() -> Path | None:
    """The keyed cache directory (created, older ones pruned); None when it cannot be used."""
    cache_root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    path = cache_root / "ieds-gym" / f"numba-{_source_hash()}"
    try:
        path.mkdir(parents=True, exist_ok=True)
        os.utime(path)
        old = sorted(path.parent.glob("numba-*"), key=lambda d: d.stat().st_mtime)[:-KEEP]
        for d in old:  # caches of earlier sources
            shutil.rmtree(d, ignore_errors=True)
    except OSError:
        return None  # read-only home: numba's own locators place the cache
    return path


def _owned(py_file: str) -> bool:
    p = Path(py_file).resolve()
    return any(p.is_relative_to(root) for root in ROOTS)


def configure_numba_cache() -> None:
    """Put the keyed-cache locator first in numba's list (idempotent)."""
    if os.environ.get("IEDS_GYM_NUMBA_CACHE", "").lower() == "off":
        return
    from numba.core import caching
    from numba.core import config as numba_config

    class KeyedCacheLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
        """numba cache locator for this project's kernels: the keyed directory."""

        def __init__(self, py_func, py_file):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            root = cache_dir()
            assert root is not None  # from_function declined otherwise
            self._cache_path = str(root / self.get_suitable_cache_subpath(py_file))

        def get_cache_path(self):
            return self._cache_path

        @classmethod
        def from_function(cls, py_func, py_file):
            if getattr(numba_config, "CACHE_DIR", "") or not _owned(py_file) \
                    or cache_dir() is None:
                return None  # not ours, or the user chose a directory: numba decides
            return super().from_function(py_func, py_file)

    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    assert impl is not None, "numba.core.caching has neither CacheImpl nor _CacheImpl"
    classes = impl._locator_classes
    if not any(c.__name__ == "KeyedCacheLocator" for c in classes):
        classes.insert(0, KeyedCacheLocator)
