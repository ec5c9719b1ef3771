"""Collision shapes: capsule links and sphere, capsule and box obstacles.

All shapes are frozen dataclasses in world coordinates [m]. For the planar arm
a sphere centred in the :math:`z = 0` plane is the paper's circular obstacle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers._validation import as_finite_array, check_non_negative, freeze


@dataclass(frozen=True, eq=False)
class Sphere:
    """A ball (a circle in the plane).

    Attributes:
        center: ``(3,)`` world position [m].
        radius: Radius [m], >= 0 (0 is a point obstacle).
    """

    center: NDArray[np.float64]
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", as_finite_array("center", self.center, (3,)))
        object.__setattr__(self, "radius", check_non_negative("radius", self.radius))


@dataclass(frozen=True, eq=False)
class Capsule:
    """The set of points within ``radius`` of the segment ``start``-``end``.

    Used both for links and for obstacles (a capsule of radius 0 is a segment).

    Attributes:
        start: ``(3,)`` first endpoint [m].
        end: ``(3,)`` second endpoint [m].
        radius: Radius [m], >= 0.
    """

    start: NDArray[np.float64]
    end: NDArray[np.float64]
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", as_finite_array("start", self.start, (3,)))
        object.__setattr__(self, "end", as_finite_array("end", self.end, (3,)))
        object.__setattr__(self, "radius", check_non_negative("radius", self.radius))

    @property
    def length(self) -> float:
        """Length of the core segment [m]."""
        return float(np.linalg.norm(self.end - self.start))


@dataclass(frozen=True, eq=False)
class Box:
    """An oriented box.

    Attributes:
        center: ``(3,)`` world position of the centre [m].
        half_extents: ``(3,)`` half side lengths along the box axes [m], > 0.
        rotation: ``(3, 3)`` world orientation; columns are the box axes.
    """

    center: NDArray[np.float64]
    half_extents: NDArray[np.float64]
    rotation: NDArray[np.float64] = field(default_factory=lambda: freeze(np.eye(3)))

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", as_finite_array("center", self.center, (3,)))
        half_extents = as_finite_array("half_extents", self.half_extents, (3,))
        if np.any(half_extents <= 0):
            axis = int(np.argmin(half_extents))
            raise ValueError(f"half_extents must be > 0, got half_extents[{axis}] = {half_extents[axis]}")
        object.__setattr__(self, "half_extents", half_extents)
        rotation = as_finite_array("rotation", self.rotation, (3, 3))
        if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-9) or np.linalg.det(rotation) < 0:
            raise ValueError(f"rotation must be a rotation matrix (orthonormal, det +1), got {rotation.tolist()}")
        object.__setattr__(self, "rotation", rotation)


Obstacle = Sphere | Capsule | Box
OBSTACLE_TYPES = (Sphere, Capsule, Box)


def check_obstacles(obstacles: Any) -> tuple[Obstacle, ...]:
    """Return ``obstacles`` as a tuple of shapes, or raise ``ValueError`` naming the bad entry."""
    if isinstance(obstacles, OBSTACLE_TYPES):
        raise ValueError("obstacles must be a sequence of shapes, got a single shape; wrap it in a tuple")
    try:
        items = tuple(obstacles)
    except TypeError as error:
        raise ValueError(f"obstacles must be a sequence of Sphere, Capsule or Box, got {obstacles!r}") from error
    for index, item in enumerate(items):
        if not isinstance(item, OBSTACLE_TYPES):
            raise ValueError(f"obstacles[{index}] must be a Sphere, Capsule or Box, got {type(item).__name__}")
    return items


def rotation_from_z(direction: NDArray[np.float64]) -> NDArray[np.float64]:
    """A rotation matrix whose third column is the unit vector of ``direction`` (identity for a zero vector).

    Capsules and cylinders in fcl, URDF and PyBullet lie along their local z axis.
    """
    length = float(np.linalg.norm(direction))
    if length == 0.0:
        return np.eye(3)
    z = np.asarray(direction, dtype=np.float64) / length
    helper = np.zeros(3)
    helper[int(np.argmin(np.abs(z)))] = 1.0
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


SPHERE, CAPSULE, BOX = 0, 1, 2
OBSTACLE_PARAMETER_COUNT = 15


def pack_obstacles(obstacles: tuple[Obstacle, ...]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Obstacles as arrays for the compiled kernels.

    Returns:
        ``(kinds, parameters)``: ``(m,)`` kind codes (``SPHERE``, ``CAPSULE``,
        ``BOX``) and ``(m, 15)`` parameters: a sphere's centre and radius; a
        capsule's two endpoints and radius; a box's centre, half extents and
        row-major rotation.
    """
    kinds = np.empty(len(obstacles), dtype=np.int64)
    parameters = np.zeros((len(obstacles), OBSTACLE_PARAMETER_COUNT))
    for index, obstacle in enumerate(obstacles):
        if isinstance(obstacle, Sphere):
            kinds[index] = SPHERE
            parameters[index, :4] = [*obstacle.center, obstacle.radius]
        elif isinstance(obstacle, Capsule):
            kinds[index] = CAPSULE
            parameters[index, :7] = [*obstacle.start, *obstacle.end, obstacle.radius]
        else:
            kinds[index] = BOX
            parameters[index] = [*obstacle.center, *obstacle.half_extents, *obstacle.rotation.ravel()]
    return freeze(kinds), freeze(parameters)
