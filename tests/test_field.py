"""The joint-space gradient (eq. 4) and Gauss-Newton Hessian (eq. 3) of the total potential."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from conftest import central_difference, random_chain, random_rotation
from controllers import (
    AttractionParams,
    Box,
    Capsule,
    PotentialField,
    PotentialParams,
    RepulsionParams,
    SerialChain,
    Sphere,
    compute_proximity,
    forward_kinematics,
    planar_arm,
)
from controllers.kinematics import compute_ee_jacobian
from controllers.paper import PAPER_SETUP, TEST1, TEST2
from controllers.potentials import compute_obstacle_repulsion, compute_self_collision_repulsion

OBSTACLE = RepulsionParams(gain=1e-3, rho0=0.01, rho1=0.25)
SELF = RepulsionParams(gain=1e-4, rho0=0.005, rho1=0.3)
LIMITS = RepulsionParams(gain=1e-3, rho0=0.02, rho1=2.0)


def cluttered_field(rng: np.random.Generator, chain: SerialChain, with_extensions: bool) -> PotentialField:
    center = forward_kinematics(chain, np.zeros(chain.n_joints)).joint_origins.mean(axis=0)
    obstacles = (
        Sphere(center + rng.normal(scale=0.3, size=3), 0.05),
        Capsule(center + rng.normal(scale=0.3, size=3), center + rng.normal(scale=0.3, size=3), 0.03),
        Box(center + rng.normal(scale=0.3, size=3), np.array([0.05, 0.08, 0.04]), random_rotation(rng)),
        Sphere(center + rng.normal(scale=0.3, size=3), 0.02),
    )
    params = PotentialParams(
        attraction=AttractionParams(1.5),
        obstacles=OBSTACLE,
        self_collision=SELF if with_extensions else None,
        joint_limits=LIMITS if with_extensions else None,
    )
    return PotentialField(chain, center + rng.normal(scale=0.3, size=3), obstacles, params)


def smooth_configuration(rng: np.random.Generator, field: PotentialField, spread: float) -> NDArray[np.float64] | None:
    """A configuration outside every forbidden zone, with no pair near the rho1 kink of eq. 6, if one is found."""
    for _ in range(200):
        q = rng.uniform(-spread, spread, field.n_joints)
        evaluation = field.evaluate(q, with_gradient=False)
        distances = field.compute_obstacle_distances(q)
        if evaluation.violation is None and evaluation.n_active_pairs > 0 and np.all(np.abs(distances - OBSTACLE.rho1) > 1e-3):
            return q
    return None


def random_cases(
    rng: np.random.Generator, n: int, with_extensions: bool, count: int
) -> list[tuple[PotentialField, NDArray[np.float64]]]:
    """``count`` (field, configuration) pairs with active repulsion; scenes without a valid configuration are redrawn."""
    cases: list[tuple[PotentialField, NDArray[np.float64]]] = []
    while len(cases) < count:
        field = cluttered_field(rng, random_chain(rng, n), with_extensions)
        q = smooth_configuration(rng, field, 1.5)
        if q is not None:
            cases.append((field, q))
    return cases


@pytest.mark.parametrize("n", [2, 7, 15])
@pytest.mark.parametrize("with_extensions", [False, True])
def test_gradient_matches_finite_differences_of_the_total_potential(
    rng: np.random.Generator, n: int, with_extensions: bool
) -> None:
    for field, q in random_cases(rng, n, with_extensions, 4):
        evaluation = field.evaluate(q)
        numeric = central_difference(field.compute_potential, q, 1e-7)
        np.testing.assert_allclose(evaluation.gradient, numeric, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(numeric).max()))


@pytest.mark.parametrize("scene", [TEST1, TEST2], ids=["test1", "test2"])
def test_gradient_matches_finite_differences_in_the_paper_scenes(rng: np.random.Generator, scene) -> None:  # type: ignore[no-untyped-def]
    field = PAPER_SETUP.make_field(scene)
    for _ in range(5):
        q = rng.normal(scale=0.15, size=15)
        evaluation = field.evaluate(q)
        if evaluation.violation is not None:
            continue
        numeric = central_difference(field.compute_potential, q, 1e-7)
        np.testing.assert_allclose(evaluation.gradient, numeric, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(numeric).max()))


def fixed_point_jacobian(
    chain: SerialChain, q: NDArray[np.float64], link: int, point: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Jacobian of a world point rigidly attached to ``link``, by finite differences of the kinematics."""
    pose = forward_kinematics(chain, q)
    local = pose.link_rotations[link].T @ (point - pose.joint_origins[link])

    def world(qq: NDArray[np.float64]) -> NDArray[np.float64]:
        p = forward_kinematics(chain, qq)
        return p.joint_origins[link] + p.link_rotations[link] @ local

    return central_difference(world, q)


