r"""Many bounded Newton steps in one call: the reactive expert's labels for a batch of states.

Imitation learning asks the expert for its action at many states at once (every
state a learner visited). :func:`bounded_newton_steps` gives, for configurations
:math:`q_b` on scenes :math:`f_b`, exactly the step that
``BoundedController(NewtonController(f_b, step_size), max_joint_step, damper_fraction, angle_error)``
takes from :math:`q_b`: the damped Newton step, scaled so that no joint moves more
than ``max_joint_step``, stopped at the joint limits, then slowed by the velocity
damper (:mod:`controllers.bounded`). A state inside a forbidden zone gets a zero
step, where the controller would raise :class:`~controllers.controller.InCollisionError`.

One compiled loop per scene does all of that without Python in between, and the
scenes are shared out among threads: the kernels release the GIL
(:mod:`controllers._jit`), so two threads use both cores.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers._jit import jit
from controllers._validation import check_in_range, check_non_negative, check_positive, check_positive_int
from controllers.bounded import bound_step
from controllers.damper import certify_margin
from controllers.field import PotentialField
from controllers.newton import DampingParams, newton_step_kernel

#: States per compiled call: enough to hide the call's overhead, few enough to share one scene among threads.
CHUNK = 128


@jit
def bounded_newton_steps_kernel(  # type: ignore[no-untyped-def]
    qs,
    model,
    kinds,
    settings,
    step_size,
    max_damping,
    singular_threshold,
    max_joint_step,
    low,
    high,
    rho0,
    fraction,
    radii,
    margin,
):
    """``(m, n)`` bounded, limit-stopped, damped Newton steps from the rows of ``qs``, all on one scene."""
    m, n = qs.shape
    steps = np.zeros((m, n))
    for b in range(m):
        q = qs[b].copy()
        step, _, _, _, _, _, _, violation = newton_step_kernel(
            q, model, kinds, settings, step_size, False, max_damping, singular_threshold
        )
        if violation != 0:
            continue
        steps[b] = bound_step(q, step, max_joint_step, low, high, model, kinds, rho0, fraction, radii, margin)
    return steps


def bounded_newton_steps(
    fields: Sequence[PotentialField],
    q: ArrayLike,
    max_joint_step: float,
    damper_fraction: float = 0.5,
    step_size: float = 1.0,
    damping: DampingParams | None = None,
    threads: int = 2,
    angle_error: float = 0.0,
) -> NDArray[np.float64]:
    """The bounded Newton step of every state of a batch (module docstring).

    Args:
        fields: ``B`` scenes, one per state; states that share a scene object are
            computed together.
        q: ``(B, n)`` configurations [rad].
        max_joint_step: Largest step of any joint [rad], > 0.
        damper_fraction: :math:`\\eta \\in (0, 1]` of the velocity damper.
        step_size: Newton's :math:`\\alpha` > 0.
        damping: The Newton damping (``DampingParams()`` by default).
        threads: Threads to share the scenes among, >= 1.
        angle_error: :math:`e \\ge 0` [rad], how far each angle of ``q`` may be from the arm's (:mod:`controllers.damper`).

    Returns:
        ``(B, n)`` joint steps [rad]; zero rows for states inside a forbidden zone.

    Raises:
        ValueError: If the shapes disagree, a field is not a ``PotentialField``, or a
            parameter is out of range.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.ndim != 2 or len(fields) != q.shape[0]:
        raise ValueError(f"q must be (B, n) with B = len(fields) = {len(fields)}, got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError("q must be finite")
    max_joint_step = check_positive("max_joint_step", max_joint_step)
    damper_fraction = check_in_range("damper_fraction", damper_fraction, 0.0, 1.0, low_open=True)
    step_size = check_positive("step_size", step_size)
    threads = check_positive_int("threads", threads)
    angle_error = check_non_negative("angle_error", angle_error)
    damping = DampingParams() if damping is None else damping
    groups: dict[int, list[int]] = {}
    for index, field in enumerate(fields):
        if not isinstance(field, PotentialField):
            raise ValueError(f"fields[{index}] must be a PotentialField, got {type(field).__name__}")
        if field.chain.n_joints != q.shape[1]:
            raise ValueError(f"fields[{index}] has {field.chain.n_joints} joints but q has {q.shape[1]} columns")
        groups.setdefault(id(field), []).append(index)
    steps = np.zeros_like(q)

    def run(indices: list[int]) -> None:
        field = fields[indices[0]]
        model, kinds, settings = field.packed
        gain = field.params.attraction.gain
        limits = field.chain.joint_limits
        steps[indices] = bounded_newton_steps_kernel(
            np.ascontiguousarray(q[indices]),
            model,
            kinds,
            settings,
            step_size,
            gain * damping.max_damping,
            gain * damping.singular_threshold,
            max_joint_step,
            np.ascontiguousarray(limits[:, 0]),
            np.ascontiguousarray(limits[:, 1]),
            field.params.obstacles.rho0,
            damper_fraction,
            field.chain.sweep_radii,
            certify_margin(field.chain, angle_error),
        )

    # Work in chunks, so that one scene with many states also keeps every thread busy.
    chunks = [indices[start : start + CHUNK] for indices in groups.values() for start in range(0, len(indices), CHUNK)]
    if threads == 1 or len(chunks) == 1:
        for chunk in chunks:
            run(chunk)
    else:
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(run, chunks))
    return steps
