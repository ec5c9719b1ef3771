r"""The planner's loop in one compiled call, for the per-tick expert's routes (bounded Newton, direct or by a waypoint).

:func:`controllers.planner.plan` runs any controller one Python call per step.
The lookahead expert, the learned-waypoint agents and their training run one
controller far more than any other: :class:`~controllers.bounded.BoundedController`
around :class:`~controllers.newton.NewtonController`, directly or in the two phases
of a :class:`~controllers.waypoint.WaypointController`. Training the shipped
waypoint agents plans some 34 million such steps per scorer (8,000 scenes of 17
routes), and a step spent some 40 % of its time in Python between the compiled
kernels.

:func:`compile_route` recognises those controllers (their exact classes and
methods, so that a subclass or a patched method that changes a step is never
taken for them) and :meth:`CompiledRoute.run` runs :func:`~controllers.planner.plan`'s
loop for them in one compiled call. Its every value comes from the compiled
functions the Python loop calls (:func:`~controllers.newton.newton_step_kernel`,
:func:`~controllers.bounded.bounded_step_kernel`, :func:`~controllers.sweep.sweep_entry_kernel`,
:func:`~controllers.sweep.travel_bound`, :func:`~controllers.waypoint.end_effector_distance`)
on the same values, so every configuration, step and diagnostic is the same, bit
for bit (a test compares them). Only the ordinary steps run here: at a step that
enters a forbidden zone, or whose configuration or step is not finite, the call
stops *before* that step, and ``plan`` takes the run over from there in Python,
which records the collision or raises the clear error exactly as it always has.

The call holds ``max_iterations + 1`` rows of every array from the start, so
``plan`` runs budgets above :data:`MAX_COMPILED_ITERATIONS` step by step; and it
cannot be interrupted (Ctrl-C waits for it), which within such a budget of 300-step
routes is a matter of milliseconds.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from controllers._jit import jit
from controllers.bounded import BoundedController, bounded_step_kernel
from controllers.controller import Controller
from controllers.field import PotentialField
from controllers.kinematics import chain_arrays
from controllers.newton import NewtonController, newton_step_kernel
from controllers.sweep import CONTACT_TOLERANCE, MAX_SAMPLES, sweep_entry_kernel, travel_bound
from controllers.waypoint import WaypointController, end_effector_distance

#: The largest budget run compiled: its arrays take some 19 MB for 15 joints.
MAX_COMPILED_ITERATIONS = 65_536
#: :meth:`CompiledRoute.run` ended the run: the goal reached or the budget spent.
FINISHED = 0
#: :meth:`CompiledRoute.run` stopped before a step that ``plan`` must take in Python.
HANDED_OVER = 1


@jit
def _phase_step(q, newton_arguments, bound_arguments, rho0):  # type: ignore[no-untyped-def]
    """One phase controller's ``compute_step``: ``(ok, step, value, gradient_norm, min_clearance, n_active, damping, distance)``.

    ``ok`` is False where the Python controller would not return a plain step (a violation, a non-finite value).
    """
    step, value, gradient_norm, min_distance, n_active, damping, distance, violation = newton_step_kernel(q, *newton_arguments)
    if violation != 0:
        return False, step, value, gradient_norm, 0.0, n_active, damping, distance
    bounded, finite = bounded_step_kernel(q, step, *bound_arguments)
    return finite, bounded, value, gradient_norm, min_distance - rho0, n_active, damping, distance


@jit
def route_kernel(  # type: ignore[no-untyped-def]
    q0,
    goal_newton,
    goal_bound,
    goal_rho0,
    waypoint_newton,
    waypoint_bound,
    waypoint_rho0,
    has_waypoint,
    switch_radius,
    max_waypoint_steps,
    chain,
    goal,
    radii,
    reach,
    sweep_model,
    sweep_kinds,
    sweep_rho0,
    tolerance,
    max_iterations,
):
    """``plan``'s loop (:mod:`controllers.planner`) for the route the arguments describe.

    Returns:
        ``(status, evaluations, path, steps, columns, n_active_pairs, heading, waypoint_steps)``: the fields of
        :class:`RouteRun`, then the waypoint phase's state where the run stopped (``heading`` True while it heads for
        the waypoint; ``waypoint_steps`` the steps taken towards it), as :class:`~controllers.waypoint.WaypointController`
        keeps them.
    """
    n = q0.shape[0]
    path = np.empty((max_iterations + 1, n))
    steps = np.empty((max_iterations, n))
    columns = np.empty((5, max_iterations + 1))
    n_active_pairs = np.empty(max_iterations + 1, dtype=np.int64)
    q = q0.copy()
    path[0] = q
    heading = has_waypoint
    waypoint_steps = 0
    for iteration in range(max_iterations + 1):
        heading_before, waypoint_steps_before = heading, waypoint_steps
        if heading:  # WaypointController.compute_step
            ok, step, value, gradient_norm, clearance, n_active, damping, distance = _phase_step(
                q, waypoint_newton, waypoint_bound, waypoint_rho0
            )
            if not ok:
                return HANDED_OVER, iteration, path, steps, columns, n_active_pairs, heading_before, waypoint_steps_before
            waypoint_steps += 1
            if distance > switch_radius and waypoint_steps <= max_waypoint_steps:
                distance = end_effector_distance(q, chain, goal)
                if not np.isfinite(distance):
                    return HANDED_OVER, iteration, path, steps, columns, n_active_pairs, heading_before, waypoint_steps_before
            else:
                heading = False
        if not heading:
            ok, step, value, gradient_norm, clearance, n_active, damping, distance = _phase_step(
                q, goal_newton, goal_bound, goal_rho0
            )
            if not ok:
                return HANDED_OVER, iteration, path, steps, columns, n_active_pairs, heading_before, waypoint_steps_before
        columns[0, iteration] = value
        columns[1, iteration] = gradient_norm
        columns[2, iteration] = clearance
        columns[3, iteration] = damping
        columns[4, iteration] = distance
        n_active_pairs[iteration] = n_active
        if distance <= tolerance or iteration == max_iterations:
            return FINISHED, iteration + 1, path, steps, columns, n_active_pairs, heading, waypoint_steps
        # controllers.sweep.find_sweep_entry: clear without a query if no link can travel as far as the clearance.
        if not (clearance > CONTACT_TOLERANCE and travel_bound(step, reach) < clearance):
            entry = sweep_entry_kernel(q, step, radii, sweep_model, sweep_kinds, sweep_rho0, CONTACT_TOLERANCE, MAX_SAMPLES)
            if entry >= 0.0:  # a collision on the way: plan records it
                return HANDED_OVER, iteration, path, steps, columns, n_active_pairs, heading_before, waypoint_steps_before
        steps[iteration] = step
        q = q + step
        path[iteration + 1] = q
    # Not reached (the last iteration returns above); it gives the function one return type.
    return FINISHED, max_iterations + 1, path, steps, columns, n_active_pairs, heading, waypoint_steps


class RouteRun(NamedTuple):
    """What :meth:`CompiledRoute.run` did.

    Attributes:
        status: :data:`FINISHED` or :data:`HANDED_OVER`.
        evaluations: :math:`k`, the configurations evaluated: ``columns[:, :k]`` and ``n_active_pairs[:k]`` are
            filled, and ``path[:k]`` and ``steps[:k - 1]`` when finished, ``path[:k + 1]`` and ``steps[:k]`` when
            handed over (``plan`` then evaluates ``path[k]`` itself).
        path: ``(max_iterations + 1, n)`` configurations [rad].
        steps: ``(max_iterations, n)`` joint steps [rad].
        columns: ``(5, max_iterations + 1)`` potential, gradient norm, min clearance [m], damping, distance to goal [m].
        n_active_pairs: ``(max_iterations + 1,)``.
    """

    status: int
    evaluations: int
    path: NDArray[np.float64]
    steps: NDArray[np.float64]
    columns: NDArray[np.float64]
    n_active_pairs: NDArray[np.int64]


class CompiledRoute:
    """A recognised controller (:func:`compile_route`) with the arguments its compiled run takes."""

    def __init__(self, controller: Controller, goal_phase: BoundedController, waypoint_phase: BoundedController | None) -> None:
        self.controller = controller
        field = controller.field
        chain = field.chain
        self._radii = chain.sweep_radii
        self._reach = chain.sweep_joint_reach
        model, kinds, _ = field.packed
        self._sweep = (model, kinds, float(field.params.obstacles.rho0))
        self._goal = _phase_arguments(goal_phase)
        self._waypoint = self._goal if waypoint_phase is None else _phase_arguments(waypoint_phase)
        self._is_waypoint_route = waypoint_phase is not None
        # The waypoint phase reports the distance to the field's own goal, as WaypointController computes it (both
        # unused on a direct route).
        if isinstance(controller, WaypointController):
            self._chain, self._real_goal = controller._chain, controller.field.goal
        else:
            self._chain, self._real_goal = chain_arrays(chain), field.goal

    def run(self, q0: NDArray[np.float64], tolerance: float, max_iterations: int) -> RouteRun:
        """``plan``'s loop from the checked ``q0`` until the goal, the budget or a step ``plan`` must take itself.

        On :data:`HANDED_OVER` the controller is left in the state it had before that step (the waypoint phase and its
        step count), so that ``plan`` goes on from ``path[evaluations]`` as if it had run every step itself.
        """
        controller = self.controller
        switch_radius, max_waypoint_steps = 0.0, 0
        if self._is_waypoint_route:
            assert isinstance(controller, WaypointController)
            switch_radius, max_waypoint_steps = controller.switch_radius, controller.max_waypoint_steps
        status, evaluations, path, steps, columns, n_active, heading, waypoint_steps = route_kernel(
            q0,
            *self._goal,
            *self._waypoint,
            self._is_waypoint_route,
            float(switch_radius),
            max_waypoint_steps,
            self._chain,
            self._real_goal,
            self._radii,
            self._reach,
            *self._sweep,
            float(tolerance),
            int(max_iterations),
        )
        if isinstance(controller, WaypointController):
            controller.heading_to_waypoint, controller._steps = bool(heading), int(waypoint_steps)
        return RouteRun(int(status), int(evaluations), path, steps, columns, n_active)


# The methods the compiled loop stands for, as imported: a class patched since (a spy, a mock) runs step by step.
_ORIGINAL_METHODS: dict[type, object] = {
    BoundedController: BoundedController.compute_step,
    NewtonController: NewtonController.compute_step,
    WaypointController: WaypointController.compute_step,
}


def _is_original(controller: object, cls: type) -> bool:
    # The exact class (a subclass may change what a step is), its own compute_step, none set on the instance.
    return (
        type(controller) is cls
        and vars(cls).get("compute_step") is _ORIGINAL_METHODS[cls]
        and "compute_step" not in vars(controller)
    )


def _is_bounded_newton(controller: object) -> bool:
    if not _is_original(controller, BoundedController):
        return False
    assert isinstance(controller, BoundedController)
    inner, field = controller.inner, controller.field
    if not _is_original(inner, NewtonController):
        return False
    assert isinstance(inner, NewtonController)
    # The bound reads its own field, Newton the packed copy it took of its own: the compiled loop takes both as one.
    return (
        type(field) is PotentialField
        and field is inner.field
        and all(mine is theirs for mine, theirs in zip(inner._packed, field.packed, strict=True))
    )


def _phase_arguments(phase: BoundedController) -> tuple[tuple[object, ...], tuple[object, ...], float]:
    # Exactly what BoundedController.compute_step and NewtonController.compute_step pass their kernels, at the time of
    # the run, and the offset of NewtonController's clearance.
    inner = phase.inner
    assert isinstance(inner, NewtonController)
    return inner.kernel_arguments(), phase.kernel_arguments(), float(inner.field.params.obstacles.rho0)


def compile_route(controller: Controller) -> CompiledRoute | None:
    """The compiled form of ``controller`` if it is a bounded Newton controller, directly or in both phases of a
    :class:`~controllers.waypoint.WaypointController`, else ``None`` (``plan`` then runs it step by step)."""
    if _is_bounded_newton(controller):
        assert isinstance(controller, BoundedController)
        return CompiledRoute(controller, controller, None)
    if _is_original(controller, WaypointController) and type(controller.field) is PotentialField:
        assert isinstance(controller, WaypointController)
        to_waypoint, to_goal = controller._to_waypoint, controller._to_goal
        if (
            _is_bounded_newton(to_waypoint)
            and _is_bounded_newton(to_goal)
            and type(controller.max_waypoint_steps) is int  # as checked at construction, compared as it is
            and to_waypoint.field.chain is controller.field.chain is to_goal.field.chain
        ):
            assert isinstance(to_waypoint, BoundedController) and isinstance(to_goal, BoundedController)
            return CompiledRoute(controller, to_goal, to_waypoint)
    return None
