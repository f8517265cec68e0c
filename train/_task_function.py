"""A trained task function: the GP posterior mean over the kept inputs, saved as one ``.npz``.

``TaskFunction.predict(features (..., 31)) -> (...,)`` is the real-valued task output
(the simulator's units, TASKS.md) predicted from the 31-number p-tool input
(25-vector + centre of mass m + inertia diagonal kg m^2). It is jitted, batched
(chunked internally, so 1e5 inputs do not build a 1e5 x n kernel at once) and
differentiable (``jax.grad`` through it drives the gradient-guided projection).
``category(raw)`` turns outputs into the affordance categories 1..4 with the task's
three thresholds: category = 1 + number of thresholds <= raw.

File format (``save``/``load``): an uncompressed ``.npz`` of float64 arrays plus a
``metadata`` entry holding a JSON string (no pickles; loads with ``allow_pickle=False``).
"""

from __future__ import annotations

import hashlib
import json
import os
from functools import partial
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["FEATURE_NAMES", "TASK_NAMES", "TaskFunctionArrays", "TaskFunction", "predict_features", "support_features",
           "ptool_features",
           "categorise", "data_sha256"]

jax.config.update("jax_enable_x64", True)

_PART = ("a1", "a2", "a3", "e1", "e2", "Kx", "Ky", "k", "t")
#: Names of the 31 task-function inputs (0-based order).
FEATURE_NAMES: tuple[str, ...] = (
    tuple(f"grasp_{p}" for p in _PART) + tuple(f"action_{p}" for p in _PART)
    + ("ga_x", "ga_y", "ga_z", "a_phi", "a_theta", "a_psi", "mass", "com_x", "com_y", "com_z", "Ixx", "Iyy", "Izz")
)
TASK_NAMES: tuple[str, ...] = ("hammering_nail", "lifting_pancake", "rolling_dough", "cutting_lasagna",
                               "scooping_grains")
_ARRAY_KEYS = ("x_train", "alpha", "kept", "x_mean", "x_std", "log_ell", "log_amp", "log_noise", "mean",
               "y_mean", "y_std", "thresholds")
#: Default chunk (inputs per kernel block) of :func:`predict_features`.
CHUNK = 8192
#: Kernel entries per block that :meth:`TaskFunction.predict` aims for by default: a
#: block of ~2.5e6 float64 entries (20 MB) stays in cache; one block of 8192 x 5000
#: did not, and ran 2-2.5x slower (measured on 2 cores).
BLOCK_ENTRIES = 2_500_000


def auto_chunk(n_train: int) -> int:
    """Inputs per kernel block for a model with ``n_train`` training points: a power of
    two near ``BLOCK_ENTRIES / n_train``, between 256 and 8192."""
    c = BLOCK_ENTRIES / max(int(n_train), 1)
    return int(np.clip(2 ** int(np.round(np.log2(c))), 256, 8192))


class TaskFunctionArrays(NamedTuple):
    """The arrays :func:`predict_features` needs (a pytree; pre-scaled at construction).

    A: ``(n, k)`` training inputs over the kept dims, standardised and divided by ``ell``.
    A2: ``(n,)`` ``|A|^2``.  w: ``(n,)`` ``amp * alpha * y_std`` (raw output units).
    kept: ``(k,)`` int32 kept input indices into the 31 features.
    shift: ``(k,)`` ``x_mean``;  scale: ``(k,)`` ``1 / (x_std * ell)``.
    offset: ``()`` ``mean * y_std + y_mean`` (raw output units).
    """

    A: jax.Array
    A2: jax.Array
    w: jax.Array
    kept: jax.Array
    shift: jax.Array
    scale: jax.Array
    offset: jax.Array


def _sq_dist(arr: TaskFunctionArrays, F: jax.Array) -> jax.Array:
    """``(b, n)`` squared distances, in lengthscales, from inputs ``F (b, 31)`` to the training inputs."""
    B = (F[:, arr.kept] - arr.shift) * arr.scale
    return jnp.maximum(jnp.sum(B * B, -1)[:, None] + arr.A2[None, :] - 2.0 * B @ arr.A.T, 0.0)


def _block(arr: TaskFunctionArrays, F: jax.Array) -> jax.Array:
    # a fused multiply-and-reduce rather than a matrix-vector product: XLA then never
    # writes the (b, n) kernel matrix to memory (1.3-1.6x faster on CPU, measured)
    return jnp.sum(jnp.exp(-0.5 * _sq_dist(arr, F)) * arr.w, axis=-1) + arr.offset


