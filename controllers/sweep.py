r"""Certify that a joint step never enters a forbidden zone on the way.

A controller that checked only the configurations it lands on could jump over
an obstacle's :math:`\rho_0` zone in one step. Conservative advancement (as in
FCL's continuous collision checks) rules that out for the straight joint-space
motion :math:`q(t) = q_0 + t\,\Delta q`, :math:`t \in [0, 1]`.

**The bound.** A point :math:`p` of link :math:`i` moves with velocity
:math:`\sum_{j \le i} \dot q_j\, \hat a_j \times (p - o_j)`, so its speed is at
most :math:`B = \sum_j \lvert \Delta q_j \rvert R_j` per unit of :math:`t`, where
:math:`R_j` bounds the distance from joint :math:`j` to any point of the links
after it (:func:`compute_sweep_radii`). Obstacles are static, so the clearance
:math:`c(t) = \min \rho - \rho_0` changes no faster than :math:`B`. From a sample
with clearance :math:`c > 0`, the motion is therefore clear for
:math:`\Delta t < c / B`; advancing by that much and sampling again either
reaches :math:`t = 1` or finds the clearance gone.

Only obstacle zones are certified this way; self-collision and joint limits are
checked at the configurations themselves (joint limits are linear in
:math:`t`, so their endpoints suffice).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controllers.chain import SerialChain
from controllers.field import PotentialField

#: Clearance [m] below which a sampled configuration counts as touching its zone.
CONTACT_TOLERANCE = 1e-9
#: Samples after which a motion that keeps grazing a zone is declared unsafe.
MAX_SAMPLES = 10_000


def compute_sweep_radii(chain: SerialChain) -> NDArray[np.float64]:
    r"""``(n,)`` bound :math:`R_j` [m] on the distance from joint :math:`j` to any point of links :math:`j, \dots, n-1`.

    Valid for every configuration: the chain's offsets and link extents are
    summed, which bounds any folding of the links in between.
    """
    offsets = np.linalg.norm(chain.joint_positions, axis=1)  # |o_k - o_{k-1}|
    extents = np.linalg.norm(chain.link_segments, axis=2).max(axis=1) + chain.link_radii
    n = chain.n_joints
    radii = np.empty(n)
    for j in range(n):
        reach = 0.0
        best = 0.0
        for i in range(j, n):
            if i > j:
                reach += offsets[i]
            best = max(best, reach + extents[i])
        radii[j] = best
    return radii


def find_sweep_entry(
    field: PotentialField,
    q_from: NDArray[np.float64],
    step: NDArray[np.float64],
    start_clearance: float,
    radii: NDArray[np.float64],
) -> float | None:
    """Where the motion ``q_from + t * step`` first may enter an obstacle zone.

    Args:
        field: Gives the obstacles and :math:`\\rho_0`.
        q_from: ``(n,)`` start configuration [rad].
        step: ``(n,)`` joint step [rad].
        start_clearance: Clearance at ``q_from`` [m] (already known to the caller).
        radii: Output of :func:`compute_sweep_radii` for the field's chain.

    Returns:
        ``None`` if the whole motion is certified clear, else the fraction
        :math:`t \\in [0, 1]` of the step at which the clearance fell below
        :data:`CONTACT_TOLERANCE`.
    """
    speed = float(np.abs(step) @ radii)
    t, clearance = 0.0, start_clearance
    for _ in range(MAX_SAMPLES):
        if clearance <= CONTACT_TOLERANCE:
            return t
        if speed * (1.0 - t) < clearance:
            return None
        t += clearance / speed
        clearance = field.evaluate(q_from + t * step, with_gradient=False).min_clearance
    return t
