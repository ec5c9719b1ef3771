"""The per-tick step rule (BoundedController), the waypoint controller and the lookahead that chooses a route."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import random_rotation
from controllers import PotentialField, forward_kinematics, plan, planar_arm
from controllers.bounded import BoundedController
from controllers.controller import ControlStep, StepDiagnostics
from controllers.damper import compute_damper_scale
from controllers.distance import compute_proximity
from controllers.lookahead import REACH_FRACTION, choose_route, point_is_outside_influence, sample_waypoints
from controllers.newton import NewtonController
from controllers.paper import PAPER_SETUP, TEST1, TEST2
from controllers.shapes import Box, Capsule, Sphere, pack_obstacles
from controllers.waypoint import WaypointController

MAX_STEP = 0.02


def paper_field(scene=TEST2, link_radius: float = 0.01) -> PotentialField:  # type: ignore[no-untyped-def]
    """A paper scene with the environments' arm (capsule links of radius ``link_radius``)."""
    chain = planar_arm(15, 0.2, link_radius)
    goal = np.array([*scene.goal, 0.0])
    return PotentialField(chain, goal, PAPER_SETUP.make_obstacles(scene), PAPER_SETUP.potential_params)


def bounded_newton(field: PotentialField) -> BoundedController:
    return BoundedController(NewtonController(field, 1.0), MAX_STEP, 0.5)


def test_bounded_step_is_the_inner_step_capped_then_damped(rng: np.random.Generator) -> None:
    field = paper_field()
    inner = NewtonController(field, 1.0)
    bounded = BoundedController(NewtonController(field, 1.0), MAX_STEP, 0.5)
    # Configurations along the arm's way to Test 2's goal (near obstacles, where the damper acts) and random ones.
    path = plan(bounded, np.zeros(15), max_iterations=300).path
    states = [*path, *(path[-1] + rng.normal(scale=0.05, size=(20, 15)))]
    capped_any = damped_any = False
    for q in states:
        if field.evaluate(q, with_gradient=False).violation is not None:
            continue
        raw = inner.compute_step(q).step
        step = bounded.compute_step(q).step
        cap = min(1.0, MAX_STEP / np.abs(raw).max())
        damper = compute_damper_scale(field, q, raw * cap, 0.5)
        np.testing.assert_allclose(step, raw * cap * damper, rtol=1e-12, atol=1e-15)
        assert np.abs(step).max() <= MAX_STEP * (1 + 1e-12)
        if damper > 0:  # the direction is kept
            assert np.dot(step, raw) / (np.linalg.norm(step) * np.linalg.norm(raw)) == pytest.approx(1.0, abs=1e-12)
        capped_any |= cap < 1.0
        damped_any |= damper < 1.0
    assert capped_any and damped_any


