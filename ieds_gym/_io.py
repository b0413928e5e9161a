"""Atomic output files and the per-directory manifest of what a directory holds.

Every file ieds-gym writes (JSON, Markdown, NPZ, PNG, model archives) goes through
:func:`atomic_path`: the writer fills a temporary file in the destination's own directory, which
is flushed, ``fsync``-ed and moved over the destination with :func:`os.replace` (atomic on
POSIX and Windows within one file system). A crash, a full disk or an exception mid-write
leaves the previous file as it was, never a truncated one that looks valid; the temporary file
is removed on an exception (after a ``SIGKILL`` a hidden ``.<name>.*.tmp<suffix>`` may remain;
it is ignored by the manifest and overwritten by nothing).

:func:`write_manifest` writes ``SHA256SUMS`` in a directory: one line
``<sha256>  <relative path>`` per file it holds (sub-directories included, sorted), the
format of coreutils' ``sha256sum``, so ``cd DIR && sha256sum -c SHA256SUMS`` checks it without
ieds-gym; :func:`verify_manifest` does the same in Python.

This is a leaf module: the standard library only (numpy and matplotlib are imported inside the
functions that take their objects).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

__all__ = ["MANIFEST", "PICKLE_SUFFIXES", "atomic_open", "atomic_path", "read_manifest",
           "save_figure", "save_npz", "sha256_file", "untrusted_message", "verify_manifest",
           "write_bytes", "write_json", "write_manifest", "write_text"]

#: File name of the manifest written into every output directory.
MANIFEST = "SHA256SUMS"
_TMP_MARK = ".tmp"
_UMASK = os.umask(0o022)  # read the process umask (the only way), then put it back
os.umask(_UMASK)


def _open_for_write(path: Path) -> IO[bytes]:
    """The one place a temporary output file is opened (tests replace it to simulate a full
    disk).
    """
    return open(path, "wb")  # noqa: SIM115 -- closed by atomic_open


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # e.g. Windows: directories cannot be opened; the rename is still atomic
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` for a writer that takes a file name (SB3's
    ``model.save``, ``VecNormalize.save``); on a clean exit it replaces ``path``.

    The temporary name keeps ``path``'s suffix (``.<name>.<random>.tmp<suffix>``), so writers
    that append a missing suffix (numpy, SB3) write exactly there. The parent directory is
    created if needed; the new file gets the usual permissions (0o666 less the umask). On an
    exception the temporary file is removed and ``path`` is untouched.
    """
    dest = Path(path)
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=_TMP_MARK + dest.suffix,
                                    dir=dest.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes it 0o600
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, dest)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(dest.parent)


@contextmanager
def atomic_open(path: str | Path) -> Iterator[IO[bytes]]:
    """A binary file object whose content replaces ``path`` atomically on a clean exit."""
    with atomic_path(path) as tmp:
        f = _open_for_write(tmp)
        try:
            yield f
            f.flush()
            os.fsync(f.fileno())
        finally:
            f.close()


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_open(path) as f:
        f.write(data)
    return Path(path)