def _chunked(fn, F: jax.Array, chunk: int) -> jax.Array:
    """``fn`` (``(c, 31) -> (c,)``) on ``F (b, 31)``, at most ``chunk`` rows at a time: larger
    inputs are padded to a multiple of ``chunk`` and mapped block by block (``lax.map``), so
    memory stays ``O(chunk * n)``."""
    b = F.shape[0]
    if b <= chunk:
        return fn(F)
    nc = -(-b // chunk)
    Fp = jnp.concatenate([F, jnp.broadcast_to(F[:1], (nc * chunk - b, F.shape[1]))])
    return jax.lax.map(fn, Fp.reshape(nc, chunk, -1)).reshape(-1)[:b]


@partial(jax.jit, static_argnames=("chunk",))
def support_features(arr: TaskFunctionArrays, features: jax.Array, chunk: int = CHUNK) -> jax.Array:
    """``(b,)`` the largest kernel correlation ``max_j exp(-d_j^2 / 2)`` of each input with a
    training input, in (0, 1]: near 1 on the data, near 0 where the GP only extrapolates."""
    F = jnp.asarray(features, arr.A.dtype).reshape(-1, len(FEATURE_NAMES))
    return jnp.exp(-0.5 * _chunked(lambda blk: jnp.min(_sq_dist(arr, blk), axis=1), F, chunk))


@partial(jax.jit, static_argnames=("chunk",))
def predict_features(arr: TaskFunctionArrays, features: jax.Array, chunk: int = CHUNK) -> jax.Array:
    """Raw task output ``(...,)`` at ``features (..., 31)``; pure, jitted, differentiable.

    Evaluated at most ``chunk`` inputs at a time (:func:`_chunked`), so memory stays
    ``O(chunk * n)``. Computes in ``arr``'s dtype.
    """
    F = jnp.asarray(features, arr.A.dtype)
    if F.shape[-1] != len(FEATURE_NAMES):
        raise ValueError(f"features must have shape (..., {len(FEATURE_NAMES)}), got {F.shape}")
    batch = F.shape[:-1]
    return _chunked(partial(_block, arr), F.reshape(-1, F.shape[-1]), chunk).reshape(batch)


@jax.jit
def _features_jit(flat: jax.Array) -> jax.Array:
    from ptool_jax import PTool

    return jax.vmap(lambda x: PTool.from_vector(x).features())(flat)


def ptool_features(vectors, *, chunk: int = 2048) -> jax.Array:
    """``(..., 31)`` task-function inputs of p-tool vectors ``(..., 25)`` (:meth:`PTool.features`).

    Differentiable and usable under ``jit``. Concrete (host) batches larger than
    ``chunk`` or of a new size are padded to multiples of ``chunk``: one compilation
    serves every batch size.
    """
    v = jnp.asarray(vectors, jnp.float64)
    if v.shape[-1] != 25:
        raise ValueError(f"p-tool vectors must have shape (..., 25), got {v.shape}")
    flat = v.reshape(-1, 25)
    if isinstance(flat, jax.core.Tracer) or flat.shape[0] == 0:
        f = _features_jit(flat) if flat.shape[0] else jnp.zeros((0, len(FEATURE_NAMES)))
    else:
        b = flat.shape[0]
        nc = -(-b // chunk)
        pad = jnp.concatenate([flat, jnp.broadcast_to(flat[:1], (nc * chunk - b, 25))])
        f = jnp.concatenate([_features_jit(pad[i * chunk:(i + 1) * chunk]) for i in range(nc)])[:b]
    return f.reshape(v.shape[:-1] + (f.shape[-1],))


def categorise(raw, thresholds) -> np.ndarray:
    """Categories ``1..4`` (int) of raw outputs: 1 + number of ``thresholds (3,)`` <= raw."""
    return (np.searchsorted(np.asarray(thresholds, np.float64), np.asarray(raw, np.float64), side="right") + 1
            ).astype(np.int64)


def data_sha256(*arrays: np.ndarray) -> str:
    """sha256 hex digest of float64 C-order copies of ``arrays`` (the training-data hash)."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(np.asarray(a, np.float64))
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _models_dir() -> Path:
    return Path(str(resources.files("train") / "models"))


class TaskFunction:
    """A trained task function (GP posterior mean) with its thresholds and provenance.

    Attributes:
      x_train: ``(n, k)`` raw training inputs over the kept dims.
      alpha: ``(n,)`` ``(K + noise I)^-1 (y - mean)``, standardised output units.
      kept: ``(k,)`` int, kept input indices (into :data:`FEATURE_NAMES`).
      x_mean, x_std: ``(k,)`` input standardisation (raw units) of the kept dims.
      log_ell: ``(k,)`` log lengthscales (standardised input units) of the kept dims.
      log_amp, log_noise, mean: ``()`` kernel log-amplitude, log noise std, constant mean
        (standardised output units).  y_mean, y_std: ``()`` output standardisation.
      thresholds: ``(3,)`` raw output thresholds of categories 2, 3, 4.
      metadata: JSON-able dict (task, label source, data hash, history, metrics, versions).
    """

    def __init__(self, *, x_train, alpha, kept, x_mean, x_std, log_ell, log_amp, log_noise, mean, y_mean, y_std,
                 thresholds, metadata: dict | None = None):
        f = lambda a: np.asarray(a, np.float64)  # noqa: E731
        self.x_train, self.alpha, self.x_mean, self.x_std, self.log_ell = map(f, (x_train, alpha, x_mean, x_std,
                                                                                     log_ell))
        self.kept = np.asarray(kept, np.int64).reshape(-1)
        self.log_amp, self.log_noise, self.mean, self.y_mean, self.y_std = (float(np.asarray(v)) for v in (
            log_amp, log_noise, mean, y_mean, y_std))
        self.thresholds = f(thresholds).reshape(3)
        if not np.all(np.diff(self.thresholds) > 0):
            raise ValueError(f"thresholds must increase, got {self.thresholds}")
        n, k = self.x_train.shape
        for name, a, shape in (("alpha", self.alpha, (n,)), ("kept", self.kept, (k,)), ("x_mean", self.x_mean, (k,)),
                               ("x_std", self.x_std, (k,)), ("log_ell", self.log_ell, (k,))):
            if a.shape != shape:
                raise ValueError(f"{name} must have shape {shape} (x_train is {(n, k)}), got {a.shape}")
        self.metadata = dict(metadata or {})
        self._arrays: dict[Any, TaskFunctionArrays] = {}

    # ------------------------------------------------------------------ prediction
    def arrays(self, dtype=jnp.float64) -> TaskFunctionArrays:
        """The pre-scaled :class:`TaskFunctionArrays` (cached per dtype) for :func:`predict_features`."""
        key = jnp.dtype(dtype).name
        if key not in self._arrays:
            ell = np.exp(self.log_ell)
            scale = 1.0 / (self.x_std * ell)
            A = (self.x_train - self.x_mean) * scale
            w = np.exp(2.0 * self.log_amp) * self.alpha * self.y_std
            arr = TaskFunctionArrays(A, np.sum(A * A, 1), w, self.kept.astype(np.int32), self.x_mean, scale,
                                     np.asarray(self.mean * self.y_std + self.y_mean))
            self._arrays[key] = jax.tree.map(
                lambda a: jnp.asarray(a, jnp.int32 if a.dtype.kind == "i" else dtype), arr)
        return self._arrays[key]

    def predict(self, features, *, precision: str = "float64", chunk: int | None = None) -> jax.Array:
        """Raw task output ``(...,)`` (the simulator's units) at ``features (..., 31)``.

        Jitted (compiled once per input shape), batched, differentiable; evaluated in
        blocks of ``chunk`` inputs (default :func:`auto_chunk` of the training size). ``precision=
        "float32"`` roughly doubles throughput on CPU, at errors up to ~1e-3 of the
        output's scale (cancellation among the GP weights): fine for ranking candidates,
        not for gradients.
        """
        if precision not in ("float64", "float32"):
            raise ValueError(f"precision must be 'float64' or 'float32', got {precision!r}")
        chunk = auto_chunk(len(self.x_train)) if chunk is None else int(chunk)
        return predict_features(self.arrays(jnp.dtype(precision)), features, chunk=chunk)

    def predict_ptools(self, vectors, **kw) -> jax.Array:
        """Raw task output ``(...,)`` of p-tool vectors ``(..., 25)`` (features computed here)."""
        return self.predict(ptool_features(vectors), **kw)

    def predict_variance(self, features) -> np.ndarray:
        """Posterior variance ``(b,)`` of the latent output (raw units squared) at ``features (b, 31)``.

        Refactorises the ``(n, n)`` kernel on first use (seconds for n = 5000); not jitted end to end.
        """
        from ._gp import predict_variance

        F = np.asarray(features, np.float64).reshape(-1, len(FEATURE_NAMES))[:, self.kept]
        params = {"log_ell": self.log_ell, "log_amp": self.log_amp, "log_noise": self.log_noise, "mean": self.mean}
        Xs = (self.x_train - self.x_mean) / self.x_std
        return predict_variance(params, Xs, (F - self.x_mean) / self.x_std) * self.y_std**2

    def fingerprint(self) -> str:
        """A short hash of everything a prediction or category depends on (training inputs,
        weights, hyperparameters, kept dimensions, thresholds): cached results keyed by it
        go stale when the model or its thresholds change."""
        return data_sha256(self.x_train, self.alpha, self.kept, self.x_mean, self.x_std, self.log_ell,
                           self.log_amp, self.log_noise, self.mean, self.y_mean, self.y_std, self.thresholds)[:16]

    def category(self, raw) -> np.ndarray:
        """Affordance category ``1..4`` (int, same shape as ``raw``) from raw outputs."""
        return categorise(raw, self.thresholds)

    def support(self, features, *, chunk: int | None = None) -> np.ndarray:
        """``(b,)`` in (0, 1]: the kernel correlation of each input ``(b, 31)`` with its nearest
        training input (1 = on the data; below ~0.3 the prediction is mostly extrapolation)."""
        chunk = auto_chunk(len(self.x_train)) if chunk is None else int(chunk)
        return np.asarray(support_features(self.arrays(jnp.float64), features, chunk=chunk))

    def input_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo (k,), hi (k,))``: the training inputs' range over the kept dims (raw units).

        Outside it the GP extrapolates; an argmax over candidates (projection) would
        favour exactly such points, so projection keeps to this box."""
        return self.x_train.min(0), self.x_train.max(0)

    def output_bounds(self) -> tuple[float, float]:
        """``(min, max)`` of the posterior mean at the training inputs (raw units): the
        range the model has evidence for. Cached."""
        if getattr(self, "_out_bounds", None) is None:
            F = np.zeros((len(self.x_train), len(FEATURE_NAMES)))
            F[:, self.kept] = self.x_train
            v = np.asarray(self.predict(F))
            self._out_bounds = (float(v.min()), float(v.max()))
        return self._out_bounds

    # ------------------------------------------------------------------ views
    @property
    def output(self) -> str:
        """What :meth:`predict` returns and :attr:`thresholds` are on: ``"raw"``, the task's
        output, or ``"log1p"``, ``log(1 + output)`` (``train_task(output=...)``)."""
        return str(self.metadata.get("output", "raw"))

    @property
    def task(self) -> str | None:
        """The task name from the metadata (or None)."""
        return self.metadata.get("task")

    @property
    def kept_names(self) -> list[str]:
        """Names of the kept inputs."""
        return [FEATURE_NAMES[i] for i in self.kept]

    @property
    def lengthscales(self) -> np.ndarray:
        """``(k,)`` lengthscales of the kept dims in raw input units."""
        return np.exp(self.log_ell) * self.x_std

    def __repr__(self) -> str:
        return (f"TaskFunction(task={self.task!r}, n={self.x_train.shape[0]}, kept={self.kept_names}, "
                f"thresholds={self.thresholds.tolist()}, labels={self.metadata.get('label_source')!r})")

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike) -> Path:
        """Write the ``.npz`` (arrays + ``metadata`` JSON string); returns the path written."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {k: np.asarray(getattr(self, k)) for k in _ARRAY_KEYS}
        meta = json.dumps(self.metadata, sort_keys=True, default=_json_default)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, metadata=np.array(meta), **arrays)
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, task_name_or_path: str | os.PathLike) -> "TaskFunction":
        """Load a saved task function: a file path, or a task name for the shipped model.

        A task name (``hammering_nail``, ``lifting_pancake``, ``rolling_dough``,
        ``cutting_lasagna``, ``scooping_grains``) loads ``train/models/<task>.npz``.
        """
        s = str(task_name_or_path)
        if s in TASK_NAMES:
            path = _models_dir() / f"{s}.npz"
            if not path.is_file():
                raise FileNotFoundError(f"no shipped task function for {s!r} ({path} is missing); "
                                        "train one with 'ptool train --task {s}'")
        elif os.path.exists(s):
            path = Path(s)
        else:
            raise FileNotFoundError(f"{s!r} is neither a task function file nor a task name "
                                    f"({', '.join(TASK_NAMES)})")
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in _ARRAY_KEYS + ("metadata",) if k not in z.files]
            if missing:
                raise ValueError(f"{path}: not a task function file (missing {', '.join(missing)})")
            arrays = {k: z[k] for k in _ARRAY_KEYS}
            meta = json.loads(str(z["metadata"]))
        return cls(**arrays, metadata=meta)


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
