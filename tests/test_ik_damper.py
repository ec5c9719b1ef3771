"""Damped-least-squares IK, the velocity damper and the per-link nearest-obstacle query."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from conftest import random_chain
from controllers import DampingParams, NewtonController, PotentialField, forward_kinematics, planar_arm
from controllers.batch import bounded_newton_steps
from controllers.bounded import BoundedController
from controllers.damper import (
    certify_margin,
    compute_damper_projection,
    compute_damper_rows,
    compute_damper_scale,
    compute_gap_rows,
    least_distance,
)
from controllers.ik import solve_ik
from controllers.kinematics import compute_ee_jacobian
from controllers.paper import PAPER_SETUP, TEST2
from controllers.potentials.params import PotentialParams
from controllers.shapes import Sphere
from controllers.sweep import CONTACT_TOLERANCE, compute_sweep_radii, find_sweep_entry


@pytest.mark.parametrize("seed", range(5))
def test_ik_reaches_reachable_goals(seed: int) -> None:
    rng = np.random.default_rng(seed)
    chain = random_chain(rng, 7) if seed % 2 else planar_arm(15)
    goal = forward_kinematics(chain, rng.uniform(-1.0, 1.0, chain.n_joints)).ee_position
    result = solve_ik(chain, goal, rng.uniform(-1.0, 1.0, chain.n_joints), tolerance=1e-6, max_iterations=2000)
    assert result.reached and result.error <= 1e-6
    np.testing.assert_allclose(forward_kinematics(chain, result.q).ee_position, goal, atol=1e-6)


def test_one_ik_step_is_the_newton_step_without_obstacles(rng: np.random.Generator) -> None:
    chain = planar_arm(15)
    goal = np.array([0.5, 1.0, 0.0])
    q = rng.uniform(-0.5, 0.5, 15)
    newton = NewtonController(PotentialField(chain, goal), 0.5, damping=DampingParams(0.01, 0.01))
    ik = solve_ik(chain, goal, q, damping=0.01, step_size=0.5, tolerance=1e-12, max_iterations=1)
    np.testing.assert_allclose(ik.q - q, newton.compute_step(q).step, atol=1e-9)


def test_ik_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match=r"step_size must lie in \(0, 1\]"):
        solve_ik(planar_arm(3), np.zeros(3), np.zeros(3), step_size=1.5)
    with pytest.raises(ValueError, match="damping must be > 0"):
        solve_ik(planar_arm(3), np.zeros(3), np.zeros(3), damping=0.0)


def gap_closing(field: PotentialField, q: np.ndarray, step: np.ndarray) -> np.ndarray:
    """First-order closing speed of every link-obstacle gap for ``step``, by finite differences of the distances."""
    h = 1e-7
    return -(field.compute_obstacle_distances(q + h * step) - field.compute_obstacle_distances(q - h * step)) / (2 * h)


def test_damped_step_closes_at_most_the_fraction_of_every_gap(rng: np.random.Generator) -> None:
    field = PAPER_SETUP.make_field(TEST2)
    limited = 0
    for _ in range(30):
        q = rng.normal(scale=0.1, size=15)
        if field.evaluate(q, with_gradient=False).violation is not None:
            continue
        step = rng.normal(scale=0.05, size=15)
        scale = compute_damper_scale(field, q, step, 0.5)
        assert 0.0 < scale <= 1.0
        gaps = field.compute_obstacle_distances(q) - field.params.obstacles.rho0
        closing = gap_closing(field, q, scale * step)
        assert np.all(closing <= 0.5 * gaps + 1e-6)
        limited += scale < 1.0
    assert limited > 0  # the damper acted in some cases


def test_damper_leaves_slow_or_receding_steps_alone() -> None:
    field = PAPER_SETUP.make_field(TEST2)
    q = PAPER_SETUP.start_configuration()
    assert compute_damper_scale(field, q, np.zeros(15)) == 1.0
    assert compute_damper_scale(PotentialField(field.chain, field.goal), q, np.ones(15)) == 1.0  # no obstacles
    with pytest.raises(ValueError, match=r"fraction must lie in \(0.0, 1.0\]"):
        compute_damper_scale(field, q, np.zeros(15), 0.0)


def test_nearest_obstacles_agree_with_the_distance_matrix(rng: np.random.Generator) -> None:
    field = PAPER_SETUP.make_field(TEST2)
    q = rng.normal(scale=0.2, size=15)
    nearest = field.compute_nearest_obstacles(q)
    distances = field.compute_obstacle_distances(q)
    np.testing.assert_allclose(nearest.distance, distances.min(axis=1), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(nearest.offset, axis=1), np.abs(nearest.distance), atol=1e-12)
    np.testing.assert_allclose(nearest.ee_position, forward_kinematics(field.chain, q).ee_position, atol=1e-12)
    empty = PotentialField(field.chain, field.goal).compute_nearest_obstacles(q)
    assert np.all(np.isinf(empty.distance)) and np.all(empty.offset == 0.0)
    assert compute_ee_jacobian(field.chain, forward_kinematics(field.chain, q)).shape == (3, 15)


def test_damper_stops_a_sideways_step_whose_curvature_would_cross_a_tiny_gap() -> None:
    # Two 1 m links bent at a right angle: link 0 up to the elbow (0, 1), link 1 west from it. A sphere sits
    # right above the elbow, 1 um outside its zone. Turning the base by -0.02 rad moves the elbow sideways
    # (no first-order approach, so the first-order bound passes the step whole), but tilts link 1 up: at
    # x = 0 it rises by (1 / cos 0.02 - 1) m = 0.2 mm, through the 1 um gap.
    chain = planar_arm(2, link_length=1.0)
    rho0 = PotentialParams().obstacles.rho0
    gap = 1e-6
    radius = 0.1
    field = PotentialField(chain, np.array([0.5, 0.5, 0.0]), (Sphere(np.array([0.0, 1.0 + rho0 + gap + radius, 0.0]), radius),))
    q = np.array([0.0, np.pi / 2])
    step = np.array([-0.02, 0.0])
    assert field.evaluate(q).min_clearance == pytest.approx(gap, abs=1e-12)
    assert np.all(gap_closing(field, q, step) <= 1e-9)  # only the curvature closes it
    radii = compute_sweep_radii(chain)
    assert find_sweep_entry(field, q, step, radii) is not None  # the whole step would enter the zone
    scale = compute_damper_scale(field, q, step, 0.5)
    assert 0.0 < scale < 1.0
    assert find_sweep_entry(field, q, scale * step, radii) is None
    # Away from contact the certificate changes nothing: the same step with the sphere 1 cm off passes whole.
    far = PotentialField(chain, field.goal, (Sphere(np.array([0.0, 1.0 + rho0 + 0.01 + radius, 0.0]), radius),))
    assert compute_damper_scale(far, q, step, 0.5) == 1.0


def sphere_beside_the_tip(chain, q: np.ndarray, clearance: float) -> PotentialField:
    """A field whose one sphere sits beside the straight arm's last link (up +y; turning joints moves it towards -x),
    ``clearance`` [m] outside its zone."""
    radius = 0.05
    probe = PotentialField(chain, np.array([0.5, 0.5, 0.0]), (Sphere(np.array([-1.0, 2.9, 0.0]), radius),))
    nearer = -1.0 + (probe.evaluate(q).min_clearance - clearance)  # the clearance is linear in the sphere's x
    return PotentialField(chain, probe.goal, (Sphere(np.array([nearer, 2.9, 0.0]), radius),))


@pytest.mark.parametrize("gap", [4e-6, 5e-6])
def test_a_certified_step_stays_clear_from_the_worst_configuration_within_the_angle_error(gap: float) -> None:
    # Rounded angles (float32) put the arm up to e = 1.25e-7 rad per joint from where the damper believes it is,
    # which moves the last link's point beside the sphere by some 2.8 um. Turning every joint by +e moves it towards
    # the sphere the most (the worst corner of the box of errors); from there the step the damper certified with
    # angle_error e must stay clear, where the step it certifies without one enters the zone.
    chain = planar_arm(15)
    q = np.zeros(15)
    field = sphere_beside_the_tip(chain, q, gap)
    assert field.evaluate(q).min_clearance == pytest.approx(gap, abs=1e-12)
    error = 1.25e-7
    worst = q + error  # every joint turned towards the sphere
    assert field.evaluate(worst).min_clearance > CONTACT_TOLERANCE  # the arm itself is clear there
    step = np.zeros(15)
    step[0] = 0.02  # swings the whole arm into the sphere
    radii = compute_sweep_radii(chain)
    blind = compute_damper_scale(field, q, step, 0.5)
    assert blind > 0.0 and find_sweep_entry(field, q, blind * step, radii) is None
    assert find_sweep_entry(field, worst, blind * step, radii) is not None  # without the angle error: enters
    scale = compute_damper_scale(field, q, step, 0.5, angle_error=error)
    assert 0.0 < scale < blind
    assert find_sweep_entry(field, worst, scale * step, radii) is None
    assert field.evaluate(q + scale * step).min_clearance > certify_margin(chain, error)


def test_the_certificates_margin_bounds_how_far_an_angle_error_moves_any_link() -> None:
    # Checked by brute force on a general 3D chain: every corner of the box |dq_j| <= e moves no point of any link
    # further than certify_margin (e times the largest sum over joints of the sweep's bounds).
    rng = np.random.default_rng(3)
    chain = random_chain(rng, 7)
    error = 1e-3
    margin = certify_margin(chain, error)
    assert certify_margin(chain) == 0.0
    along = np.linspace(0.0, 1.0, 5)[:, None]

    def link_points(q: np.ndarray) -> np.ndarray:
        segments = forward_kinematics(chain, q).link_segments
        return segments[:, :1] + along[None] * (segments[:, 1:] - segments[:, :1])

    for _ in range(3):
        q = rng.uniform(-2.0, 2.0, 7)
        points = link_points(q)
        largest = 0.0
        for corner in range(2**7):
            signs = np.array([1.0 if corner >> j & 1 else -1.0 for j in range(7)])
            moved = link_points(q + error * signs)
            largest = max(largest, float(np.linalg.norm(moved - points, axis=-1).max()))
        assert 0.0 < largest <= margin


def test_an_arm_within_the_certificates_margin_is_held_still() -> None:
    chain = planar_arm(15)
    q = np.zeros(15)
    error = 1.25e-7
    field = sphere_beside_the_tip(chain, q, 0.5 * certify_margin(chain, error))
    away = np.zeros(15)
    away[0] = -0.02
    assert compute_damper_scale(field, q, away, 0.5) == 1.0  # without the angle error the step away passes whole
    assert compute_damper_scale(field, q, away, 0.5, angle_error=error) == 0.0  # no motion can be certified
    with pytest.raises(ValueError, match="angle_error must be >= 0, got -1e-07"):
        compute_damper_scale(field, q, away, 0.5, angle_error=-1e-7)


@pytest.mark.parametrize("gap", [1.5e-6, 4e-6, 2e-5, 5e-4])
def test_the_batched_steps_allow_for_the_angle_error_as_the_bounded_controller_does(gap: float) -> None:
    # Near contact, where the certificate acts: the batch (the experts' labels) and the controller agree bit for bit,
    # and within the margin (1.5 um < 3.0 um) both hold the arm still where, without the error, it would move.
    chain = planar_arm(15)
    q = np.zeros(15)
    field = sphere_beside_the_tip(chain, q, gap)
    error = 1.25e-7
    for angle_error in (0.0, error):
        controller = BoundedController(NewtonController(field, 1.0), 0.02, 0.5, angle_error)
        batch = bounded_newton_steps([field], q[None, :], 0.02, 0.5, 1.0, angle_error=angle_error)[0]
        np.testing.assert_array_equal(batch, controller.compute_step(q).step)
    held = bounded_newton_steps([field], q[None, :], 0.02, 0.5, 1.0, angle_error=error)[0]
    free = bounded_newton_steps([field], q[None, :], 0.02, 0.5, 1.0)[0]
    assert np.any(free != 0.0)
    assert np.all(held == 0.0) == (gap < certify_margin(chain, error))


def test_gap_rows_give_every_links_nearest_gap_and_its_first_order_closing(rng: np.random.Generator) -> None:
    field = PAPER_SETUP.make_field(TEST2)
    rho0 = field.params.obstacles.rho0
    for _ in range(5):
        q = rng.normal(scale=0.1, size=15)
        gaps, rows = compute_gap_rows(field, q)
        np.testing.assert_allclose(gaps, field.compute_nearest_obstacles(q).distance - rho0, atol=1e-12)
        step = rng.normal(scale=0.05, size=15)
        nearest = np.argmin(field.compute_obstacle_distances(q), axis=1)
        closing = gap_closing(field, q, step)[np.arange(15), nearest]
        np.testing.assert_allclose(rows @ step, closing, atol=1e-6)


def test_damper_rows_give_every_pairs_gap_and_its_first_order_closing(rng: np.random.Generator) -> None:
    field = PAPER_SETUP.make_field(TEST2)
    rho0 = field.params.obstacles.rho0
    for _ in range(5):
        q = rng.normal(scale=0.1, size=15)
        gaps, rows = compute_damper_rows(field, q)
        distances = field.compute_obstacle_distances(q)
        np.testing.assert_allclose(gaps, distances.ravel() - rho0, atol=1e-12)  # pair i K + k: link i, obstacle k
        step = rng.normal(scale=0.05, size=15)
        np.testing.assert_allclose(rows @ step, gap_closing(field, q, step).ravel(), atol=1e-6)


def test_least_distance_agrees_with_slsqp_and_detects_infeasibility(rng: np.random.Generator) -> None:
    for _ in range(20):
        g = rng.normal(size=(8, 5))
        h = g @ rng.normal(size=5) - rng.uniform(0.0, 1.0, 8)  # feasible: that point meets every row
        x = least_distance(g, h)
        assert x is not None and np.all(g @ x >= h - 1e-9)
        constraints = {"type": "ineq", "fun": lambda y, g=g, h=h: g @ y - h, "jac": lambda y, g=g: g}
        second = minimize(lambda y: y @ y, np.zeros(5), jac=lambda y: 2 * y, constraints=constraints, method="SLSQP")
        assert second.success
        np.testing.assert_allclose(x, second.x, atol=1e-6)
    # x >= 1 and -x >= 0 have no solution.
    assert least_distance(np.array([[1.0], [-1.0]]), np.array([1.0, 0.0])) is None
    # Nor do constraints that contradict one another by a hair, where NNLS stops short of its optimum.
    for margin in np.geomspace(1e-9, 1e-3, 40):
        g = rng.normal(size=(8, 5))
        h = g @ rng.normal(size=5) - rng.uniform(0.0, 1.0, 8)
        g, h = np.vstack([g, -g[:1]]), np.concatenate([h, -h[:1] + margin])  # g_0 x >= h_0 and g_0 x <= h_0 - margin
        assert least_distance(g, h) is None, margin


def projection_case(
    rng: np.random.Generator, least_gap: float = 0.005
) -> tuple[PotentialField, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A configuration of TEST2 whose every gap exceeds ``least_gap`` [m], one within 5 cm, a random full step and its box."""
    field = PAPER_SETUP.make_field(TEST2)
    while True:
        q = rng.normal(scale=0.3, size=15)
        if least_gap < np.min(compute_damper_rows(field, q)[0]) < 0.05:
            break
    step = rng.uniform(-0.02, 0.02, 15)
    return field, q, step, np.full(15, -0.02), np.full(15, 0.02)