def gauss_newton_by_definition(field: PotentialField, q: NDArray[np.float64]) -> tuple[NDArray[np.float64], dict[str, int]]:
    """Eq. 3 assembled term by term from the public API: H = sum_k J_k^T (Cartesian Hessian of u_k) J_k.

    Also returns how many terms of each kind were active.
    """
    chain, params = field.chain, field.params
    counts = {"obstacle": 0, "self_collision": 0, "joint_limit": 0}
    pose = forward_kinematics(chain, q)
    jacobian_ee = fixed_point_jacobian(chain, q, chain.n_joints - 1, pose.ee_position)
    hessian = params.attraction.gain * jacobian_ee.T @ jacobian_ee
    for link in range(chain.n_joints):
        capsule = Capsule(pose.link_segments[link, 0], pose.link_segments[link, 1], chain.link_radii[link])
        for obstacle in field.obstacles:
            proximity = compute_proximity(capsule, obstacle)
            if proximity.distance > params.obstacles.rho1:
                continue
            control = proximity.point_on_link + chain.link_radii[link] * proximity.normal  # on the link's core
            cartesian = compute_obstacle_repulsion(control, obstacle, params.obstacles, chain.link_radii[link]).hessian
            jacobian = fixed_point_jacobian(chain, q, link, control)
            hessian += jacobian.T @ cartesian @ jacobian
            counts["obstacle"] += 1
    if params.self_collision is not None:
        for a in range(chain.n_joints):
            for b in range(a + 2, chain.n_joints):
                proximity = compute_proximity(
                    Capsule(pose.link_segments[a, 0], pose.link_segments[a, 1], chain.link_radii[a]),
                    Capsule(pose.link_segments[b, 0], pose.link_segments[b, 1], chain.link_radii[b]),
                )
                if proximity.distance > params.self_collision.rho1:
                    continue
                point_a = proximity.point_on_link + chain.link_radii[a] * proximity.normal
                point_b = proximity.point_on_obstacle - chain.link_radii[b] * proximity.normal
                cartesian = compute_self_collision_repulsion(
                    point_a - point_b, chain.link_radii[a] + chain.link_radii[b], params.self_collision
                ).hessian
                relative = fixed_point_jacobian(chain, q, a, point_a) - fixed_point_jacobian(chain, q, b, point_b)
                hessian += relative.T @ cartesian @ relative
                counts["self_collision"] += 1
    if params.joint_limits is not None:
        limits = params.joint_limits
        for j, (low, high) in enumerate(chain.joint_limits):
            for rho in (q[j] - low, high - q[j]):
                if rho <= limits.rho1:
                    hessian[j, j] += 2.0 * limits.gain / (rho - limits.rho0) ** 3
                    counts["joint_limit"] += 1
    return hessian, counts


@pytest.mark.parametrize("n", [2, 7, 15])
@pytest.mark.parametrize("with_extensions", [False, True])
def test_gauss_newton_hessian_matches_its_definition(rng: np.random.Generator, n: int, with_extensions: bool) -> None:
    seen = {"obstacle": 0, "self_collision": 0, "joint_limit": 0}
    for field, q in random_cases(rng, n, with_extensions, 3):
        hessian = field.evaluate(q).hessian
        expected, counts = gauss_newton_by_definition(field, q)
        np.testing.assert_allclose(hessian, expected, rtol=1e-6, atol=1e-7 * max(1.0, np.abs(expected).max()))
        np.testing.assert_array_equal(hessian, hessian.T)
        seen = {kind: seen[kind] + counts[kind] for kind in seen}
    assert seen["obstacle"] > 0
    if with_extensions:
        assert seen["joint_limit"] > 0
        assert seen["self_collision"] > 0 or n < 3  # two links are adjacent: no self-collision pair exists


