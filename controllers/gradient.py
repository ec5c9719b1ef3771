r"""Gradient descent on the total potential (eq. 9 and its fixed-step form).

.. math::
    \Delta q = -\alpha\, g \qquad\text{or}\qquad \Delta q = -\alpha\, \frac{g}{\lVert g \rVert}\;\;\text{(eqs. 7, 9)}.

This is the classical attraction/repulsion-vector controller: :math:`g` is the
sum of the Jacobian-transposed Cartesian forces (eq. 4).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from controllers._jit import jit
from controllers.controller import ControlStep, FieldController, StepDiagnostics
from controllers.field import PotentialField, evaluate_packed


@jit
def gradient_step_kernel(q, model, kinds, settings, step_size, normalized, velocity, momentum):  # type: ignore[no-untyped-def]
    """Field gradient and a (heavy-ball) gradient step in one compiled call.

    Returns the new velocity :math:`v \\leftarrow \\beta v - \\alpha s`, which is
    also the step; with ``momentum`` 0 it is plain gradient descent.
    """
    (value, gradient, _, _, distance_to_goal, min_distance, _, _, n_active, violation, _, _, _) = evaluate_packed(
        q, model, kinds, settings, True, False
    )
    gradient_norm = np.sqrt((gradient * gradient).sum())
    if violation != 0:
        return np.zeros(q.shape[0]), value, gradient_norm, min_distance, n_active, distance_to_goal, violation
    direction = gradient
    if normalized and gradient_norm > 0.0:
        direction = gradient / gradient_norm
    return momentum * velocity - step_size * direction, value, gradient_norm, min_distance, n_active, distance_to_goal, violation


class GradientController(FieldController):
    """Gradient descent, the baseline the paper compares Newton's method with.

    Args:
        field: The potential to minimise.
        step_size: :math:`\\alpha` > 0 [rad^2 per potential unit], or [rad] with
            ``normalized=True``, where every step has norm :math:`\\alpha`.
        normalized: Use the unit direction of eq. 9.
    """

    momentum = 0.0

    def __init__(self, field: PotentialField, step_size: float = 1e-3, normalized: bool = False) -> None:
        super().__init__(field, step_size, normalized)
        self._velocity = np.zeros(field.n_joints)

    def reset(self) -> None:
        """Zero the velocity (only momentum uses it); call at the start of every episode or plan."""
        self._velocity = np.zeros(self.field.n_joints)

    def compute_step(self, q: ArrayLike) -> ControlStep:
        """Gradient step from ``q`` (``(n,)`` [rad]), plus momentum for :class:`~controllers.momentum.MomentumController`."""
        q = self._check_q(q)
        step, value, gradient_norm, min_distance, n_active, distance, violation = gradient_step_kernel(
            q, *self._packed, self.step_size, self.normalized, self._velocity, self.momentum
        )
        self._raise_for(q, violation)
        self._velocity = step
        return ControlStep(
            step, StepDiagnostics(value, gradient_norm, min_distance - self.field.params.obstacles.rho0, n_active, 0.0, distance)
        )
