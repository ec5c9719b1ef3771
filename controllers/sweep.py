r"""Certify that a joint step never enters a forbidden zone on the way.

A controller that checked only the configurations it lands on could jump over
an obstacle's :math:`\rho_0` zone in one step. Conservative advancement (as in
FCL's continuous collision checks) rules that out for the straight joint-space
motion :math:`q(t) = q_0 + t\,\Delta q`, :math:`t \in [0, 1]`.

**The bound.** A point :math:`p` of link :math:`i` moves with velocity
:math:`\sum_{j \le i} \dot q_j\, \hat a_j \times (p - o_j)`, so its speed is at
most :math:`B_i = \sum_{j \le i} \lvert \Delta q_j \rvert R_{ji}` per unit of
:math:`t`, where :math:`R_{ji}` bounds the distance from joint :math:`j` to any
point of link :math:`i` in any configuration (:func:`compute_sweep_radii`).
Obstacles are static, so link :math:`i`'s clearance :math:`c_i(t) = \min_j
\rho_{(i,j)} - \rho_0` changes no faster than :math:`B_i`. From a sample where
every :math:`c_i > 0`, the motion is therefore clear for
:math:`\Delta t < \min_i c_i / B_i`; advancing by that much and sampling again
either reaches :math:`t = 1` or finds a clearance gone. The whole loop runs in
one compiled call.

Only obstacle zones are certified this way; self-collision and joint limits are
checked at the configurations themselves (joint limits are linear in
:math:`t`, so their endpoints suffice).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controllers._jit import jit
from controllers.chain import SerialChain
from controllers.field import PotentialField, nearest_obstacles_packed

#: Clearance [m] below which a sampled configuration counts as touching its zone.
CONTACT_TOLERANCE = 1e-9
#: Samples after which a motion that keeps grazing a zone is declared unsafe.
MAX_SAMPLES = 10_000


def compute_sweep_radii(chain: SerialChain) -> NDArray[np.float64]:
    r"""``(n, n)`` bounds :math:`R_{ji}` [m] on the distance from joint :math:`j` to any point of link :math:`i \ge j`.

    The chain's :attr:`~controllers.chain.SerialChain.sweep_radii`, computed once per chain.
    """
    return chain.sweep_radii


@jit
def sweep_entry_kernel(q_from, step, radii, model, kinds, rho0, tolerance, max_samples):  # type: ignore[no-untyped-def]
    """Conservative advancement along ``q_from + t step``; ``t`` of a possible entry, or -1 if clear."""
    n = q_from.shape[0]
    speeds = np.zeros(n)
    for j in range(n):
        magnitude = abs(step[j])
        for i in range(j, n):
            speeds[i] += magnitude * radii[j, i]
    t = 0.0
    for _ in range(max_samples):
        distances, _, _ = nearest_obstacles_packed(q_from + t * step, model, kinds)
        advance = np.inf
        for i in range(n):
            clearance = distances[i] - rho0
            if clearance <= tolerance:
                return t
            if speeds[i] > 0.0:
                advance = min(advance, clearance / speeds[i])
        if t + advance >= 1.0:
            return -1.0
        t += advance
    return t


@jit
def travel_bound(step, reach):  # type: ignore[no-untyped-def]
    r""":math:`\sum_j \lvert \Delta q_j \rvert \max_i R_{ji}` [m], no link's travel along ``step`` can exceed it.

    ``reach`` is ``(n,)`` :math:`\max_i R_{ji}` (:attr:`~controllers.chain.SerialChain.sweep_joint_reach`). One
    compiled form, summed in one order, for :func:`find_sweep_entry` and :mod:`controllers.compiled_route`.
    """
    travel = 0.0
    for j in range(step.shape[0]):
        travel += abs(step[j]) * reach[j]
    return travel


def find_sweep_entry(
    field: PotentialField,
    q_from: NDArray[np.float64],
    step: NDArray[np.float64],
    radii: NDArray[np.float64],
    start_clearance: float | None = None,
) -> float | None:
    """Where the motion ``q_from + t * step`` first may enter an obstacle zone.

    Args:
        field: Gives the obstacles and :math:`\\rho_0`.
        q_from: ``(n,)`` start configuration [rad].
        step: ``(n,)`` joint step [rad].
        radii: Output of :func:`compute_sweep_radii` for the field's chain.
        start_clearance: Smallest clearance at ``q_from`` [m], if the caller knows it:
            a motion too short to close it is certified without any query.

    Returns:
        ``None`` if the whole motion is certified clear, else the fraction
        :math:`t \\in [0, 1]` of the step at which a clearance fell below
        :data:`CONTACT_TOLERANCE`.
    """
    if start_clearance is not None and start_clearance > CONTACT_TOLERANCE:
        # The chain's own radii come with their row maxima computed once, as this runs at every step of a plan.
        reach = field.chain.sweep_joint_reach if radii is field.chain.sweep_radii else radii.max(axis=1)
        if travel_bound(np.ascontiguousarray(step, dtype=np.float64), reach) < start_clearance:  # no link travels that far
            return None
    model, kinds, _ = field.packed
    t = sweep_entry_kernel(
        np.ascontiguousarray(q_from, dtype=np.float64),
        np.ascontiguousarray(step, dtype=np.float64),
        radii,
        model,
        kinds,
        field.params.obstacles.rho0,
        CONTACT_TOLERANCE,
        MAX_SAMPLES,
    )
    return None if t < 0.0 else float(t)
