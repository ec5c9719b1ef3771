r"""A velocity damper: slow a step down before it closes a gap to an obstacle too fast.

Faverjon and Tournassoud's velocity damper (1987) bounds how fast each link may
approach each obstacle by a fraction of the remaining clearance. For a joint
step :math:`\Delta q`, the closest point :math:`cp` of link :math:`i` to obstacle
:math:`j` moves by :math:`J(cp)\,\Delta q` to first order, and the gap
:math:`c = \rho - \rho_0` closes by :math:`-\hat n^\top J(cp)\,\Delta q`. The damper
scales the whole step (keeping its direction) by the largest :math:`s \le 1` with

.. math::
    -s\,\hat n_{ij}^\top J_{ij}\,\Delta q \;\le\; \eta\, c_{ij} \qquad \text{for every pair } (i, j),

so that, to first order, no step closes more than a fraction :math:`\eta` of any
gap: the approach slows geometrically and, to first order, the gap is never
crossed. Motion along or away from obstacles is not limited.

**The second order.** The bound is first-order, and the approach it allows
shrinks with the gap, so an arm pressed against an obstacle closes the gap
geometrically, towards zero, and at a gap of micrometres the curvature of a
fast step sideways (a few hundredths of a millimetre for a full step) crosses
it. So wherever a gap is below :data:`CERTIFY_GAP`, the scaled step is also
certified with :mod:`controllers.sweep`, the conservative advancement the
environment judges collisions with; a step it cannot certify is cut to half
of the way to where it may enter, until it can. Above that gap nothing
changes, so the damper's steps away from contact are what they always were.

**Measured angles carry an error.** A controller that reads the arm's angles rounded
(an encoder's resolution, a float32 observation) certifies a motion that starts a
little away from the arm's. If every angle is within :math:`e` of the true one,
every point of link :math:`i` is within :math:`\delta_i = e \sum_{j \le i} R_{ji}`
of its true place (the sweep's bound :math:`R_{ji}`, :mod:`controllers.sweep`), and
so is its clearance. So with ``angle_error`` :math:`e` the certificate widens every
zone by :math:`\max_i \delta_i` (:func:`certify_margin`), and gives the true motion
the guarantee it gives a motion from exact angles, provided the motion the arm makes
also ends within :math:`e` of the certified step's end (it starts within :math:`e`
of it, and is as straight in joint space); the certificate then applies below
:data:`CERTIFY_GAP` of the widened zones. Without it, the float32 angles of
the environment's observation (up to :math:`1.2 \times 10^{-7}` rad off) hid an
entry from the certificate: a pressed arm's gap halved to 7.7 nm, and the next step
ended 4.0 nm inside the zone (the README's hard scene 2,000,659). An arm whose
measured clearance is already within that margin (and
:data:`~controllers.sweep.CONTACT_TOLERANCE`) has no motion that can be certified,
so the damper holds it still (scale 0), and a policy that pressed it there has to
wait out its episode: a timeout instead of a collision.

**A security distance** :math:`d_s \ge 0` (Faverjon and Tournassoud's, 0 by
default) puts the limit on the gap beyond it: :math:`\eta\,\max(c - d_s, 0)`.
With :math:`d_s = 0` the gap of an arm that keeps pushing halves every tick and
reaches contact (the environment's collision) in some 25 ticks, or, with an
angle error (above), the widened zone, where the damper then holds it; with
:math:`d_s > 0` it tends to :math:`d_s` instead, and within :math:`d_s` no step
may close any gap. The experts need none (their repulsion keeps them away);
:class:`gym_newtonpf.safety_filter.SafetyFilter`, which must hold any policy off, uses one.

The per-tick controllers of
:mod:`gym_newtonpf` apply it; it is not part of the paper's planner, whose fixed
:math:`\alpha` is chosen offline.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import nnls

from controllers._jit import jit
from controllers._validation import check_in_range, check_non_negative
from controllers.chain import SerialChain
from controllers.field import PotentialField, obstacle_query, pose_packed
from controllers.kinematics import accumulate_point_jacobian
from controllers.sweep import CONTACT_TOLERANCE, MAX_SAMPLES, sweep_entry_kernel

#: Gap [m] below which the damper certifies its step with the sweep (module docstring): far above the
#: micrometres where a step's curvature matters, far below the 2 cm the experts keep.
CERTIFY_GAP = 1e-3
#: Cuts after which a step that still cannot be certified is refused (scale 0).
CERTIFY_CUTS = 60


@jit
def damper_scale_kernel(q, step, model, kinds, rho0, fraction, radii, security, margin):  # type: ignore[no-untyped-def]
    """Largest scale in (0, 1] of ``step`` allowed by the damper (0 if a gap is already closed).

    ``margin`` [m]: how much wider than :math:`\\rho_0` the certificate takes every zone (:func:`certify_margin`).
    """
    n = q.shape[0]
    origins, axes, segments, _, link_radii, parameters = pose_packed(q, model, kinds)
    jacobian = np.empty((3, n))
    scale = 1.0
    least_gap = np.inf
    for i in range(n):
        start = (segments[i, 0, 0], segments[i, 0, 1], segments[i, 0, 2])
        end = (segments[i, 1, 0], segments[i, 1, 1], segments[i, 1, 2])
        for k in range(kinds.shape[0]):
            rho, _, point, normal, _ = obstacle_query(kinds, parameters, k, start, end, link_radii[i])
            gap = rho - rho0
            if gap <= 0.0:
                return 0.0
            least_gap = min(least_gap, gap)
            # Velocity of the control point per unit of the step: its partial Jacobian times the step.
            accumulate_point_jacobian(origins, axes, i, point, jacobian)
            vx = vy = vz = 0.0
            for j in range(i + 1):
                vx += jacobian[0, j] * step[j]
                vy += jacobian[1, j] * step[j]
                vz += jacobian[2, j] * step[j]
            approach = -(normal[0] * vx + normal[1] * vy + normal[2] * vz)
            allowed = fraction * max(gap - security, 0.0)
            if approach > allowed:
                scale = min(scale, allowed / approach)
    # Below CERTIFY_GAP of the widened zone, so that a gap the angle error hides is still certified.
    if least_gap < CERTIFY_GAP + margin:
        return certified_scale(q, step, scale, radii, model, kinds, rho0 + margin)
    return scale


@jit
def certified_scale(q, step, scale, radii, model, kinds, rho0):  # type: ignore[no-untyped-def]
    """The first of ``scale``, ``scale * t_1 / 2``, ... whose motion the sweep certifies clear (``t_k``: where it may enter).

    Each cut costs a sweep of up to ``MAX_SAMPLES`` distance queries, so a step that grazes a zone for many
    cuts is slow; it only happens within ``CERTIFY_GAP`` of contact.
    """
    for _ in range(CERTIFY_CUTS):
        entry = sweep_entry_kernel(q, scale * step, radii, model, kinds, rho0, CONTACT_TOLERANCE, MAX_SAMPLES)
        if entry < 0.0:
            return scale
        if entry == 0.0:
            return 0.0  # already touching the (widened) zone: no motion can be certified
        scale *= 0.5 * entry
    return 0.0


def certify_margin(chain: SerialChain, angle_error: float = 0.0) -> float:
    r"""How much [m] the damper's certificate widens every zone when each measured angle is within ``angle_error`` [rad].

    :math:`e \max_i \sum_{j \le i} R_{ji}` (module docstring): 3.0 um for the paper's 15-link arm at
    :data:`gym_newtonpf.expert.OBSERVED_ANGLE_ERROR`, the float32 observation's error; 0 for exact angles.

    Raises:
        ValueError: If ``angle_error`` is negative or not finite.
    """
    angle_error = check_non_negative("angle_error", angle_error)
    return angle_error * chain.sweep_reach


def compute_damper_scale(
    field: PotentialField,
    q: ArrayLike,
    step: ArrayLike,
    fraction: float = 0.5,
    security: float = 0.0,
    angle_error: float = 0.0,
) -> float:
    """The factor in [0, 1] by which to shrink ``step`` at ``q`` so that it closes at most ``fraction`` of any gap.

    Args:
        field: Gives the arm, the obstacles and :math:`\\rho_0`.
        q: ``(n,)`` configuration [rad].
        step: ``(n,)`` proposed joint step [rad].
        fraction: :math:`\\eta \\in (0, 1]`.
        security: :math:`d_s \\ge 0` [m] (module docstring).
        angle_error: :math:`e \\ge 0` [rad], how far each angle of ``q`` may be from the arm's (module docstring).

    Returns:
        1 when the step is slow enough already; 0 when ``q`` is inside a zone, or within
        :data:`~controllers.sweep.CONTACT_TOLERANCE` (where the environment counts a collision) of
        one widened by :func:`certify_margin`.
    """
    q = field.chain.check_configuration(q)
    step = field.chain.check_configuration(step, "step")
    fraction = check_in_range("fraction", fraction, 0.0, 1.0, low_open=True)
    security = check_non_negative("security", security)
    model, kinds, _ = field.packed
    rho0 = field.params.obstacles.rho0
    margin = certify_margin(field.chain, angle_error)
    return float(damper_scale_kernel(q, step, model, kinds, rho0, fraction, field.chain.sweep_radii, security, margin))


@jit
def gap_rows_kernel(q, model, kinds, rho0):  # type: ignore[no-untyped-def]
    """Per link, its nearest pair's gap and the row :math:`-\\hat n^\\top J(cp)`; a link without obstacles gets gap inf."""
    n = q.shape[0]
    origins, axes, segments, _, link_radii, parameters = pose_packed(q, model, kinds)
    jacobian = np.empty((3, n))
    gaps = np.full(n, np.inf)
    rows = np.zeros((n, n))
    for i in range(n):
        start = (segments[i, 0, 0], segments[i, 0, 1], segments[i, 0, 2])
        end = (segments[i, 1, 0], segments[i, 1, 1], segments[i, 1, 2])
        for k in range(kinds.shape[0]):
            rho, _, point, normal, _ = obstacle_query(kinds, parameters, k, start, end, link_radii[i])
            gap = rho - rho0
            if gap >= gaps[i]:
                continue
            gaps[i] = gap
            accumulate_point_jacobian(origins, axes, i, point, jacobian)
            for j in range(n):
                rows[i, j] = -(normal[0] * jacobian[0, j] + normal[1] * jacobian[1, j] + normal[2] * jacobian[2, j])
    return gaps, rows


