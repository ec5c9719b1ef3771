"""The classical expert as a policy: any :mod:`controllers` controller acting in a :class:`~gym_newtonpf.ReachEnv`.

:class:`ControllerPolicy` has stable-baselines3's ``predict(observation, state,
episode_start, deterministic)`` signature, so
``stable_baselines3.common.evaluation.evaluate_policy`` scores it exactly as it
scores a trained agent.

**Where it reads the scene.** The observation does not list the obstacles, so at
every call the policy asks the environment for the current episode's
:class:`~controllers.field.PotentialField` (goal and obstacles): through
``get_attr("field")`` on a vectorised environment (SB3's ``VecEnv`` or
Gymnasium's ``VectorEnv``), through ``unwrapped.field`` on a single one. The
configuration comes from the observation (its first ``n`` entries, the measured
joint angles).

**From a joint step to an action.** The controller's step :math:`\\Delta q` [rad]
is scaled down, keeping its direction (clipping each joint separately would
not), first so that no entry exceeds ``max_joint_step``, then by the velocity
damper of :mod:`controllers.damper` so that no link closes more than half of its
gap to any obstacle in one tick, and divided by ``max_joint_step``. The paper's
planner avoids overshooting obstacles with an offline choice of
:math:`\\alpha`; a per-tick controller needs an online rule, and the damper is
the classical one. All three methods get the same treatment.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.controller import Controller, InCollisionError
from controllers.damper import compute_damper_scale
from controllers.field import PotentialField
from controllers.gradient import GradientController
from controllers.momentum import MomentumController
from controllers.newton import NewtonController

#: Step sizes of the built-in experts. Far from the goal all three propose steps larger
#: than the action bound and are limited by it alike; near the goal Newton's full step
#: (alpha = 1) converges in a few ticks, and the first-order methods get the alpha
#: whose raw step is of the same size there (unit gain on the gradient; the heavy
#: ball's alpha / (1 - beta) = 1).
EXPERT_STEP_SIZES = {"newton": 1.0, "gradient": 1.0, "momentum": 0.1}
METHODS = tuple(EXPERT_STEP_SIZES)
#: The damper's eta: at most half of any gap closes in one tick.
DAMPER_FRACTION = 0.5


def make_expert_controller(method: str, field: PotentialField, step_size: float | None = None) -> Controller:
    """The controller ``method`` (``"newton"``, ``"gradient"`` or ``"momentum"``) on ``field``."""
    if method not in EXPERT_STEP_SIZES:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    alpha = EXPERT_STEP_SIZES[method] if step_size is None else step_size
    if method == "newton":
        return NewtonController(field, alpha)
    if method == "gradient":
        return GradientController(field, alpha)
    return MomentumController(field, alpha, momentum=0.9)


class ControllerPolicy:
    """A :mod:`controllers` controller behind SB3's policy interface.

    Args:
        env: The environment it acts in: a single Gymnasium env, or a vectorised
            one (SB3 ``VecEnv`` or Gymnasium ``VectorEnv``).
        method: ``"newton"``, ``"gradient"`` or ``"momentum"``.
        step_size: :math:`\\alpha`; :data:`EXPERT_STEP_SIZES` by default.
    """

    def __init__(self, env: Any, method: str = "newton", step_size: float | None = None) -> None:
        if method not in EXPERT_STEP_SIZES:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        self.env = env
        self.method = method
        self.step_size = step_size
        self._vectorised = hasattr(env, "get_attr") and hasattr(env, "num_envs")
        base = env.get_attr("unwrapped")[0] if self._vectorised else env.unwrapped
        self.max_joint_step = float(base.max_joint_step)
        self.n_joints = int(base.chain.n_joints)
        self._controllers: list[Controller | None] = []
        self._fields: list[PotentialField | None] = []

    def _current_fields(self) -> list[PotentialField]:
        if self._vectorised:
            return list(self.env.get_attr("field"))
        return [self.env.unwrapped.field]

    def reset(self) -> None:
        """Forget the controllers' state (momentum)."""
        self._controllers, self._fields = [], []

    def predict(
        self,
        observation: dict[str, NDArray[np.float32]],
        state: Any = None,
        episode_start: NDArray[np.bool_] | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """Actions for ``observation`` (a batch for a vectorised env); ``state`` is passed through."""
        q_batch = np.asarray(observation["observation"], dtype=np.float64)
        single = q_batch.ndim == 1
        q_batch = np.atleast_2d(q_batch)[:, : self.n_joints]
        fields = self._current_fields()
        if len(fields) != len(q_batch):
            raise ValueError(f"observation holds {len(q_batch)} environments but the env has {len(fields)}")
        if len(self._controllers) != len(fields):
            self._controllers, self._fields = [None] * len(fields), [None] * len(fields)
        starts = np.zeros(len(fields), dtype=bool) if episode_start is None else np.asarray(episode_start, dtype=bool).reshape(-1)
        actions = np.zeros((len(fields), self.n_joints), dtype=np.float32)
        for index, (field, q) in enumerate(zip(fields, q_batch, strict=True)):
            if field is None:
                raise RuntimeError("the environment has no scene yet: call reset() first")
            previous = self._fields[index]
            if starts[index] or previous is None or not _same_scene(previous, field):
                # A new episode (a new field object): a fresh controller, so no momentum carries over.
                self._controllers[index] = make_expert_controller(self.method, field, self.step_size)
                self._fields[index] = field
            actions[index] = self._action(self._controllers[index], q)  # type: ignore[arg-type]
        return (actions[0] if single else actions), state

    def _action(self, controller: Controller, q: NDArray[np.float64]) -> NDArray[np.float32]:
        try:
            step = controller.compute_step(q).step
        except InCollisionError:
            return np.zeros(self.n_joints, dtype=np.float32)  # the episode is over; any valid action will do
        step = step * min(1.0, self.max_joint_step / max(float(np.abs(step).max()), 1e-300))
        step = step * compute_damper_scale(controller.field, q, step, DAMPER_FRACTION)
        return (step / self.max_joint_step).astype(np.float32)


def _same_scene(a: PotentialField, b: PotentialField) -> bool:
    # Subprocess vector envs hand back a fresh copy at every call: compare contents, not identity.
    return a is b or (a.packed[0].shape == b.packed[0].shape and bool(np.array_equal(a.packed[0], b.packed[0])))
