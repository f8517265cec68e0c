"""The persistent JAX compilation cache shared by the command line and the simulators."""

from __future__ import annotations

import os

__all__ = ["enable_compile_cache"]


def enable_compile_cache() -> None:
    """Persist JAX compilations in ``$XDG_CACHE_HOME/ptool/jax`` (default ``~/.cache/ptool/jax``).

    ``PTOOL_NO_CACHE=1`` turns it off. Every compilation is stored, the small ones too: a
    projection compiles about 270 programs of ~45 ms each (operations run outside ``jit``),
    12 s in all, in every fresh process when only those over a second were stored (JAX's
    default). ``ptool demo`` in a fresh process with a warm cache: 39.8 and 47.6 s storing
    only those, 30.1 and 35.4 s storing all (alternating runs, 2026-12-17).

    It also stores the big programs' lowered code in ``.../ptool/export`` (:mod:`._aot`),
    so a later process skips their tracing as well.
    """
    if os.environ.get("PTOOL_NO_CACHE"):
        return
    import jax

    path = os.path.join(os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "ptool", "jax")
    try:
        os.makedirs(path, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    except (OSError, AttributeError):
        return
    from . import _aot

    _aot.enable(os.path.join(os.path.dirname(path), "export"))