def compute_gap_rows(field: PotentialField, q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The damper's constraint on every link's nearest gap, for learners that should respect it.

    A step :math:`\\Delta q` closes link :math:`i`'s gap to its nearest obstacle by
    :math:`r_i^\\top \\Delta q` to first order (:math:`r_i = -J_i^\\top \\hat n_i` at the
    closest point); the damper allows at most :math:`\\eta\\, c_i` of it.

    Args:
        field: Gives the arm, the obstacles and :math:`\\rho_0`.
        q: ``(n,)`` configuration [rad].

    Returns:
        ``(gaps, rows)``: ``(n,)`` gaps :math:`c_i = \\rho_i - \\rho_0` [m] (``inf`` without
        obstacles) and ``(n, n)`` rows :math:`r_i` [m/rad].
    """
    q = field.chain.check_configuration(q)
    model, kinds, _ = field.packed
    return gap_rows_kernel(q, model, kinds, field.params.obstacles.rho0)  # type: ignore[no-any-return]


#: Each projected bound is tightened by this share of the most its row could close in one step, so that the
#: projection's rounding cannot leave its step a hair over a bound of zero, where the damper's scale would fall to 0.
PROJECTION_SLACK = 1e-9
#: Relative tolerance within which :func:`least_distance` accepts its answer as meeting a constraint.
LDP_TOLERANCE = 1e-12


@jit
def damper_rows_kernel(q, model, kinds, rho0):  # type: ignore[no-untyped-def]
    """Every link-obstacle pair's gap and row :math:`-\\hat n^\\top J(cp)`; pair ``i K + k`` is link i, obstacle k."""
    n = q.shape[0]
    n_obstacles = kinds.shape[0]
    origins, axes, segments, _, link_radii, parameters = pose_packed(q, model, kinds)
    jacobian = np.empty((3, n))
    gaps = np.empty(n * n_obstacles)
    rows = np.zeros((n * n_obstacles, n))
    for i in range(n):
        start = (segments[i, 0, 0], segments[i, 0, 1], segments[i, 0, 2])
        end = (segments[i, 1, 0], segments[i, 1, 1], segments[i, 1, 2])
        for k in range(n_obstacles):
            rho, _, point, normal, _ = obstacle_query(kinds, parameters, k, start, end, link_radii[i])
            pair = i * n_obstacles + k
            gaps[pair] = rho - rho0
            accumulate_point_jacobian(origins, axes, i, point, jacobian)
            for j in range(i + 1):
                rows[pair, j] = -(normal[0] * jacobian[0, j] + normal[1] * jacobian[1, j] + normal[2] * jacobian[2, j])
    return gaps, rows


def compute_damper_rows(field: PotentialField, q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Every link-obstacle pair's gap and the row by which a step closes it, to first order.

    Args:
        field: Gives the arm, the obstacles and :math:`\\rho_0`.
        q: ``(n,)`` configuration [rad].

    Returns:
        ``(gaps, rows)``: ``(n K,)`` gaps :math:`c_{ik} = \\rho_{ik} - \\rho_0` [m] and ``(n K, n)`` rows
        :math:`r_{ik} = -J_{ik}^\\top \\hat n_{ik}` [m/rad], pair ``i K + k`` for link ``i`` and obstacle ``k`` of
        ``K``: a step :math:`\\Delta q` closes that gap by :math:`r_{ik}^\\top \\Delta q`.
    """
    q = field.chain.check_configuration(q)
    model, kinds, _ = field.packed
    return damper_rows_kernel(q, model, kinds, field.params.obstacles.rho0)  # type: ignore[no-any-return]


def least_distance(g: NDArray[np.float64], h: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """The shortest :math:`x` with :math:`G x \\ge h`, or ``None`` where there is none.

    Lawson and Hanson's least-distance programming (*Solving Least Squares Problems*, 1974, ch. 23): with
    :math:`u \\ge 0` the non-negative least-squares solution of :math:`[G^\\top; h^\\top]\\, u = e_{n+1}` and
    :math:`r` its residual, :math:`x = -r_{1..n} / r_{n+1}`, and :math:`r = 0` means the constraints are infeasible;
    an answer that does not meet them (within :data:`LDP_TOLERANCE`) is refused as well.
    SciPy has no quadratic-programming solver, and its SLSQP reaches this same reduction through a general
    nonlinear interface at many times the cost, so we reduce to its ``nnls`` directly.

    Args:
        g: ``(m, n)`` constraint rows :math:`G`.
        h: ``(m,)`` bounds :math:`h`.
    """
    m, n = g.shape
    system = np.vstack([g.T, h[None, :]])
    target = np.zeros(n + 1)
    target[n] = 1.0
    try:
        weights, _ = nnls(system, target, maxiter=max(50 * m, 100))
    except RuntimeError:  # the iteration limit: no answer to trust
        return None
    residual = system @ weights - target
    if not residual[n] < 0.0:
        return None
    x = np.asarray(-residual[:n] / residual[n], dtype=np.float64)
    # The residual test alone is exact only at the optimum: on constraints infeasible by a hair, NNLS stops short
    # with a small residual[n] and x far off, so the answer is checked against the constraints themselves.
    if not np.all(g @ x >= h - LDP_TOLERANCE * (1.0 + np.abs(h))):
        return None
    return x


def compute_damper_projection(
    field: PotentialField,
    q: ArrayLike,
    step: ArrayLike,
    low: ArrayLike,
    high: ArrayLike,
    fraction: float = 0.5,
    security: float = 0.0,
) -> NDArray[np.float64] | None:
    r"""The joint step nearest to ``step`` that closes no gap faster than the damper allows, to first order.

    Where :func:`compute_damper_scale` shortens the step until its worst pair is within bound, this solves
    the velocity damper's constraints as Faverjon and Tournassoud (and Kanoun et al.'s task hierarchies) pose
    them, as linear inequalities on the step, and keeps as much of the step as they leave:

    .. math::
        \Delta q^\star = \arg\min_{\Delta q'} \lVert \Delta q' - \Delta q \rVert \quad \text{s.t.} \quad
        r_{ik}^\top \Delta q' \le \eta\, (c_{ik} - d_s)\ \ \forall (i, k), \qquad
        \ell \le \Delta q' \le u,

    the projection of a control-barrier-function safety filter (Ames et al., 2019) with the barrier
    :math:`c - d_s`. An arm pressed against an obstacle, which the scale stops dead, slides along it instead:
    the step loses only its share into the gap. Within :math:`d_s` a bound turns negative, so the step must
    open that gap again, by :math:`\eta\,(d_s - c)` to first order: a sliding step's curvature closes a gap a
    little every tick (up to millimetres for a full step), and with the damper's bound of zero there an arm
    that keeps sliding would creep to contact. Where no step within the box can open every such gap (an arm
    wedged between two obstacles), the damper's own bounds :math:`\eta \max(c - d_s, 0)` are used instead,
    which the zero step always meets, so a projection exists whenever :math:`\ell \le 0 \le u`. Pairs whose
    bound exceeds the most their row could close within the box are left out, as they cannot bind.

    Args:
        field: Gives the arm, the obstacles and :math:`\rho_0`.
        q: ``(n,)`` configuration [rad].
        step: ``(n,)`` proposed joint step [rad].
        low: ``(n,)`` least step of each joint [rad], :math:`\ell \le 0`.
        high: ``(n,)`` largest step of each joint [rad], :math:`u \ge 0`.
        fraction: :math:`\eta \in (0, 1]`.
        security: :math:`d_s \ge 0` [m].

    Returns:
        ``(n,)`` the projected step [rad], which meets the damper's bounds: equal to ``step`` when that meets
        every restoring bound (so within :math:`d_s` a step that only holds a gap, the zero step too, is changed
        to open it), ``None`` when ``q`` is
        inside a zone or touches one (a gap at or below zero), where no step is judged safe.

    Raises:
        ValueError: If ``low`` or ``high`` is not ``(n,)`` and finite, or ``low > 0`` or ``high < 0``.
    """
    q = field.chain.check_configuration(q)
    step = field.chain.check_configuration(step, "step")
    low = field.chain.check_configuration(low, "low")
    high = field.chain.check_configuration(high, "high")
    if np.any(low > 0.0) or np.any(high < 0.0):
        j = int(np.argmax((low > 0.0) | (high < 0.0)))
        raise ValueError(f"the step's box must hold zero: low[{j}] = {low[j]} must be <= 0 <= high[{j}] = {high[j]}")
    fraction = check_in_range("fraction", fraction, 0.0, 1.0, low_open=True)
    security = check_non_negative("security", security)
    gaps, rows = compute_damper_rows(field, q)
    if np.any(gaps <= 0.0):
        return None
    inside = np.all((low <= step) & (step <= high))
    # Restoring bounds first: within d_s a gap must open again (module docstring of the filter); where no step in
    # the box can open every such gap (an arm wedged between two obstacles), the damper's own bounds.
    for bounds in (fraction * (gaps - security), fraction * np.maximum(gaps - security, 0.0)):
        if inside and np.all(rows @ step <= bounds):
            return step
        change = _project_onto(rows, bounds, step, low, high)
        if change is not None:
            return np.clip(step + change, low, high)
    return np.zeros(q.shape[0])  # only where the slack leaves no room; the zero step meets every untightened bound


def _project_onto(
    rows: NDArray[np.float64],
    bounds: NDArray[np.float64],
    step: NDArray[np.float64],
    low: NDArray[np.float64],
    high: NDArray[np.float64],
) -> NDArray[np.float64] | None:
    """The shortest change :math:`x` with ``rows @ (step + x) <= bounds`` and ``low <= step + x <= high``, or ``None``."""
    reach = np.abs(rows) @ np.maximum(-low, high)
    binding = bounds < reach  # a row whose bound exceeds the most it could close in the box cannot bind
    rows, bounds = rows[binding], bounds[binding] - PROJECTION_SLACK * reach[binding]
    n = step.shape[0]
    g = np.vstack([-rows, np.eye(n), -np.eye(n)])
    h = np.concatenate([rows @ step - bounds, low - step, step - high])
    return least_distance(g, h)
