r"""The total potential of eq. 1 and its joint-space gradient and Hessian.

.. math::
    u^{total}(q) = u^{att}(x_{ef}(q)) + \sum_{(i,j)} u^{rep}_{(i,j)}(cp_{(i,j)}(q))
        \;[+ \text{self-collision}] \;[+ \text{joint limits}]

For every term :math:`k` with control point :math:`x_k` and partial Jacobian
:math:`J_k = \partial x_k / \partial q`, the paper's appendix gives

.. math::
    g = \sum_k J_k^\top \nabla u_k \quad\text{(eq. 4)},\qquad
    H = \sum_k J_k^\top \nabla^2 u_k\, J_k \quad\text{(eq. 3)}.

**The gradient is exact.** The control point of a repulsion term is the point
of the link closest to the obstacle; moving it along the link does not change
the distance to first order (it is a minimiser), so holding it fixed gives the
true derivative of :math:`u^{total}` (the envelope theorem).

**The Hessian is a Gauss-Newton approximation.** The exact Hessian is

.. math::
    \nabla^2_q u^{total} = \sum_k \Big( J_k^\top \nabla^2 u_k\, J_k
        + \sum_{a=1}^{3} (\nabla u_k)_a\, \frac{\partial^2 x_{k,a}}{\partial q^2} \Big)
        + (\text{motion of the closest points along the links}),

and eq. 3 drops the second sum (the :math:`\partial J / \partial q` term) and the
closest-point motion. Consequences for the sign of :math:`H`:

* the attraction's part :math:`k_{att} J^\top J` is positive semi-definite but
  has rank at most 3 (2 for the planar arm), so :math:`H` is singular for any
  redundant arm and the damping :math:`\lambda` of eq. 2 is always needed;
* the dropped term is what makes the exact Hessian indefinite far from the goal;
  eq. 3 is positive semi-definite wherever every :math:`\nabla^2 u_k` is;
* the repulsion's Cartesian Hessian has a negative part (the barrier bends down
  around an obstacle, :mod:`controllers.potentials.repulsion`), so near
  obstacles :math:`H` itself can be indefinite. :mod:`controllers.newton`
  handles that explicitly.

One compiled kernel does the forward kinematics, every link-obstacle query, the
partial Jacobians and both sums, so that a 15-link, 10-obstacle evaluation costs
a few microseconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers._jit import jit, jit_inline
from controllers._validation import as_finite_array, freeze
from controllers._vec3 import IDENTITY9, cross, dot, lerp, norm, scale, sub
from controllers.chain import SerialChain
from controllers.distance import closest_parameters_between_segments, link_box_query, link_capsule_query, link_sphere_query
from controllers.kinematics import accumulate_point_jacobian, chain_arrays, compute_chain_pose
from controllers.potentials.joint_limits import accumulate_joint_limits
from controllers.potentials.params import PotentialParams
from controllers.potentials.repulsion import repulsion_cartesian
from controllers.shapes import CAPSULE, SPHERE, Obstacle, check_obstacles, pack_obstacles

_NO_VIOLATION, _OBSTACLE, _SELF_COLLISION, _JOINT_LIMIT, _NOT_FINITE = 0, 1, 2, 3, -1
VIOLATION_KINDS = {_OBSTACLE: "obstacle", _SELF_COLLISION: "self_collision", _JOINT_LIMIT: "joint_limit"}


class Violation(NamedTuple):
    """A term whose forbidden zone (:math:`\\rho \\le \\rho_0`) has been entered.

    Attributes:
        kind: ``"obstacle"``, ``"self_collision"`` or ``"joint_limit"``.
        first: The link (or, for joint limits, the joint) concerned.
        second: The obstacle index, the other link, or -1 for joint limits.
        margin: :math:`\\rho - \\rho_0` [m or rad], <= 0.
    """

    kind: str
    first: int
    second: int
    margin: float

    def describe(self) -> str:
        """A sentence for error messages."""
        if self.kind == "obstacle":
            return f"link {self.first} is inside the rho0 zone of obstacle {self.second} (clearance {self.margin:.3g} m)"
        if self.kind == "self_collision":
            return f"links {self.first} and {self.second} are inside their rho0 zone (clearance {self.margin:.3g} m)"
        return f"joint {self.first} is inside the rho0 zone of its limit (margin {self.margin:.3g} rad)"


class FieldEvaluation(NamedTuple):
    """The total potential and its derivatives at one configuration.

    Attributes:
        value: :math:`u^{total}`; ``inf`` when ``violation`` is set.
        gradient: ``(n,)`` joint-space gradient :math:`g` (eq. 4), or zeros if not requested.
        hessian: ``(n, n)`` joint-space Hessian :math:`H` (eq. 3), or ``None`` if not requested.
        ee_position: ``(3,)`` end-effector position [m].
        distance_to_goal: :math:`\\lVert x_{ef} - x_g \\rVert` [m].
        min_distance: Smallest link-obstacle distance :math:`\\rho` [m]; ``inf`` without obstacles.
        min_clearance: ``min_distance - rho0`` [m]: the gap to the nearest forbidden zone.
        closest_link: Link of the closest pair, or -1.
        closest_obstacle: Obstacle of the closest pair, or -1.
        n_active_pairs: Link-obstacle and self-collision pairs inside their influence radius.
        violation: The deepest forbidden-zone entry, or ``None``.
    """

    value: float
    gradient: NDArray[np.float64]
    hessian: NDArray[np.float64] | None
    ee_position: NDArray[np.float64]
    distance_to_goal: float
    min_distance: float
    min_clearance: float
    closest_link: int
    closest_obstacle: int
    n_active_pairs: int
    violation: Violation | None


@jit_inline
def obstacle_query(kinds, parameters, k, start, end, link_radius):  # type: ignore[no-untyped-def]
    """Query a link segment against packed obstacle ``k`` (see :func:`~controllers.shapes.pack_obstacles`).

    Returns ``(rho, d, cp, n, P)`` as in :mod:`controllers.distance`.
    """
    p = parameters
    kind = kinds[k]
    if kind == SPHERE:
        return link_sphere_query(start, end, link_radius, (p[k, 0], p[k, 1], p[k, 2]), p[k, 3])
    if kind == CAPSULE:
        return link_capsule_query(start, end, link_radius, (p[k, 0], p[k, 1], p[k, 2]), (p[k, 3], p[k, 4], p[k, 5]), p[k, 6])
    rotation = (p[k, 6], p[k, 7], p[k, 8], p[k, 9], p[k, 10], p[k, 11], p[k, 12], p[k, 13], p[k, 14])
    return link_box_query(start, end, link_radius, (p[k, 0], p[k, 1], p[k, 2]), (p[k, 3], p[k, 4], p[k, 5]), rotation)


@jit_inline
def _add_term(jacobian, columns, gradient_x, hessian_x, gradient, hessian, moment, with_hessian):  # type: ignore[no-untyped-def]
    # g += J^T grad_x and H += J^T hess_x J over the leading `columns` joints.
    for j in range(columns):
        gradient[j] += jacobian[0, j] * gradient_x[0] + jacobian[1, j] * gradient_x[1] + jacobian[2, j] * gradient_x[2]
    if not with_hessian:
        return
    h = hessian_x
    for col in range(columns):
        x, y, z = jacobian[0, col], jacobian[1, col], jacobian[2, col]
        moment[0, col] = h[0] * x + h[1] * y + h[2] * z
        moment[1, col] = h[3] * x + h[4] * y + h[5] * z
        moment[2, col] = h[6] * x + h[7] * y + h[8] * z
    for j in range(columns):
        x, y, z = jacobian[0, j], jacobian[1, j], jacobian[2, j]
        for col in range(j, columns):
            term = x * moment[0, col] + y * moment[1, col] + z * moment[2, col]
            hessian[j, col] += term
            if col != j:
                hessian[col, j] += term


@jit
def evaluate_field(  # type: ignore[no-untyped-def]
    q,
    base_position,
    base_rotation,
    joint_positions,
    joint_rotations,
    joint_axes,
    link_segments,
    ee_point,
    link_radii,
    joint_limits,
    goal,
    kinds,
    parameters,
    attraction_gain,
    obstacle_gain,
    obstacle_rho0,
    obstacle_rho1,
    self_on,
    self_gain,
    self_rho0,
    self_rho1,
    limits_on,
    limit_gain,
    limit_rho0,
    limit_rho1,
    with_gradient,
    with_hessian,
):
    """Compiled evaluation of :class:`PotentialField`; see :meth:`PotentialField.evaluate`."""
    n = q.shape[0]
    gradient = np.zeros(n)
    hessian = np.zeros((n, n))
    for j in range(n):
        if not np.isfinite(q[j]):
            return np.inf, gradient, hessian, np.zeros(3), np.inf, np.inf, -1, -1, 0, _NOT_FINITE, j, -1, q[j]
    origins, axes, _, segments, ee = compute_chain_pose(
        q, base_position, base_rotation, joint_positions, joint_rotations, joint_axes, link_segments, ee_point
    )
    jacobian = np.empty((3, n))
    moment = np.empty((3, n))

    error = (ee[0] - goal[0], ee[1] - goal[1], ee[2] - goal[2])
    value = 0.5 * attraction_gain * dot(error, error)
    if with_gradient:
        k = attraction_gain
        accumulate_point_jacobian(origins, axes, n - 1, (ee[0], ee[1], ee[2]), jacobian)
        _add_term(jacobian, n, scale(error, k), (k, 0.0, 0.0, 0.0, k, 0.0, 0.0, 0.0, k), gradient, hessian, moment, with_hessian)

    violation = _NO_VIOLATION
    violation_first = -1
    violation_second = -1
    violation_margin = 0.0
    min_distance = np.inf
    closest_link = -1
    closest_obstacle = -1
    n_active = 0
    for i in range(n):
        start = (segments[i, 0, 0], segments[i, 0, 1], segments[i, 0, 2])
        end = (segments[i, 1, 0], segments[i, 1, 1], segments[i, 1, 2])
        for k in range(kinds.shape[0]):
            rho, core, point, normal, projector = obstacle_query(kinds, parameters, k, start, end, link_radii[i])
            if rho < min_distance:
                min_distance = rho
                closest_link = i
                closest_obstacle = k
            if rho <= obstacle_rho0:
                if violation != _OBSTACLE or rho - obstacle_rho0 < violation_margin:
                    violation = _OBSTACLE
                    violation_first = i
                    violation_second = k
                    violation_margin = rho - obstacle_rho0
                continue
            if rho > obstacle_rho1:
                continue
            n_active += 1
            u, gradient_x, hessian_x = repulsion_cartesian(
                rho, core, normal, projector, obstacle_gain, obstacle_rho0, obstacle_rho1
            )
            value += u
            if with_gradient:
                accumulate_point_jacobian(origins, axes, i, point, jacobian)
                _add_term(jacobian, i + 1, gradient_x, hessian_x, gradient, hessian, moment, with_hessian)

    if self_on:
        for i in range(n):
            a0 = (segments[i, 0, 0], segments[i, 0, 1], segments[i, 0, 2])
            a1 = (segments[i, 1, 0], segments[i, 1, 1], segments[i, 1, 2])
            for j in range(i + 2, n):
                b0 = (segments[j, 0, 0], segments[j, 0, 1], segments[j, 0, 2])
                b1 = (segments[j, 1, 0], segments[j, 1, 1], segments[j, 1, 2])
                s, t = closest_parameters_between_segments(a0, a1, b0, b1)
                point_a = lerp(a0, a1, s)
                point_b = lerp(b0, b1, t)
                gap = sub(point_a, point_b)
                core = norm(gap)
                rho = core - link_radii[i] - link_radii[j]
                if rho <= self_rho0 or core == 0.0:
                    if violation == _NO_VIOLATION or (violation == _SELF_COLLISION and rho - self_rho0 < violation_margin):
                        violation = _SELF_COLLISION
                        violation_first = i
                        violation_second = j
                        violation_margin = rho - self_rho0
                    continue
                if rho > self_rho1:
                    continue
                n_active += 1
                u, gradient_x, hessian_x = repulsion_cartesian(
                    rho, core, scale(gap, 1.0 / core), IDENTITY9, self_gain, self_rho0, self_rho1
                )
                value += u
                if with_gradient:
                    # Relative Jacobian J(p_a) - J(p_b): joints up to i move both points alike.
                    for col in range(j + 1):
                        axis = (axes[col, 0], axes[col, 1], axes[col, 2])
                        if col <= i:
                            column = cross(axis, gap)
                        else:
                            column = scale(cross(axis, sub(point_b, (origins[col, 0], origins[col, 1], origins[col, 2]))), -1.0)
                        jacobian[0, col] = column[0]
                        jacobian[1, col] = column[1]
                        jacobian[2, col] = column[2]
                    _add_term(jacobian, j + 1, gradient_x, hessian_x, gradient, hessian, moment, with_hessian)

    if limits_on:
        limit_value, worst_joint, worst_margin = accumulate_joint_limits(
            q, joint_limits, limit_gain, limit_rho0, limit_rho1, gradient, hessian, with_hessian
        )
        value += limit_value
        if not np.isfinite(limit_value) and violation == _NO_VIOLATION:
            violation = _JOINT_LIMIT
            violation_first = worst_joint
            violation_margin = worst_margin - limit_rho0

    if violation != _NO_VIOLATION:
        value = np.inf
    return (
        value,
        gradient,
        hessian,
        ee,
        np.sqrt(dot(error, error)),
        min_distance,
        closest_link,
        closest_obstacle,
        n_active,
        violation,
        violation_first,
        violation_second,
        violation_margin,
    )


@jit_inline
def unpack_model(model, n, m):  # type: ignore[no-untyped-def]
    """Views of the packed model (see :meth:`PotentialField.packed`), in the argument order of :func:`evaluate_field`.

    ``(base_position, base_rotation, joint_positions, joint_rotations, joint_axes, link_segments, ee_point,
    link_radii, joint_limits, goal, obstacle_parameters)``.
    """
    sizes = (3, 9, 3 * n, 9 * n, 3 * n, 6 * n, 3, n, 2 * n, 3, 15 * m)
    o = np.zeros(len(sizes) + 1, dtype=np.int64)
    for index in range(len(sizes)):
        o[index + 1] = o[index] + sizes[index]
    return (
        model[o[0] : o[1]],
        model[o[1] : o[2]].reshape((3, 3)),
        model[o[2] : o[3]].reshape((n, 3)),
        model[o[3] : o[4]].reshape((n, 3, 3)),
        model[o[4] : o[5]].reshape((n, 3)),
        model[o[5] : o[6]].reshape((n, 2, 3)),
        model[o[6] : o[7]],
        model[o[7] : o[8]],
        model[o[8] : o[9]].reshape((n, 2)),
        model[o[9] : o[10]],
        model[o[10] : o[11]].reshape((m, 15)),
    )


@jit
def evaluate_packed(q, model, kinds, settings, with_gradient, with_hessian):  # type: ignore[no-untyped-def]
    """:func:`evaluate_field` on the packed arrays of :meth:`PotentialField.packed`.

    Six arguments instead of twenty-seven: a Python-to-compiled call pays about
    0.15 us per argument, a tenth of a Newton update's budget.
    """
    (base_position, base_rotation, joint_positions, joint_rotations, joint_axes, link_segments, ee_point, link_radii,
     joint_limits, goal, parameters) = unpack_model(model, q.shape[0], kinds.shape[0])  # fmt: skip
    return evaluate_field(
        q,
        base_position,
        base_rotation,
        joint_positions,
        joint_rotations,
        joint_axes,
        link_segments,
        ee_point,
        link_radii,
        joint_limits,
        goal,
        kinds,
        parameters,
        settings[0],
        settings[1],
        settings[2],
        settings[3],
        settings[4] > 0.0,
        settings[5],
        settings[6],
        settings[7],
        settings[8] > 0.0,
        settings[9],
        settings[10],
        settings[11],
        with_gradient,
        with_hessian,
    )


@jit_inline
def pose_packed(q, model, kinds):  # type: ignore[no-untyped-def]
    """Forward kinematics on the packed model: ``(origins, axes, segments, ee, link_radii, obstacle_parameters)``."""
    (base_position, base_rotation, joint_positions, joint_rotations, joint_axes, link_segments, ee_point, link_radii,
     _, _, parameters) = unpack_model(model, q.shape[0], kinds.shape[0])  # fmt: skip
    origins, axes, _, segments, ee = compute_chain_pose(
        q, base_position, base_rotation, joint_positions, joint_rotations, joint_axes, link_segments, ee_point
    )
    return origins, axes, segments, ee, link_radii, parameters


@jit
def obstacle_distances_packed(q, model, kinds):  # type: ignore[no-untyped-def]
    """``(n, m)`` signed distance of every link to every obstacle [m], on the packed model."""
    n = q.shape[0]
    _, _, segments, _, link_radii, parameters = pose_packed(q, model, kinds)
    distances = np.empty((n, kinds.shape[0]))
    for i in range(n):
        start = (segments[i, 0, 0], segments[i, 0, 1], segments[i, 0, 2])
        end = (segments[i, 1, 0], segments[i, 1, 1], segments[i, 1, 2])
        for k in range(kinds.shape[0]):
            distances[i, k] = obstacle_query(kinds, parameters, k, start, end, link_radii[i])[0]
    return distances


@jit
def nearest_obstacles_packed(q, model, kinds):  # type: ignore[no-untyped-def]
    """Per link, the distance to its nearest obstacle and the vector to it (:meth:`PotentialField.compute_nearest_obstacles`)."""
    n = q.shape[0]
    _, _, segments, ee, link_radii, parameters = pose_packed(q, model, kinds)
    distances = np.full(n, np.inf)
    offsets = np.zeros((n, 3))
    for i in range(n):
        start = (segments[i, 0, 0], segments[i, 0, 1], segments[i, 0, 2])
        end = (segments[i, 1, 0], segments[i, 1, 1], segments[i, 1, 2])
        for k in range(kinds.shape[0]):
            rho, _, _, normal, _ = obstacle_query(kinds, parameters, k, start, end, link_radii[i])
            if rho < distances[i]:
                distances[i] = rho
                for r in range(3):
                    offsets[i, r] = -rho * normal[r]
    return distances, offsets, ee


class NearestObstacles(NamedTuple):
    """For every link, its nearest obstacle.

    Attributes:
        distance: ``(n,)`` signed surface distance :math:`\\min_j \\rho_{(i,j)}` [m]; ``inf`` without obstacles.
        offset: ``(n, 3)`` vector from the link's closest surface point to the obstacle's [m] (zero without obstacles).
        ee_position: ``(3,)`` end-effector position [m].
    """

    distance: NDArray[np.float64]
    offset: NDArray[np.float64]
    ee_position: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class PotentialField:
    """The total potential of a chain reaching for a goal among obstacles.

    Attributes:
        chain: The arm.
        goal: ``(3,)`` goal position of the end effector [m].
        obstacles: Static obstacles, in world coordinates.
        params: Gains and radii of every term.
    """

    chain: SerialChain
    goal: NDArray[np.float64]
    obstacles: tuple[Obstacle, ...] = ()
    params: PotentialParams = field(default_factory=PotentialParams)
    _kinds: NDArray[np.int64] = field(init=False, repr=False)
    _model: NDArray[np.float64] = field(init=False, repr=False)
    _settings: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.chain, SerialChain):
            raise ValueError(f"chain must be a SerialChain, got {type(self.chain).__name__}")
        if not isinstance(self.params, PotentialParams):
            raise ValueError(f"params must be PotentialParams, got {type(self.params).__name__}")
        object.__setattr__(self, "goal", as_finite_array("goal", self.goal, (3,)))
        object.__setattr__(self, "obstacles", check_obstacles(self.obstacles))
        kinds, parameters = pack_obstacles(self.obstacles)
        object.__setattr__(self, "_kinds", kinds)
        c = self.chain
        model = np.concatenate([np.ravel(a) for a in (*chain_arrays(c), c.link_radii, c.joint_limits, self.goal, parameters)])
        object.__setattr__(self, "_model", freeze(model))
        p = self.params
        settings = [p.attraction.gain, p.obstacles.gain, p.obstacles.rho0, p.obstacles.rho1]
        for term in (p.self_collision, p.joint_limits):
            settings += [0.0, 0.0, 0.0, 0.0] if term is None else [1.0, term.gain, term.rho0, term.rho1]
        object.__setattr__(self, "_settings", freeze(np.array(settings)))

    @property
    def packed(self) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
        """``(model, kinds, settings)``: the field as the compiled kernels take it (:func:`evaluate_packed`)."""
        return self._model, self._kinds, self._settings

    @property
    def n_joints(self) -> int:
        """Number of joints of the chain."""
        return self.chain.n_joints

    def with_goal(self, goal: ArrayLike) -> PotentialField:
        """The same field with another goal [m]."""
        return replace(self, goal=np.asarray(goal, dtype=np.float64))

    def _check_q(self, q: ArrayLike) -> NDArray[np.float64]:
        # Fast path for the common case; finiteness is checked inside the kernel.
        if type(q) is np.ndarray and q.dtype == np.float64 and q.shape == (self.chain.n_joints,):
            return q
        return self.chain.check_configuration(q)

    def evaluate(self, q: ArrayLike, *, with_gradient: bool = True, with_hessian: bool = True) -> FieldEvaluation:
        """Value, gradient and Hessian of the total potential at ``q``.

        Args:
            q: ``(n,)`` joint angles [rad].
            with_gradient: Compute :math:`g` (eq. 4); otherwise it is zeros.
            with_hessian: Compute :math:`H` (eq. 3); otherwise ``hessian`` is ``None``.

        Returns:
            The :class:`FieldEvaluation`. Inside a forbidden zone ``value`` is
            ``inf``, ``violation`` says where, and the derivatives are not
            meaningful.

        Raises:
            ValueError: If ``q`` has the wrong shape or is not finite.
        """
        q = self._check_q(q)
        with_hessian = bool(with_hessian and with_gradient)
        (
            value,
            gradient,
            hessian,
            ee,
            distance,
            min_distance,
            closest_link,
            closest_obstacle,
            n_active,
            kind,
            first,
            second,
            margin,
        ) = evaluate_packed(q, *self.packed, bool(with_gradient), with_hessian)
        if kind == _NOT_FINITE:
            raise ValueError(f"q must be finite, got {margin} at index {first}")
        violation = None if kind == _NO_VIOLATION else Violation(VIOLATION_KINDS[kind], int(first), int(second), float(margin))
        return FieldEvaluation(
            value=float(value),
            gradient=gradient,
            hessian=hessian if with_hessian else None,
            ee_position=ee,
            distance_to_goal=float(distance),
            min_distance=float(min_distance),
            min_clearance=float(min_distance - self.params.obstacles.rho0),
            closest_link=int(closest_link),
            closest_obstacle=int(closest_obstacle),
            n_active_pairs=int(n_active),
            violation=violation,
        )

    def compute_potential(self, q: ArrayLike) -> float:
        """:math:`u^{total}(q)`; ``inf`` inside any forbidden zone."""
        return self.evaluate(q, with_gradient=False).value

    def compute_nearest_obstacles(self, q: ArrayLike) -> NearestObstacles:
        """Each link's nearest obstacle at ``q`` (one compiled call; what an observation needs)."""
        return NearestObstacles(*nearest_obstacles_packed(self.chain.check_configuration(q), self._model, self._kinds))

    def compute_obstacle_distances(self, q: ArrayLike) -> NDArray[np.float64]:
        """``(n, m)`` signed distance :math:`\\rho` of every link to every obstacle [m]."""
        q = self.chain.check_configuration(q)
        return obstacle_distances_packed(q, self._model, self._kinds)
