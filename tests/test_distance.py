"""Closed-form link-obstacle distances against python-fcl and against brute force."""

from __future__ import annotations

import fcl
import numpy as np
import pytest
from numpy.typing import NDArray

from conftest import random_rotation
from controllers import Box, Capsule, Sphere, compute_proximity
from controllers.fcl_geometry import compute_proximity_fcl

# fcl's specialised capsule-sphere and capsule-capsule distances are exact to rounding; its GJK-based
# capsule-box distance is exact for zero-radius capsules in general position (see controllers/fcl_geometry.py).
EXACT = 1e-9


def random_capsule(rng: np.random.Generator, radius: float | None = None) -> Capsule:
    start = rng.normal(scale=0.3, size=3)
    return Capsule(start, start + rng.normal(scale=0.2, size=3), rng.uniform(0.0, 0.05) if radius is None else radius)


def random_obstacle(rng: np.random.Generator, kind: str) -> Sphere | Capsule | Box:
    if kind == "sphere":
        return Sphere(rng.normal(scale=0.3, size=3), rng.uniform(0.0, 0.1))
    if kind == "capsule":
        return random_capsule(rng)
    return Box(rng.normal(scale=0.3, size=3), rng.uniform(0.02, 0.2, 3), random_rotation(rng))


def separated_pairs(
    rng: np.random.Generator, kind: str, count: int, link_radius: float | None = None
) -> list[tuple[Capsule, object]]:
    pairs: list[tuple[Capsule, object]] = []
    while len(pairs) < count:
        link, obstacle = random_capsule(rng, link_radius), random_obstacle(rng, kind)
        if compute_proximity(link, obstacle).distance > 1e-3:  # fcl answers -1 without points on overlap
            pairs.append((link, obstacle))
    return pairs


@pytest.mark.parametrize("kind", ["sphere", "capsule"])
def test_closed_form_matches_fcl_for_spheres_and_capsules(rng: np.random.Generator, kind: str) -> None:
    for link, obstacle in separated_pairs(rng, kind, 300):
        ours, theirs = compute_proximity(link, obstacle), compute_proximity_fcl(link, obstacle)  # type: ignore[arg-type]
        assert ours.distance == pytest.approx(theirs.distance, abs=EXACT)
        # Closest points are unique except for parallel segments, where the distance still agrees.
        if not _parallel(link, obstacle):
            np.testing.assert_allclose(ours.point_on_link, theirs.point_on_link, atol=1e-7)
            np.testing.assert_allclose(ours.point_on_obstacle, theirs.point_on_obstacle, atol=1e-7)


def test_closed_form_matches_fcl_for_boxes_in_general_position(rng: np.random.Generator) -> None:
    for link, box in separated_pairs(rng, "box", 300, link_radius=0.0):
        ours, theirs = compute_proximity(link, box), compute_proximity_fcl(link, box)  # type: ignore[arg-type]
        assert ours.distance == pytest.approx(theirs.distance, abs=EXACT)
        np.testing.assert_allclose(ours.point_on_obstacle, theirs.point_on_obstacle, atol=1e-7)


def point_box_distance(point: NDArray[np.float64], box: Box) -> float:
    local = box.rotation.T @ (point - box.center)
    return float(np.linalg.norm(local - np.clip(local, -box.half_extents, box.half_extents)))


def brute_force_segment_box(link: Capsule, box: Box) -> float:
    """Distance by golden-section search of the convex function t -> dist(point(t), box)."""
    f = lambda t: point_box_distance(link.start + t * (link.end - link.start), box)  # noqa: E731
    low, high, ratio = 0.0, 1.0, (np.sqrt(5.0) - 1.0) / 2.0
    for _ in range(200):
        a, b = high - ratio * (high - low), low + ratio * (high - low)
        if f(a) < f(b):
            high = b
        else:
            low = a
    return f(0.5 * (low + high)) - link.radius


