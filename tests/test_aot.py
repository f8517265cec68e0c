"""Exported programs (ptool_jax._aot): stored once, loaded in later processes, same results."""

from __future__ import annotations

import os
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ptool_jax as pt
from ptool_jax import _aot


@partial(jax.jit, static_argnames=("n",))
def _program(scale: jax.Array, keys: jax.Array, n: int):
    """A small program with the features the fit's has: PRNG keys in, SQs and a NamedTuple out."""
    b = len(scale)
    z = jnp.zeros((b, 3))
    sqs = pt.Superquadric(scale=jnp.abs(scale) + 0.01, shape=jnp.tile(jnp.array([0.5, 1.0]), (b, 1)), euler_zyz=z,
                          centre=z, taper=z[:, :2], bend=z[:, 0], kind=jnp.zeros(b, jnp.int32))
    pts = jax.vmap(lambda s, k: pt.sample_surface(s, k, n).points)(sqs, keys)
    return pt.FitResult(sq=sqs, fit_score=pts.mean((1, 2)), sub_sqs=sqs, sub_scores=pts[:, :4, 0],
                        subfit=jnp.zeros(len(scale), jnp.int32), n_points=jnp.full(len(scale), n))


def _args(b=2):
    return (jnp.asarray(np.random.default_rng(0).uniform(0.02, 0.1, (b, 3))),
            jax.random.split(jax.random.key(3), b))


@pytest.fixture
def store(tmp_path, monkeypatch):
    """An empty export folder, and this process's loaded programs forgotten afterwards."""
    monkeypatch.setattr(_aot, "_state", {"dir": None})
    monkeypatch.setattr(_aot, "_programs", {})
    _aot.enable(tmp_path)
    if _aot._state["dir"] is None:
        pytest.skip("flatbuffers not installed")
    return tmp_path


def _leaves_equal(a, b):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for x, y in zip(la, lb):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_exported_program_is_stored_then_loaded_without_tracing(store, monkeypatch):
    call = _aot.exported(_program, static_argnames=("n",))
    want = _program(*_args(), n=64)
    got = call(*_args(), n=64)
    _leaves_equal(got, want)
    assert isinstance(got, pt.FitResult) and isinstance(got.sq, pt.Superquadric)
    files = list(store.glob("*/*.jax"))
    assert len(files) == 1 and files[0].name.endswith(".jax") and "._program-" in files[0].name

    # a "fresh process": nothing loaded; the file must be used, not a new export
    monkeypatch.setattr(_aot, "_programs", {})

    def no_export(*a, **k):
        raise AssertionError("exported again although the stored program was valid")

    monkeypatch.setattr(jax.export, "export", no_export)
    again = _aot.exported(_program, static_argnames=("n",))(*_args(), n=64)
    _leaves_equal(again, want)


def test_new_static_arguments_or_shapes_get_their_own_program(store):
    call = _aot.exported(_program, static_argnames=("n",))
    call(*_args(2), n=64)
    call(*_args(2), n=64)
    assert len(list(store.glob("*/*.jax"))) == 1
    out = call(*_args(2), n=32)
    assert out.sub_scores.shape == (2, 4)
    _leaves_equal(call(*_args(3), n=64), _program(*_args(3), n=64))
    assert len(list(store.glob("*/*.jax"))) == 3


def test_a_broken_file_is_exported_again(store, monkeypatch):
    call = _aot.exported(_program, static_argnames=("n",))
    call(*_args(), n=16)
    (path,) = store.glob("*/*.jax")
    path.write_bytes(b"not a program")
    monkeypatch.setattr(_aot, "_programs", {})
    _leaves_equal(_aot.exported(_program, static_argnames=("n",))(*_args(), n=16), _program(*_args(), n=16))
    assert path.read_bytes() != b"not a program"


def test_disabled_is_plain_jit(monkeypatch, tmp_path):
    monkeypatch.setattr(_aot, "_state", {"dir": None})
    call = _aot.exported(_program, static_argnames=("n",))
    _leaves_equal(call(*_args(), n=16), _program(*_args(), n=16))
    assert not list(tmp_path.iterdir())


def test_debugging_without_jit_runs_the_python_code(store):
    """Under ``jax.disable_jit()`` the function runs op by op, as it would without the store."""
    call = _aot.exported(_program, static_argnames=("n",))
    with jax.disable_jit():
        call(*_args(), n=16)
    assert not list(store.glob("*/*.jax"))


def test_the_key_follows_the_source(monkeypatch):
    """Editing a file of any of the packages changes the key (a stale program is never loaded)."""
    from pathlib import Path

    k = _aot._file_key("f", (), ())
    assert k == _aot._file_key("f", (), ()) != _aot._file_key("g", (), ())
    for edited in ("_fit.py", "_candidates.py"):  # ptool_jax's and project's sources both count
        real = Path.read_bytes
        monkeypatch.setattr(Path, "read_bytes", lambda self: real(self) + (b"#" if self.name == edited else b""))
        _aot._source_digest.cache_clear()
        try:
            assert _aot._file_key("f", (), ()) != k, edited
        finally:
            monkeypatch.undo()
            _aot._source_digest.cache_clear()
    assert _aot._file_key("f", (), ()) == k


def test_old_source_versions_are_pruned(tmp_path):
    for i in range(5):
        (tmp_path / f"v{i}").mkdir()
        (tmp_path / f"v{i}" / "p.jax").write_bytes(b"x")
        os.utime(tmp_path / f"v{i}", (i, i))
    current = tmp_path / "new"
    current.mkdir()
    _aot._prune(tmp_path, current)
    assert sorted(d.name for d in tmp_path.iterdir()) == sorted(["new"] + [f"v{i}" for i in range(5 - (_aot.KEEP_VERSIONS - 1), 5)])