def test_bounded_step_stops_each_joint_at_its_limit() -> None:
    field = paper_field()
    bounded = bounded_newton(field)
    q = np.zeros(15)
    q[14] = np.pi  # the last joint on its upper limit, folded back on the arm
    free = bounded.compute_step(q).step
    inner = NewtonController(field, 1.0).compute_step(q).step
    assert inner[14] > 0.0  # the unbounded step would push the last joint past its limit
    assert free[14] == 0.0 and np.all(q + free <= field.chain.joint_limits[:, 1])
    cap = min(1.0, MAX_STEP / np.abs(inner).max())
    clipped = inner * cap
    clipped[14] = 0.0
    np.testing.assert_allclose(free, clipped * compute_damper_scale(field, q, clipped, 0.5), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("angle_error", [0.0, 1.25e-7])
def test_the_compiled_bounded_step_is_the_checked_one_bit_for_bit(
    rng: np.random.Generator, angle_error: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    # compute_step runs the rule in one compiled call; checked_step spells it out with numpy and checks its arguments.
    field = paper_field()
    inner = NewtonController(field, 1.0)
    bounded = BoundedController(NewtonController(field, 1.0), MAX_STEP, 0.5, angle_error)
    compiled = BoundedController(NewtonController(field, 1.0), MAX_STEP, 0.5, angle_error)
    monkeypatch.setattr(compiled, "checked_step", None)  # so that the compiled path must give every step compared below
    path = plan(bounded, np.zeros(15), max_iterations=300).path
    at_limit = np.zeros(15)
    at_limit[14] = np.pi  # the last joint on its limit, which the inner step would push past
    states = [*path, *(path[-1] + rng.normal(scale=0.05, size=(20, 15))), at_limit]
    checked = capped = stopped = damped = 0
    for q in states:
        if field.evaluate(q, with_gradient=False).violation is not None:
            continue
        raw = inner.compute_step(q).step
        step = bounded.checked_step(q, raw)
        np.testing.assert_array_equal(compiled.compute_step(q).step, step)
        checked += 1
        capped_step = raw * min(1.0, MAX_STEP / np.abs(raw).max())
        before_damper = field.chain.stop_at_limits(q, capped_step)
        capped += np.abs(raw).max() > MAX_STEP
        stopped += before_damper is not capped_step
        damped += compute_damper_scale(field, q, before_damper, 0.5, angle_error=angle_error) < 1.0
    assert checked > 40 and capped and stopped and damped  # every branch of the rule was taken


class _FixedStep:
    """A controller that always proposes ``step``, checking nothing."""

    def __init__(self, field: PotentialField, step: object) -> None:
        self.field = field
        self.step = step

    def reset(self) -> None:
        pass

    def compute_step(self, q: object) -> ControlStep:
        return ControlStep(self.step, StepDiagnostics(0.0, 0.0, 1.0, 0, 0.0, 1.0))  # type: ignore[arg-type]


def test_a_bad_inner_step_gets_the_clear_error_not_a_silent_nan() -> None:
    field = paper_field()
    q = np.zeros(15)
    nan_step = np.full(15, 0.01)
    nan_step[3] = np.nan
    with pytest.raises(ValueError, match="step must be finite, got nan at index 3"):
        BoundedController(_FixedStep(field, nan_step), MAX_STEP).compute_step(q)
    with pytest.raises(ValueError, match=r"step must have shape \(15,\), got shape \(14,\)"):
        BoundedController(_FixedStep(field, np.zeros(14)), MAX_STEP).compute_step(q)
    with pytest.raises(ValueError, match="q must be finite, got inf at index 0"):
        BoundedController(_FixedStep(field, np.zeros(15)), MAX_STEP).compute_step(np.r_[np.inf, np.zeros(14)])
    with pytest.raises(ValueError, match="q must be finite, got nan at index 2"):  # the waypoint phase checks q too
        bad = np.zeros(15)
        bad[2] = np.nan
        WaypointController(field, np.array([-1.0, 1.5, 0.0]), lambda f: _FixedStep(f, np.zeros(15))).compute_step(bad)
    expected = BoundedController(_FixedStep(field, np.full(15, 0.001)), MAX_STEP).compute_step(q).step
    frozen = np.full(15, 0.001)
    frozen.setflags(write=False)  # as the package's frozen arrays are
    for step in ([0.001] * 15, frozen):  # any array-like step
        np.testing.assert_array_equal(BoundedController(_FixedStep(field, step), MAX_STEP).compute_step(q).step, expected)


def test_bounded_controller_rejects_bad_arguments() -> None:
    inner = NewtonController(paper_field(), 1.0)
    with pytest.raises(ValueError, match="max_joint_step"):
        BoundedController(inner, 0.0)
    with pytest.raises(ValueError, match="damper_fraction"):
        BoundedController(inner, MAX_STEP, 1.5)
    with pytest.raises(ValueError, match="inner must be a Controller"):
        BoundedController("newton", MAX_STEP)  # type: ignore[arg-type]


def test_waypoint_controller_heads_for_the_waypoint_then_the_goal() -> None:
    field = paper_field()
    q0 = np.zeros(15)
    waypoint = np.array([-1.0, 1.5, 0.0])
    controller = WaypointController(field, waypoint, bounded_newton, switch_radius=0.1, max_waypoint_steps=2)
    to_waypoint = bounded_newton(field.with_goal(waypoint))
    to_goal = bounded_newton(field)

    first = controller.compute_step(q0)
    np.testing.assert_allclose(first.step, to_waypoint.compute_step(q0).step)
    # The diagnostics measure the distance to the real goal, so a planner stops only there.
    ee = forward_kinematics(field.chain, q0).ee_position
    assert first.diagnostics.distance_to_goal == pytest.approx(np.linalg.norm(ee - field.goal), abs=1e-12)
    assert controller.heading_to_waypoint
    controller.compute_step(q0)
    # After max_waypoint_steps the goal phase begins.
    np.testing.assert_allclose(controller.compute_step(q0).step, to_goal.compute_step(q0).step)
    assert not controller.heading_to_waypoint
    controller.reset()
    assert controller.heading_to_waypoint
    np.testing.assert_allclose(controller.compute_step(q0).step, first.step)


def test_waypoint_controller_switches_inside_the_switch_radius() -> None:
    field = paper_field()
    q0 = np.zeros(15)
    ee = forward_kinematics(field.chain, q0).ee_position
    controller = WaypointController(field, ee + np.array([0.05, 0.0, 0.0]), bounded_newton, switch_radius=0.1)
    np.testing.assert_allclose(controller.compute_step(q0).step, bounded_newton(field).compute_step(q0).step)
    assert not controller.heading_to_waypoint
    with pytest.raises(ValueError, match="waypoint must have shape"):
        WaypointController(field, [1.0, 2.0], bounded_newton)
    with pytest.raises(ValueError, match="switch_radius"):
        WaypointController(field, ee, bounded_newton, switch_radius=-1.0)


def test_waypoints_are_seeded_reachable_in_the_plane_and_outside_every_influence_zone() -> None:
    field = paper_field(TEST1)
    first = sample_waypoints(field, 50, np.random.default_rng(3))
    again = sample_waypoints(field, 50, np.random.default_rng(3))
    other = sample_waypoints(field, 50, np.random.default_rng(4))
    np.testing.assert_array_equal(first, again)
    assert not np.allclose(first, other)
    assert first.shape == (50, 3)
    np.testing.assert_array_equal(first[:, 2], 0.0)  # the planar arm's plane
    assert np.all(np.linalg.norm(first[:, :2], axis=1) <= REACH_FRACTION * 15 * 0.2)
    # Checked against the circles' closed form, not the distance module that chose them.
    rho1 = field.params.obstacles.rho1
    for center in TEST1.obstacle_centers:
        assert np.all(np.linalg.norm(first[:, :2] - np.array(center), axis=1) - PAPER_SETUP.obstacle_radius > rho1)
    assert sample_waypoints(field, 0, np.random.default_rng(0)).shape == (0, 3)
    with pytest.raises(ValueError, match="count"):
        sample_waypoints(field, -1, np.random.default_rng(0))
    with pytest.raises(ValueError, match="rng"):
        sample_waypoints(field, 1, 0)  # type: ignore[arg-type]


def test_the_compiled_influence_test_answers_as_compute_proximity_to_the_last_bit() -> None:
    rng = np.random.default_rng(11)
    for _ in range(300):
        obstacles = (
            Sphere(rng.normal(scale=0.3, size=3), rng.uniform(0.01, 0.1)),
            Capsule(rng.normal(scale=0.3, size=3), rng.normal(scale=0.3, size=3), rng.uniform(0.01, 0.1)),
            Box(rng.normal(scale=0.3, size=3), rng.uniform(0.02, 0.2, 3), random_rotation(rng)),
        )
        point = rng.normal(scale=0.4, size=3)
        probe = Capsule(point, point, 0.0)
        # At rho1 equal to the distance the point is not outside (d > rho1 fails), one ulp below it, it is: a distance
        # that differed from compute_proximity's by one ulp either way would flip one of the two. Each shape alone,
        # then all three, where the nearest decides.
        for scene in [(obstacle,) for obstacle in obstacles] + [obstacles]:
            kinds, parameters = pack_obstacles(scene)
            nearest = min(compute_proximity(probe, obstacle).distance for obstacle in scene)
            assert not point_is_outside_influence(point, kinds, parameters, nearest)
            assert point_is_outside_influence(point, kinds, parameters, np.nextafter(nearest, -np.inf))


def test_the_direct_route_is_kept_when_it_reaches_the_goal() -> None:
    field = paper_field(TEST2)
    route = choose_route(bounded_newton, field, np.zeros(15), np.random.default_rng(0), n_waypoints=4)
    assert route.found and route.waypoint is None and route.candidates_tried == 1
    assert route.prediction.reached and not route.prediction.collided


def test_a_waypoint_route_gets_out_of_test1s_local_minimum_and_its_prediction_replays() -> None:
    field = paper_field(TEST1)
    q0 = np.zeros(15)
    direct = plan(bounded_newton(field), q0, max_iterations=300)
    assert not direct.reached  # the reactive controller stalls: what the lookahead is for
    route = choose_route(bounded_newton, field, q0, np.random.default_rng(0), n_waypoints=16, horizon=300)
    assert route.found and route.waypoint is not None and route.candidates_tried >= 2
    assert route.prediction.reached and not route.prediction.collided
    # The returned controller is reset: running it again gives the predicted path.
    replay = plan(route.controller, q0, max_iterations=300)
    assert replay.reached and replay.iterations == route.prediction.iterations
    np.testing.assert_allclose(replay.path, route.prediction.path)


def test_choose_route_without_a_way_out_returns_the_direct_route() -> None:
    field = paper_field(TEST1)
    route = choose_route(bounded_newton, field, np.zeros(15), np.random.default_rng(0), n_waypoints=0, horizon=300)
    assert not route.found and route.waypoint is None and route.candidates_tried == 1
    with pytest.raises(ValueError, match="horizon"):
        choose_route(bounded_newton, field, np.zeros(15), np.random.default_rng(0), horizon=0)
    with pytest.raises(ValueError, match="n_waypoints"):
        choose_route(bounded_newton, field, np.zeros(15), np.random.default_rng(0), n_waypoints=-2)


def test_stop_at_limits_stops_only_the_joints_that_would_pass() -> None:
    chain = planar_arm(3, 0.2, 0.01)
    q, step = np.array([0.0, np.pi - 0.01, -np.pi + 0.01]), np.array([0.02, 0.02, -0.02])
    np.testing.assert_allclose(chain.stop_at_limits(q, step), [0.02, 0.01, -0.01], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(q + chain.stop_at_limits(q, step), [0.02, np.pi, -np.pi])  # exactly on the limits
    inside = np.array([0.01, -0.01, 0.0])
    assert chain.stop_at_limits(q, inside) is inside  # bit for bit when no joint would pass
