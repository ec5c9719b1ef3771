r"""Closest points between a capsule link and an obstacle.

Every query answers with a :class:`Proximity`: the signed distance
:math:`\rho` between the two surfaces, the closest point on each, and the unit
normal :math:`\hat n` pointing from the obstacle to the link, so that
``point_on_link = point_on_obstacle + distance * normal``.

Sphere, capsule and box obstacles all use closed forms (the hot path; compiled).
python-fcl (:mod:`controllers.fcl_geometry`) answers the same query for any
shape it knows and is the independent check of the closed forms in the tests. It
is not the runtime path for boxes because its GJK distance between a segment and
a box is wrong in about half of planar configurations (see
:mod:`controllers.fcl_geometry`), which is exactly the planar arm's case.

The compiled ``link_*_query`` kernels take and return 3-vectors as tuples
(:mod:`controllers._vec3`) and return ``(rho, d, cp, n, P)``: the signed
distance, the core distance :math:`d` between the closest point :math:`cp` of
the link's *core segment* (the control point) and the obstacle's core, the
normal, and the projector :math:`P` of the distance's curvature (a row-major
9-tuple), so that for the control point held fixed on the link

.. math::
    \rho(x) = d(x) - r_\text{link} - r_\text{obs},\qquad
    \nabla \rho = \hat n,\qquad
    \nabla^2 \rho = \frac{P - \hat n \hat n^\top}{d},

with :math:`P = I` for a point feature (sphere centre, segment end, box corner),
:math:`P = I - \hat e \hat e^\top` for a line feature of direction
:math:`\hat e` (segment interior, box edge) and :math:`P = \hat n \hat n^\top`
for a face (no curvature).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from controllers._jit import jit_inline
from controllers._vec3 import IDENTITY9, dot, lerp, norm, scale, sub
from controllers.shapes import Box, Capsule, Obstacle, Sphere

_PARALLEL_TOLERANCE = 1e-12


class Proximity(NamedTuple):
    """Result of a link-obstacle distance query.

    Attributes:
        distance: Signed surface distance :math:`\\rho` [m]; negative when the
            shapes overlap (then the penetration depth where it is defined).
        point_on_link: ``(3,)`` closest point on the link surface [m].
        point_on_obstacle: ``(3,)`` closest point on the obstacle surface [m].
        normal: ``(3,)`` unit vector from the obstacle towards the link.
    """

    distance: float
    point_on_link: NDArray[np.float64]
    point_on_obstacle: NDArray[np.float64]
    normal: NDArray[np.float64]


@jit_inline
def closest_parameter_on_segment(start, end, point):  # type: ignore[no-untyped-def]
    """Parameter :math:`t \\in [0, 1]` of the point of ``start + t (end - start)`` closest to ``point``."""
    direction = sub(end, start)
    length_sq = dot(direction, direction)
    if length_sq <= 0.0:
        return 0.0
    return min(1.0, max(0.0, dot(sub(point, start), direction) / length_sq))


@jit_inline
def closest_parameters_between_segments(p0, p1, q0, q1):  # type: ignore[no-untyped-def]
    """Parameters ``(s, t)`` of the closest pair ``p0 + s (p1 - p0)``, ``q0 + t (q1 - q0)``.

    Ericson, *Real-Time Collision Detection*, section 5.1.9. For parallel
    segments one of the (non-unique) closest pairs is returned.
    """
    d1 = sub(p1, p0)
    d2 = sub(q1, q0)
    w = sub(p0, q0)
    a = dot(d1, d1)
    e = dot(d2, d2)
    f = dot(d2, w)
    if a <= 0.0 and e <= 0.0:
        return 0.0, 0.0
    if a <= 0.0:
        return 0.0, min(1.0, max(0.0, f / e))
    c = dot(d1, w)
    if e <= 0.0:
        return min(1.0, max(0.0, -c / a)), 0.0
    b = dot(d1, d2)
    denominator = a * e - b * b
    s = 0.0
    if denominator > _PARALLEL_TOLERANCE * a * e:
        s = min(1.0, max(0.0, (b * f - c * e) / denominator))
    t = (b * s + f) / e
    if t < 0.0:
        t = 0.0
        s = min(1.0, max(0.0, -c / a))
    elif t > 1.0:
        t = 1.0
        s = min(1.0, max(0.0, (b - c) / a))
    return s, t


@jit_inline
def unit_normal(link_point, obstacle_point, link_start, link_end):  # type: ignore[no-untyped-def]
    """``(n, d)``: the unit vector from ``obstacle_point`` to ``link_point`` and their distance.

    When the points coincide any unit vector perpendicular to the link is a
    valid normal: the link axis crossed with the coordinate axis it is least
    aligned with.
    """
    gap = sub(link_point, obstacle_point)
    distance = norm(gap)
    if distance > 0.0:
        return scale(gap, 1.0 / distance), distance
    a = sub(link_end, link_start)
    if abs(a[0]) <= abs(a[1]) and abs(a[0]) <= abs(a[2]):
        perpendicular = (0.0, a[2], -a[1])
    elif abs(a[1]) <= abs(a[2]):
        perpendicular = (-a[2], 0.0, a[0])
    else:
        perpendicular = (a[1], -a[0], 0.0)
    length = norm(perpendicular)
    if length == 0.0:
        return (1.0, 0.0, 0.0), 0.0
    return scale(perpendicular, 1.0 / length), 0.0


@jit_inline
def link_sphere_query(start, end, link_radius, center, sphere_radius):  # type: ignore[no-untyped-def]
    """Closed-form capsule-sphere query; returns ``(rho, d, cp, n, P)`` with :math:`P = I`."""
    point = lerp(start, end, closest_parameter_on_segment(start, end, center))
    normal, core = unit_normal(point, center, start, end)
    return core - link_radius - sphere_radius, core, point, normal, IDENTITY9


@jit_inline
def link_capsule_query(start, end, link_radius, obstacle_start, obstacle_end, obstacle_radius):  # type: ignore[no-untyped-def]
    """Closed-form capsule-capsule query; returns ``(rho, d, cp, n, P)``.

    :math:`P = I - \\hat e \\hat e^\\top` when the closest obstacle point is inside its
    segment (a line feature of direction :math:`\\hat e`), :math:`I` at an end.
    """
    s, t = closest_parameters_between_segments(start, end, obstacle_start, obstacle_end)
    point = lerp(start, end, s)
    normal, core = unit_normal(point, lerp(obstacle_start, obstacle_end, t), start, end)
    e = sub(obstacle_end, obstacle_start)
    length_sq = dot(e, e)
    k = 1.0 / length_sq if (0.0 < t < 1.0 and length_sq > 0.0) else 0.0
    projector = (
        1.0 - k * e[0] * e[0], -k * e[0] * e[1], -k * e[0] * e[2],
        -k * e[1] * e[0], 1.0 - k * e[1] * e[1], -k * e[1] * e[2],
        -k * e[2] * e[0], -k * e[2] * e[1], 1.0 - k * e[2] * e[2],
    )  # fmt: skip
    return core - link_radius - obstacle_radius, core, point, normal, projector


@jit_inline
def box_local(point, center, rotation):  # type: ignore[no-untyped-def]
    """Coordinates of ``point`` in the frame of a box (``rotation`` a row-major 9-tuple)."""
    d = sub(point, center)
    return (
        rotation[0] * d[0] + rotation[3] * d[1] + rotation[6] * d[2],
        rotation[1] * d[0] + rotation[4] * d[1] + rotation[7] * d[2],
        rotation[2] * d[0] + rotation[5] * d[1] + rotation[8] * d[2],
    )


@jit_inline
def _box_slope(u, w, half_extents, t):  # type: ignore[no-untyped-def]
    # f'(t) / 2 for f(t) = sum_k max(0, |u_k + t w_k| - h_k)^2.
    slope = 0.0
    for k in range(3):
        value = u[k] + t * w[k]
        if value > half_extents[k]:
            slope += w[k] * (value - half_extents[k])
        elif value < -half_extents[k]:
            slope += w[k] * (value + half_extents[k])
    return slope


@jit_inline
def closest_parameter_segment_box(start, end, center, half_extents, rotation):  # type: ignore[no-untyped-def]
    r"""Exact parameter :math:`t \in [0, 1]` of the segment point closest to a box.

    In box coordinates :math:`l_k(t) = u_k + t w_k`, the squared distance
    :math:`f(t) = \sum_k \max(0, |l_k(t)| - h_k)^2` is convex and piecewise
    quadratic, so :math:`f'` is non-decreasing and piecewise linear with knots
    where :math:`l_k(t) = \pm h_k`. Bracketing its root between the last knot
    with :math:`f' \le 0` and the first with :math:`f' \ge 0` leaves one linear
    piece, whose root is exact.
    """
    u = box_local(start, center, rotation)
    tip = box_local(end, center, rotation)
    w = sub(tip, u)
    slope_low = _box_slope(u, w, half_extents, 0.0)
    if slope_low >= 0.0:
        return 0.0
    slope_high = _box_slope(u, w, half_extents, 1.0)
    if slope_high <= 0.0:
        return 1.0
    low, high = 0.0, 1.0
    for k in range(3):
        if w[k] == 0.0:
            continue
        for side in range(2):
            knot = ((half_extents[k] if side else -half_extents[k]) - u[k]) / w[k]
            if not low < knot < high:
                continue
            slope = _box_slope(u, w, half_extents, knot)
            if slope <= 0.0:
                low, slope_low = knot, slope
            else:
                high, slope_high = knot, slope
    return low - slope_low * (high - low) / (slope_high - slope_low)


@jit_inline
def closest_point_on_box(point, center, half_extents, rotation):  # type: ignore[no-untyped-def]
    """The point of the solid box closest to ``point``, and how many box axes ``point`` lies outside.

    Returns ``(closest, outside)`` where ``outside`` is a tuple of three 0/1 flags.
    """
    local = box_local(point, center, rotation)
    c = (
        min(half_extents[0], max(-half_extents[0], local[0])),
        min(half_extents[1], max(-half_extents[1], local[1])),
        min(half_extents[2], max(-half_extents[2], local[2])),
    )
    outside = (
        1.0 if c[0] != local[0] else 0.0,
        1.0 if c[1] != local[1] else 0.0,
        1.0 if c[2] != local[2] else 0.0,
    )
    closest = (
        center[0] + rotation[0] * c[0] + rotation[1] * c[1] + rotation[2] * c[2],
        center[1] + rotation[3] * c[0] + rotation[4] * c[1] + rotation[5] * c[2],
        center[2] + rotation[6] * c[0] + rotation[7] * c[1] + rotation[8] * c[2],
    )
    return closest, outside


@jit_inline
def link_box_query(start, end, link_radius, center, half_extents, rotation):  # type: ignore[no-untyped-def]
    """Closed-form capsule-box query; returns ``(rho, d, cp, n, P)``.

    :math:`P` projects onto the box axes along which the control point lies
    outside the box: one for a face (no curvature), two for an edge, three for a
    corner. When the link's core segment reaches into the box the core distance
    is 0 and the signed distance is reported as ``-link_radius`` (the true
    penetration is at least that deep).
    """
    point = lerp(start, end, closest_parameter_segment_box(start, end, center, half_extents, rotation))
    closest, o = closest_point_on_box(point, center, half_extents, rotation)
    normal, core = unit_normal(point, closest, start, end)
    r = rotation
    projector = (
        o[0] * r[0] * r[0] + o[1] * r[1] * r[1] + o[2] * r[2] * r[2],
        o[0] * r[0] * r[3] + o[1] * r[1] * r[4] + o[2] * r[2] * r[5],
        o[0] * r[0] * r[6] + o[1] * r[1] * r[7] + o[2] * r[2] * r[8],
        o[0] * r[3] * r[0] + o[1] * r[4] * r[1] + o[2] * r[5] * r[2],
        o[0] * r[3] * r[3] + o[1] * r[4] * r[4] + o[2] * r[5] * r[5],
        o[0] * r[3] * r[6] + o[1] * r[4] * r[7] + o[2] * r[5] * r[8],
        o[0] * r[6] * r[0] + o[1] * r[7] * r[1] + o[2] * r[8] * r[2],
        o[0] * r[6] * r[3] + o[1] * r[7] * r[4] + o[2] * r[8] * r[5],
        o[0] * r[6] * r[6] + o[1] * r[7] * r[7] + o[2] * r[8] * r[8],
    )
    return core - link_radius, core, point, normal, projector


def as_tuple3(vector: NDArray[np.float64]) -> tuple[float, float, float]:
    """A ``(3,)`` array as the tuple the kernels take."""
    return (float(vector[0]), float(vector[1]), float(vector[2]))


def as_tuple9(matrix: NDArray[np.float64]) -> tuple[float, ...]:
    """A ``(3, 3)`` array as the row-major 9-tuple the kernels take."""
    return tuple(float(x) for x in np.asarray(matrix).ravel())


def query_obstacle(start: NDArray[np.float64], end: NDArray[np.float64], link_radius: float, obstacle: Obstacle) -> tuple:  # type: ignore[type-arg]
    """Run the closed-form kernel matching ``obstacle``; returns ``(rho, d, cp, n, P)`` as tuples."""
    a, b = as_tuple3(start), as_tuple3(end)
    if isinstance(obstacle, Sphere):
        return link_sphere_query(a, b, link_radius, as_tuple3(obstacle.center), obstacle.radius)  # type: ignore[no-any-return]
    if isinstance(obstacle, Capsule):
        return link_capsule_query(a, b, link_radius, as_tuple3(obstacle.start), as_tuple3(obstacle.end), obstacle.radius)  # type: ignore[no-any-return]
    if isinstance(obstacle, Box):
        return link_box_query(  # type: ignore[no-any-return]
            a, b, link_radius, as_tuple3(obstacle.center), as_tuple3(obstacle.half_extents), as_tuple9(obstacle.rotation)
        )
    raise ValueError(f"obstacle must be a Sphere, Capsule or Box, got {type(obstacle).__name__}")


def compute_proximity(link: Capsule, obstacle: Obstacle) -> Proximity:
    """Closest points between a capsule ``link`` and an ``obstacle``.

    Closed form for every shape; :func:`controllers.fcl_geometry.compute_proximity_fcl`
    answers the same question through python-fcl.

    Raises:
        ValueError: If ``obstacle`` is not a supported shape.
    """
    if not isinstance(link, Capsule):
        raise ValueError(f"link must be a Capsule, got {type(link).__name__}")
    rho, _, point, normal, _ = query_obstacle(link.start, link.end, link.radius, obstacle)
    n = np.array(normal)
    on_link = np.array(point) - link.radius * n
    return Proximity(float(rho), on_link, on_link - rho * n, n)
