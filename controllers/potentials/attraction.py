r"""The attraction of the end effector to the goal (eq. 5).

.. math::
    u^{att} = \tfrac12 k_{att} (x_{ef} - x_g)^\top (x_{ef} - x_g),\qquad
    \nabla u^{att} = k_{att} (x_{ef} - x_g),\qquad
    \nabla^2 u^{att} = k_{att} I.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from controllers._validation import as_finite_array
from controllers.potentials.params import AttractionParams, PotentialDerivatives


def compute_attraction(ee_position: ArrayLike, goal: ArrayLike, params: AttractionParams) -> PotentialDerivatives:
    """Attraction value, ``(3,)`` gradient and ``(3, 3)`` Hessian with respect to ``ee_position`` [m]."""
    error = as_finite_array("ee_position", ee_position, (3,)) - as_finite_array("goal", goal, (3,))
    gain = params.gain
    return PotentialDerivatives(0.5 * gain * float(error @ error), gain * error, gain * np.eye(3))
