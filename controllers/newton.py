r"""The damped Newton controller of the paper (eqs. 2 and 8).

.. math::
    \Delta q = -\alpha\, d \;\;\text{(eq. 2)}\qquad\text{or}\qquad
    \Delta q = -\alpha\, \frac{d}{\lVert d \rVert} \;\;\text{(eqs. 7-8)},\qquad
    d = \big(\lvert H \rvert + \lambda I\big)^{-1} g .

**Indefinite Hessians, on purpose.** Near obstacles :math:`H` (eq. 3) can have
negative eigenvalues (:mod:`controllers.field`), and then
:math:`(H + \lambda I)^{-1} g` can point uphill or blow up. With the
eigendecomposition :math:`H = V \operatorname{diag}(\mu) V^\top` we use
:math:`\lvert H \rvert = V \operatorname{diag}(\lvert\mu\rvert) V^\top`, the
matrix with the same singular values as :math:`H` (Dauphin et al.'s saddle-free
Newton). It equals :math:`H` wherever :math:`H \succeq 0`, so away from
obstacles this is exactly the paper's step, and :math:`\lvert H \rvert + \lambda I
\succ 0` always gives a descent direction, :math:`g^\top d > 0`.

**Damping from the smallest singular value** (Nakamura and Hanafusa; the paper's
ref. 26 applies it to :math:`J`, here it is applied to :math:`H`):

.. math::
    \lambda = \begin{cases}
        \lambda_{max} \big(1 - (\sigma_{min} / \epsilon)^2\big) & \sigma_{min} < \epsilon \\
        0 & \text{otherwise}
    \end{cases},\qquad \sigma_{min} = \min_i \lvert \mu_i \rvert .

Both :math:`\lambda_{max}` and :math:`\epsilon` are given in units of the
attraction gain (:math:`\lambda = k_{att}\,\bar\lambda` [m^2]), so that far from
obstacles, where :math:`H = k_{att} J^\top J`, the Newton step is damped least
squares with damping :math:`\bar\lambda_{max}` whatever the gain. For a
redundant arm :math:`H` is always singular in free space (rank 2 or 3), so there
:math:`\lambda = k_{att}\bar\lambda_{max}`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers._jit import jit
from controllers._validation import check_positive
from controllers.controller import ControlStep, FieldController, StepDiagnostics
from controllers.field import PotentialField, evaluate_packed


@dataclass(frozen=True)
class DampingParams:
    """Damping of the Newton step, in units of the attraction gain.

    Attributes:
        max_damping: :math:`\\bar\\lambda_{max}` [m^2], > 0: the damping of a
            singular Hessian. Damped least squares moves the joints by at most
            :math:`\\lVert e \\rVert / (2 \\sqrt{\\bar\\lambda})` [rad] per full
            step for an end-effector error :math:`e`; 1 m^2 keeps the full step
            (:math:`\\alpha = 1`) from the paper's farthest start (2 m from the
            goal) within 1 rad, the range where the linearisation means
            something.
        singular_threshold: :math:`\\bar\\epsilon` [m^2], > 0: below this
            smallest singular value the damping turns on; the same 1 m^2.
    """

    max_damping: float = 1.0
    singular_threshold: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_damping", check_positive("max_damping", self.max_damping))
        object.__setattr__(self, "singular_threshold", check_positive("singular_threshold", self.singular_threshold))


@jit
def compute_newton_direction(hessian, gradient, max_damping, singular_threshold):  # type: ignore[no-untyped-def]
    """``(d, lambda, sigma_min, n_negative)`` for :math:`d = (|H| + \\lambda I)^{-1} g`.

    ``max_damping`` and ``singular_threshold`` are absolute here (already
    multiplied by the attraction gain).
    """
    eigenvalues, eigenvectors = np.linalg.eigh(hessian)
    magnitudes = np.abs(eigenvalues)
    sigma_min = magnitudes.min()
    damping = 0.0
    if sigma_min < singular_threshold:
        ratio = sigma_min / singular_threshold
        damping = max_damping * (1.0 - ratio * ratio)
    coefficients = eigenvectors.T @ gradient
    coefficients /= magnitudes + damping
    n_negative = 0
    for value in eigenvalues:
        if value < 0.0:
            n_negative += 1
    return eigenvectors @ coefficients, damping, sigma_min, n_negative


@jit
def newton_step_kernel(q, model, kinds, settings, step_size, normalized, max_damping, singular_threshold):  # type: ignore[no-untyped-def]
    """Field evaluation and Newton step in one compiled call (one dispatch per tick).

    ``max_damping`` and ``singular_threshold`` are absolute (times the attraction gain).
    """
    (value, gradient, hessian, _, distance_to_goal, min_distance, _, _, n_active, violation, _, _, _) = evaluate_packed(
        q, model, kinds, settings, True, True
    )
    gradient_norm = np.sqrt((gradient * gradient).sum())
    if violation != 0:
        return np.zeros(q.shape[0]), value, gradient_norm, min_distance, n_active, 0.0, distance_to_goal, violation
    direction, damping, _, _ = compute_newton_direction(hessian, gradient, max_damping, singular_threshold)
    if normalized:
        length = np.sqrt((direction * direction).sum())
        if length > 0.0:
            direction /= length
    return -step_size * direction, value, gradient_norm, min_distance, n_active, damping, distance_to_goal, violation


class NewtonController(FieldController):
    """Damped Newton steps on the total potential (the paper's method).

    Args:
        field: The potential to minimise.
        step_size: :math:`\\alpha` > 0. With ``normalized=False`` (eq. 2),
            :math:`\\alpha = 1` is the full Newton step; with ``normalized=True``
            (eqs. 7-8) every step has norm :math:`\\alpha` [rad].
        normalized: Use the unit direction of eq. 8.
        damping: How :math:`\\lambda` follows the smallest singular value.
    """

    def __init__(
        self,
        field: PotentialField,
        step_size: float = 0.1,
        normalized: bool = False,
        damping: DampingParams | None = None,
    ) -> None:
        super().__init__(field, step_size, normalized)
        self.damping = DampingParams() if damping is None else damping
        if not isinstance(self.damping, DampingParams):
            raise ValueError(f"damping must be DampingParams, got {type(self.damping).__name__}")
        gain = field.params.attraction.gain
        self._max_damping = gain * self.damping.max_damping
        self._singular_threshold = gain * self.damping.singular_threshold

    def compute_step(self, q: ArrayLike) -> ControlStep:
        """Newton step from ``q`` (``(n,)`` [rad]); see the module docstring."""
        q = self._check_q(q)
        step, value, gradient_norm, min_distance, n_active, damping, distance, violation = newton_step_kernel(
            q, *self.kernel_arguments()
        )
        self._raise_for(q, violation)
        return ControlStep(
            step,
            StepDiagnostics(value, gradient_norm, min_distance - self.field.params.obstacles.rho0, n_active, damping, distance),
        )

    def kernel_arguments(self) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64], float, bool, float, float]:
        """What :func:`newton_step_kernel` takes after ``q``.

        :meth:`compute_step` and the compiled routes (:mod:`controllers.compiled_route`) both pass exactly this, so
        that the two cannot read different settings.

        Returns:
            ``(model, kinds, settings, step_size, normalized, max_damping, singular_threshold)``: the field's packed
            arrays (:attr:`~controllers.field.PotentialField.packed`), :math:`\\alpha` (> 0; [rad] when
            normalised), the normalised form's flag, and :math:`\\lambda_{max}` and the singular-value threshold,
            both absolute (times the attraction gain).
        """
        return (*self._packed, self.step_size, self.normalized, self._max_damping, self._singular_threshold)

    def compute_direction(self, q: ArrayLike) -> tuple[NDArray[np.float64], float]:
        """The raw direction :math:`d` and :math:`\\lambda` at ``q``, for analysis and tests."""
        evaluation = self.field.evaluate(q)
        assert evaluation.hessian is not None
        direction, damping, _, _ = compute_newton_direction(
            evaluation.hessian, evaluation.gradient, self._max_damping, self._singular_threshold
        )
        return direction, float(damping)
