r"""Rewards of the reaching task, batched so that hindsight relabelling (HER) can recompute them.

With :math:`d = \lVert x_{ef} - x_g \rVert` [m], the clearance :math:`c` (the
smallest :math:`\rho - \rho_0` over link-obstacle pairs, [m]) and the safety
margin :math:`m`:

* ``dense``: :math:`r = -d - w_c \max(0, 1 - c / m) - w_x \,[\text{collision}]`,
  which lies in :math:`[-(d_{max} + w_c + w_x), 0]`;
* ``sparse``: :math:`r = -[d > \text{tolerance}]`, i.e. -1 until success, then 0.

The clearance and collision terms do not depend on the goal, so they come from
``info``, which HER passes along with the relabelled goals.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers._validation import check_non_negative, check_positive

REWARD_TYPES = ("dense", "sparse")


@dataclass(frozen=True)
class RewardParams:
    """Weights of the reward.

    Attributes:
        reward_type: ``"dense"`` or ``"sparse"``.
        tolerance: Success radius [m] (the paper: 0.02).
        safety_margin: :math:`m` [m]; clearances below it are penalised and count as a cost.
        clearance_weight: :math:`w_c`, the penalty at zero clearance.
        collision_weight: :math:`w_x`, the penalty for entering a forbidden zone.
    """

    reward_type: str = "dense"
    tolerance: float = 0.02
    safety_margin: float = 0.02
    clearance_weight: float = 0.1
    collision_weight: float = 10.0

    def __post_init__(self) -> None:
        if self.reward_type not in REWARD_TYPES:
            raise ValueError(f"reward_type must be one of {REWARD_TYPES}, got {self.reward_type!r}")
        check_positive("tolerance", self.tolerance)
        check_positive("safety_margin", self.safety_margin)
        check_non_negative("clearance_weight", self.clearance_weight)
        check_non_negative("collision_weight", self.collision_weight)


def _info_array(info: Mapping[str, Any] | Sequence[Mapping[str, Any]] | NDArray[Any], key: str, size: int) -> NDArray[np.float64]:
    # A single info dict (one transition) or a batch of them, as SB3's HER passes.
    if isinstance(info, Mapping):
        return np.broadcast_to(np.asarray(info[key], dtype=np.float64), (size,))
    return np.array([item[key] for item in info], dtype=np.float64).reshape(size)


def transition_reward(distance: float, min_clearance: float, collision: bool, params: RewardParams) -> float:
    """The reward of one transition from its distance to the goal [m], clearance [m] and collision flag."""
    if params.reward_type == "sparse":
        return -float(distance > params.tolerance)
    shortfall = min(1.0, max(0.0, 1.0 - min_clearance / params.safety_margin))
    return -distance - params.clearance_weight * shortfall - params.collision_weight * float(collision)


def compute_reward(
    achieved_goal: NDArray[np.float64],
    desired_goal: NDArray[np.float64],
    info: Mapping[str, Any] | Sequence[Mapping[str, Any]] | NDArray[Any],
    params: RewardParams,
) -> NDArray[np.float64] | float:
    """Rewards for one transition or a batch.

    Args:
        achieved_goal: ``(3,)`` or ``(B, 3)`` end-effector positions [m].
        desired_goal: Goals of the same shape [m].
        info: The step's info dict, or ``B`` of them (needs ``min_clearance`` and
            ``collision``; only for the dense reward).
        params: The weights.

    Returns:
        A float for one transition, else ``(B,)`` rewards.
    """
    achieved = np.asarray(achieved_goal, dtype=np.float64)
    desired = np.asarray(desired_goal, dtype=np.float64)
    single = achieved.ndim == 1
    if single and isinstance(info, Mapping):
        # One transition (every env step): the same formula on scalars, without array overhead.
        return transition_reward(float(np.linalg.norm(achieved - desired)), info["min_clearance"], info["collision"], params)
    achieved, desired = np.atleast_2d(achieved), np.atleast_2d(desired)
    distance = np.linalg.norm(achieved - desired, axis=-1)
    if params.reward_type == "sparse":
        reward = -(distance > params.tolerance).astype(np.float64)
    else:
        clearance = _info_array(info, "min_clearance", len(distance))
        collision = _info_array(info, "collision", len(distance))
        shortfall = np.clip(1.0 - clearance / params.safety_margin, 0.0, 1.0)
        reward = -distance - params.clearance_weight * shortfall - params.collision_weight * collision
    return float(reward[0]) if single else reward