def test_damper_projection_is_the_nearest_step_that_meets_every_bound(rng: np.random.Generator) -> None:
    # Every gap beyond d_s, where the projection's bounds are the damper's.
    fraction, security = 0.5, 0.005
    turned = 0
    for _ in range(40):
        field, q, step, low, high = projection_case(rng)
        projected = compute_damper_projection(field, q, step, low, high, fraction, security)
        assert projected is not None
        gaps, rows = compute_damper_rows(field, q)
        bounds = fraction * np.maximum(gaps - security, 0.0)
        assert np.all(rows @ projected <= bounds + 1e-12) and np.all((low <= projected) & (projected <= high))
        # Checked by a second method: the same bounds by finite differences of the distances.
        assert np.all(gap_closing(field, q, projected).ravel() <= bounds + 1e-6)
        if np.array_equal(projected, step):
            continue
        turned += 1
        # The scale's step meets the same bounds, so the projection is at least as near the proposed one.
        scaled = compute_damper_scale(field, q, step, fraction, security) * step
        assert np.linalg.norm(projected - step) <= np.linalg.norm(scaled - step) + 1e-12
        # And a general solver finds none nearer.
        constraints = [
            {"type": "ineq", "fun": lambda y, r=rows, b=bounds: b - r @ y, "jac": lambda y, r=rows: -r},
        ]
        second = minimize(
            lambda y, p=step: (y - p) @ (y - p),
            np.zeros(15),
            jac=lambda y, p=step: 2 * (y - p),
            bounds=list(zip(low, high, strict=True)),
            constraints=constraints,
            method="SLSQP",
            options={"ftol": 1e-14, "maxiter": 500},
        )
        assert second.success
        assert np.linalg.norm(projected - step) <= np.linalg.norm(second.x - step) + 1e-7
    assert turned >= 10, "too few steps needed projecting: the checks above were nearly empty"


