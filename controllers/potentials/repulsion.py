r"""Khatib's repulsion between a link's control point and an obstacle (eq. 6).

With the control point :math:`x` held fixed on the link, the potential is
:math:`u(x) = f(\rho(x))` where :math:`f` is the barrier of
:class:`~controllers.potentials.params.RepulsionParams` and :math:`\rho` the
distance to the obstacle (:mod:`controllers.distance`). The chain rule gives
the Cartesian derivatives in closed form:

.. math::
    f'(\rho) = -\frac{k}{(\rho - \rho_0)^2},\qquad
    f''(\rho) = \frac{2k}{(\rho - \rho_0)^3},

.. math::
    \nabla u = f'(\rho)\,\hat n,\qquad
    \nabla^2 u = f''(\rho)\,\hat n \hat n^\top + f'(\rho)\,\frac{P - \hat n \hat n^\top}{d}.

The second term is negative semi-definite (:math:`f' < 0`): around a sphere the
barrier curves down in the directions tangent to it. That is why the joint-space
Hessian can be indefinite near obstacles (see :mod:`controllers.newton`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from controllers._jit import jit_inline
from controllers._validation import as_finite_array, check_finite_scalar, check_non_negative
from controllers.distance import query_obstacle
from controllers.potentials.params import PotentialDerivatives, RepulsionParams
from controllers.shapes import Obstacle


@jit_inline
def khatib_profile(rho, gain, rho0, rho1):  # type: ignore[no-untyped-def]
    """Barrier value and its first two derivatives ``(f, f', f'')`` at ``rho``.

    Zero beyond ``rho1``. The caller must keep ``rho > rho0``.
    """
    if rho > rho1:
        return 0.0, 0.0, 0.0
    gap = rho - rho0
    return gain / gap - gain / (rho1 - rho0), -gain / (gap * gap), 2.0 * gain / (gap * gap * gap)


@jit_inline
def repulsion_cartesian(rho, core, normal, projector, gain, rho0, rho1):  # type: ignore[no-untyped-def]
    """``(u, grad, hess)``: the value, the gradient 3-tuple and the row-major Hessian 9-tuple."""
    value, slope, curvature = khatib_profile(rho, gain, rho0, rho1)
    bend = slope / core if core > 0.0 else 0.0
    n = normal
    p = projector
    a = curvature - bend
    hessian = (
        a * n[0] * n[0] + bend * p[0], a * n[0] * n[1] + bend * p[1], a * n[0] * n[2] + bend * p[2],
        a * n[1] * n[0] + bend * p[3], a * n[1] * n[1] + bend * p[4], a * n[1] * n[2] + bend * p[5],
        a * n[2] * n[0] + bend * p[6], a * n[2] * n[1] + bend * p[7], a * n[2] * n[2] + bend * p[8],
    )  # fmt: skip
    return value, (slope * n[0], slope * n[1], slope * n[2]), hessian


def compute_khatib_profile(rho: float, params: RepulsionParams) -> tuple[float, float, float]:
    """The barrier :math:`f(\\rho)` and its derivatives :math:`f'`, :math:`f''`.

    Raises:
        ValueError: If ``rho`` is not above ``params.rho0`` (inside the forbidden zone).
    """
    rho = check_finite_scalar("rho", rho)
    if rho <= params.rho0:
        raise ValueError(f"rho must be > rho0 = {params.rho0} (outside the forbidden zone), got {rho}")
    value, slope, curvature = khatib_profile(rho, params.gain, params.rho0, params.rho1)
    return float(value), float(slope), float(curvature)


def compute_obstacle_repulsion(
    point: ArrayLike, obstacle: Obstacle, params: RepulsionParams, link_radius: float = 0.0
) -> PotentialDerivatives:
    """Repulsion :math:`u(x)` of a control point from an obstacle, with Cartesian derivatives.

    Args:
        point: ``(3,)`` control point :math:`x` on the link core [m].
        obstacle: The obstacle.
        params: Barrier parameters [m].
        link_radius: Radius of the link around its core [m].

    Returns:
        Value, ``(3,)`` gradient and ``(3, 3)`` Hessian with respect to ``point``.

    Raises:
        ValueError: On bad input, or if the point is inside the forbidden zone.
    """
    x = as_finite_array("point", point, (3,))
    radius = check_non_negative("link_radius", link_radius)
    # A zero-length link at the point: the distance is then a function of x alone.
    rho, core, _, normal, projector = query_obstacle(x, x, radius, obstacle)
    if rho <= params.rho0:
        raise ValueError(f"point is inside the forbidden zone: distance {rho} <= rho0 = {params.rho0}")
    value, gradient, hessian = repulsion_cartesian(rho, core, normal, projector, params.gain, params.rho0, params.rho1)
    return PotentialDerivatives(float(value), np.array(gradient), np.array(hessian).reshape(3, 3))
