r"""Repulsion between two non-adjacent links (an extension the paper names).

The control points :math:`p_a` and :math:`p_b` are the closest points of the two
link cores, both held fixed on their links. The barrier acts on
:math:`\rho = \lVert v \rVert - r_a - r_b` with :math:`v = p_a - p_b`:

.. math::
    \nabla_v u = f'(\rho)\,\hat n,\qquad
    \nabla_v^2 u = f''(\rho)\,\hat n \hat n^\top + f'(\rho)\,\frac{I - \hat n \hat n^\top}{\lVert v \rVert},
    \qquad \hat n = v / \lVert v \rVert,

and the joint-space terms use the relative Jacobian
:math:`J_{ab} = J(p_a) - J(p_b)`. Adjacent links share a joint and always
touch, so they are never paired.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from controllers._validation import as_finite_array, check_non_negative
from controllers._vec3 import IDENTITY9
from controllers.potentials.params import PotentialDerivatives, RepulsionParams
from controllers.potentials.repulsion import repulsion_cartesian


def compute_self_collision_repulsion(relative: ArrayLike, radius_sum: float, params: RepulsionParams) -> PotentialDerivatives:
    """Self-collision value, ``(3,)`` gradient and ``(3, 3)`` Hessian with respect to ``v = p_a - p_b`` [m].

    Raises:
        ValueError: On bad input, or if the links are inside the forbidden zone.
    """
    v = as_finite_array("relative", relative, (3,))
    radii = check_non_negative("radius_sum", radius_sum)
    core = float(np.linalg.norm(v))
    rho = core - radii
    if rho <= params.rho0 or core == 0.0:
        raise ValueError(f"links are inside the forbidden zone: distance {rho} <= rho0 = {params.rho0}")
    normal = (float(v[0]) / core, float(v[1]) / core, float(v[2]) / core)
    value, gradient, hessian = repulsion_cartesian(rho, core, normal, IDENTITY9, params.gain, params.rho0, params.rho1)
    return PotentialDerivatives(float(value), np.array(gradient), np.array(hessian).reshape(3, 3))
