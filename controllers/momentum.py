r"""Gradient descent with momentum (the heavy ball; the paper's ref. 28, Qian 1999).

.. math::
    v_{m+1} = \beta\, v_m - \alpha\, g(q_m),\qquad q_{m+1} = q_m + v_{m+1},\qquad v_0 = 0.

With ``normalized=True`` the unit gradient :math:`g / \lVert g \rVert` replaces
:math:`g`.
"""

from __future__ import annotations

from controllers._validation import check_in_range
from controllers.field import PotentialField
from controllers.gradient import GradientController


class MomentumController(GradientController):
    """Heavy-ball gradient descent.

    Args:
        field: The potential to minimise.
        step_size: :math:`\\alpha` > 0, as for :class:`~controllers.gradient.GradientController`.
        momentum: :math:`\\beta \\in [0, 1)`; 0.9 is the customary value.
        normalized: Use the unit gradient.
    """

    def __init__(self, field: PotentialField, step_size: float = 1e-4, momentum: float = 0.9, normalized: bool = False) -> None:
        super().__init__(field, step_size, normalized)
        self.momentum = check_in_range("momentum", momentum, 0.0, 1.0, high_open=True)

    def __repr__(self) -> str:
        return f"MomentumController(step_size={self.step_size:g}, momentum={self.momentum:g}, normalized={self.normalized})"
