r"""Repulsion from the joint limits (an extension the paper names).

Each joint sees the barrier on its distance to either limit,
:math:`\rho^-_j = q_j - q^{min}_j` and :math:`\rho^+_j = q^{max}_j - q_j` [rad].
The potential is already a function of :math:`q`, so its Jacobian is the
identity and its Hessian is diagonal:

.. math::
    u = \sum_j f(\rho^-_j) + f(\rho^+_j),\qquad
    \frac{\partial u}{\partial q_j} = f'(\rho^-_j) - f'(\rho^+_j),\qquad
    \frac{\partial^2 u}{\partial q_j^2} = f''(\rho^-_j) + f''(\rho^+_j).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from controllers._jit import jit
from controllers._validation import as_finite_array
from controllers.potentials.params import PotentialDerivatives, RepulsionParams
from controllers.potentials.repulsion import khatib_profile


@jit
def accumulate_joint_limits(q, limits, gain, rho0, rho1, gradient, hessian, with_hessian):  # type: ignore[no-untyped-def]
    """Add the joint-limit terms to ``gradient`` and ``hessian``.

    Returns ``(value, worst_joint, worst_margin)``: the potential (``inf`` when a
    joint is at or past ``rho0`` from a limit), and the joint with the smallest
    margin :math:`\\min(\\rho^-, \\rho^+)` [rad] with that margin.
    """
    value = 0.0
    worst_joint = -1
    worst_margin = np.inf
    for j in range(q.shape[0]):
        for side in range(2):
            if side == 0:
                rho = q[j] - limits[j, 0]
                sign = 1.0
            else:
                rho = limits[j, 1] - q[j]
                sign = -1.0
            if rho < worst_margin:
                worst_margin = rho
                worst_joint = j
            if not np.isfinite(rho) or rho > rho1:
                continue
            if rho <= rho0:
                value = np.inf
                continue
            f, slope, curvature = khatib_profile(rho, gain, rho0, rho1)
            value += f
            gradient[j] += sign * slope
            if with_hessian:
                hessian[j, j] += curvature
    return value, worst_joint, worst_margin


def compute_joint_limit_repulsion(q: ArrayLike, limits: ArrayLike, params: RepulsionParams) -> PotentialDerivatives:
    """Joint-limit value, ``(n,)`` gradient and ``(n, n)`` Hessian with respect to ``q`` [rad].

    Args:
        q: ``(n,)`` joint angles [rad].
        limits: ``(n, 2)`` lower and upper limits [rad]; infinite entries are unlimited.
        params: Barrier parameters [rad].

    Raises:
        ValueError: On bad input, or if a joint is within ``rho0`` of a limit.
    """
    q = as_finite_array("q", q, (None,))
    bounds = np.asarray(limits, dtype=np.float64)
    if bounds.shape != (q.shape[0], 2) or np.any(np.isnan(bounds)):
        raise ValueError(f"limits must have shape ({q.shape[0]}, 2) without NaN, got shape {bounds.shape}")
    gradient, hessian = np.zeros(q.shape[0]), np.zeros((q.shape[0], q.shape[0]))
    value, joint, margin = accumulate_joint_limits(q, bounds, params.gain, params.rho0, params.rho1, gradient, hessian, True)
    if not np.isfinite(value):
        raise ValueError(f"joint {joint} is inside the forbidden zone: margin {margin} rad <= rho0 = {params.rho0} rad")
    return PotentialDerivatives(float(value), gradient, hessian)
