"""The interface every controller shares, and what one update returns.

A controller turns the current configuration into a joint step:
:math:`q_{m+1} = q_m + \\Delta q`. It is used either once per control tick
(:meth:`Controller.compute_step`, what the environments do) or in a loop until
the goal is reached (:func:`controllers.planner.plan`).
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers._validation import check_positive
from controllers.field import PotentialField, Violation


class InCollisionError(ValueError):
    """The configuration lies inside a forbidden zone, where the potential is undefined.

    Attributes:
        violation: Which zone was entered, and how deep.
    """

    def __init__(self, violation: Violation) -> None:
        super().__init__(f"configuration is inside a forbidden zone: {violation.describe()}; the potential is undefined there")
        self.violation = violation


class StepDiagnostics(NamedTuple):
    """What a controller saw at the configuration it stepped from.

    Attributes:
        potential: :math:`u^{total}(q)`.
        gradient_norm: :math:`\\lVert g \\rVert`.
        min_clearance: Smallest :math:`\\rho - \\rho_0` over link-obstacle pairs [m]; ``inf`` without obstacles.
        n_active_pairs: Pairs inside their influence radius :math:`\\rho_1`.
        damping: :math:`\\lambda` of eq. 2; 0 for first-order methods.
        distance_to_goal: End-effector distance to the goal [m].
    """

    potential: float
    gradient_norm: float
    min_clearance: float
    n_active_pairs: int
    damping: float
    distance_to_goal: float


class ControlStep(NamedTuple):
    """One controller update.

    Attributes:
        step: ``(n,)`` joint displacement :math:`\\Delta q` to apply [rad].
        diagnostics: The :class:`StepDiagnostics` at the starting configuration.
    """

    step: NDArray[np.float64]
    diagnostics: StepDiagnostics


@runtime_checkable
class Controller(Protocol):
    """A joint-space minimiser of a :class:`~controllers.field.PotentialField`."""

    field: PotentialField

    def reset(self) -> None:
        """Forget any internal state (momentum); call at the start of an episode."""

    def compute_step(self, q: ArrayLike) -> ControlStep:
        """The step from ``q`` (``(n,)`` [rad]).

        Raises:
            ValueError: If ``q`` has the wrong shape or is not finite.
            InCollisionError: If ``q`` is inside a forbidden zone.
        """
        ...


class FieldController:
    """Shared construction and checks of the built-in controllers.

    Args:
        field: The potential to minimise.
        step_size: :math:`\\alpha` > 0. In the normalised form the step has norm
            :math:`\\alpha` [rad]; otherwise it scales the raw direction.
        normalized: Use the unit direction :math:`s` of eqs. 7-9 instead of the raw one.
    """

    def __init__(self, field: PotentialField, step_size: float, normalized: bool) -> None:
        if not isinstance(field, PotentialField):
            raise ValueError(f"field must be a PotentialField, got {type(field).__name__}")
        self.field = field
        self.step_size = check_positive("step_size (alpha)", step_size)
        if not isinstance(normalized, bool):
            raise ValueError(f"normalized must be True or False, got {normalized!r}")
        self.normalized = normalized
        self._packed = field.packed

    def reset(self) -> None:
        """Stateless by default."""

    def _check_q(self, q: ArrayLike) -> NDArray[np.float64]:
        return self.field._check_q(q)

    def _raise_for(self, q: NDArray[np.float64], kind: int) -> None:
        # Slow path: re-evaluate in Python to build the error message.
        if kind:
            evaluation = self.field.evaluate(q, with_gradient=False)
            if evaluation.violation is not None:
                raise InCollisionError(evaluation.violation)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(step_size={self.step_size:g}, normalized={self.normalized})"
