r"""Look ahead in the model before moving: escape the potential field's local minima by a waypoint.

A reactive potential-field controller stops wherever attraction and repulsion
balance. For a redundant arm that is most often an arm folded over an obstacle
(the attraction to the goal pulls the fold onto it) or wedged in a gap. The
controller knows the whole scene, so it can try its own behaviour in its model
before committing to it. :func:`choose_route`

1. runs the controller from :math:`q_0` with :func:`controllers.planner.plan`
   for the episode's ``horizon`` steps, every step's motion certified against
   the :math:`\rho_0` zones;
2. if that does not reach the goal, runs it by way of each waypoint of
   :func:`sample_waypoints` in turn (:class:`~controllers.waypoint.WaypointController`);
3. returns the first route predicted to reach the goal without collision, or
   the direct one when none is.

The prediction holds as long as the robot executes the commanded steps. The
chosen controller runs closed-loop on the measured configuration; small tracking
or rounding errors die out under Newton's method but a heavy ball can amplify
them, so a caller should compare the measured configuration with
``Route.prediction.path`` and choose again when they part
(:class:`gym_newtonpf.expert.ControllerPolicy` does). This is the classical randomised escape of potential-field
planning (Barraquand and Latombe's randomized path planner) reduced to one
choice per episode: which point to pass through first. Each candidate costs one
model run, at most ``horizon`` controller steps.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers._jit import jit
from controllers._validation import check_non_negative, check_positive, check_positive_int
from controllers.controller import Controller
from controllers.field import PotentialField, obstacle_query
from controllers.kinematics import forward_kinematics
from controllers.planner import GOAL_TOLERANCE, PlanResult, plan
from controllers.shapes import pack_obstacles
from controllers.waypoint import ControllerFactory, WaypointController

#: Waypoints lie within this fraction of the arm's length from its first joint.
REACH_FRACTION = 0.9


class Route(NamedTuple):
    """What :func:`choose_route` chose.

    Attributes:
        controller: The controller to run, reset and ready to start from ``q0``.
        waypoint: ``(3,)`` the waypoint it passes first [m], or ``None`` for the direct route.
        prediction: The model run of ``controller`` from ``q0``.
        candidates_tried: Model runs made, the direct one included (>= 1).
        found: Whether ``prediction`` reaches the goal without collision.
    """

    controller: Controller
    waypoint: NDArray[np.float64] | None
    prediction: PlanResult
    candidates_tried: int
    found: bool


@jit
def point_is_outside_influence(point, kinds, parameters, rho1):  # type: ignore[no-untyped-def]
    """Whether ``point`` lies farther than ``rho1`` from every obstacle, the point taken as a zero-radius link.

    The same closed-form queries as :func:`~controllers.distance.compute_proximity` on the same values, so the
    same answer bit for bit; one compiled call per point because :func:`sample_waypoints` tests some 100 points
    per scene with 10 obstacles each, which through Python took most of a learned-waypoint agent's first action.

    Args:
        point: ``(3,)`` position [m].
        kinds: ``(m,)`` obstacle kind codes, from :func:`~controllers.shapes.pack_obstacles`.
        parameters: ``(m, 15)`` obstacle parameters [m], from the same.
        rho1: The influence radius [m].

    Returns:
        True if every obstacle's signed distance to ``point`` exceeds ``rho1`` (so True without obstacles, and
        False for a NaN distance).
    """
    probe = (point[0], point[1], point[2])
    for k in range(kinds.shape[0]):
        if not obstacle_query(kinds, parameters, k, probe, probe, 0.0)[0] > rho1:
            return False
    return True


def sample_waypoints(field: PotentialField, count: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """Up to ``count`` random end-effector waypoints in free space, drawn only from ``rng``.

    Each is uniform in the ball (the disc in the plane of motion, for a planar
    arm) of radius :data:`REACH_FRACTION` :math:`\\cdot L` around the first joint,
    :math:`L` the sum of the link lengths, and kept only if it lies outside every
    obstacle's influence radius :math:`\\rho_1` (measured from the point itself,
    not from a link around it). At most ``100 * count`` points are drawn, so a
    crowded scene can yield fewer.

    Args:
        field: Gives the arm, the obstacles and :math:`\\rho_1`.
        count: How many, >= 0.
        rng: The only source of randomness.

    Returns:
        ``(k, 3)`` waypoints [m], :math:`k \\le` ``count``.
    """
    count = check_positive_int("count", count, minimum=0)
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    chain = field.chain
    center = forward_kinematics(chain, np.zeros(chain.n_joints)).joint_origins[0]
    radius = REACH_FRACTION * float(chain.link_lengths.sum())
    dimensions = 2 if chain.is_planar else 3
    rho1 = field.params.obstacles.rho1
    kinds, parameters = pack_obstacles(field.obstacles)
    waypoints: list[NDArray[np.float64]] = []
    for _ in range(100 * count):
        if len(waypoints) == count:
            break
        direction = rng.normal(size=dimensions)
        direction /= max(float(np.linalg.norm(direction)), 1e-12)
        offset = np.zeros(3)
        offset[:dimensions] = direction * radius * rng.uniform() ** (1.0 / dimensions)
        point = center + offset
        if point_is_outside_influence(point, kinds, parameters, rho1):
            waypoints.append(point)
    return np.array(waypoints, dtype=np.float64).reshape(len(waypoints), 3)


def choose_route(
    make_controller: ControllerFactory,
    field: PotentialField,
    q0: ArrayLike,
    rng: np.random.Generator,
    *,
    n_waypoints: int = 16,
    horizon: int = 300,
    tolerance: float = GOAL_TOLERANCE,
    switch_radius: float = 0.1,
) -> Route:
    """The direct route if the model predicts it reaches the goal, else the first waypoint route that does.

    Args:
        make_controller: Builds the controller to run on a field, exactly as it
            will act (for a per-tick expert: wrapped in a
            :class:`~controllers.bounded.BoundedController`).
        field: The task.
        q0: ``(n,)`` start configuration [rad].
        rng: Draws the waypoints (:func:`sample_waypoints`).
        n_waypoints: Waypoint candidates tried after the direct route, >= 0.
        horizon: Steps each model run may take (the episode length), >= 1.
        tolerance: Success radius around the goal [m], > 0.
        switch_radius: Passed to :class:`~controllers.waypoint.WaypointController`.
            The waypoint phase lasts at most half the horizon.

    Returns:
        The :class:`Route`; ``found`` is False when no candidate reaches the
        goal, and then the direct route is returned.
    """
    n_waypoints = check_positive_int("n_waypoints", n_waypoints, minimum=0)
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    horizon = check_positive_int("horizon", horizon)
    tolerance = check_positive("tolerance", tolerance)
    switch_radius = check_non_negative("switch_radius", switch_radius)
    q0 = field.chain.check_configuration(q0, "q0")

    def predict(controller: Controller) -> PlanResult:
        result = plan(controller, q0, tolerance=tolerance, max_iterations=horizon)
        controller.reset()
        return result

    direct = make_controller(field)
    direct_prediction = predict(direct)
    if direct_prediction.reached and not direct_prediction.collided:
        return Route(direct, None, direct_prediction, 1, True)
    waypoints = sample_waypoints(field, n_waypoints, rng)
    for index, waypoint in enumerate(waypoints):
        candidate = WaypointController(field, waypoint, make_controller, switch_radius, max(1, horizon // 2))
        prediction = predict(candidate)
        if prediction.reached and not prediction.collided:
            return Route(candidate, waypoint, prediction, index + 2, True)
    return Route(direct, None, direct_prediction, 1 + len(waypoints), False)
