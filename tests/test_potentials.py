"""Cartesian gradients and Hessians of every potential against finite differences."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from numpy.typing import NDArray

from conftest import central_difference, random_rotation
from controllers import AttractionParams, Box, Capsule, RepulsionParams, Sphere
from controllers.potentials import (
    PotentialDerivatives,
    compute_attraction,
    compute_joint_limit_repulsion,
    compute_khatib_profile,
    compute_obstacle_repulsion,
    compute_self_collision_repulsion,
)

PARAMS = RepulsionParams(gain=1e-3, rho0=0.02, rho1=0.2)


def assert_derivatives_match(
    terms: Callable[[NDArray[np.float64]], PotentialDerivatives], x: NDArray[np.float64], h: float = 1e-6
) -> None:
    """Analytic gradient vs FD of the value, analytic Hessian vs FD of the analytic gradient."""
    value = lambda p: terms(p).value  # noqa: E731
    gradient = lambda p: terms(p).gradient  # noqa: E731
    g, hess = gradient(x), terms(x).hessian
    scale = max(1.0, float(np.abs(hess).max()))
    np.testing.assert_allclose(g, central_difference(value, x, h), rtol=1e-6, atol=1e-7 * scale)
    np.testing.assert_allclose(hess, central_difference(gradient, x, h), rtol=1e-5, atol=1e-6 * scale)
    np.testing.assert_allclose(hess, hess.T, atol=1e-12 * scale)


def outside_point(rng: np.random.Generator, surface: NDArray[np.float64], outward: NDArray[np.float64]) -> NDArray[np.float64]:
    """A point at a repulsion distance inside (rho0, rho1), away from the kink at rho1."""
    return surface + rng.uniform(PARAMS.rho0 + 0.02, PARAMS.rho1 - 0.02) * outward / np.linalg.norm(outward)


def test_khatib_profile_derivatives(rng: np.random.Generator) -> None:
    for rho in rng.uniform(PARAMS.rho0 + 0.005, PARAMS.rho1 - 0.005, 20):
        _, slope, curvature = compute_khatib_profile(rho, PARAMS)
        f = lambda r: np.array(compute_khatib_profile(float(r[0]), PARAMS))  # noqa: E731
        numeric = central_difference(f, np.array([rho]), 1e-7)[:, 0]
        assert slope == pytest.approx(numeric[0], rel=1e-6)
        assert curvature == pytest.approx(numeric[1], rel=1e-5)
    assert compute_khatib_profile(PARAMS.rho1 + 1e-9, PARAMS) == (0.0, 0.0, 0.0)
    assert compute_khatib_profile(PARAMS.rho1, PARAMS)[0] == pytest.approx(0.0, abs=1e-12)  # continuous at rho1


def test_attraction_derivatives(rng: np.random.Generator) -> None:
    goal, params = rng.normal(size=3), AttractionParams(2.5)
    assert_derivatives_match(lambda x: compute_attraction(x, goal, params), rng.normal(size=3))


def _check_repulsion(obstacle: object, x: NDArray[np.float64], link_radius: float = 0.0) -> None:
    assert_derivatives_match(lambda p: compute_obstacle_repulsion(p, obstacle, PARAMS, link_radius), x)  # type: ignore[arg-type]


def test_sphere_repulsion_derivatives(rng: np.random.Generator) -> None:
    for _ in range(20):
        sphere = Sphere(rng.normal(size=3), rng.uniform(0.0, 0.2))
        direction = rng.normal(size=3)
        _check_repulsion(
            sphere, outside_point(rng, sphere.center + sphere.radius * direction / np.linalg.norm(direction), direction)
        )


@pytest.mark.parametrize("feature", ["interior", "end"])
def test_capsule_repulsion_derivatives(rng: np.random.Generator, feature: str) -> None:
    for _ in range(20):
        capsule = Capsule(rng.normal(size=3), rng.normal(size=3), rng.uniform(0.0, 0.1))
        axis = capsule.end - capsule.start
        side = np.cross(axis, rng.normal(size=3))
        if feature == "interior":
            core = capsule.start + rng.uniform(0.2, 0.8) * axis
            direction = side
        else:
            core = capsule.end
            direction = axis / np.linalg.norm(axis) + 0.5 * side / np.linalg.norm(side)
        _check_repulsion(capsule, outside_point(rng, core + capsule.radius * direction / np.linalg.norm(direction), direction))


@pytest.mark.parametrize("outside_axes", [1, 2, 3], ids=["face", "edge", "corner"])
def test_box_repulsion_derivatives(rng: np.random.Generator, outside_axes: int) -> None:
    for _ in range(20):
        box = Box(rng.normal(size=3), rng.uniform(0.1, 0.4, 3), random_rotation(rng))
        signs = rng.choice([-1.0, 1.0], 3)
        local_surface = rng.uniform(-0.7, 0.7, 3) * box.half_extents
        local_surface[:outside_axes] = signs[:outside_axes] * box.half_extents[:outside_axes]
        local_out = np.zeros(3)
        local_out[:outside_axes] = signs[:outside_axes] * rng.uniform(0.5, 1.0, outside_axes)
        surface = box.center + box.rotation @ local_surface
        _check_repulsion(box, outside_point(rng, surface, box.rotation @ local_out))


def test_repulsion_with_link_radius(rng: np.random.Generator) -> None:
    sphere = Sphere(np.zeros(3), 0.1)
    _check_repulsion(sphere, np.array([0.0, 0.1 + 0.03 + 0.08, 0.0]), link_radius=0.03)


def test_self_collision_derivatives(rng: np.random.Generator) -> None:
    for _ in range(20):
        direction = rng.normal(size=3)
        v = outside_point(rng, 0.04 * direction / np.linalg.norm(direction), direction)
        assert_derivatives_match(lambda x: compute_self_collision_repulsion(x, 0.04, PARAMS), v)


def test_joint_limit_derivatives(rng: np.random.Generator) -> None:
    limits = np.tile([-1.0, 1.0], (7, 1))
    limits[3] = [-np.inf, np.inf]
    params = RepulsionParams(gain=1e-2, rho0=0.05, rho1=0.3)
    for _ in range(20):
        q = rng.uniform(-0.9, 0.9, 7)
        # Stay off the kinks at rho1 so that central differences see one smooth piece.
        q = np.where(np.abs(np.abs(q) - 0.7) < 1e-3, q + 0.01, q)
        assert_derivatives_match(lambda x: compute_joint_limit_repulsion(x, limits, params), q)
        hessian = compute_joint_limit_repulsion(q, limits, params).hessian
        assert np.all(hessian == np.diag(np.diag(hessian)))


def test_repulsion_is_zero_beyond_the_influence_radius() -> None:
    terms = compute_obstacle_repulsion(np.array([0.0, 1.0, 0.0]), Sphere(np.zeros(3), 0.1), PARAMS)
    assert terms.value == 0.0
    assert np.all(terms.gradient == 0.0) and np.all(terms.hessian == 0.0)


def test_repulsion_curves_down_tangentially() -> None:
    """The documented source of indefinite Hessians: negative curvature around a sphere."""
    terms = compute_obstacle_repulsion(np.array([0.0, 0.15, 0.0]), Sphere(np.zeros(3), 0.05), PARAMS)
    eigenvalues = np.linalg.eigvalsh(terms.hessian)
    assert eigenvalues[0] < 0.0 < eigenvalues[-1]


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: RepulsionParams(1e-3, 0.2, 0.2), "rho0 must be < rho1"),
        (lambda: RepulsionParams(1e-3, 0.3, 0.2), r"rho0 must be < rho1 .* got rho0=0.3, rho1=0.2"),
        (lambda: RepulsionParams(-1.0, 0.0, 0.2), "repulsion gain must be > 0, got -1.0"),
        (lambda: RepulsionParams(1.0, -0.1, 0.2), "rho0 must be >= 0, got -0.1"),
        (lambda: AttractionParams(0.0), "attraction gain must be > 0, got 0.0"),
        (lambda: compute_khatib_profile(0.01, PARAMS), "rho must be > rho0 = 0.02"),
        (lambda: compute_obstacle_repulsion(np.zeros(3), Sphere(np.zeros(3), 0.1), PARAMS), "inside the forbidden zone"),
        (
            lambda: compute_joint_limit_repulsion(np.array([0.99]), [[-1.0, 1.0]], RepulsionParams(1.0, 0.05, 0.2)),
            "joint 0 is inside",
        ),
    ],
)
def test_bad_potential_input_raises(make: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make()  # type: ignore[operator]
