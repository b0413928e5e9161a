"""The submitter's path, as a user walks it: commands typed in a shell, from a folder of their own.

Every command runs in a subprocess through the installed ``ieds-gym`` script (or ``python``),
with the working directory a temporary folder that holds the user's module, exactly as the
README's "Submitting a policy" section tells a user to do.
"""

from __future__ import annotations

import hashlib
import os
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import ieds_gym
from ieds_gym import tasks as T
from ieds_gym.evaluation import catalog

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def sh(cmd: str, cwd: Path, env: dict[str, str] | None = None,
       timeout: float = 600) -> subprocess.CompletedProcess[str]:
    """Run ``cmd`` as typed (``ieds-gym`` and ``python`` from this interpreter's venv)."""
    argv = shlex.split(cmd)
    if argv[0] in ("ieds-gym", "python"):
        argv[0] = str(BIN / argv[0]) if argv[0] == "ieds-gym" else sys.executable
    full_env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # as a user has it
    full_env.update(env or {})
    return subprocess.run(argv, cwd=cwd, capture_output=True, text=True, env=full_env,
                          timeout=timeout, check=False)


# --------------------------------------------------------------- licence and citation ---
def test_license_is_mit_as_pyproject_says():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert meta["license"]["text"] == "MIT"
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License\n")
    assert "Permission is hereby granted, free of charge" in text


def test_citation_names_the_project_and_the_paper():
    cff = (ROOT / "CITATION.cff").read_text()
    top = {m.group(1): m.group(2).strip().strip('"') for m in
           re.finditer(r"^([a-z-]+):[ ]*(.*)$", cff, flags=re.M)}
    assert top["cff-version"] == "1.2.0" and top["type"] == "software"
    assert top["version"] == ieds_gym.__version__
    assert top["license"] == "MIT" and top["title"].startswith("ieds-gym")
    ref = cff[cff.index("references:"):]
    assert "type: article" in ref and "doi: 10.3390/act14080386" in ref
    assert "journal: Actuators" in ref and "year: 2025" in ref and "start: 386" in ref
    families = re.findall(r"family-names: (\w+)", ref)
    assert families == ["Cui", "Lu", "Xu", "Zhang", "Zou"]
    assert "\t" not in cff  # YAML forbids tabs in indentation


# -------------------------------------------------------------------- ieds-gym list -----
def test_list_shows_what_exists(tmp_path):
    r = sh("ieds-gym list", tmp_path)
    assert r.returncode == 0, r.stderr
    for section in catalog.SECTIONS:
        assert f"{section}:" in r.stdout
    for env_id in ieds_gym.ENV_IDS:
        assert env_id in r.stdout
    for name in ("none", "qpmr_ffhc", "speed_resonant", "ppo_torque_ripple"):
        assert re.search(rf"^{name}\s", r.stdout, flags=re.M), name
    from ieds_gym.evaluation.suite import default_suite

    for e in default_suite():
        assert re.search(rf"^{e.name}\s", r.stdout, flags=re.M), e.name
    for sc in ("condition1", "condition2", "sensor_offset", "random", "op"):
        assert re.search(rf"^{sc}\s", r.stdout, flags=re.M), sc

    r = sh("ieds-gym list entries", tmp_path)
    assert r.returncode == 0 and "perturbed" in r.stdout and "envs:" not in r.stdout
    r = sh("ieds-gym list bogus", tmp_path)
    assert r.returncode == 2
    assert "invalid choice: 'bogus'" in r.stderr and "'policies'" in r.stderr


# ---------------------------------------------------------- the README observation table -
def _readme_block(marker: str) -> str:
    text = (ROOT / "README.md").read_text()
    start = text.index(f"<!-- {marker} -->")
    end = text.index(f"<!-- /{marker} -->")
    return text[start:end].split("-->", 1)[1].strip()


def test_readme_observation_table_is_generated_from_tasks(tmp_path):
    block = _readme_block("observation table: ieds-gym list observation")
    assert block == catalog.observation_table()
    rows = [[c.strip() for c in ln.strip("|").split("|")] for ln in block.splitlines()[2:]]
    assert [int(r[0]) for r in rows] == list(range(T.N_OBS))
    assert tuple(r[1].strip("`") for r in rows) == T.OBS_NAMES
    assert tuple(r[2] for r in rows) == T.OBS_UNITS
    assert [float(r[3]) for r in rows] == T.OBS_SCALES.tolist()
    assert [float(r[4]) for r in rows] == T.OBS_LOW.tolist()
    assert [float(r[5]) for r in rows] == T.OBS_HIGH.tolist()
    assert all(r[6] for r in rows)  # every element explained
    r = sh("ieds-gym list observation", tmp_path)
    assert r.returncode == 0 and r.stdout.strip() == block


# ------------------------------------------------------------- compile-on-first-use notice -
KERNEL = """
from numba import njit

@njit(cache=True)
def twice(x):
    return 2.0 * x
"""


