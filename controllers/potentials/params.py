"""Parameters of the potential terms, and the shared result type."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from controllers._validation import check_non_negative, check_positive


class PotentialDerivatives(NamedTuple):
    """A potential's value with its first and second derivatives.

    Attributes:
        value: :math:`u`.
        gradient: ``(k,)`` :math:`\\nabla u` with respect to the term's variable.
        hessian: ``(k, k)`` :math:`\\nabla^2 u`.
    """

    value: float
    gradient: NDArray[np.float64]
    hessian: NDArray[np.float64]


@dataclass(frozen=True)
class AttractionParams:
    """Gain of the attraction :math:`u^{att} = \\tfrac12 k_{att} \\lVert x_{ef} - x_g \\rVert^2` (eq. 5).

    Attributes:
        gain: :math:`k_{att}` [potential units / m^2], > 0.
    """

    gain: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "gain", check_positive("attraction gain", self.gain))


@dataclass(frozen=True)
class RepulsionParams:
    r"""Khatib's barrier (eq. 6) on a distance :math:`\rho`.

    .. math::
        u(\rho) = \begin{cases}
            \dfrac{k}{\rho - \rho_0} - \dfrac{k}{\rho_1 - \rho_0} & \rho \le \rho_1 \\
            0 & \rho > \rho_1
        \end{cases}

    The distance is in metres for obstacles and self-collision and in radians
    for joint limits; ``gain`` carries the matching unit.

    Attributes:
        gain: :math:`k` [potential units x distance unit], > 0.
        rho0: :math:`\rho_0`, the forbidden zone: the barrier is infinite there. >= 0.
        rho1: :math:`\rho_1`, the influence radius: no force beyond it. > ``rho0``.
    """

    gain: float
    rho0: float
    rho1: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "gain", check_positive("repulsion gain", self.gain))
        rho0 = check_non_negative("rho0", self.rho0)
        rho1 = check_positive("rho1", self.rho1)
        if rho0 >= rho1:
            raise ValueError(f"rho0 must be < rho1 (forbidden zone inside the influence radius), got rho0={rho0}, rho1={rho1}")
        object.__setattr__(self, "rho0", rho0)
        object.__setattr__(self, "rho1", rho1)


def _default_obstacle_repulsion() -> RepulsionParams:
    # The values chosen for the paper's scenes; controllers/paper.py says why.
    return RepulsionParams(gain=1e-5, rho0=0.01, rho1=0.1)


@dataclass(frozen=True)
class PotentialParams:
    """Every term of the total potential (eq. 1).

    Attributes:
        attraction: Pull of the end effector to the goal.
        obstacles: Repulsion between every link and every obstacle [m].
        self_collision: Repulsion between non-adjacent links [m]; ``None`` turns it off.
        joint_limits: Repulsion from each joint limit [rad]; ``None`` turns it off.
    """

    attraction: AttractionParams = field(default_factory=AttractionParams)
    obstacles: RepulsionParams = field(default_factory=_default_obstacle_repulsion)
    self_collision: RepulsionParams | None = None
    joint_limits: RepulsionParams | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.attraction, AttractionParams):
            raise ValueError(f"attraction must be AttractionParams, got {type(self.attraction).__name__}")
        for name in ("obstacles", "self_collision", "joint_limits"):
            value = getattr(self, name)
            if value is None and name == "obstacles":
                raise ValueError("obstacles must be RepulsionParams, got None")
            if value is not None and not isinstance(value, RepulsionParams):
                raise ValueError(f"{name} must be RepulsionParams or None, got {type(value).__name__}")
