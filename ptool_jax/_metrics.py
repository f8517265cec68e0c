"""Surface-to-surface distances for judging fits (host side, open3d ray-casting scenes).

Used by the benchmarks and tests, not on the fitting path.
"""

from __future__ import annotations

import numpy as np

from ._sampling import sample_surface, surface_mesh
from ._superquadric import Superquadric

__all__ = ["surface_chamfer"]


def _distance_to_mesh(points: np.ndarray, verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    mesh = o3d.t.geometry.TriangleMesh()
    mesh.vertex.positions = o3d.core.Tensor(verts.astype(np.float32))
    mesh.triangle.indices = o3d.core.Tensor(faces.astype(np.int32))
    scene.add_triangles(mesh)
    q = o3d.core.Tensor(points.astype(np.float32))
    return scene.compute_distance(q).numpy().astype(np.float64)


def surface_chamfer(a: Superquadric, b: Superquadric, n: int = 5000, grid: tuple[int, int] = (160, 320), seed: int = 0) -> float:
    """Symmetric Chamfer distance between two SQ surfaces (m).

    Mean distance from ``n`` uniform samples of each surface to a fine triangle mesh
    (``grid`` cells) of the other, summed over both directions. Unlike a sample-to-
    sample Chamfer it has almost no sampling floor (two meshes of one surface give
    ~1e-4 of its size), so it measures the geometry, not the sample spacing.
    """
    import jax

    ka, kb = jax.random.split(jax.random.key(seed))
    pa = np.asarray(sample_surface(a, ka, n).points)
    pb = np.asarray(sample_surface(b, kb, n).points)
    va, fa, _ = surface_mesh(a, *grid)
    vb, fb, _ = surface_mesh(b, *grid)
    return float(_distance_to_mesh(pa, vb, fb).mean() + _distance_to_mesh(pb, va, fa).mean())
