"""Two engines behind one call: roll out a batch of compiled models of one task, record the states.

Both engines start every run from ``mj_resetData`` + ``mj_forward`` and apply a fixed
open-loop control schedule ``(B, N_STEPS, nu)``; both return a :class:`Trajectory` of
the state every ``record_every`` steps (row 0 = the initial state, so
``T = n_steps // record_every + 1``).

- ``"mujoco"``: MuJoCo C through ``mujoco.rollout`` on a persistent thread pool (all
  cores), chunked over the batch to bound memory. Models of different size signatures
  would crash the process, so :func:`check_signatures` refuses them first.
- ``"mjx"``: MJX (JAX implementation) in float64: ``mjx.put_model`` of each compiled
  model, the leaves that differ between tools stacked (geometry, inertia, ...), one
  ``jax.vmap`` over the batched model inside one jitted ``lax.scan``; the model is a
  jit *argument*, so JAX's persistent compilation cache (``~/.cache/ptool/jax``) reuses
  the compile across processes for the same task and batch size. Batches above
  :data:`MJX_CHUNK` rollouts run as consecutive calls of that size (the last one padded
  with repeats), because XLA's CPU runtime deadlocked on larger ones (see there).
"""

from __future__ import annotations

import copy
import os
from functools import lru_cache
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from ptool_jax._cache import enable_compile_cache
from ptool_jax._carry import tie

__all__ = ["ENGINES", "Trajectory", "SignatureError", "check_signatures", "rollout_mujoco", "rollout_mjx",
           "run_models", "enable_compile_cache"]

ENGINES = ("mujoco", "mjx")
#: Memory budget (bytes) of one ``mujoco.rollout`` call's outputs; larger batches are chunked.
MAX_ROLLOUT_BYTES = 256 * 2**20
_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
#: Most rollouts per compiled MJX call. On the 2-core CPU (jax 0.10.2), lifting_pancake at
#: 128 and 256 rollouts deadlocked in XLA's CPU runtime within the first 100 steps, every
#: thread idle and the caller waiting on the result (also with
#: ``--xla_cpu_multi_thread_eigen=false`` or ``--xla_cpu_use_xnnpack=false``); each half
#: of the 128 tools ran in ~55 s, and 64 rollouts per call ran as fast per rollout as 256
#: did on hammering (``benchmarks/results/sims_speed.json``).
MJX_CHUNK = 64


class SignatureError(ValueError):
    """Models of one batch differ in size or structure (they cannot share one rollout)."""


class Trajectory(NamedTuple):
    """Recorded states of ``B`` runs, ``T = n_steps // record_every + 1`` records each."""

    qpos: np.ndarray  # (B, T, nq)
    qvel: np.ndarray  # (B, T, nv)
    sensordata: np.ndarray  # (B, T, nsensordata)


def _structure(m: mujoco.MjModel) -> tuple:
    return (m.nq, m.nv, m.nu, m.na, m.nbody, m.njnt, m.ngeom, m.nsensordata, m.neq, m.ntendon, m.nmocap,
            tuple(m.geom_type), tuple(m.jnt_type), tuple(m.geom_contype), tuple(m.geom_conaffinity))


def check_signatures(models: Sequence[mujoco.MjModel]) -> None:
    """Raise :class:`SignatureError` unless all models share sizes, ``MjModel.signature`` and geom types."""
    if not models:
        raise ValueError("no models to simulate")
    s0, k0 = models[0].signature, _structure(models[0])
    for i, m in enumerate(models[1:], 1):
        if m.signature != s0 or _structure(m) != k0:
            raise SignatureError(
                f"model {i} differs in size or structure from model 0 (signature {m.signature} vs {s0}; "
                f"nq/nv/nu/na/nbody/njnt/ngeom/nsensordata... {_structure(m)[:11]} vs {k0[:11]}): "
                "a task's models must not depend on the tool (pad with inert geoms)")


def _initial_state(m: mujoco.MjModel) -> np.ndarray:
    d = mujoco.MjData(m)
    mujoco.mj_resetData(m, d)
    mujoco.mj_forward(m, d)
    s = np.empty(mujoco.mj_stateSize(m, _STATE_SPEC))
    mujoco.mj_getState(m, d, s, _STATE_SPEC)
    return s


def _check_controls(models, controls: np.ndarray, n_steps: int, record_every: int) -> np.ndarray:
    u = np.asarray(controls, dtype=np.float64)
    if u.shape != (len(models), n_steps, models[0].nu):
        raise ValueError(f"controls must have shape (B, n_steps, nu) = {(len(models), n_steps, models[0].nu)}, "
                         f"got {u.shape}")
    if record_every < 1 or n_steps % record_every:
        raise ValueError(f"n_steps ({n_steps}) must be a positive multiple of record_every ({record_every})")
    return u


