"""Behaviour of the Newton, gradient and momentum controllers and of the planner."""

from __future__ import annotations

import numpy as np
import pytest

from controllers import (
    DampingParams,
    GradientController,
    InCollisionError,
    MomentumController,
    NewtonController,
    PotentialField,
    Sphere,
    forward_kinematics,
    plan,
    planar_arm,
)
from controllers.newton import compute_newton_direction
from controllers.paper import PAPER_SETUP, TEST1, TEST2

CONTROLLERS = {
    "newton": lambda field, alpha: NewtonController(field, alpha),
    "gradient": lambda field, alpha: GradientController(field, alpha),
    "momentum": lambda field, alpha: MomentumController(field, alpha),
}


@pytest.mark.parametrize("method", CONTROLLERS)
@pytest.mark.parametrize("normalized", [False, True])
def test_zero_step_at_the_goal_in_free_space(rng: np.random.Generator, method: str, normalized: bool) -> None:
    chain = planar_arm(15)
    q = rng.uniform(-0.5, 0.5, 15)
    field = PotentialField(chain, forward_kinematics(chain, q).ee_position)
    controller = CONTROLLERS[method](field, 0.1)
    controller.normalized = normalized
    update = controller.compute_step(q)
    np.testing.assert_array_equal(update.step, np.zeros(15))
    assert update.diagnostics.distance_to_goal == 0.0
    assert update.diagnostics.potential == 0.0
    assert update.diagnostics.min_clearance == np.inf


@pytest.mark.parametrize("scene", [TEST1, TEST2], ids=["test1", "test2"])
def test_newton_direction_descends_at_random_configurations(rng: np.random.Generator, scene) -> None:  # type: ignore[no-untyped-def]
    field = PAPER_SETUP.make_field(scene)
    controller = NewtonController(field, 1e-3)
    checked = indefinite = 0
    while checked < 30:
        q = rng.normal(scale=0.3, size=15)
        evaluation = field.evaluate(q)
        if evaluation.violation is not None:
            continue
        direction, _ = controller.compute_direction(q)
        assert evaluation.gradient @ direction > 0.0
        assert field.compute_potential(q + controller.compute_step(q).step) < evaluation.value
        indefinite += int(np.linalg.eigvalsh(evaluation.hessian).min() < -1e-9)
        checked += 1
    assert indefinite > 0  # the indefinite case was exercised


@pytest.mark.parametrize("scene", [TEST1, TEST2], ids=["test1", "test2"])
@pytest.mark.parametrize("alpha", [0.01, 0.05])
def test_potential_decreases_at_every_newton_step_of_a_plan(scene, alpha: float) -> None:  # type: ignore[no-untyped-def]
    result = plan(NewtonController(PAPER_SETUP.make_field(scene), alpha), PAPER_SETUP.start_configuration(), max_iterations=1000)
    assert not result.collided
    assert np.all(np.diff(result.potential) < 0.0)


@pytest.mark.parametrize("seed", range(5))
def test_newton_converges_in_free_space(seed: int) -> None:
    rng = np.random.default_rng(seed)
    chain = planar_arm(15)
    goal = forward_kinematics(chain, rng.uniform(-0.6, 0.6, 15)).ee_position  # reachable by construction
    result = plan(
        NewtonController(PotentialField(chain, goal), 0.5), rng.uniform(-0.6, 0.6, 15), tolerance=1e-4, max_iterations=1000
    )
    assert result.reached and not result.collided
    assert result.distance_to_goal[-1] <= 1e-4


def test_newton_equals_the_paper_step_where_the_hessian_is_positive_definite(rng: np.random.Generator) -> None:
    basis = rng.normal(size=(6, 6))
    hessian = basis @ basis.T + 0.5 * np.eye(6)
    gradient = rng.normal(size=6)
    direction, damping, sigma_min, negatives = compute_newton_direction(hessian, gradient, 1.0, 0.1)
    assert damping == 0.0 and negatives == 0 and sigma_min >= 0.5
    np.testing.assert_allclose(direction, np.linalg.solve(hessian, gradient), rtol=1e-10)


def test_damping_follows_the_smallest_singular_value() -> None:
    gradient = np.ones(3)
    _, full, _, _ = compute_newton_direction(np.diag([0.0, 1.0, 2.0]), gradient, 0.3, 0.5)
    _, partial, _, _ = compute_newton_direction(np.diag([0.25, 1.0, 2.0]), gradient, 0.3, 0.5)
    _, none, _, _ = compute_newton_direction(np.diag([0.6, 1.0, 2.0]), gradient, 0.3, 0.5)
    assert full == pytest.approx(0.3)
    assert partial == pytest.approx(0.3 * (1.0 - (0.25 / 0.5) ** 2))
    assert none == 0.0


def test_indefinite_hessian_uses_absolute_eigenvalues(rng: np.random.Generator) -> None:
    rotation, _ = np.linalg.qr(rng.normal(size=(4, 4)))
    eigenvalues = np.array([-2.0, -0.5, 1.0, 3.0])
    hessian = rotation @ np.diag(eigenvalues) @ rotation.T
    gradient = rng.normal(size=4)
    direction, damping, _, negatives = compute_newton_direction(hessian, gradient, 1.0, 0.1)
    expected = rotation @ ((rotation.T @ gradient) / np.abs(eigenvalues))
    assert negatives == 2 and damping == 0.0
    np.testing.assert_allclose(direction, expected, rtol=1e-10)
    assert gradient @ direction > 0.0


