"""plan's compiled loop for the per-tick expert's routes: the same run as the step-by-step loop, bit for bit."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from controllers import PotentialField, plan, planar_arm
from controllers import compiled_route as compiled_module
from controllers import planner as planner_module
from controllers.bounded import BoundedController
from controllers.compiled_route import FINISHED, HANDED_OVER, CompiledRoute, compile_route
from controllers.controller import InCollisionError
from controllers.gradient import GradientController
from controllers.lookahead import sample_waypoints
from controllers.newton import NewtonController
from controllers.paper import PAPER_SETUP, TEST1, TEST2
from controllers.planner import PlanResult
from controllers.shapes import Sphere
from controllers.waypoint import WaypointController


def paper_field(scene) -> PotentialField:  # type: ignore[no-untyped-def]
    chain = planar_arm(15, 0.2, 0.01)
    return PotentialField(chain, np.array([*scene.goal, 0.0]), PAPER_SETUP.make_obstacles(scene), PAPER_SETUP.potential_params)


def step_by_step(controller, q0, monkeypatch: pytest.MonkeyPatch, **kwargs) -> PlanResult:  # type: ignore[no-untyped-def]
    with monkeypatch.context() as patch:
        patch.setattr(planner_module, "compile_route", lambda controller: None)
        return plan(controller, q0, **kwargs)


def assert_same_run(compiled: PlanResult, reference: PlanResult) -> None:
    for name in PlanResult._fields:
        mine, theirs = getattr(compiled, name), getattr(reference, name)
        if isinstance(theirs, np.ndarray):
            assert mine.dtype == theirs.dtype and mine.shape == theirs.shape, name
            assert mine.tobytes() == theirs.tobytes(), name  # the same bits: -0.0 is not 0.0, NaN is NaN
        else:
            assert mine == theirs, name


@pytest.mark.parametrize("angle_error", [0.0, 1.25e-7])
def test_the_compiled_routes_are_the_step_by_step_ones_bit_for_bit(angle_error: float, monkeypatch: pytest.MonkeyPatch) -> None:
    statuses: Counter[int] = Counter()
    run = CompiledRoute.run

    def counting_run(self, *args):  # type: ignore[no-untyped-def]
        result = run(self, *args)
        statuses[result.status] += 1
        return result

    monkeypatch.setattr(CompiledRoute, "run", counting_run)
    outcomes: Counter[str] = Counter()
    switches: Counter[str] = Counter()
    # Damper fraction 1 lets a step close a whole gap, so that some routes collide and plan takes them over (not on
    # Test 2, where such steps graze the zones for the sweep check's 10,000 samples: seconds a step).
    # The last setting gives the waypoint phase other bounds than the goal phase's.
    settings = [(TEST1, 1.0, 0.1, 150), (TEST1, 1.0, 0.02, 40), (TEST1, 0.5, 0.1, 10), (TEST1, 0.5, 0.02, 150)]
    settings += [(TEST2, 0.5, 0.02, 150), (TEST2, 0.5, 0.1, 10), (TEST2, 0.5, 0.05, 150)]
    for scene, fraction, max_step, max_waypoint_steps in settings:
        field = paper_field(scene)
        waypoints = [*sample_waypoints(field, 4, np.random.default_rng(0)), field.goal + np.array([0.01, 0.0, 0.0])]
        other_phase = max_step == 0.05

        def make(f: PotentialField) -> BoundedController:
            if other_phase and f is not field:  # noqa: B023
                return BoundedController(NewtonController(f, 0.5), 0.02, 0.8, 0.0)
            return BoundedController(NewtonController(f, 1.0), max_step, fraction, angle_error)  # noqa: B023

        for index, waypoint in enumerate([None, *waypoints]):
            # Beside the goal with no switch radius: the real goal is reached while the route heads for the waypoint.
            switch_radius = 0.0 if index == len(waypoints) else 0.1
            route: BoundedController | WaypointController = (
                make(field) if waypoint is None else WaypointController(field, waypoint, make, switch_radius, max_waypoint_steps)
            )
            assert compile_route(route) is not None
            compiled = plan(route, np.zeros(15), max_iterations=300)
            state = None if waypoint is None else (route.heading_to_waypoint, route._steps)
            reference = step_by_step(route, np.zeros(15), monkeypatch, max_iterations=300)
            assert_same_run(compiled, reference)
            if waypoint is not None:
                assert state == (route.heading_to_waypoint, route._steps)  # the phase the run ended in
                if not route.heading_to_waypoint:
                    switches["by steps" if route._steps > max_waypoint_steps else "by radius"] += 1
                elif reference.reached:
                    switches["reached before"] += 1
            outcomes["reached" if reference.reached else "collided" if reference.collided else "budget"] += 1
    assert set(outcomes) == {"reached", "collided", "budget"}
    assert set(switches) == {"by steps", "by radius", "reached before"}
    assert statuses[FINISHED] and statuses[HANDED_OVER] == outcomes["collided"]


def test_a_start_inside_a_zone_is_handed_over_and_reported_as_before(monkeypatch: pytest.MonkeyPatch) -> None:
    field = paper_field(TEST2)
    on_the_arm = Sphere(np.array([0.0, 1.0, 0.0]), 0.05)
    field = PotentialField(field.chain, field.goal, (*field.obstacles, on_the_arm), field.params)
    controller = BoundedController(NewtonController(field, 1.0), 0.02, 0.5)
    with pytest.raises(InCollisionError):
        controller.compute_step(np.zeros(15))
    compiled = plan(controller, np.zeros(15), max_iterations=50)
    assert compiled.collided and compiled.iterations == 0 and compiled.collision is not None
    reference = step_by_step(controller, np.zeros(15), monkeypatch, max_iterations=50)
    assert_same_run(compiled, reference)


def test_only_the_exact_bounded_newton_routes_are_compiled(monkeypatch: pytest.MonkeyPatch) -> None:
    field = paper_field(TEST2)

    class LouderNewton(NewtonController):
        pass

    def bounded(f: PotentialField) -> BoundedController:
        return BoundedController(NewtonController(f, 1.0), 0.02)

    assert compile_route(bounded(field)) is not None
    assert compile_route(WaypointController(field, np.array([-1.0, 1.5, 0.0]), bounded)) is not None
    assert compile_route(NewtonController(field, 1.0)) is None
    assert compile_route(BoundedController(GradientController(field, 1.0), 0.02)) is None
    assert compile_route(BoundedController(LouderNewton(field, 1.0), 0.02)) is None
    mixed = iter([bounded, lambda f: BoundedController(GradientController(f, 1.0), 0.02)])
    assert compile_route(WaypointController(field, np.array([-1.0, 1.5, 0.0]), lambda f: next(mixed)(f))) is None

    class OwnBounded(BoundedController):
        pass

    class OwnWaypoint(WaypointController):
        pass

    class OwnField(PotentialField):
        pass

    assert compile_route(OwnBounded(NewtonController(field, 1.0), 0.02)) is None
    assert compile_route(OwnWaypoint(field, np.array([-1.0, 1.5, 0.0]), bounded)) is None
    own_field = OwnField(field.chain, field.goal, field.obstacles, field.params)
    assert compile_route(bounded(own_field)) is None
    patched = bounded(field)
    patched.compute_step = patched.compute_step  # type: ignore[method-assign]  # e.g. a spy on one instance
    assert compile_route(patched) is None
    with monkeypatch.context() as patch:  # e.g. a spy on the class
        original = NewtonController.compute_step
        patch.setattr(NewtonController, "compute_step", lambda self, q: original(self, q))
        assert compile_route(bounded(field)) is None
    assert compile_route(bounded(field)) is not None
    # A callback sees every step as it is taken, and a budget past the compiled one's would take its memory up front,
    # so plan runs those step by step.
    monkeypatch.setattr(compiled_module, "route_kernel", None)
    ticks: list[int] = []
    result = plan(bounded(field), np.zeros(15), max_iterations=20, callback=lambda k, _: ticks.append(k))
    assert ticks == list(range(result.iterations + 1))
    monkeypatch.setattr(planner_module, "MAX_COMPILED_ITERATIONS", 19)
    assert plan(bounded(field), np.zeros(15), max_iterations=20).iterations == result.iterations
    with pytest.raises(TypeError):  # the compiled loop is taken within the budget (here: the kernel is gone)
        plan(bounded(field), np.zeros(15), max_iterations=19)
