"""Programs traced once and loaded from disk in later processes (``jax.export``).

A fresh process pays, for every big jitted program, its trace and lowering to StableHLO
(about 8 s for one fit program on this 2-core machine) even when the persistent
compilation cache (:mod:`._cache`) then hands it the compiled code. :func:`exported` wraps
a ``jax.jit`` function so that, while the cache is on, its lowered program is serialised
to ``$XDG_CACHE_HOME/ptool/export/<source version>`` the first time and deserialised after
that (a few ms; the :data:`KEEP_VERSIONS` newest versions are kept):
a fit's first call in a fresh process with a warm cache took 2.5 s instead of 10.5 s,
with bitwise the same results.

The file name hashes the program's name, its static arguments, the shapes and dtypes of
its array arguments, the JAX version and the source of all four packages (:data:`PACKAGES`),
so editing the code, upgrading JAX or calling with new shapes exports anew. An unreadable
file is exported again. Only for programs that are not differentiated: an exported
function has no JVP/VJP rule unless exported with one.

A stored program is the code as it is on disk: a module constant changed at run time (a
monkeypatch, an environment variable read while tracing) does not reach it. Experiments
that do that run with ``PTOOL_NO_CACHE=1``.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import threading
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable

import jax

__all__ = ["enable", "exported"]

_state: dict[str, Any] = {"dir": None}
_programs: dict[str, Callable] = {}  # file key -> jitted call of the exported program
_locks: dict[str, threading.Lock] = {}
_locks_guard = threading.Lock()


def enable(path: str | os.PathLike) -> None:
    """Store and load exported programs under ``path`` (called by ``enable_compile_cache``);
    a no-op without ``flatbuffers`` (jax.export's serialisation needs it)."""
    try:
        import flatbuffers  # noqa: F401
    except ImportError:
        return
    _state["dir"] = Path(path)


#: The packages whose source a program may run (a program of ``project`` calls ``ptool_jax``).
PACKAGES = ("ptool_jax", "project", "train", "sims_mjx")


@lru_cache(maxsize=None)
def _source_digest() -> str:
    """sha256 of every ``.py`` file of :data:`PACKAGES` (names and contents)."""
    h = hashlib.sha256()
    for name in PACKAGES:
        spec = importlib.util.find_spec(name)
        for root in (spec.submodule_search_locations or []) if spec else []:
            for f in sorted(Path(root).rglob("*.py")):
                h.update(f"{name}/{f.relative_to(root)}".encode())
                h.update(f.read_bytes())
    return h.hexdigest()


def _file_key(name: str, static: tuple, specs: tuple) -> str:
    h = hashlib.sha256()
    x64 = str(jax.config.jax_enable_x64)
    for part in (name, repr(static), repr(specs), jax.__version__, x64, _source_digest()):
        h.update(part.encode())
        h.update(b"\0")
    return f"{name}-{h.hexdigest()[:32]}"


#: Folders of stored programs kept, one per version of the source (the newest ones).
KEEP_VERSIONS = 3


def _prune(root: Path, current: Path) -> None:
    """Remove all but the :data:`KEEP_VERSIONS` newest source-version folders under ``root``."""
    import shutil

    try:
        dirs = sorted((d for d in root.iterdir() if d.is_dir() and d != current), key=lambda d: d.stat().st_mtime)
        for d in dirs[: max(0, len(dirs) - (KEEP_VERSIONS - 1))]:
            shutil.rmtree(d, ignore_errors=True)
    except OSError:
        pass


def _load_or_export(path: Path, jitted: Callable, static: dict, specs: tuple) -> Callable:
    from jax import export

    exp = None
    if path.is_file():
        try:
            exp = export.deserialize(bytearray(path.read_bytes()))
        except Exception:  # noqa: BLE001 - a stale or broken file is exported again
            exp = None
    if exp is None:
        exp = export.export(jitted)(*specs, **static)
        try:
            if not path.parent.is_dir():
                path.parent.mkdir(parents=True, exist_ok=True)
                _prune(path.parent.parent, path.parent)
            tmp = path.with_suffix(f".tmp{os.getpid()}.{threading.get_ident()}")
            tmp.write_bytes(exp.serialize())
            os.replace(tmp, path)
        except OSError:
            pass  # a read-only cache: this process still uses the exported program
    return jax.jit(exp.call)


def exported(jitted: Callable, static_argnames: tuple[str, ...] = ()) -> Callable:
    """``jitted`` (a ``jax.jit`` function whose static arguments, if any, are passed by the
    keywords ``static_argnames``), loaded from or exported to disk while :func:`enable` is on.

    Positional arguments must be arrays or pytrees of arrays; the call returns what
    ``jitted`` returns (pytree types in and out must be registered for ``jax.export``
    serialisation, as ``Superquadric`` and ``FitResult`` are).
    """
    short = getattr(jitted, "__name__", "program")
    name = f"{jitted.__module__}.{short}"  # the file name's prefix

    loaded: list[Callable] = []  # this wrapper's programs (for _cache_size)

    def call(*args, **static):
        root = _state["dir"]
        if root is None or jax.config.jax_disable_jit:  # off, or debugging op by op
            return jitted(*args, **static)
        if set(static) - set(static_argnames):
            raise TypeError(f"{name}: keyword arguments other than {static_argnames}: {sorted(static)}")
        leaves = jax.tree.leaves(args)
        if not all(hasattr(a, "shape") and hasattr(a, "dtype") for a in leaves):
            return jitted(*args, **static)  # e.g. a static argument passed by position
        specs = jax.tree.map(lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype), args)
        static_items = tuple(sorted((k, static[k]) for k in static_argnames if k in static))
        key = _file_key(name, static_items, specs)
        program = _programs.get(key)
        if program is None:
            with _locks_guard:
                lock = _locks.setdefault(key, threading.Lock())
            with lock:  # concurrent first calls (one per core) export once
                program = _programs.get(key)
                if program is None:
                    path = root / _source_digest()[:16] / f"{key}.jax"
                    program = _load_or_export(path, jitted, dict(static_items), specs)
                    _programs[key] = program
                    loaded.append(program)
        return program(*args)

    call.__name__ = short
    call.__doc__ = jitted.__doc__
    call.__wrapped__ = jitted
    # compiled variants in this process, as jax.jit's own _cache_size (tests check for recompiles)
    call._cache_size = lambda: jitted._cache_size() + len(loaded) + sum(p._cache_size() for p in loaded)
    return call