def test_dropped_term_is_the_second_derivative_of_the_kinematics(rng: np.random.Generator) -> None:
    """Attraction only: exact Hessian = k J^T J + sum_a k e_a d2x_a/dq2, the term eq. 3 leaves out."""
    chain = random_chain(rng, 7)
    field = PotentialField(chain, rng.normal(size=3), (), PotentialParams(attraction=AttractionParams(2.0)))
    q = rng.uniform(-1.0, 1.0, 7)
    exact = central_difference(lambda x: field.evaluate(x, with_hessian=False).gradient, q)
    error = forward_kinematics(chain, q).ee_position - field.goal
    second = central_difference(lambda x: compute_ee_jacobian(chain, forward_kinematics(chain, x)), q)  # (3, n, n)
    dropped = 2.0 * np.einsum("a,aij->ij", error, second)
    np.testing.assert_allclose(field.evaluate(q).hessian + dropped, exact, atol=1e-6)
    assert np.abs(dropped).max() > 1e-2  # the approximation is not exact away from the goal


def test_gauss_newton_hessian_is_positive_semidefinite_without_obstacles(rng: np.random.Generator) -> None:
    field = PotentialField(planar_arm(15), np.array([0.4, 1.1, 0.0]))
    eigenvalues = np.linalg.eigvalsh(field.evaluate(rng.normal(size=15)).hessian)
    assert eigenvalues.min() > -1e-12
    assert np.sum(eigenvalues > 1e-9) == 2  # rank 2 for the planar end effector: damping is required


def test_hessian_is_indefinite_near_an_obstacle() -> None:
    field = PotentialField(
        planar_arm(3), np.array([0.0, 0.6, 0.0]), (Sphere(np.array([0.06, 0.3, 0.0]), 0.02),), PotentialParams(obstacles=OBSTACLE)
    )
    eigenvalues = np.linalg.eigvalsh(field.evaluate(np.zeros(3)).hessian)
    assert eigenvalues.min() < 0.0 < eigenvalues.max()


def test_evaluation_reports_distances_and_violations() -> None:
    sphere = Sphere(np.array([0.1, 0.5, 0.0]), 0.05)
    field = PotentialField(planar_arm(3), np.array([0.3, 0.3, 0.0]), (sphere,), PotentialParams(obstacles=OBSTACLE))
    evaluation = field.evaluate(np.zeros(3))
    assert evaluation.min_distance == pytest.approx(0.05)
    assert evaluation.min_clearance == pytest.approx(0.04)
    assert (evaluation.closest_link, evaluation.closest_obstacle) == (2, 0)
    assert evaluation.violation is None
    assert evaluation.distance_to_goal == pytest.approx(np.hypot(0.3, 0.3))
    inside = PotentialField(planar_arm(3), field.goal, (Sphere(np.array([0.055, 0.5, 0.0]), 0.05),), field.params)
    evaluation = inside.evaluate(np.zeros(3))
    assert evaluation.value == np.inf
    assert evaluation.violation is not None
    assert evaluation.violation.kind == "obstacle"
    assert (evaluation.violation.first, evaluation.violation.second) == (2, 0)
    assert evaluation.violation.margin == pytest.approx(-0.005)


def test_obstacle_distance_matrix_matches_pairwise_queries(rng: np.random.Generator) -> None:
    field = cluttered_field(rng, random_chain(rng, 7), False)
    q = rng.uniform(-1.0, 1.0, 7)
    pose = forward_kinematics(field.chain, q)
    expected = [
        [
            compute_proximity(Capsule(pose.link_segments[i, 0], pose.link_segments[i, 1], field.chain.link_radii[i]), o).distance
            for o in field.obstacles
        ]
        for i in range(7)
    ]
    np.testing.assert_allclose(field.compute_obstacle_distances(q), expected, atol=1e-12)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: PotentialField(planar_arm(3), [0.0, np.nan, 0.0]), "goal must be finite, got nan at index 1"),
        (lambda: PotentialField(planar_arm(3), [0.0, 1.0]), r"goal must have shape \(3,\)"),
        (lambda: PotentialField(planar_arm(3), np.zeros(3), Sphere(np.zeros(3), 0.1)), "obstacles must be a sequence"),
        (lambda: PotentialField(planar_arm(3), np.zeros(3), ("rock",)), r"obstacles\[0\] must be a Sphere, Capsule or Box"),
        (lambda: PotentialField("arm", np.zeros(3)), "chain must be a SerialChain"),
        (lambda: PotentialField(planar_arm(3), np.zeros(3)).evaluate(np.zeros(4)), r"q must have shape \(3,\)"),
        (
            lambda: PotentialField(planar_arm(3), np.zeros(3)).evaluate(np.array([0.0, np.inf, 0.0])),
            "q must be finite, got inf at index 1",
        ),
    ],
)
def test_bad_field_input_raises(make: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make()  # type: ignore[operator]
