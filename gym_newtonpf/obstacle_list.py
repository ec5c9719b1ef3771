"""The scene's obstacles as a fixed-size, padded set: the observation option ``obstacle_slots``.

The default observation gives each link only its nearest obstacle within the
sensing range, while the expert knows the whole scene. ``ReachEnv(obstacle_slots=K)``
adds the key ``"obstacles"``, a flat ``(5K,)`` float32 vector of ``K`` rows
(row-major; flat because SB3's ``MultiInputPolicy`` takes non-image keys as
vectors), one per obstacle,

    [x, y, z, r, 1]

the centre [m] in the world frame (the arm's base is the origin) and the radius [m]
of the obstacle's bounding sphere (a sphere's own radius; a capsule's radius plus
half its length; a box's half-diagonal), then a 1 that marks the row as present.
Rows are ordered by the centre's distance from the base, nearest first, so the
order is fixed for an episode; rows past the scene's obstacles are all zero.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from controllers.shapes import Box, Capsule, Obstacle, Sphere

#: Columns of a row: centre x, y, z [m], bounding radius [m], present (1) or padding (0).
COLUMNS = 5


def bounding_sphere(obstacle: Obstacle) -> tuple[NDArray[np.float64], float]:
    """Centre ``(3,)`` [m] and radius [m] of a sphere that holds ``obstacle``."""
    if isinstance(obstacle, Sphere):
        return obstacle.center, float(obstacle.radius)
    if isinstance(obstacle, Capsule):
        return 0.5 * (obstacle.start + obstacle.end), float(obstacle.radius + 0.5 * obstacle.length)
    if isinstance(obstacle, Box):
        return obstacle.center, float(np.linalg.norm(obstacle.half_extents))
    raise ValueError(f"obstacle must be a Sphere, Capsule or Box, got {type(obstacle).__name__}")


def encode_obstacles(obstacles: Sequence[Obstacle], slots: int) -> NDArray[np.float32]:
    """The ``(slots, 5)`` padded set of ``obstacles`` (module docstring).

    Raises:
        ValueError: If the scene has more obstacles than ``slots``.
    """
    if len(obstacles) > slots:
        raise ValueError(f"the scene has {len(obstacles)} obstacles but obstacle_slots is {slots}; raise obstacle_slots")
    rows = np.zeros((slots, COLUMNS), dtype=np.float32)
    spheres = [bounding_sphere(obstacle) for obstacle in obstacles]
    spheres.sort(key=lambda sphere: float(np.linalg.norm(sphere[0])))
    for index, (center, radius) in enumerate(spheres):
        rows[index] = (*center, radius, 1.0)
    return rows
