r"""Reach the goal by way of an intermediate end-effector waypoint.

A potential field has local minima: a redundant arm that folds over an obstacle
can be held there by it, the attraction to the goal pulling the fold tighter.
Passing first through another point :math:`w` changes how the arm folds, and so
which side of each obstacle it ends up on. :class:`WaypointController` runs
one controller on the same field with the goal moved to :math:`w`,

.. math::
    u_w(q) = \tfrac12 k_{att} \lVert x_{ef}(q) - w \rVert^2 + \sum_{i,j} u^{rep}_{ij}(q),

until the end effector is within ``switch_radius`` of :math:`w` (or after
``max_waypoint_steps`` steps), then a fresh one on the original field. The
obstacles, and so the repulsion, are the same in both phases.
:mod:`controllers.lookahead` chooses the waypoint.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers._jit import jit
from controllers._validation import as_finite_array, check_non_negative, check_positive_int
from controllers.controller import Controller, ControlStep
from controllers.field import PotentialField
from controllers.kinematics import chain_arrays, compute_chain_pose

#: Builds a controller on a field; :class:`WaypointController` calls it for each phase.
ControllerFactory = Callable[[PotentialField], Controller]


@jit
def end_effector_distance(q, chain, point):  # type: ignore[no-untyped-def]
    r""":math:`\lVert x_{ef}(q) - p \rVert` [m] for ``chain`` as :func:`~controllers.kinematics.chain_arrays` gives it.

    One compiled form, summed in one order, for :class:`WaypointController` and the compiled routes of
    :mod:`controllers.compiled_route`, so that the two agree on every CPU (numpy's norm leaves the order to BLAS).
    """
    ee = compute_chain_pose(q, *chain)[4]
    squared = 0.0
    for r in range(3):
        offset = ee[r] - point[r]
        squared += offset * offset
    return np.sqrt(squared)


class WaypointController:
    """Two phases: ``make_controller`` on ``field`` with the goal at ``waypoint``, then on ``field`` itself.

    The diagnostics always give the distance to the real goal, so that
    :func:`controllers.planner.plan` stops only there.

    Args:
        field: The task: arm, obstacles and the real goal.
        waypoint: ``(3,)`` intermediate end-effector target :math:`w` [m].
        make_controller: Builds the controller of each phase from its field.
        switch_radius: The waypoint counts as passed within this distance [m], >= 0.
        max_waypoint_steps: Steps after which the second phase starts anyway, >= 1.

    Attributes:
        heading_to_waypoint: True during the first phase.
    """

    def __init__(
        self,
        field: PotentialField,
        waypoint: ArrayLike,
        make_controller: ControllerFactory,
        switch_radius: float = 0.1,
        max_waypoint_steps: int = 150,
    ) -> None:
        if not isinstance(field, PotentialField):
            raise ValueError(f"field must be a PotentialField, got {type(field).__name__}")
        self.field = field
        self.waypoint = as_finite_array("waypoint", waypoint, (3,))
        self.switch_radius = check_non_negative("switch_radius", switch_radius)
        self.max_waypoint_steps = check_positive_int("max_waypoint_steps", max_waypoint_steps)
        if not callable(make_controller):
            raise ValueError(f"make_controller must be a callable field -> Controller, got {make_controller!r}")
        self._to_waypoint = make_controller(field.with_goal(self.waypoint))
        self._to_goal = make_controller(field)
        self._chain = chain_arrays(field.chain)
        self.reset()

    def reset(self) -> None:
        """Back to the first phase."""
        self._to_waypoint.reset()
        self._to_goal.reset()
        self.heading_to_waypoint = True
        self._steps = 0

    def _distance_to_goal(self, q: NDArray[np.float64]) -> float:
        return float(end_effector_distance(q, self._chain, self.field.goal))

    def compute_step(self, q: ArrayLike) -> ControlStep:
        """The current phase's step from ``q`` (``(n,)`` [rad])."""
        if self.heading_to_waypoint:
            update = self._to_waypoint.compute_step(q)
            self._steps += 1
            if update.diagnostics.distance_to_goal > self.switch_radius and self._steps <= self.max_waypoint_steps:
                distance = self._distance_to_goal(self.field._check_q(q))
                if not math.isfinite(distance):  # a q the inner controller let through: the clear error, not a NaN
                    self.field.chain.check_configuration(q)
                return ControlStep(update.step, update.diagnostics._replace(distance_to_goal=distance))
            self.heading_to_waypoint = False
        return self._to_goal.compute_step(q)

    def __repr__(self) -> str:
        return f"WaypointController(waypoint={np.round(self.waypoint, 3).tolist()}, {self._to_goal!r})"
