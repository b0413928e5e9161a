"""Atomic output files and the SHA256SUMS manifest (ieds_gym._io)."""

from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess

import numpy as np
import pytest

from ieds_gym import _io


def _no_temporaries(d) -> bool:
    return not [p for p in d.rglob("*") if ".tmp" in p.name]


def test_writes_have_the_content_and_usual_permissions(tmp_path):
    _io.write_text(tmp_path / "a.md", "é\n")
    assert (tmp_path / "a.md").read_text(encoding="utf-8") == "é\n"
    _io.write_json(tmp_path / "sub" / "b.json", {"x": [1.5, None]}, indent=1, newline=True)
    assert json.loads((tmp_path / "sub" / "b.json").read_text()) == {"x": [1.5, None]}
    _io.save_npz(tmp_path / "c.npz", compressed=True, a=np.arange(3.0))
    with np.load(tmp_path / "c.npz", allow_pickle=False) as z:
        np.testing.assert_array_equal(z["a"], [0.0, 1.0, 2.0])
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "a.md").stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0o600
    assert _no_temporaries(tmp_path)


def test_figure_is_a_png(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1])
    _io.save_figure(fig, tmp_path / "f.png", dpi=50)
    plt.close(fig)
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_exception_mid_write_leaves_the_previous_file_intact(tmp_path):
    p = tmp_path / "leaderboard.json"
    _io.write_json(p, {"old": 1})
    before = p.read_bytes()
    with pytest.raises(RuntimeError, match="crash"):
        with _io.atomic_open(p) as f:
            f.write(b'{"new": ')  # half a JSON document
            raise RuntimeError("crash")
    assert p.read_bytes() == before
    with pytest.raises(TypeError, match="not JSON serializable"):
        _io.write_json(p, {"x": object()})  # fails while serialising, before touching p
    assert p.read_bytes() == before
    assert _no_temporaries(tmp_path)


def test_interrupted_npz_leaves_the_previous_file_intact(tmp_path):
    class Boom:
        def __array__(self, dtype=None, copy=None):
            raise KeyboardInterrupt  # Ctrl-C while numpy writes the second array

    p = tmp_path / "signals.npz"
    _io.save_npz(p, a=np.ones(4))
    before = p.read_bytes()
    with pytest.raises(KeyboardInterrupt):
        _io.save_npz(p, a=np.zeros(10_000), b=Boom())
    assert p.read_bytes() == before
    assert _no_temporaries(tmp_path)


class FullDisk:
    """A file object that accepts ``room`` bytes, then fails like a full disk."""

    def __init__(self, path, room: int):
        self.f = open(path, "wb")  # noqa: SIM115
        self.room = room

    def write(self, data):
        if len(data) > self.room:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.room -= len(data)
        return self.f.write(data)

    def __getattr__(self, name):
        return getattr(self.f, name)


def test_full_disk_leaves_the_previous_file_intact(tmp_path, monkeypatch):
    p = tmp_path / "summary.json"
    _io.write_json(p, {"ok": True})
    before = p.read_bytes()
    monkeypatch.setattr(_io, "_open_for_write", lambda path: FullDisk(path, room=4))
    with pytest.raises(OSError, match="No space left on device"):
        _io.write_json(p, {"much": "x" * 100})
    with pytest.raises(OSError, match="No space left on device"):
        _io.save_npz(tmp_path / "new.npz", a=np.zeros(100))
    assert p.read_bytes() == before
    assert not (tmp_path / "new.npz").exists()
    assert _no_temporaries(tmp_path)


def test_atomic_path_for_writers_that_take_a_file_name(tmp_path):
    """SB3's model.save appends .zip when the suffix is missing: the temporary name keeps it."""
    from stable_baselines3.common.save_util import save_to_zip_file

    target = tmp_path / "final_model.zip"
    with _io.atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".zip" and tmp.name.startswith(".")
        save_to_zip_file(tmp, data={"n": 1})
    assert target.is_file() and _no_temporaries(tmp_path)
    with _io.atomic_path(tmp_path / "signals.npz") as tmp:
        np.savez(tmp, a=np.ones(2))  # numpy too appends .npz to a name without it
    assert (tmp_path / "signals.npz").is_file() and _no_temporaries(tmp_path)


def test_manifest_lists_every_file_and_sha256sum_checks_it(tmp_path):
    (tmp_path / "sub").mkdir()
    _io.write_text(tmp_path / "a.txt", "a")
    _io.write_text(tmp_path / "sub" / "b.txt", "b")
    _io.write_text(tmp_path / "cache" / "row.json", "{}")
    (tmp_path / ".x.json.abc.tmp.json").write_text("left by a SIGKILL")
    m = _io.write_manifest(tmp_path, exclude=["cache"])
    listed = _io.read_manifest(tmp_path)
    assert sorted(listed) == ["a.txt", "sub/b.txt"]
    assert listed["a.txt"] == _io.sha256_file(tmp_path / "a.txt")
    assert _io.verify_manifest(tmp_path, exclude=["cache"]) == []
    if shutil.which("sha256sum"):
        r = subprocess.run(["sha256sum", "-c", m.name], cwd=tmp_path, capture_output=True,
                           text=True, check=False)
        assert r.returncode == 0, r.stdout + r.stderr
    (tmp_path / "a.txt").write_text("changed")
    (tmp_path / "sub" / "b.txt").unlink()
    (tmp_path / "c.txt").write_text("new")
    assert _io.verify_manifest(tmp_path, exclude=["cache"]) == [
        "a.txt: SHA-256 differs from SHA256SUMS", "sub/b.txt: listed in SHA256SUMS but missing",
        "c.txt: present but not listed in SHA256SUMS"]
    (tmp_path / "SHA256SUMS").write_text("nonsense\n")
    with pytest.raises(ValueError, match=r"line 1: expected '<sha256>  <path>'"):
        _io.read_manifest(tmp_path)