def test_within_the_security_distance_the_projected_step_opens_the_gap_again(rng: np.random.Generator) -> None:
    fraction, security = 0.5, 0.05  # a wide d_s, so that random configurations fall within it
    opened = 0
    for _ in range(20):
        field, q, step, low, high = projection_case(rng, least_gap=0.0)
        gaps, rows = compute_damper_rows(field, q)
        if np.min(gaps) >= security:
            continue
        projected = compute_damper_projection(field, q, step, low, high, fraction, security)
        assert projected is not None
        restoring = fraction * (gaps - security)
        damper = fraction * np.maximum(gaps - security, 0.0)
        assert np.all(rows @ projected <= damper + 1e-12)  # always the damper's bounds
        if np.all(rows @ projected <= restoring + 1e-12):
            opened += 1
            within = gaps < security
            assert np.all(gap_closing(field, q, projected).ravel()[within] < 0.0)  # every gap within d_s opens
    assert opened >= 5, f"only {opened} cases opened their gaps: the check above was nearly empty"


def test_damper_projection_passes_a_safe_step_and_refuses_contact_and_a_bad_box() -> None:
    field = PAPER_SETUP.make_field(TEST2)
    q, low, high = np.zeros(15), np.full(15, -0.02), np.full(15, 0.02)
    step = np.full(15, 1e-4)
    np.testing.assert_array_equal(compute_damper_projection(field, q, step, low, high, 0.5), step)
    with pytest.raises(ValueError, match=r"low\[3\] = 0.01 must be <= 0"):
        compute_damper_projection(field, q, step, np.where(np.arange(15) == 3, 0.01, -0.02), high)
    chain = planar_arm(2, link_length=1.0)
    inside = PotentialField(chain, np.array([0.5, 0.5, 0.0]), (Sphere(np.array([0.0, 1.0, 0.0]), 0.1),))
    assert compute_damper_projection(inside, np.array([0.0, np.pi / 2]), np.zeros(2), np.full(2, -0.1), np.full(2, 0.1)) is None
