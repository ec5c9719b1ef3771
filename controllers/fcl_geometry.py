"""python-fcl queries: any shape fcl knows, and the check of the closed forms.

Traps avoided on purpose:

* a reused ``fcl.DistanceResult`` keeps the smallest distance of every earlier
  call (it is an accumulator), so every query builds a fresh one;
* nearest points are only filled in with ``enable_nearest_points=True``;
* ``enable_signed_distance=True`` switches fcl to a less accurate GJK/EPA path
  (capsule-sphere errors of 1e-5 m instead of 1e-15 m in our checks), so it is
  only used for a second call when the shapes overlap and fcl answers ``-1``.

Known fcl defect (python-fcl 0.7.0.11, either GJK solver): the distance from a
segment or thin capsule to a box lying in the same plane, which is every query
of the planar arm against a box obstacle, is wrong in about half of random
cases, by up to 0.08 m; the same query in general 3D position is exact. This is
why :mod:`controllers.distance` computes boxes in closed form and the tests
compare it with fcl only in general position (and with an independent 1-D
minimisation in the plane).
"""

from __future__ import annotations

import fcl
import numpy as np
from numpy.typing import NDArray

from controllers.distance import Proximity
from controllers.shapes import Box, Capsule, Obstacle, Sphere, rotation_from_z


def make_fcl_object(shape: Capsule | Obstacle) -> fcl.CollisionObject:
    """An ``fcl.CollisionObject`` placed in the world like ``shape``."""
    if isinstance(shape, Sphere):
        return fcl.CollisionObject(fcl.Sphere(shape.radius), fcl.Transform(np.eye(3), shape.center))
    if isinstance(shape, Capsule):
        # fcl capsules lie along their local z axis, centred on the origin.
        geometry = fcl.Capsule(shape.radius, shape.length)
        transform = fcl.Transform(rotation_from_z(shape.end - shape.start), 0.5 * (shape.start + shape.end))
        return fcl.CollisionObject(geometry, transform)
    if isinstance(shape, Box):
        return fcl.CollisionObject(fcl.Box(*(2.0 * shape.half_extents)), fcl.Transform(shape.rotation, shape.center))
    raise ValueError(f"shape must be a Sphere, Capsule or Box, got {type(shape).__name__}")


def query_fcl(first: fcl.CollisionObject, second: fcl.CollisionObject) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """Signed distance [m] and world nearest points ``(on_first, on_second)``."""
    request = fcl.DistanceRequest(enable_nearest_points=True)
    result = fcl.DistanceResult()
    distance = fcl.distance(first, second, request, result)
    if distance < 0.0:
        request = fcl.DistanceRequest(enable_nearest_points=True, enable_signed_distance=True)
        result = fcl.DistanceResult()
        distance = fcl.distance(first, second, request, result)
    return float(distance), np.array(result.nearest_points[0], dtype=np.float64), np.array(result.nearest_points[1])


def proximity_from_points(distance: float, on_link: NDArray[np.float64], on_obstacle: NDArray[np.float64]) -> Proximity:
    """A :class:`Proximity` from fcl's distance and nearest points."""
    gap = on_link - on_obstacle
    length = float(np.linalg.norm(gap))
    normal = gap / length if length > 0.0 else np.zeros(3)
    if distance < 0.0:
        # Overlap: fcl's witness points span the penetration, pointing into the link.
        normal = -normal
    return Proximity(float(distance), on_link, on_obstacle, normal)


def compute_proximity_fcl(link: Capsule, obstacle: Obstacle | fcl.CollisionObject) -> Proximity:
    """Closest points between a capsule ``link`` and an obstacle, by python-fcl.

    Args:
        link: The link.
        obstacle: One of our shapes, or any ``fcl.CollisionObject`` placed in the
            world (a cylinder, a convex hull, a triangle mesh...): the route for
            shapes that have no closed form here.
    """
    target = obstacle if isinstance(obstacle, fcl.CollisionObject) else make_fcl_object(obstacle)
    distance, on_link, on_obstacle = query_fcl(make_fcl_object(link), target)
    return proximity_from_points(distance, on_link, on_obstacle)
