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
from numpy.typing import ArrayLike, NDArray

from controllers._jit import jit
from controllers._validation import check_in_range, check_non_negative, check_positive
from controllers.controller import Controller, ControlStep
from controllers.damper import certify_margin, compute_damper_scale, damper_scale_kernel
from controllers.field import PotentialField


@jit
def bound_step(q, step, max_joint_step, low, high, model, kinds, rho0, fraction, radii, margin):  # type: ignore[no-untyped-def]
    """The module docstring's :math:`\\Delta q'` for the finite inner step ``step`` at the finite ``q``, as a new array.

    The one compiled form of the rule: :class:`BoundedController` and the batched labels of
    :mod:`controllers.batch` both call it. ``low`` and ``high`` are the ``(n,)`` joint limits [rad];
    ``margin`` is :func:`~controllers.damper.certify_margin`'s [m].
    """
    n = q.shape[0]
    largest = np.abs(step).max()
    if largest > max_joint_step:
        step = step * (max_joint_step / largest)
    else:
        step = step.copy()
    outside = False
    for j in range(n):
        target = q[j] + step[j]
        if target < low[j] or target > high[j]:
            outside = True
    if outside:  # as SerialChain.stop_at_limits: every joint's step becomes clip(q + step) - q
        for j in range(n):
            step[j] = min(max(q[j] + step[j], low[j]), high[j]) - q[j]
    return step * damper_scale_kernel(q, step, model, kinds, rho0, fraction, radii, 0.0, margin)


@jit
def bounded_step_kernel(q, step, max_joint_step, low, high, model, kinds, rho0, fraction, radii, margin):  # type: ignore[no-untyped-def]
    """``(step', finite)``: :func:`bound_step`, or ``finite`` False (and zeros) if ``q`` or ``step`` is not finite."""
    for j in range(q.shape[0]):
        if not (np.isfinite(q[j]) and np.isfinite(step[j])):
            return np.zeros(q.shape[0]), False
    return bound_step(q, step, max_joint_step, low, high, model, kinds, rho0, fraction, radii, margin), True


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
        q = np.asarray(q, dtype=np.float64)
        step = update.step
        field = self.field
        # This runs at every tick of every route that the lookahead and the waypoint training plan, where checking
        # every argument again cost some 40 % of a tick: one compiled call does the module docstring's rule, and the
        # checked path below (the same arithmetic, bit for bit) runs only to raise the clear error for bad input.
        if type(step) is np.ndarray and step.dtype == np.float64 and q.shape == step.shape == (field.n_joints,):
            bounded, finite = bounded_step_kernel(q, step, *self.kernel_arguments())
            if finite:
                return ControlStep(bounded, update.diagnostics)
        return ControlStep(self.checked_step(q, step), update.diagnostics)

    def kernel_arguments(
        self,
    ) -> tuple[
        float,
        NDArray[np.float64],
        NDArray[np.float64],
        NDArray[np.float64],
        NDArray[np.int64],
        float,
        float,
        NDArray[np.float64],
        float,
    ]:
        """What :func:`bounded_step_kernel` takes after ``(q, step)``: the rule's settings and the field's arrays.

        :meth:`compute_step` and the compiled routes (:mod:`controllers.compiled_route`) both pass exactly this, so
        that the two cannot read different settings.

        Returns:
            ``(max_joint_step, low, high, model, kinds, rho0, damper_fraction, sweep_radii, margin)``:
            :math:`\\Delta q_{max}` [rad], the ``(n,)`` lower and upper joint limits [rad], the field's packed
            arrays, the forbidden zone's :math:`\\rho_0` [m], :math:`\\eta`, the ``(n,)`` links' sweep radii [m] and
            :func:`~controllers.damper.certify_margin`'s margin for ``angle_error`` [m].
        """
        field = self.field
        model, kinds, _ = field.packed
        chain = field.chain
        low, high = chain.joint_limits.T
        margin = certify_margin(chain, self.angle_error)
        rho0 = field.params.obstacles.rho0
        return (self.max_joint_step, low, high, model, kinds, rho0, self.damper_fraction, chain.sweep_radii, margin)

    def checked_step(self, q: ArrayLike, step: ArrayLike) -> np.ndarray:
        """The module docstring's :math:`\\Delta q'` for the inner step ``step`` at ``q``, every argument checked.

        :meth:`compute_step` gives the same, bit for bit, from one compiled call.

        Raises:
            ValueError: If ``q`` or ``step`` is not a finite ``(n,)`` array.
        """
        q = self.field.chain.check_configuration(q)
        step = self.field.chain.check_configuration(step, "step")
        largest = float(np.abs(step).max())
        if largest > self.max_joint_step:
            step = step * (self.max_joint_step / largest)
        # Stopped at the joint limits first, so that the damper judges, and the lookahead's model predicts,
        # the motion the arm will make.
        step = self.field.chain.stop_at_limits(q, step)
        return step * compute_damper_scale(self.field, q, step, self.damper_fraction, angle_error=self.angle_error)

    def __repr__(self) -> str:
        bounds = f"max_joint_step={self.max_joint_step:g}, damper_fraction={self.damper_fraction:g}"
        if self.angle_error:
            bounds += f", angle_error={self.angle_error:g}"
        return f"BoundedController({self.inner!r}, {bounds})"
