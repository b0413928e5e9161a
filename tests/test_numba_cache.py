"""The keyed numba cache: our kernels in a directory keyed by their sources, nothing else moved."""

from __future__ import annotations

import os

import numba
import numpy as np
from numba.core import caching

import ieds_gym  # noqa: F401  (installs the locator)
from ieds_gym import _numba_cache
from ieds_gym.physics import integrate


def _locator(func):
    return func._cache._impl.locator  # the dispatcher's own cache (cache=True)


def test_our_kernels_use_the_keyed_directory_and_other_code_is_left_alone(tmp_path):
    if os.environ.get("NUMBA_CACHE_DIR"):
        # the user chose a directory: it wins for our kernels too, and is left as it was
        assert numba.config.CACHE_DIR == os.environ["NUMBA_CACHE_DIR"]
        assert type(_locator(integrate.step_period)).__name__ != "KeyedCacheLocator"
        return
    assert not numba.config.CACHE_DIR  # the process-wide setting is untouched
    keyed = _numba_cache.cache_dir()
    assert keyed is not None and keyed.name.startswith("numba-")
    ours = _locator(integrate.step_period)
    assert type(ours).__name__ == "KeyedCacheLocator"
    assert ours.get_cache_path().startswith(str(keyed))
    user_file = tmp_path / "user_kernels.py"
    user_file.write_text("import numba\n\n@numba.njit(cache=True)\ndef twice(x):\n"
                         "    return 2 * x\n")
    ns: dict = {}
    exec(compile(user_file.read_text(), str(user_file), "exec"), ns)
    theirs = _locator(ns["twice"])
    assert type(theirs).__name__ != "KeyedCacheLocator"
    assert not theirs.get_cache_path().startswith(str(keyed.parent))
    assert ns["twice"](np.float64(2.0)) == 4.0


def test_locator_is_installed_once():
    before = list((getattr(caching, "CacheImpl", None) or caching._CacheImpl)._locator_classes)
    _numba_cache.configure_numba_cache()
    after = (getattr(caching, "CacheImpl", None) or caching._CacheImpl)._locator_classes
    assert after == before
