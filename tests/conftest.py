"""Shared fixtures: random SQs of every kind, the shared data directory, an in-process CLI runner."""

from __future__ import annotations

import contextlib
import io

import jax
import pytest

import ptool_jax as pt
from ptool_jax._cache import enable_compile_cache

# the persistent compile cache, as the command line uses it: the two xdist workers then
# share a compilation instead of each compiling it (PTOOL_NO_CACHE=1 turns it off)
enable_compile_cache()


random_sq = pt.random_superquadric  # tests draw their shapes from the library's generator


@pytest.fixture(scope="session")
def data_dir():
    d = pt.find_data_dir()
    if d is None:
        pytest.skip("shared data directory not found (../shared/data or PTOOL_DATA)")
    return d


@contextlib.contextmanager
def new_programs():
    """A list that collects one entry per program JAX lowers inside the ``with`` block: every
    program it had not built in this process, whether or not the persistent compile cache
    then holds its compiled code (so an empty list means nothing was traced and compiled)."""
    seen: list[float] = []

    def listener(event, duration, **kwargs):
        if event == "/jax/core/compile/jaxpr_to_mlir_module_duration":
            seen.append(duration)

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield seen
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


def run_cli(argv) -> tuple[int, str, str]:
    """``ptool`` ``main(argv)`` in-process, stdout / stderr captured (usable in module-scoped fixtures)."""
    from ptool_jax.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def assert_one_line_error(rc: int, err: str, *must_contain: str) -> None:
    """A command's bad-input contract: exit code 2 and one ``ptool: error:`` line naming ``must_contain``."""
    assert rc == 2
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("ptool: error: "), err
    for s in must_contain:
        assert s in lines[0], (s, err)