def test_box_distance_matches_brute_force_in_the_plane(rng: np.random.Generator) -> None:
    """The planar arm's case, where fcl's GJK is unreliable: links and boxes in the z = 0 plane."""
    for k in range(400):
        angle = rng.uniform(-np.pi, np.pi) if k % 2 else 0.0
        rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
        box = Box(np.r_[rng.normal(scale=0.3, size=2), 0.0], rng.uniform(0.02, 0.2, 3), rotation)
        start = np.r_[rng.normal(scale=0.4, size=2), 0.0]
        heading = rng.choice([0.0, np.pi / 2]) if k % 3 == 0 else rng.uniform(-np.pi, np.pi)
        link = Capsule(start, start + 0.2 * np.array([np.cos(heading), np.sin(heading), 0.0]), rng.uniform(0.0, 0.03))
        assert compute_proximity(link, box).distance == pytest.approx(brute_force_segment_box(link, box), abs=1e-9)


@pytest.mark.parametrize("kind", ["sphere", "capsule", "box"])
def test_proximity_is_self_consistent(rng: np.random.Generator, kind: str) -> None:
    for link, obstacle in separated_pairs(rng, kind, 200):
        p = compute_proximity(link, obstacle)  # type: ignore[arg-type]
        np.testing.assert_allclose(p.point_on_link - p.point_on_obstacle, p.distance * p.normal, atol=1e-12)
        assert np.linalg.norm(p.normal) == pytest.approx(1.0)


def test_fcl_answers_for_general_shapes(rng: np.random.Generator) -> None:
    """A box given to fcl as a convex hull (a general shape) agrees with our closed-form box."""
    for link, box in separated_pairs(rng, "box", 50, link_radius=0.0):
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * box.half_extents
        vertices = corners @ box.rotation.T + box.center
        faces = [
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
        ]
        hull = fcl.Convex(vertices, len(faces), np.hstack([np.full((len(faces), 1), 3), faces]).ravel())
        theirs = compute_proximity_fcl(link, fcl.CollisionObject(hull, fcl.Transform()))
        assert theirs.distance == pytest.approx(compute_proximity(link, box).distance, abs=1e-6)


def test_overlap_gives_the_penetration_depth() -> None:
    link = Capsule(np.array([0.0, -1.0, 0.0]), np.array([0.0, 1.0, 0.0]), 0.05)
    assert compute_proximity(link, Sphere(np.array([0.1, 0.0, 0.0]), 0.08)).distance == pytest.approx(-0.03)
    assert compute_proximity(link, Box(np.array([0.12, 0.0, 0.0]), np.array([0.1, 0.1, 0.1]))).distance == pytest.approx(-0.03)
    assert compute_proximity_fcl(link, Sphere(np.array([0.1, 0.0, 0.0]), 0.08)).distance < 0.0


def _parallel(link: Capsule, obstacle: object) -> bool:
    if not isinstance(obstacle, Capsule):
        return False
    a, b = link.end - link.start, obstacle.end - obstacle.start
    return bool(np.linalg.norm(np.cross(a, b)) < 1e-6 * np.linalg.norm(a) * np.linalg.norm(b))


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: Sphere(np.zeros(3), -0.1), "radius must be >= 0, got -0.1"),
        (lambda: Capsule(np.zeros(3), np.ones(3), -1.0), "radius must be >= 0, got -1.0"),
        (lambda: Box(np.zeros(3), np.array([0.1, 0.0, 0.1])), r"half_extents must be > 0, got half_extents\[1\] = 0.0"),
        (lambda: Box(np.zeros(3), np.ones(3), 2.0 * np.eye(3)), "rotation must be a rotation matrix"),
        (lambda: Sphere(np.array([0.0, np.nan, 0.0]), 0.1), "center must be finite, got nan at index 1"),
        (lambda: compute_proximity(Capsule(np.zeros(3), np.ones(3), 0.0), "wall"), "obstacle must be a Sphere, Capsule or Box"),
    ],
)
def test_bad_shapes_raise_value_error(make: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make()  # type: ignore[operator]
