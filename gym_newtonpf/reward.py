r"""Rewards of the reaching task, batched so that hindsight relabelling (HER) can recompute them.

**What the rewards promise.** Summed over an episode (undiscounted, as SB3's
``evaluate_policy`` reports), on the same scene and for any episode length:

1. every episode that ends in a collision returns less than every episode that
   does not, on any scene;
2. every successful episode returns more than every unsuccessful one on the same scene.

A reward that does not keep this order teaches the wrong task. The v0 rewards
(minus the distance every step, or -1 every step) paid for ending an episode
early, so crashing at once beat reaching the goal late, and PPO learned to crash.

**Dense.** With :math:`d_t = \lVert x_{ef,t} - x_g \rVert` [m], the arm length
:math:`L` [m] (``distance_scale``), the clearance :math:`c_t` (the smallest
:math:`\rho - \rho_0` over link-obstacle pairs, [m]), its shortfall below the
safety margin :math:`m`, :math:`s_t = \mathrm{clip}(1 - c_t / m, 0, 1)`, and the
flags :math:`\text{success}_t` (within ``tolerance`` and no collision) and
:math:`\text{collision}_t`:

.. math::

    r_t = \frac{d_{t-1} - d_t}{L} + w_c (s_{t-1} - s_t)
          + B\,[\text{success}_t] - P\,[\text{collision}_t].

The first two terms are potential differences (progress towards the goal, and
away from the obstacles' margin), so over an episode they telescope to
:math:`(d_0 - d_T)/L + w_c (s_0 - s_T)` whatever its length: they shape every
step without letting a long or a short episode collect more. Every goal lies
within reach (:math:`\lVert x_g - x_{base} \rVert \le L`, which the
environment checks) and so does the end effector, so :math:`0 \le d \le 2L`
and the shaping of any episode lies in :math:`[-(2 + w_c), 2 + w_c]`. Hence a
collision penalty :math:`P > 4 + 2 w_c` puts every crash below every safe
episode, on any scene. On one scene :math:`d_0` is shared, so a success bonus
:math:`B > 2 w_c` puts every success (which ends with :math:`d_T \le`
tolerance) above every failure (which ends farther away). :class:`RewardParams`
refuses weights that break either inequality. There is no per-step time
penalty: without knowing the horizon it would make a short crash beat a long
safe episode again; an agent's discount factor already rewards arriving early.

A discount :math:`\gamma < 1` also changes what the shaping asks. With
:math:`\Phi = -d / L`, Ng, Harada and Russell's (1999) potential-based shaping
:math:`\gamma \Phi_t - \Phi_{t-1}`, which leaves the optimal policy as it is
(their theorem, with :math:`\Phi = 0` where an episode ends), is
:math:`(d_{t-1} - \gamma d_t) / L`; the progress term is that minus
:math:`(1 - \gamma)\, d_t / L`, a cost on every step for the distance still
to go. So a discounted learner is paid to close the distance now rather than
by a detour that closes it later (and, by the same reckoning for the
clearance term, to stay out of the margin). The closer :math:`\gamma` is to 1,
the smaller that cost. :mod:`gym_newtonpf.discounted_shaping` adds the
cost back, for training only.

**Sparse.** :math:`r_t = [\text{success}_t] - [\text{collision}_t]`: +1 on
success, -1 on a collision, 0 otherwise. The same order holds trivially: a
crash returns -1, a safe failure 0, a success +1.

For HER, what does not depend on the goal (the clearances and the collision
flag) and the previous end-effector position come from ``info``. The env's step
reward comes from :func:`transition_reward`, the scalar twin of the batched
:func:`compute_reward`, which does the same float64 operations in the same
order, so the two agree bit for bit.
SB3's ``HerReplayBuffer`` passes the stored infos with the relabelled goals only
with ``replay_buffer_kwargs={"copy_info_dict": True}`` (without it, empty dicts,
which :func:`compute_reward` refuses with a message that says so).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers._validation import check_non_negative, check_positive

REWARD_TYPES = ("dense", "sparse")
#: Bound on the telescoped progress term :math:`|d_0 - d_T| / L` of any episode: ``0 <= d <= 2 L`` when both
#: the goal and the end effector lie within ``L`` of the base.
PROGRESS_BOUND = 2.0
#: The ``info`` keys that :func:`compute_reward` reads.
INFO_KEYS = ("previous_achieved_goal", "min_clearance", "previous_min_clearance", "collision")


@dataclass(frozen=True)
class RewardParams:
    """Weights of the reward (the module docstring gives the formulas and why).

    Attributes:
        reward_type: ``"dense"`` or ``"sparse"``.
        tolerance: Success radius [m] (the paper: 0.02).
        safety_margin: :math:`m` [m]; clearances below it are penalised (dense) and count as a cost.
        distance_scale: :math:`L` [m], the arm's reach, which makes the progress term dimensionless.
        clearance_weight: :math:`w_c`, the largest total the clearance shaping can add or take.
        success_bonus: :math:`B`, paid once on success; must exceed :math:`2 w_c`.
        collision_penalty: :math:`P`, taken once on a collision; must exceed :math:`4 + 2 w_c`.
    """

    reward_type: str = "dense"
    tolerance: float = 0.02
    safety_margin: float = 0.02
    distance_scale: float = 3.0
    clearance_weight: float = 0.1
    success_bonus: float = 1.0
    collision_penalty: float = 5.0

    def __post_init__(self) -> None:
        if self.reward_type not in REWARD_TYPES:
            raise ValueError(f"reward_type must be one of {REWARD_TYPES}, got {self.reward_type!r}")
        check_positive("tolerance", self.tolerance)
        check_positive("safety_margin", self.safety_margin)
        check_positive("distance_scale", self.distance_scale)
        check_non_negative("clearance_weight", self.clearance_weight)
        # The two inequalities that keep the order of returns (module docstring).
        if not self.success_bonus > 2.0 * self.clearance_weight:
            raise ValueError(
                f"success_bonus must be > 2 * clearance_weight = {2.0 * self.clearance_weight}, got {self.success_bonus}"
            )
        floor = 2.0 * (PROGRESS_BOUND + self.clearance_weight)
        if not self.collision_penalty > floor:
            raise ValueError(
                f"collision_penalty must be > 2 * ({PROGRESS_BOUND} + clearance_weight) = {floor}, got {self.collision_penalty}"
            )


def _info_array(info: Sequence[Mapping[str, Any]] | NDArray[Any], key: str, size: int) -> NDArray[np.float64]:
    # A batch of info dicts, as SB3's HER passes them.
    if any(key not in item for item in info):
        raise ValueError(_missing(key))
    return np.array([item[key] for item in info], dtype=np.float64).reshape((size, *np.shape(info[0][key])))


def _missing(key: str) -> str:
    return (
        f"compute_reward needs the step's info with the keys {INFO_KEYS}, got one without {key!r}; "
        "with SB3's HerReplayBuffer pass replay_buffer_kwargs={'copy_info_dict': True}, which stores them"
    )


def shortfall(min_clearance: NDArray[np.float64], safety_margin: float) -> NDArray[np.float64]:
    """:math:`s = \\mathrm{clip}(1 - c / m, 0, 1)`: 0 at or beyond the margin, 1 at or inside the forbidden zone."""
    return np.clip(1.0 - np.asarray(min_clearance, dtype=np.float64) / safety_margin, 0.0, 1.0)


def goal_distance(achieved_goal: NDArray[np.floating[Any]], desired_goal: NDArray[np.floating[Any]]) -> NDArray[np.float64]:
    """``(B,)`` distances [m] between ``(B, 3)`` positions.

    Written out as :math:`\\sqrt{(d_x^2 + d_y^2) + d_z^2}` rather than left to a
    reduction, so that :func:`point_distance`, its one-transition twin, rounds
    exactly alike: the step reward and HER's batched reward agree bit for bit.
    """
    d = np.asarray(achieved_goal, dtype=np.float64) - np.asarray(desired_goal, dtype=np.float64)
    return np.sqrt((d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) + d[..., 2] * d[..., 2])


def point_distance(achieved_goal: NDArray[np.floating[Any]], desired_goal: NDArray[np.floating[Any]]) -> float:
    """The distance [m] between two ``(3,)`` positions, rounded exactly as :func:`goal_distance` rounds it."""
    dx = float(achieved_goal[0]) - float(desired_goal[0])
    dy = float(achieved_goal[1]) - float(desired_goal[1])
    dz = float(achieved_goal[2]) - float(desired_goal[2])
    return math.sqrt((dx * dx + dy * dy) + dz * dz)


def transition_reward(
    distance: float,
    previous_distance: float,
    min_clearance: float,
    previous_min_clearance: float,
    collision: bool,
    params: RewardParams,
) -> float:
    """The reward of one transition from its distances to the goal [m], clearances [m] and collision flag.

    Every env step calls it, so it works on floats; it computes exactly what
    :func:`compute_reward` computes for a batch, operation for operation.
    """
    success = distance <= params.tolerance and not collision
    if params.reward_type == "sparse":
        return float(success) - float(collision)
    margin = params.safety_margin
    before = min(1.0, max(0.0, 1.0 - previous_min_clearance / margin))
    after = min(1.0, max(0.0, 1.0 - min_clearance / margin))
    return (
        (previous_distance - distance) / params.distance_scale
        + params.clearance_weight * (before - after)
        + params.success_bonus * float(success)
        - params.collision_penalty * float(collision)
    )


def compute_reward(
    achieved_goal: NDArray[np.float64],
    desired_goal: NDArray[np.float64],
    info: Mapping[str, Any] | Sequence[Mapping[str, Any]] | NDArray[Any],
    params: RewardParams,
) -> NDArray[np.float64] | float:
    """Rewards for one transition or a batch.

    Args:
        achieved_goal: ``(3,)`` or ``(B, 3)`` end-effector positions after the step [m].
        desired_goal: Goals of the same shape [m] (relabelled ones, under HER).
        info: The step's info dict, or ``B`` of them; the keys in :data:`INFO_KEYS` are read.
        params: The weights.

    Returns:
        A float for one transition, else ``(B,)`` rewards.
    """
    if isinstance(info, Mapping) and np.ndim(achieved_goal) > 1:
        info = [info] * len(achieved_goal)  # one info for a whole batch
    if isinstance(info, Mapping):
        missing = [key for key in INFO_KEYS if key not in info]
        if missing:
            raise ValueError(_missing(missing[0]))
        return transition_reward(
            point_distance(achieved_goal, desired_goal),
            point_distance(info["previous_achieved_goal"], desired_goal),
            float(info["min_clearance"]),
            float(info["previous_min_clearance"]),
            bool(info["collision"]),
            params,
        )
    achieved = np.atleast_2d(np.asarray(achieved_goal, dtype=np.float64))
    desired = np.atleast_2d(np.asarray(desired_goal, dtype=np.float64))
    size = len(achieved)
    distance = goal_distance(achieved, desired)
    collision = _info_array(info, "collision", size) > 0.0
    success = (distance <= params.tolerance) & ~collision
    if params.reward_type == "sparse":
        return success.astype(np.float64) - collision.astype(np.float64)
    previous = goal_distance(_info_array(info, "previous_achieved_goal", size), desired)
    before = shortfall(_info_array(info, "previous_min_clearance", size), params.safety_margin)
    after = shortfall(_info_array(info, "min_clearance", size), params.safety_margin)
    return (
        (previous - distance) / params.distance_scale
        + params.clearance_weight * (before - after)
        + params.success_bonus * success
        - params.collision_penalty * collision
    )
