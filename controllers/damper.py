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
gap: the approach slows geometrically and the gap is never crossed. Motion along
or away from obstacles is not limited. The per-tick controllers of
:mod:`gym_newtonpf` apply it; it is not part of the paper's planner, whose fixed
:math:`\alpha` is chosen offline.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from controllers._jit import jit
from controllers._validation import check_in_range
from controllers.field import PotentialField, obstacle_query, pose_packed
from controllers.kinematics import accumulate_point_jacobian


@jit
def damper_scale_kernel(q, step, model, kinds, rho0, fraction):  # type: ignore[no-untyped-def]
    """Largest scale in (0, 1] of ``step`` allowed by the damper (0 if a gap is already closed)."""
    n = q.shape[0]
    origins, axes, segments, _, link_radii, parameters = pose_packed(q, model, kinds)
    jacobian = np.empty((3, n))
    scale = 1.0
    for i in range(n):
        start = (segments[i, 0, 0], segments[i, 0, 1], segments[i, 0, 2])
        end = (segments[i, 1, 0], segments[i, 1, 1], segments[i, 1, 2])
        for k in range(kinds.shape[0]):
            rho, _, point, normal, _ = obstacle_query(kinds, parameters, k, start, end, link_radii[i])
            gap = rho - rho0
            if gap <= 0.0:
                return 0.0
            # Velocity of the control point per unit of the step: its partial Jacobian times the step.
            accumulate_point_jacobian(origins, axes, i, point, jacobian)
            vx = vy = vz = 0.0
            for j in range(i + 1):
                vx += jacobian[0, j] * step[j]
                vy += jacobian[1, j] * step[j]
                vz += jacobian[2, j] * step[j]
            approach = -(normal[0] * vx + normal[1] * vy + normal[2] * vz)
            if approach > fraction * gap:
                scale = min(scale, fraction * gap / approach)
    return scale


def compute_damper_scale(field: PotentialField, q: ArrayLike, step: ArrayLike, fraction: float = 0.5) -> float:
    """The factor in [0, 1] by which to shrink ``step`` at ``q`` so that it closes at most ``fraction`` of any gap.

    Args:
        field: Gives the arm, the obstacles and :math:`\\rho_0`.
        q: ``(n,)`` configuration [rad].
        step: ``(n,)`` proposed joint step [rad].
        fraction: :math:`\\eta \\in (0, 1]`.

    Returns:
        1 when the step is slow enough already; 0 when ``q`` is inside a zone.
    """
    q = field.chain.check_configuration(q)
    step = field.chain.check_configuration(step, "step")
    fraction = check_in_range("fraction", fraction, 0.0, 1.0, low_open=True)
    model, kinds, _ = field.packed
    return float(damper_scale_kernel(q, step, model, kinds, field.params.obstacles.rho0, fraction))
