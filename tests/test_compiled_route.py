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
            np.testing.assert_array_equal(mine, theirs, err_msg=name)  # equal bits (NaN where NaN)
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
    settings = [(TEST1, 1.0, 0.1, 150), (TEST1, 1.0, 0.02, 40), (TEST1, 0.5, 0.1, 10), (TEST1, 0.5, 0.02, 150)]
    for scene, fraction, max_step, max_waypoint_steps in [*settings, (TEST2, 0.5, 0.02, 150), (TEST2, 0.5, 0.1, 10)]:
        field = paper_field(scene)
        waypoints = sample_waypoints(field, 4, np.random.default_rng(0))

        def make(f: PotentialField) -> BoundedController:
            return BoundedController(NewtonController(f, 1.0), max_step, fraction, angle_error)  # noqa: B023

        for waypoint in [None, *waypoints]:
            route = make(field) if waypoint is None else WaypointController(field, waypoint, make, 0.1, max_waypoint_steps)
            assert compile_route(route) is not None
            compiled = plan(route, np.zeros(15), max_iterations=300)
            state = None if waypoint is None else (route.heading_to_waypoint, route._steps)
            reference = step_by_step(route, np.zeros(15), monkeypatch, max_iterations=300)
            assert_same_run(compiled, reference)
            if waypoint is not None:
                assert state == (route.heading_to_waypoint, route._steps)  # the phase the run ended in
                if not route.heading_to_waypoint:
                    switches["by steps" if route._steps > max_waypoint_steps else "by radius"] += 1
            outcomes["reached" if reference.reached else "collided" if reference.collided else "budget"] += 1
    assert set(outcomes) == {"reached", "collided", "budget"} and set(switches) == {"by steps", "by radius"}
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
    # A callback sees every step as it is taken, so plan runs those step by step.
    monkeypatch.setattr(compiled_module, "route_kernel", None)
    ticks: list[int] = []
    result = plan(bounded(field), np.zeros(15), max_iterations=20, callback=lambda k, _: ticks.append(k))
    assert ticks == list(range(result.iterations + 1))
