r"""The expert's velocity damper as a safety filter for any policy.

The Newton expert never acts unfiltered: every step it proposes passes the
velocity damper of :mod:`controllers.damper`, which scales the whole step down
(keeping its direction) until, to first order, no link closes more than a
fraction :math:`\eta` of its gap to any obstacle in one tick. :class:`SafetyFilter`
gives any policy the same filter, so that learned agents can be evaluated with
and without it, like for like. For the action :math:`a \in [-1, 1]^n` it passes

.. math::
    a' = s\,a, \qquad s = \max\{\sigma \in [0, 1] : -\sigma\,\hat n_{ij}^\top J_{ij}\,\Delta q_{max}\,a
    \le \eta\, \max(c_{ij} - d_s, 0) \ \text{for every pair}\},

computed at the measured configuration, with the security distance :math:`d_s`
(:data:`SECURITY_DISTANCE`, 5 mm), which the expert's own damper does without:
a learned policy may keep pushing towards an obstacle, and with :math:`d_s = 0`
the damper only halves the gap each tick, so the arm reaches contact, which the
environment counts as a collision (it did in 8 of 30 validation episodes of
the ``pretrained:dagger-medium`` shipped before 2026-12-24). An action that closes no gap too fast
passes unchanged (:math:`s = 1`); any other is only shortened, never turned.
As in the expert, :math:`s` is computed for the motion the arm will make: a
joint that would pass its limit stops there, so its share is left out.
``info["safety_filter_scale"]`` reports :math:`s` at every step, so a result can
say how often the filter acted.

**Sliding instead of stopping** (``mode="project"``). The scale keeps the action's direction, so
an arm pressed against an obstacle at :math:`d_s` stops dead whenever its step has any share into
the gap, and a policy that does not cancel that share exactly makes no progress at all. The
projecting filter instead passes the joint step nearest to the action's that meets every pair's
bound (:func:`controllers.damper.compute_damper_projection`, the projection of a control-barrier-function
safety filter), so the arm slides along the obstacle, and then scales that step as above, which certifies it
near contact. It may turn an action, and may let a pair that was opening close, within its bound; within
:math:`d_s` it asks the step to open the gap again, so it changes even an action that would only hold
a gap there. The damper's bounds, and what the scale filter guarantees, hold as before. ``info["safety_filter_change"]`` reports
:math:`\lVert a' - a \rVert_\infty` in either mode.

**Training to do without it** (``intervention_penalty`` :math:`\kappa > 0`). A policy
trained behind the filter may lean on it: ``pretrained:ppo-ee-goal-easy`` collides in
46 % of the test scenes once it is taken away. With :math:`\kappa` the wrapper takes
:math:`\kappa (1 - s)` from every step's reward, so that pushing into an obstacle
costs something even where the filter stops it (a shield that punishes, after
Alshiekh et al., 2018). The env's rewards keep their order of returns (every crash
below every safe episode, every success above every failure of its scene;
:mod:`gym_newtonpf.reward`) only if no episode can lose more than the slack those
inequalities leave, so the wrapper refuses a :math:`\kappa` with :math:`\kappa T`
at or above it, for the horizon :math:`T` (``max_episode_steps``). A training signal,
not a measure: evaluations use :math:`\kappa = 0`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from controllers._validation import check_in_range, check_non_negative
from controllers.damper import compute_damper_projection, compute_damper_scale
from gym_newtonpf.expert import DAMPER_FRACTION
from gym_newtonpf.reach_env import ReachEnv, unwrapped_reach_env
from gym_newtonpf.reward import PROGRESS_BOUND, RewardParams

#: The filter's security distance :math:`d_s` [m] (:mod:`controllers.damper`): a policy that keeps pushing towards an
#: obstacle ends this far from its zone rather than in contact, which the environment counts as a collision. Behind
#: the projecting filter it may end a little closer: the projection holds :math:`d_s` to first order, and a step
#: that slides along an obstacle curves into it (the shipped agents' closest approaches there are 1.7 to 2.6 mm).
SECURITY_DISTANCE = 0.005
#: How the filter makes an unsafe action safe (module docstring): shorten it, or project it and then shorten it.
SAFETY_FILTER_MODES = ("scale", "project")


def penalty_slack(params: RewardParams) -> float:
    """The most an episode's rewards may lose, beyond the env's own, with the order of returns kept.

    Dense: a crash stays below every safe episode while :math:`P - 2 (2 + w_c)` exceeds the loss, and a
    success above every failure of its scene while :math:`B - 2 w_c` does (:mod:`gym_newtonpf.reward`).
    Sparse: a crash returns -1, a safe failure 0 and a success +1, so the slack is 1.
    """
    if params.reward_type == "sparse":
        return 1.0
    crash = params.collision_penalty - 2.0 * (PROGRESS_BOUND + params.clearance_weight)
    return min(crash, params.success_bonus - 2.0 * params.clearance_weight)


def damper_scale(
    base: ReachEnv,
    q: NDArray[np.float64],
    command: NDArray[np.float64],
    fraction: float,
    security: float = 0.0,
    angle_error: float = 0.0,
) -> float:
    """The damper's scale :math:`s \\in [0, 1]` for the action ``command`` (in [-1, 1]) from ``q`` [rad] in ``base``.

    As the expert's :class:`~controllers.bounded.BoundedController` does, it judges the
    motion the arm will make: each joint that would pass its limit stopped there.
    ``angle_error`` [rad] bounds how far ``q`` may be from the arm's angles
    (:func:`controllers.damper.certify_margin`): the observation's float32 angles need
    :data:`~gym_newtonpf.expert.OBSERVED_ANGLE_ERROR`; the env's own float64 angles, which the
    filter reads, are off only by the action's float32 rounding (1.2e-9 rad), far inside its
    security distance.
    """
    if base.field is None:
        raise RuntimeError("call reset() before step()")
    step = base.chain.stop_at_limits(q, command * base.max_joint_step)
    return compute_damper_scale(base.field, q, step, fraction, security, angle_error)


class SafetyFilter(gym.Wrapper[Any, NDArray[np.float32], Any, NDArray[np.float32]]):
    """Scale every action by the velocity damper before the env takes it.

    Args:
        env: A :class:`~gym_newtonpf.ReachEnv`, wrapped or not (``gym.make`` gives one).
        fraction: :math:`\\eta \\in (0, 1]`, the largest share of any gap one tick may
            close; the expert's :data:`~gym_newtonpf.expert.DAMPER_FRACTION` by default.
        security_distance: :math:`d_s \\ge 0` [m], the gap the filter holds a policy off at.
        intervention_penalty: :math:`\\kappa \\ge 0`, taken from the reward times :math:`1 - s` at every
            step (module docstring); 0, the default, leaves the rewards alone.
        mode: One of :data:`SAFETY_FILTER_MODES`: ``"scale"`` (the expert's damper, the default) or ``"project"``.

    Raises:
        TypeError: If ``env`` is not one of ours.
        ValueError: If ``fraction`` is outside (0, 1], ``security_distance`` or ``intervention_penalty`` is
            negative, ``mode`` is not one of :data:`SAFETY_FILTER_MODES` (or is ``"project"`` with a penalty), or the
            penalty could cost an episode of ``env``'s horizon as much as :func:`penalty_slack`
            (or the env has no horizon).
    """

    def __init__(
        self,
        env: gym.Env[Any, Any],
        fraction: float = DAMPER_FRACTION,
        security_distance: float = SECURITY_DISTANCE,
        intervention_penalty: float = 0.0,
        mode: str = "scale",
    ) -> None:
        super().__init__(env)
        base = unwrapped_reach_env(env, type(self).__name__)
        self._reach_env = base
        self.fraction = check_in_range("fraction", fraction, 0.0, 1.0, low_open=True)
        self.security_distance = check_non_negative("security_distance", security_distance)
        self.intervention_penalty = check_non_negative("intervention_penalty", intervention_penalty)
        if mode not in SAFETY_FILTER_MODES:
            raise ValueError(f"mode must be one of {', '.join(map(repr, SAFETY_FILTER_MODES))}, got {mode!r}")
        if mode == "project" and self.intervention_penalty > 0.0:
            # Its 1 - s no longer measures the intervention: a projected action is turned, not shortened.
            raise ValueError(f"intervention_penalty {intervention_penalty} works with mode 'scale' only, got mode 'project'")
        self.mode = mode
        if self.intervention_penalty > 0.0:
            horizon = env.spec.max_episode_steps if env.spec is not None else None
            if horizon is None:
                raise ValueError("intervention_penalty needs an env with a horizon (max_episode_steps), to bound its total")
            slack = penalty_slack(base.reward_params)
            if not self.intervention_penalty * horizon < slack:
                raise ValueError(
                    f"intervention_penalty must be < {slack:.6g} / {horizon} steps = {slack / horizon:.6g} (beyond it a "
                    "penalised episode could rank below a crash, or a success below a failure), "
                    f"got {self.intervention_penalty}"
                )

    def filter(self, action: NDArray[np.float32]) -> tuple[NDArray[np.float32], float]:
        """The filtered action for the current state, and the scale :math:`s \\in [0, 1]` it applied."""
        base = self._reach_env
        if base.field is None:
            raise RuntimeError("call reset() before step()")
        command = base.check_action(action)
        q = base.joint_angles
        projected = self._projected(q, command) if self.mode == "project" else command
        scale = damper_scale(base, q, projected, self.fraction, self.security_distance)
        if projected is not command:
            return (projected * scale).astype(np.float32), scale
        filtered = action if scale == 1.0 else (command * scale).astype(np.float32)
        return filtered, scale

    def _projected(self, q: NDArray[np.float64], command: NDArray[np.float64]) -> NDArray[np.float64]:
        """The action of the projected step (:func:`~controllers.damper.compute_damper_projection`), or ``command``."""
        base = self._reach_env
        assert base.field is not None
        limit = base.max_joint_step
        limits = base.chain.joint_limits
        low = np.clip(limits[:, 0] - q, -limit, 0.0)
        high = np.clip(limits[:, 1] - q, 0.0, limit)
        step = base.chain.stop_at_limits(q, command * limit)
        projected = compute_damper_projection(base.field, q, step, low, high, self.fraction, self.security_distance)
        if projected is None or np.array_equal(projected, step):
            return command  # in contact (the scale refuses every step) or safe already
        return np.clip(projected / limit, -1.0, 1.0)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        observation, info = self.env.reset(seed=seed, options=options)
        info["safety_filter_scale"] = 1.0  # nothing filtered yet; the keys are in every info
        info["safety_filter_change"] = 0.0
        return observation, info

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        """The env's :meth:`~gym_newtonpf.ReachEnv.compute_reward` less the penalty of each transition's filter scale.

        SB3's ``HerReplayBuffer`` recomputes relabelled rewards through this method, which it finds before the
        env's; the penalty belongs to the transition's action, not to its goal, so it stays under relabelling.
        """
        base = self._reach_env
        reward = base.compute_reward(achieved_goal, desired_goal, info)
        if self.intervention_penalty == 0.0:
            return reward
        infos = [info] if isinstance(info, Mapping) else list(info)
        if any("safety_filter_scale" not in item for item in infos):
            raise ValueError("compute_reward with an intervention penalty needs each step's info['safety_filter_scale']")
        scales = np.array([item["safety_filter_scale"] for item in infos], dtype=np.float64)
        penalties = self.intervention_penalty * (1.0 - scales)
        return reward - penalties[0] if isinstance(reward, float) else reward - penalties

    def step(self, action: NDArray[np.float32]) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        filtered, scale = self.filter(action)
        observation, reward, terminated, truncated, info = self.env.step(filtered)
        info["safety_filter_scale"] = scale
        info["safety_filter_change"] = float(np.max(np.abs(np.asarray(filtered, dtype=np.float64) - action)))
        return observation, float(reward) - self.intervention_penalty * (1.0 - scale), terminated, truncated, info