def write_text(path: str | Path, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (UTF-8 by default); returns the path."""
    return write_bytes(path, text.encode(encoding))


def write_json(path: str | Path, obj: Any, *, newline: bool = False, **dumps_kwargs: Any
               ) -> Path:
    """``json.dumps(obj, **dumps_kwargs)`` written atomically (plus a final newline if asked).

    The JSON is serialised before the file is touched, so an unserialisable object raises
    with the previous file intact.
    """
    text = json.dumps(obj, **dumps_kwargs)
    return write_text(path, text + ("\n" if newline else ""))


def save_npz(path: str | Path, *, compressed: bool = False, **arrays: Any) -> Path:
    """``numpy.savez[_compressed](path, **arrays)`` written atomically; returns the path."""
    import numpy as np

    with atomic_open(path) as f:
        (np.savez_compressed if compressed else np.savez)(f, **arrays)
    return Path(path)


def save_figure(fig: Any, path: str | Path, **savefig_kwargs: Any) -> Path:
    """``fig.savefig(path, **savefig_kwargs)`` written atomically; the format comes from the
    suffix unless ``format`` is given.
    """
    p = Path(path)
    savefig_kwargs.setdefault("format", p.suffix.lstrip(".") or "png")
    with atomic_open(p) as f:
        fig.savefig(f, **savefig_kwargs)
    return p


# ---------------------------------------------------------------------------- trust ---
#: Model files that may hold pickles (SB3 archives, VecNormalize statistics, raw pickles):
#: loading them can run arbitrary code, so they are refused unless trusted explicitly.
PICKLE_SUFFIXES = (".zip", ".pkl", ".pickle")


def untrusted_message(path: str | Path) -> str:
    """Why a pickle-bearing model file is refused, and the safe route."""
    p = Path(path)
    model = str(p) if p.suffix == ".zip" else "MODEL.zip"
    beside = "" if p.suffix == ".zip" else f" (the SB3 archive {p.name} belongs to)"
    return (f"{p}: {p.suffix} model files (stable-baselines3 archives, VecNormalize pickles) can "
            "run arbitrary code when loaded, so they are refused by default. Safe route: on "
            f"the machine that trained it, run 'ieds-gym export {model} --out DIR'{beside} and "
            "pass DIR (plain arrays and JSON, loaded without pickle). If you trust this file, "
            "pass --trust-pickle (trust_pickle=True)")


# ------------------------------------------------------------------------- manifest ---
def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    """The SHA-256 hex digest of a file, read in chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def _is_temporary(p: Path) -> bool:
    return p.name.startswith(".") and _TMP_MARK in p.name


def _listed_files(directory: Path, exclude: Iterable[str]) -> list[Path]:
    skip = set(exclude)
    out = []
    for p in sorted(directory.rglob("*")):
        rel = p.relative_to(directory)
        if not p.is_file() or p.is_symlink() or rel.as_posix() == MANIFEST:
            continue
        if rel.parts[0] in skip or any(_is_temporary(Path(part)) for part in rel.parts):
            continue
        out.append(p)
    return out


def write_manifest(directory: str | Path, exclude: Iterable[str] = ()) -> Path:
    """Write ``directory/SHA256SUMS``: the SHA-256 and relative path of every file below
    ``directory`` (sorted; the manifest itself, temporary files and the top-level names in
    ``exclude`` left out), in ``sha256sum``'s format. Returns the manifest's path.
    """
    d = Path(directory)
    lines = [f"{sha256_file(p)}  {p.relative_to(d).as_posix()}\n"
             for p in _listed_files(d, exclude)]
    return write_text(d / MANIFEST, "".join(lines))


def read_manifest(directory: str | Path) -> dict[str, str]:
    """``{relative path: sha256}`` from ``directory/SHA256SUMS``.

    :raises FileNotFoundError: there is no manifest.
    :raises ValueError: a line is not ``<64 hex digits>  <path>``.
    """
    path = Path(directory) / MANIFEST
    out: dict[str, str] = {}
    for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        digest, sep, name = line.partition("  ")
        if not sep or len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest):
            raise ValueError(f"{path}, line {i}: expected '<sha256>  <path>', got {line!r}")
        out[name] = digest
    return out


def verify_manifest(directory: str | Path, exclude: Iterable[str] = ()) -> list[str]:
    """Check ``directory`` against its manifest; returns the problems (empty: all match).

    Reports files listed but missing, files whose hash differs, and files present but not
    listed (with the same ``exclude`` as :func:`write_manifest`).
    """
    d = Path(directory)
    listed = read_manifest(d)
    problems = []
    for name, digest in listed.items():
        p = d / name
        if not p.is_file():
            problems.append(f"{name}: listed in {MANIFEST} but missing")
        elif sha256_file(p) != digest:
            problems.append(f"{name}: SHA-256 differs from {MANIFEST}")
    for p in _listed_files(d, exclude):
        name = p.relative_to(d).as_posix()
        if name not in listed:
            problems.append(f"{name}: present but not listed in {MANIFEST}")
    return problems
