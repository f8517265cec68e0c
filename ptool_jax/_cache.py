"""The persistent JAX compilation cache shared by the command line and the simulators."""

from __future__ import annotations

import os

__all__ = ["enable_compile_cache"]


def enable_compile_cache() -> None:
    """Persist JAX compilations in ``$XDG_CACHE_HOME/ptool/jax`` (default ``~/.cache/ptool/jax``).

    ``PTOOL_NO_CACHE=1`` turns it off. Compilations taking under a second are not stored.
    """
    if os.environ.get("PTOOL_NO_CACHE"):
        return
    import jax

    path = os.path.join(os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "ptool", "jax")
    try:
        os.makedirs(path, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    except (OSError, AttributeError):
        pass
