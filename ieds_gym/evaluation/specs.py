"""Policy specs as a user types them: ``NAME=SPEC`` with SPEC a module, a file or a model.

Every ``--policy`` and ``--user-policy`` takes one of

* ``module:object`` — imported with the current directory first on the import path (as
  ``python -c`` does), so ``mypkg.ctrl:MyController`` works from the folder holding ``mypkg/``
  without ``PYTHONPATH``;
* ``path/to/file.py:Object`` — the file loaded as a module (its folder on the import path, so
  it can import its neighbours);
* a saved-model path (handed to the registered loaders);

optionally prefixed by ``NAME=`` to set the row's name (default: the object's or the model
folder's name). ``object`` may be dotted (``module:Outer.attr``); it is an object with
``predict``, or a zero-argument class or factory returning one. The spec, its SHA-256 (of the
file that defines the object, or of the model's files) and its kind go into every record.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import re
import sys
import traceback
from pathlib import Path
from types import ModuleType
from typing import Any

from .evaluator import PREDICT_SIGNATURE, PolicyError

#: A row name: letters, digits and ``_ . + -`` (no ``/`` or ``:``, which belong to specs).
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")


def split_name(text: str) -> tuple[str | None, str]:
    """``"NAME=SPEC"`` -> ``(NAME, SPEC)``; a spec without a name -> ``(None, SPEC)``.

    Raises:
        PolicyError: an empty name or spec, or a name with characters other than
            ``A-Z a-z 0-9 _ . + -``.
    """
    head, sep, tail = text.partition("=")
    if not sep or "/" in head or ":" in head or os.sep in head:
        return None, text
    if not head or not tail:
        raise PolicyError(f"policy spec {text!r}: expected NAME=SPEC with both parts, e.g. "
                          "my_ctrl=mypkg.ctrl:MyController")
    if not NAME_RE.fullmatch(head):
        raise PolicyError(f"policy name {head!r} in {text!r}: allowed characters are letters, "
                          "digits and _ . + - (starting with a letter or digit)")
    return head, tail


def sha256_path(path: str | Path) -> str:
    """SHA-256 of a file's bytes (``sha256sum FILE``), or of a folder: of its files' relative
    paths and SHA-256s, in sorted order.
    """
    p = Path(path)
    if p.is_file():
        return hashlib.sha256(p.read_bytes()).hexdigest()
    h = hashlib.sha256()
    for f in sorted(q for q in p.rglob("*") if q.is_file() and "__pycache__" not in q.parts):
        h.update(f.relative_to(p).as_posix().encode() + b"\0")
        h.update(hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()


def is_code_spec(ref: str) -> bool:
    """True for ``module:object`` and ``file.py:Object`` (False for a model path)."""
    if Path(ref).exists() and not ref.endswith(".py"):
        return False
    return ":" in ref or ref.endswith(".py")


def _raised(e: BaseException) -> str:
    tb = traceback.extract_tb(e.__traceback__)
    where = f" at {tb[-1].filename}:{tb[-1].lineno}" if tb else ""
    return f"{type(e).__name__}: {e}{where}"


def _load_file(path: Path, ref: str) -> ModuleType:
    if not path.is_file():
        raise PolicyError(f"policy spec {ref!r}: no file {str(path)!r} (relative to the current "
                          f"directory {os.getcwd()})")
    path = path.resolve()
    name = f"_ieds_user_{path.stem}_{hashlib.sha256(str(path).encode()).hexdigest()[:8]}"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise PolicyError(f"policy spec {ref!r}: {str(path)!r} cannot be loaded as Python")
    mod = importlib.util.module_from_spec(spec)
    folder = str(path.parent)
    if folder not in sys.path:
        sys.path.insert(0, folder)  # so that the file can import its neighbours
    sys.modules[name] = mod  # dataclasses and pickling look the module up by name
    try:
        spec.loader.exec_module(mod)
    except Exception as e:
        del sys.modules[name]
        raise PolicyError(f"policy spec {ref!r}: loading {str(path)!r} raised {_raised(e)}") \
            from e
    return mod


def _import_module(mod_name: str, ref: str) -> ModuleType:
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.insert(0, cwd)  # what `python -c` does; console scripts do not
        importlib.invalidate_caches()
    try:
        return importlib.import_module(mod_name)
    except ModuleNotFoundError as e:
        if e.name and mod_name.startswith(e.name):
            raise PolicyError(f"policy spec {ref!r}: no module named {e.name!r} in the current "
                              f"directory ({cwd}) or the installed packages; run the command "
                              "from the folder that holds it, or give the file: "
                              "path/to/file.py:Object") from None
        raise PolicyError(f"policy spec {ref!r}: importing {mod_name!r} raised "
                          f"{_raised(e)}") from e
    except Exception as e:
        raise PolicyError(f"policy spec {ref!r}: importing {mod_name!r} raised "
                          f"{_raised(e)}") from e


def _candidates(mod: ModuleType) -> list[str]:
    return sorted(n for n, v in vars(mod).items() if not n.startswith("_")
                  and callable(getattr(v, "predict", None))
                  and getattr(v, "__module__", mod.__name__) == mod.__name__)


def import_object(ref: str) -> tuple[Any, Path | None]:
    """The object of ``module:object`` or ``file.py:Object`` and the file that defines it.

    Raises:
        PolicyError: the module or file cannot be imported, or has no such object (the
            message lists the objects with a ``predict`` it does have).
    """
    left, sep, attr = ref.rpartition(":")
    if not sep:
        left, attr = ref, ""
    by_file = left.endswith(".py") or "/" in left or os.sep in left
    mod = _load_file(Path(left), ref) if by_file else _import_module(left, ref)
    origin = Path(mod.__file__).resolve() if mod.__file__ else None
    if not attr:
        raise PolicyError(f"policy spec {ref!r}: name the object, {left}:OBJECT; candidates "
                          f"with a predict method: {_candidates(mod) or 'none'}")
    obj: Any = mod
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise PolicyError(f"policy spec {ref!r}: {left!r} has no {attr!r}; candidates "
                              f"with a predict method: {_candidates(mod) or 'none'}")
        obj = getattr(obj, part)
    return obj, origin


def instantiate(obj: Any, name: str) -> Any:
    """An object with ``predict`` from what a spec names: the object itself, or a class or
    zero-argument factory called once.

    Raises:
        PolicyError: the factory needs arguments or raised, or what it returned has no predict.
    """
    if not isinstance(obj, type) and callable(getattr(obj, "predict", None)):
        return obj
    if not callable(obj):
        raise PolicyError(f"policy {name!r}: {obj!r} is neither an object with predict nor a "
                          "class or factory returning one")
    try:
        pol = obj()
    except TypeError as e:
        raise PolicyError(f"policy {name!r}: {getattr(obj, '__name__', obj)!r} must be callable "
                          f"without arguments to build the policy ({e})") from e
    if not callable(getattr(pol, "predict", None)):
        raise PolicyError(f"policy {name!r}: {type(pol).__name__} has no predict method; "
                          f"expected {PREDICT_SIGNATURE}")
    return pol
