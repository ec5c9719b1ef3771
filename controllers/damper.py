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

**A security distance** :math:`d_s \ge 0` (Faverjon and Tournassoud's, 0 by
default) puts the limit on the gap beyond it: :math:`\eta\,\max(c - d_s, 0)`.
With :math:`d_s = 0` the gap of an arm that keeps pushing halves every tick and
reaches contact (the environment's collision) in some 25 ticks; with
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

from controllers._jit import jit
from controllers._validation import check_in_range, check_non_negative
from controllers.field import PotentialField, obstacle_query, pose_packed
from controllers.kinematics import accumulate_point_jacobian
from controllers.sweep import CONTACT_TOLERANCE, MAX_SAMPLES, sweep_entry_kernel

#: Gap [m] below which the damper certifies its step with the sweep (module docstring): far above the
#: micrometres where a step's curvature matters, far below the 2 cm the experts keep.
CERTIFY_GAP = 1e-3
#: Cuts after which a step that still cannot be certified is refused (scale 0).
CERTIFY_CUTS = 60


@jit
def damper_scale_kernel(q, step, model, kinds, rho0, fraction, radii, security):  # type: ignore[no-untyped-def]
    """Largest scale in (0, 1] of ``step`` allowed by the damper (0 if a gap is already closed)."""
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
    if least_gap < CERTIFY_GAP:
        return certified_scale(q, step, scale, radii, model, kinds, rho0)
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
        scale *= 0.5 * entry
    return 0.0


def compute_damper_scale(
    field: PotentialField, q: ArrayLike, step: ArrayLike, fraction: float = 0.5, security: float = 0.0
) -> float:
    """The factor in [0, 1] by which to shrink ``step`` at ``q`` so that it closes at most ``fraction`` of any gap.

    Args:
        field: Gives the arm, the obstacles and :math:`\\rho_0`.
        q: ``(n,)`` configuration [rad].
        step: ``(n,)`` proposed joint step [rad].
        fraction: :math:`\\eta \\in (0, 1]`.
        security: :math:`d_s \\ge 0` [m] (module docstring).

    Returns:
        1 when the step is slow enough already; 0 when ``q`` is inside a zone or touches one
        (within :data:`~controllers.sweep.CONTACT_TOLERANCE`, where the environment counts a collision).
    """
    q = field.chain.check_configuration(q)
    step = field.chain.check_configuration(step, "step")
    fraction = check_in_range("fraction", fraction, 0.0, 1.0, low_open=True)
    security = check_non_negative("security", security)
    model, kinds, _ = field.packed
    rho0 = field.params.obstacles.rho0
    return float(damper_scale_kernel(q, step, model, kinds, rho0, fraction, field.chain.sweep_radii, security))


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