def test_compile_notice_once_with_its_time_and_silent_from_cache(tmp_path):
    (tmp_path / "userkernel.py").write_text(KERNEL)
    code = ("from ieds_gym._compile_notice import install; install(); "
            "import userkernel; print(userkernel.twice(2.0))")
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "cache"), "PYTHONPATH": str(tmp_path)}
    first = sh(f"python -c {shlex.quote(code)}", tmp_path, env)
    assert first.returncode == 0, first.stderr
    assert first.stdout.strip() == "4.0"
    lines = [ln for ln in first.stderr.splitlines() if ln.startswith("ieds-gym:")]
    assert lines[0].startswith("ieds-gym: compiling numba kernels on first use")
    m = re.fullmatch(r"ieds-gym: compiled 1 numba kernel\(s\) in (\d+\.\d) s \(first use.*",
                     lines[1])
    assert m and 0.0 < float(m.group(1)) < 120
    second = sh(f"python -c {shlex.quote(code)}", tmp_path, env)
    assert second.returncode == 0 and second.stdout.strip() == "4.0"
    assert "ieds-gym:" not in second.stderr  # loaded from the cache: nothing to say


@pytest.mark.slow
def test_first_simulate_says_it_compiles(tmp_path):
    r = sh("ieds-gym simulate --duration 0.3 --no-figures --quiet --out sim", tmp_path,
           {"NUMBA_CACHE_DIR": str(tmp_path / "fresh-cache")})
    assert r.returncode == 0, r.stderr
    assert r.stderr.splitlines()[0].startswith("ieds-gym: compiling numba kernels on first use")
    assert re.search(r"ieds-gym: compiled \d+ numba kernel\(s\) in \d+\.\d s", r.stderr)


# ------------------------------------------------------------------ policy specs -------
USER_MODULE = '''
import numpy as np


class PRipple:
    """Proportional on the measured current ripple (d and q)."""

    def __init__(self, gain=2.0):
        self.gain = gain

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.atleast_2d(observation)
        a = -self.gain * (obs[:, 0:2] - obs[:, 2:4])
        return np.clip(a, -1, 1).astype(np.float32), state


class NoKeywords:
    def predict(self, obs):
        return np.zeros((len(obs), 2), np.float32)
'''


@pytest.fixture()
def user_dir(tmp_path, monkeypatch):
    """A user's folder: ``mypkg/pctrl.py`` and ``ctrl.py``, and the cwd set to it."""
    (tmp_path / "mypkg").mkdir()
    (tmp_path / "mypkg" / "__init__.py").write_text("")
    (tmp_path / "mypkg" / "pctrl.py").write_text(USER_MODULE)
    (tmp_path / "ctrl.py").write_text(USER_MODULE)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    for m in [m for m in sys.modules if m == "mypkg" or m.startswith("mypkg.")]:
        monkeypatch.delitem(sys.modules, m)
    return tmp_path


def test_spec_forms_and_their_errors(user_dir):
    from ieds_gym.evaluation import specs as S
    from ieds_gym.evaluation.evaluator import PolicyError

    assert S.split_name("mine=mypkg.pctrl:PRipple") == ("mine", "mypkg.pctrl:PRipple")
    assert S.split_name("mypkg.pctrl:PRipple") == (None, "mypkg.pctrl:PRipple")
    assert S.split_name("./a=b/ctrl.py:PRipple") == (None, "./a=b/ctrl.py:PRipple")
    with pytest.raises(PolicyError, match="allowed characters"):
        S.split_name("my ctrl=ctrl.py:PRipple")
    obj, origin = S.import_object("mypkg.pctrl:PRipple")  # cwd on the path, no PYTHONPATH
    assert obj.__name__ == "PRipple" and origin == user_dir / "mypkg" / "pctrl.py"
    obj, origin = S.import_object("ctrl.py:PRipple")
    assert obj.__name__ == "PRipple" and origin == user_dir / "ctrl.py"
    assert S.sha256_path(origin) == hashlib.sha256(USER_MODULE.encode()).hexdigest()
    with pytest.raises(PolicyError, match=r"no module named 'nopkg' in the current directory"):
        S.import_object("nopkg.ctrl:X")
    with pytest.raises(PolicyError, match=r"has no 'Nope'; candidates .*\['NoKeywords', "
                                          r"'PRipple'\]"):
        S.import_object("ctrl.py:Nope")
    with pytest.raises(PolicyError, match="name the object, ctrl.py:OBJECT"):
        S.import_object("ctrl.py")
    pol = S.instantiate(S.import_object("ctrl.py:NoKeywords")[0], "nk")
    with pytest.raises(PolicyError, match=r"NoKeywords.predict\(obs\) cannot take .*expected "
                                          r"predict\(self, observation, state=None"):
        S.check_predict(pol, "nk")
    S.check_predict(S.instantiate(S.import_object("ctrl.py:PRipple")[0], "p"), "p")