# ---------------------------------------------------------------------- MuJoCo C


@lru_cache(maxsize=4)
def _pool(nthread: int) -> mj_rollout.Rollout:
    return mj_rollout.Rollout(nthread=nthread)


def rollout_mujoco(models: Sequence[mujoco.MjModel], controls: np.ndarray, n_steps: int, record_every: int = 1,
                   nthread: int | None = None) -> Trajectory:
    """Roll out ``B`` models with MuJoCo C ``mujoco.rollout`` (persistent pool of ``nthread`` threads).

    Args:
      models: ``B`` compiled models of one task (same signature, checked).
      controls: ``(B, n_steps, nu)`` open-loop controls.
      n_steps: steps per run; ``record_every`` divides it.
      nthread: threads (default: all cores).
    """
    models = list(models)
    check_signatures(models)
    u = _check_controls(models, controls, n_steps, record_every)
    m0 = models[0]
    nthread = int(nthread or os.cpu_count() or 1)
    x0 = np.stack([_initial_state(m) for m in models])
    nstate = x0.shape[1]
    per_tool = n_steps * (nstate + m0.nsensordata) * 8
    chunk = int(max(1, min(len(models), MAX_ROLLOUT_BYTES // max(per_tool, 1))))
    pool = _pool(nthread)
    datas = [mujoco.MjData(m0) for _ in range(nthread)]
    idx = np.arange(record_every - 1, n_steps, record_every)
    nq, nv = m0.nq, m0.nv
    qpos, qvel, sens = [], [], []
    for s in range(0, len(models), chunk):
        e = min(len(models), s + chunk)
        state, sd = pool.rollout(models[s:e], datas, x0[s:e], u[s:e], nstep=n_steps)
        st = np.concatenate([x0[s:e, None], state[:, idx]], axis=1)
        qpos.append(st[..., 1:1 + nq])
        qvel.append(st[..., 1 + nq:1 + nq + nv])
        if m0.nsensordata:  # rollout gives the sensors after each step; add the initial ones
            sd = np.asarray(sd).reshape(e - s, n_steps, m0.nsensordata)[:, idx]
            sens.append(np.concatenate([_initial_sensors(models[s:e]), sd], axis=1))
        else:
            sens.append(np.zeros((e - s, len(idx) + 1, 0)))
    return Trajectory(np.concatenate(qpos), np.concatenate(qvel), np.concatenate(sens))


def _initial_sensors(models: Sequence[mujoco.MjModel]) -> np.ndarray:
    out = []
    for m in models:
        d = mujoco.MjData(m)
        mujoco.mj_resetData(m, d)
        mujoco.mj_forward(m, d)
        out.append(d.sensordata.copy())
    return np.stack(out)[:, None]


# ---------------------------------------------------------------------- MJX


def _put(m: mujoco.MjModel):
    """``mjx.put_model`` with the tool-dependent static shortcuts neutralised.

    ``geom_sameframe`` (a kinematics shortcut for geoms that sit at their body's frame)
    depends on where a tool's primitives happen to lie; MJX keeps it as static numpy
    metadata, so it is set to 0 (the general path, same result) on a copy.
    ``geom_rbound_hfield`` only matters for height fields (none here) and is taken
    from the first model by the caller.
    """
    from mujoco import mjx

    m = copy.copy(m)
    m.geom_sameframe[:] = 0
    m.body_sameframe[:] = 0
    return mjx.put_model(m, impl="jax")


def _batch_models(models: Sequence[mujoco.MjModel]):
    """``(batched mjx.Model, in_axes)``: the leaves that differ are stacked on axis 0."""
    from mujoco import mjx

    mxs = [_put(m) for m in models]
    rb0 = mxs[0]._impl.geom_rbound_hfield
    mxs = [mx.replace(_impl=mx._impl.replace(geom_rbound_hfield=rb0)) for mx in mxs]
    flat0, tdef0 = jax.tree_util.tree_flatten(mxs[0])
    flats = [flat0]
    for i, mx in enumerate(mxs[1:], 1):
        f, t = jax.tree_util.tree_flatten(mx)
        if t != tdef0:
            raise SignatureError(f"model {i}'s static MJX structure differs from model 0 (numpy fields such as "
                                 "geom types, contype/conaffinity or body tree): it cannot share a vmap")
        flats.append(f)
    leaves, axes = [], []
    for j, x0 in enumerate(flat0):
        xs = [f[j] for f in flats]
        same = all(x.shape == x0.shape and bool(jnp.array_equal(x, x0)) for x in xs[1:])
        if same:
            leaves.append(x0)
            axes.append(None)
        else:
            leaves.append(jnp.stack(xs))
            axes.append(0)
    return tdef0.unflatten(leaves), tdef0.unflatten(axes)


def _mjx_runner(axes_def, n_steps: int, record_every: int):
    """A jitted ``(model, d0, controls) -> (qpos, qvel, sensordata)`` for one in_axes layout."""
    from mujoco import mjx

    in_axes = axes_def

    def one(m, d0, u):
        d = d0.replace(qpos=m.qpos0)
        # every field batched from the start: a field that turns batched inside the loop (the
        # time, warm starts) made vmap trace mjx.step again, in both nested scans (ptool_jax._carry)
        d = tie(mjx.forward(m, d), u[0, 0])

        def inner(d, uk):
            return mjx.step(m, d.replace(ctrl=uk)), None

        def outer(d, uc):
            d, _ = jax.lax.scan(inner, d, uc)
            return d, (d.qpos, d.qvel, d.sensordata)

        uc = u.reshape(n_steps // record_every, record_every, -1)
        _, (qp, qv, sd) = jax.lax.scan(outer, d, uc)
        return (jnp.concatenate([d.qpos[None], qp]), jnp.concatenate([d.qvel[None], qv]),
                jnp.concatenate([d.sensordata[None], sd]))

    return jax.jit(jax.vmap(one, in_axes=(in_axes, None, 0)))


class _Hashable:
    """Wraps an in_axes pytree so it can key :func:`_mjx_runner`'s cache."""

    def __init__(self, tree):
        self.tree = tree
        leaves, tdef = jax.tree_util.tree_flatten(tree, is_leaf=lambda x: x is None)
        self.key = (tdef, tuple(leaves))

    def __hash__(self):
        return hash(self.key)

    def __eq__(self, other):
        return isinstance(other, _Hashable) and self.key == other.key


def _take(mb, axes, rows: np.ndarray):
    """The batched model restricted to ``rows`` (the stacked leaves only; shared ones as they are)."""
    leaves, tdef = jax.tree_util.tree_flatten(mb)
    ax = jax.tree_util.tree_flatten(axes, is_leaf=lambda x: x is None)[0]
    return tdef.unflatten([x[rows] if a == 0 else x for x, a in zip(leaves, ax)])


def rollout_mjx(models: Sequence[mujoco.MjModel], controls: np.ndarray, n_steps: int,
                record_every: int = 1, chunk: int = MJX_CHUNK) -> Trajectory:
    """Roll out ``B`` models with MJX in float64, vmapped over a batched model, one jitted scan.

    Args and result as :func:`rollout_mujoco`. Contacts are capped by the model's
    ``max_contact_points`` / ``max_geom_pairs`` numerics where the task sets them.
    ``chunk``: most rollouts per compiled call (:data:`MJX_CHUNK`); a larger batch runs as
    ``ceil(B / chunk)`` calls of ``chunk`` rollouts, the last padded with repeats of its
    final model, so it compiles once.
    """
    from mujoco import mjx

    if int(chunk) < 1:
        raise ValueError(f"chunk must be at least 1, got {chunk}")
    if not jax.config.jax_enable_x64:
        jax.config.update("jax_enable_x64", True)
    enable_compile_cache()
    models = list(models)
    check_signatures(models)
    u = _check_controls(models, controls, n_steps, record_every)
    mb, axes = _batch_models(models)
    d0 = mjx.make_data(_put(models[0]))
    axes_h = _Hashable(axes)
    run = _mjx_runner_from(axes_h, n_steps, record_every)
    B = len(models)
    if B <= chunk:
        out = [run(mb, d0, jnp.asarray(u))]
    else:
        out = []
        for s in range(0, B, chunk):
            rows = np.minimum(np.arange(s, s + chunk), B - 1)
            qp, qv, sd = run(_take(mb, axes, rows), d0, jnp.asarray(u[rows]))
            n = min(chunk, B - s)
            out.append((qp[:n], qv[:n], sd[:n]))
    qp, qv, sd = (np.concatenate([np.asarray(o[i]) for o in out]) for i in range(3))
    return Trajectory(qp, qv, sd)


@lru_cache(maxsize=16)
def _mjx_runner_from(axes_h: _Hashable, n_steps: int, record_every: int):
    return _mjx_runner(axes_h.tree, n_steps, record_every)


def run_models(models: Sequence[mujoco.MjModel], controls: np.ndarray, n_steps: int, record_every: int,
               engine: str) -> Trajectory:
    """Dispatch to :func:`rollout_mujoco` (``"mujoco"``) or :func:`rollout_mjx` (``"mjx"``)."""
    if engine == "mujoco":
        return rollout_mujoco(models, controls, n_steps, record_every)
    if engine == "mjx":
        return rollout_mjx(models, controls, n_steps, record_every)
    raise ValueError(f"unknown engine {engine!r}; valid engines: {', '.join(ENGINES)}")
