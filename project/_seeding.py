"""Seeded clouds for projection (METHOD.md 8, step 1): random seeds, spheres of random radii."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["SeedConfig", "seed_regions"]


class SeedConfig(NamedTuple):
    """How seeded clouds are planted on a tool's cloud.

    Each of ``n_seeds`` random cloud points gets ``n_radii`` spheres with radii drawn
    uniformly in ``[r_min, r_max]`` metres (paper: 0.001 to 0.1 m). A sphere holding
    fewer than ``min_points`` points grows until it holds them (the authors' code grew
    its spheres to 100 points), so every seeded cloud can be fitted.
    """

    n_seeds: int = 20
    n_radii: int = 10
    r_min: float = 0.001  # m
    r_max: float = 0.1  # m
    min_points: int = 100


def seed_regions(points: np.ndarray, rng: np.random.Generator, config: SeedConfig = SeedConfig()) -> tuple[
        list[np.ndarray], np.ndarray, np.ndarray]:
    """Indices of the cloud points in every seeded sphere.

    Args:
      points: ``(N, 3)`` metres, cloud frame; ``N >= config.min_points``.
      rng: numpy generator (the caller derives it from its seed).
    Returns:
      ``(regions, seeds, radii)``: ``n_seeds * n_radii`` index arrays (seed-major order),
      the seed point indices ``(n_seeds,)`` and the sphere radii ``(n_seeds, n_radii)`` m
      (after growing).
    """
    points = np.asarray(points, np.float64)
    n = len(points)
    if config.n_seeds < 1 or config.n_radii < 1:
        raise ValueError(f"need at least one seed and one radius, got n_seeds={config.n_seeds}, "
                         f"n_radii={config.n_radii}")
    if not 0 < config.r_min <= config.r_max:
        raise ValueError(f"need 0 < r_min <= r_max, got r_min={config.r_min}, r_max={config.r_max}")
    if n < config.min_points:
        raise ValueError(f"the cloud has {n} points; seeding needs at least {config.min_points}")
    seeds = rng.choice(n, size=config.n_seeds, replace=n < config.n_seeds)
    regions: list[np.ndarray] = []
    radii = np.zeros((config.n_seeds, config.n_radii))
    for s, c in enumerate(seeds):
        d = np.linalg.norm(points - points[c], axis=1)
        order = np.argsort(d)
        grow = d[order[config.min_points - 1]]  # radius holding min_points points
        r = np.maximum(rng.uniform(config.r_min, config.r_max, config.n_radii), grow)
        radii[s] = r
        for rr in r:
            regions.append(order[: np.searchsorted(d[order], rr, side="right")])
    return regions, seeds, radii