def test_normalized_steps_have_length_alpha(rng: np.random.Generator) -> None:
    field = PAPER_SETUP.make_field(TEST2)
    q = PAPER_SETUP.start_configuration()
    for make in (NewtonController, GradientController):
        step = make(field, 0.03, normalized=True).compute_step(q).step
        assert np.linalg.norm(step) == pytest.approx(0.03)


def test_momentum_accumulates_and_resets() -> None:
    field = PotentialField(planar_arm(5), np.array([0.3, 0.5, 0.0]))
    q = np.zeros(5)
    controller = MomentumController(field, 1e-2, momentum=0.5)
    first = controller.compute_step(q).step
    second = controller.compute_step(q).step
    np.testing.assert_allclose(second, 1.5 * first)
    controller.reset()
    np.testing.assert_allclose(controller.compute_step(q).step, first)
    np.testing.assert_allclose(GradientController(field, 1e-2).compute_step(q).step, first)


def test_diagnostics_report_the_field(rng: np.random.Generator) -> None:
    field = PAPER_SETUP.make_field(TEST2)
    q = PAPER_SETUP.start_configuration()
    evaluation = field.evaluate(q)
    diagnostics = NewtonController(field).compute_step(q).diagnostics
    assert diagnostics.potential == pytest.approx(evaluation.value)
    assert diagnostics.gradient_norm == pytest.approx(np.linalg.norm(evaluation.gradient))
    assert diagnostics.min_clearance == pytest.approx(evaluation.min_clearance)
    assert diagnostics.n_active_pairs == evaluation.n_active_pairs > 0
    assert diagnostics.damping > 0.0  # the Hessian of a redundant arm is singular
    assert diagnostics.distance_to_goal == pytest.approx(evaluation.distance_to_goal)
    assert GradientController(field).compute_step(q).diagnostics.damping == 0.0


@pytest.mark.parametrize("method", CONTROLLERS)
def test_step_from_inside_a_forbidden_zone_raises(method: str) -> None:
    field = PotentialField(planar_arm(3), np.array([0.3, 0.3, 0.0]), (Sphere(np.array([0.0, 0.3, 0.0]), 0.05),))
    with pytest.raises(InCollisionError, match="link 1 is inside the rho0 zone of obstacle 0"):
        CONTROLLERS[method](field, 0.1).compute_step(np.zeros(3))


@pytest.mark.parametrize("method", CONTROLLERS)
def test_bad_controller_input_raises(method: str) -> None:
    field = PotentialField(planar_arm(3), np.array([0.3, 0.3, 0.0]))
    for alpha in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError, match=r"step_size \(alpha\) must be"):
            CONTROLLERS[method](field, alpha)
    controller = CONTROLLERS[method](field, 0.1)
    with pytest.raises(ValueError, match=r"q must have shape \(3,\), got shape \(2,\)"):
        controller.compute_step(np.zeros(2))
    with pytest.raises(ValueError, match="q must be finite, got nan at index 2"):
        controller.compute_step(np.array([0.0, 0.0, np.nan]))
    with pytest.raises(ValueError, match="field must be a PotentialField"):
        CONTROLLERS[method]("field", 0.1)


def test_bad_method_parameters_raise() -> None:
    field = PotentialField(planar_arm(3), np.array([0.3, 0.3, 0.0]))
    with pytest.raises(ValueError, match=r"momentum must lie in \[0.0, 1.0\), got 1.0"):
        MomentumController(field, 0.1, momentum=1.0)
    with pytest.raises(ValueError, match=r"max_damping must be > 0, got 0\.0"):
        DampingParams(max_damping=0.0)
    with pytest.raises(ValueError, match="normalized must be True or False"):
        NewtonController(field, 0.1, normalized="yes")  # type: ignore[arg-type]


def test_bad_plan_arguments_raise() -> None:
    controller = NewtonController(PotentialField(planar_arm(3), np.array([0.3, 0.3, 0.0])))
    with pytest.raises(ValueError, match=r"tolerance must be > 0, got 0\.0"):
        plan(controller, np.zeros(3), tolerance=0.0)
    with pytest.raises(ValueError, match=r"max_iterations must be an integer >= 1, got 0"):
        plan(controller, np.zeros(3), max_iterations=0)
    with pytest.raises(ValueError, match=r"q0 must have shape \(3,\)"):
        plan(controller, np.zeros(4))


def test_plan_records_a_consistent_path() -> None:
    field = PAPER_SETUP.make_field(TEST2)
    result = plan(NewtonController(field, 0.1), PAPER_SETUP.start_configuration(), max_iterations=500)
    assert result.reached
    assert result.path.shape == (result.iterations + 1, 15)
    assert result.steps.shape == (result.iterations, 15)
    np.testing.assert_allclose(result.path[1:] - result.path[:-1], result.steps)
    assert len(result.potential) == len(result.min_clearance) == len(result.distance_to_goal) == result.iterations + 1
    assert result.distance_to_goal[-1] <= 0.02 < result.distance_to_goal[-2]
    np.testing.assert_allclose(forward_kinematics(field.chain, result.path[-1]).ee_position[:2], TEST2.goal, atol=0.02)
