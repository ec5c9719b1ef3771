r"""A controller whose steps fit one control tick: bounded per joint, then slowed by the velocity damper.

The paper's planner picks :math:`\alpha` offline so that no step overshoots an
obstacle. A per-tick controller needs an online rule instead. For the step
:math:`\Delta q` of any inner controller, :class:`BoundedController` returns

.. math::
    \Delta q' = s_{damp}\, \Big(\mathrm{clip}(q + s_{cap}\, \Delta q,\, q^{min},\, q^{max}) - q\Big), \qquad
    s_{cap} = \min\!\Big(1, \frac{\Delta q_{max}}{\lVert \Delta q \rVert_\infty}\Big),

where :math:`s_{damp} \in [0, 1]` is the velocity damper of
:mod:`controllers.damper` evaluated for the clipped step. Scaling the whole
step keeps its direction, which clipping each joint separately would not; the
clip to the joint limits changes only a joint that would pass its limit, which
the arm's joint would stop anyway (PyBullet's do), so that the damper judges the
motion the arm will really make. Without it, a joint held at :math:`-\pi` made
the other links move in a way the damper never checked, and the expert
collided (hard scene, seed 1,000,434 of the first test block).
This is the rule by which the expert of :mod:`gym_newtonpf.expert` turns a
controller's step into an action, and by which :mod:`controllers.lookahead`
predicts what that expert will do.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from controllers._validation import check_in_range, check_non_negative, check_positive
from controllers.controller import Controller, ControlStep
from controllers.damper import compute_damper_scale
from controllers.field import PotentialField


class BoundedController:
    """Wrap ``inner`` so that every step is at most ``max_joint_step`` per joint and passes the damper.

    Args:
        inner: Any :class:`~controllers.controller.Controller`.
        max_joint_step: :math:`\\Delta q_{max}` > 0, the largest joint change per step [rad].
        damper_fraction: :math:`\\eta \\in (0, 1]`, the largest fraction of any
            link-obstacle gap one step may close (:mod:`controllers.damper`).
        angle_error: :math:`e \\ge 0` [rad], how far each angle given to :meth:`compute_step` may be
            from the arm's; the damper's certificate keeps the clearance that error can hide
            (:func:`~controllers.damper.certify_margin`).
    """

    def __init__(self, inner: Controller, max_joint_step: float, damper_fraction: float = 0.5, angle_error: float = 0.0) -> None:
        if not isinstance(inner, Controller):
            raise ValueError(f"inner must be a Controller (field, reset, compute_step), got {type(inner).__name__}")
        self.inner = inner
        self.field: PotentialField = inner.field
        self.max_joint_step = check_positive("max_joint_step", max_joint_step)
        self.damper_fraction = check_in_range("damper_fraction", damper_fraction, 0.0, 1.0, low_open=True)
        self.angle_error = check_non_negative("angle_error", angle_error)

    def reset(self) -> None:
        """Reset the inner controller."""
        self.inner.reset()

    def compute_step(self, q: ArrayLike) -> ControlStep:
        """The inner step from ``q`` (``(n,)`` [rad]), bounded and damped; the inner diagnostics unchanged."""
        update = self.inner.compute_step(q)
        step = update.step
        largest = float(np.abs(step).max())
        if largest > self.max_joint_step:
            step = step * (self.max_joint_step / largest)
        # Stopped at the joint limits first, so that the damper judges, and the lookahead's model predicts,
        # the motion the arm will make.
        q = np.asarray(q, dtype=np.float64)
        step = self.field.chain.stop_at_limits(q, step)
        step = step * compute_damper_scale(self.field, q, step, self.damper_fraction, angle_error=self.angle_error)
        return ControlStep(step, update.diagnostics)

    def __repr__(self) -> str:
        bounds = f"max_joint_step={self.max_joint_step:g}, damper_fraction={self.damper_fraction:g}"
        if self.angle_error:
            bounds += f", angle_error={self.angle_error:g}"
        return f"BoundedController({self.inner!r}, {bounds})"
