"""Use a controller as a planner: iterate until the goal is reached.

The paper's Test 2 counts the iterations until the end effector is within
0.02 m of the goal; :func:`plan` does exactly that and keeps the whole path.
It runs any controller one step at a time, and the per-tick expert's routes
(bounded Newton, directly or by a waypoint) in one compiled call that gives
the same run bit for bit (:mod:`controllers.compiled_route`), unless a callback
is given, the sweep is not checked or the budget exceeds
:data:`~controllers.compiled_route.MAX_COMPILED_ITERATIONS`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers._validation import check_positive, check_positive_int
from controllers.compiled_route import FINISHED, MAX_COMPILED_ITERATIONS, RouteRun, compile_route
from controllers.controller import Controller, InCollisionError, StepDiagnostics
from controllers.field import Violation
from controllers.sweep import compute_sweep_radii, find_sweep_entry

#: The paper's convergence tolerance [m].
GOAL_TOLERANCE = 0.02


class PlanResult(NamedTuple):
    """A planner run.

    Row :math:`k` of every array belongs to the configuration after :math:`k`
    updates; the last row is where the run stopped.

    Attributes:
        path: ``(k + 1, n)`` configurations, the start first [rad].
        steps: ``(k, n)`` joint steps taken [rad].
        potential: ``(k + 1,)`` total potential (``inf`` inside a forbidden zone).
        gradient_norm: ``(k + 1,)`` :math:`\\lVert g \\rVert`.
        min_clearance: ``(k + 1,)`` smallest :math:`\\rho - \\rho_0` [m].
        n_active_pairs: ``(k + 1,)`` pairs inside their influence radius.
        damping: ``(k + 1,)`` :math:`\\lambda` (0 for first-order methods).
        distance_to_goal: ``(k + 1,)`` end-effector distance to the goal [m].
        iterations: :math:`k`, the number of updates applied.
        reached: The end effector got within ``tolerance`` of the goal.
        collided: A configuration, or the motion between two, entered a forbidden zone.
        collision: What was entered, if known (``None`` for an obstacle zone
            crossed between two clear configurations).
    """

    path: NDArray[np.float64]
    steps: NDArray[np.float64]
    potential: NDArray[np.float64]
    gradient_norm: NDArray[np.float64]
    min_clearance: NDArray[np.float64]
    n_active_pairs: NDArray[np.int64]
    damping: NDArray[np.float64]
    distance_to_goal: NDArray[np.float64]
    iterations: int
    reached: bool
    collided: bool
    collision: Violation | None


def plan(
    controller: Controller,
    q0: ArrayLike,
    *,
    tolerance: float = GOAL_TOLERANCE,
    max_iterations: int = 1000,
    check_sweep: bool = True,
    callback: Callable[[int, StepDiagnostics], None] | None = None,
) -> PlanResult:
    """Apply ``controller`` from ``q0`` until the goal, a collision or the budget.

    Args:
        controller: Any :class:`~controllers.controller.Controller`; it is reset first.
        q0: ``(n,)`` start configuration [rad].
        tolerance: Success radius around the goal [m], > 0 (the paper: 0.02).
        max_iterations: Budget of updates, >= 1.
        check_sweep: Certify every step's motion against obstacle zones
            (:mod:`controllers.sweep`), not only the configurations.
        callback: Called as ``callback(k, diagnostics)`` after each evaluation,
            e.g. to drive a progress bar. With one, every controller runs step by step.

    Returns:
        The :class:`PlanResult`.

    Raises:
        ValueError: On bad arguments.
    """
    tolerance = check_positive("tolerance", tolerance)
    max_iterations = check_positive_int("max_iterations", max_iterations)
    field = controller.field
    q = field.chain.check_configuration(q0, "q0")
    radii = compute_sweep_radii(field.chain) if check_sweep else None
    controller.reset()

    path = [np.array(q)]
    steps: list[NDArray[np.float64]] = []
    diagnostics: list[StepDiagnostics] = []
    reached = collided = False
    collision: Violation | None = None
    first_iteration = 0
    # A callback must see each step as it is taken; the compiled loop always certifies the sweep, as the expert does.
    compiled = None
    if check_sweep and callback is None and max_iterations <= MAX_COMPILED_ITERATIONS:
        compiled = compile_route(controller)
    if compiled is not None:
        # The per-tick expert's routes run in one compiled call, the same bit for bit (controllers.compiled_route);
        # at a step it hands over (a collision, a bad value), the loop below goes on from there.
        run = compiled.run(q, tolerance, max_iterations)
        k = run.evaluations
        if run.status == FINISHED:
            return _compiled_result(run, field.n_joints, tolerance)
        path = list(run.path[: k + 1])
        steps = list(run.steps[:k])
        diagnostics = [
            StepDiagnostics(float(value), float(norm), float(clearance), int(active), float(damping), float(distance))
            for value, norm, clearance, damping, distance, active in zip(*run.columns[:, :k], run.n_active_pairs[:k], strict=True)
        ]
        q, first_iteration = path[-1], k
    for iteration in range(first_iteration, max_iterations + 1):
        try:
            update = controller.compute_step(q)
        except InCollisionError as error:
            collided, collision = True, error.violation
            diagnostics.append(_diagnostics_inside(field, q))
            break
        diagnostics.append(update.diagnostics)
        if callback is not None:
            callback(iteration, update.diagnostics)
        if update.diagnostics.distance_to_goal <= tolerance:
            reached = True
            break
        if iteration == max_iterations:
            break
        q_next = q + update.step
        steps.append(update.step)
        path.append(q_next)
        if radii is not None and find_sweep_entry(field, q, update.step, radii, update.diagnostics.min_clearance) is not None:
            collided = True
            evaluation = field.evaluate(q_next, with_gradient=False)
            collision = evaluation.violation
            diagnostics.append(_diagnostics_inside(field, q_next))
            break
        q = q_next

    columns = list(zip(*diagnostics, strict=True))
    return PlanResult(
        path=np.array(path),
        steps=np.array(steps).reshape(len(steps), field.n_joints),
        potential=np.array(columns[0], dtype=np.float64),
        gradient_norm=np.array(columns[1], dtype=np.float64),
        min_clearance=np.array(columns[2], dtype=np.float64),
        n_active_pairs=np.array(columns[3], dtype=np.int64),
        damping=np.array(columns[4], dtype=np.float64),
        distance_to_goal=np.array(columns[5], dtype=np.float64),
        iterations=len(steps),
        reached=reached,
        collided=collided,
        collision=collision,
    )


def _compiled_result(run: RouteRun, n_joints: int, tolerance: float) -> PlanResult:
    k = run.evaluations
    distance_to_goal = run.columns[4, :k].copy()
    return PlanResult(
        path=run.path[:k].copy(),
        steps=run.steps[: k - 1].reshape(k - 1, n_joints).copy(),
        potential=run.columns[0, :k].copy(),
        gradient_norm=run.columns[1, :k].copy(),
        min_clearance=run.columns[2, :k].copy(),
        n_active_pairs=run.n_active_pairs[:k].copy(),
        damping=run.columns[3, :k].copy(),
        distance_to_goal=distance_to_goal,
        iterations=k - 1,
        reached=bool(distance_to_goal[-1] <= tolerance),
        collided=False,
        collision=None,
    )


def _diagnostics_inside(field, q: NDArray[np.float64]) -> StepDiagnostics:  # type: ignore[no-untyped-def]
    # Where a controller cannot step (inside a zone), record what the field says.
    evaluation = field.evaluate(q, with_gradient=False)
    return StepDiagnostics(
        evaluation.value, float("nan"), evaluation.min_clearance, evaluation.n_active_pairs, 0.0, evaluation.distance_to_goal
    )
