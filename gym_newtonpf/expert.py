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

**From a joint step to an action.** The controller runs inside a
:class:`~controllers.bounded.BoundedController`: its step :math:`\\Delta q` [rad]
is scaled down, keeping its direction, so that no entry exceeds
``max_joint_step``, then by the velocity damper of :mod:`controllers.damper` so
that no link closes more than half of its gap to any obstacle in one tick, and
divided by ``max_joint_step``. The paper's planner avoids overshooting obstacles
with an offline choice of :math:`\\alpha`; a per-tick controller needs an online
rule, and the damper is the classical one. All three methods get the same
treatment.

**Lookahead.** With ``lookahead=K > 0`` (the default, 16) the policy first
runs the bounded controller in its own model, from the episode's first
observed configuration, for the episode's length
(:func:`controllers.lookahead.choose_route`). If the model says it will not
reach the goal (a local minimum of the potential), it tries up to ``K`` random
waypoints, drawn from a generator seeded with ``seed`` anew for every episode,
and acts with the first that leads to the goal: the same controller, heading
for the waypoint first. ``lookahead=0`` is the plain reactive controller.
Either way every action comes from the controller on the measured
configuration; the lookahead only chooses, once per episode, where to aim
first. All methods get the same lookahead.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers._validation import check_positive_int
from controllers.bounded import BoundedController
from controllers.controller import Controller, InCollisionError
from controllers.field import PotentialField
from controllers.gradient import GradientController
from controllers.lookahead import Route, choose_route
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
#: Waypoints the lookahead may try per episode by default.
DEFAULT_LOOKAHEAD = 16
#: Horizon of the lookahead when the env has no registered ``max_episode_steps``.
DEFAULT_HORIZON = 300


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
        lookahead: Waypoints to try in the model when the direct route would not
            reach the goal, >= 0; 0 is the plain reactive controller.
        seed: Seeds the waypoint draws, anew for every episode, so the same
            scene always gets the same route.
        horizon: Steps per episode the lookahead plans for, >= 1; by default the
            env's registered ``max_episode_steps`` (:data:`DEFAULT_HORIZON` if none).

    Attributes:
        routes: Per environment, the :class:`~controllers.lookahead.Route` of
            the current episode (``None`` without lookahead).
    """

    def __init__(
        self,
        env: Any,
        method: str = "newton",
        step_size: float | None = None,
        *,
        lookahead: int = DEFAULT_LOOKAHEAD,
        seed: int = 0,
        horizon: int | None = None,
    ) -> None:
        if method not in EXPERT_STEP_SIZES:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        self.env = env
        self.method = method
        self.step_size = step_size
        self.lookahead = check_positive_int("lookahead", lookahead, minimum=0)
        self.seed = check_positive_int("seed", seed, minimum=0)
        self._vectorised = hasattr(env, "get_attr") and hasattr(env, "num_envs")
        base = env.get_attr("unwrapped")[0] if self._vectorised else env.unwrapped
        self.max_joint_step = float(base.max_joint_step)
        self.tolerance = float(base.reward_params.tolerance)
        self.n_joints = int(base.chain.n_joints)
        self.horizon = _registered_horizon(env, self._vectorised) if horizon is None else check_positive_int("horizon", horizon)
        self._controllers: list[Controller | None] = []
        self._fields: list[PotentialField | None] = []
        self.routes: list[Route | None] = []

    def make_controller(self, field: PotentialField) -> BoundedController:
        """The controller as it acts on ``field``: the method, bounded to one tick and damped."""
        return BoundedController(make_expert_controller(self.method, field, self.step_size), self.max_joint_step, DAMPER_FRACTION)

    def _current_fields(self) -> list[PotentialField]:
        if self._vectorised:
            return list(self.env.get_attr("field"))
        return [self.env.unwrapped.field]

    def reset(self) -> None:
        """Forget the controllers' state (momentum, route)."""
        self._controllers, self._fields, self.routes = [], [], []

    def _start_episode(self, field: PotentialField, q: NDArray[np.float64]) -> tuple[Controller, Route | None]:
        if self.lookahead == 0:
            return self.make_controller(field), None
        rng = np.random.default_rng(self.seed)
        route = choose_route(
            self.make_controller, field, q, rng, n_waypoints=self.lookahead, horizon=self.horizon, tolerance=self.tolerance
        )
        return route.controller, route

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
            self._controllers, self._fields, self.routes = [None] * len(fields), [None] * len(fields), [None] * len(fields)
        starts = np.zeros(len(fields), dtype=bool) if episode_start is None else np.asarray(episode_start, dtype=bool).reshape(-1)
        actions = np.zeros((len(fields), self.n_joints), dtype=np.float32)
        for index, (field, q) in enumerate(zip(fields, q_batch, strict=True)):
            if field is None:
                raise RuntimeError("the environment has no scene yet: call reset() first")
            previous = self._fields[index]
            if starts[index] or previous is None or not _same_scene(previous, field):
                # A new episode (a new field object): a fresh controller, so no momentum or route carries over.
                self._controllers[index], self.routes[index] = self._start_episode(field, q)
                self._fields[index] = field
            actions[index] = self._action(self._controllers[index], q)  # type: ignore[arg-type]
        return (actions[0] if single else actions), state

    def _action(self, controller: Controller, q: NDArray[np.float64]) -> NDArray[np.float32]:
        try:
            step = controller.compute_step(q).step
        except InCollisionError:
            return np.zeros(self.n_joints, dtype=np.float32)  # the episode is over; any valid action will do
        return (step / self.max_joint_step).astype(np.float32)


def _registered_horizon(env: Any, vectorised: bool) -> int:
    spec = env.get_attr("spec")[0] if vectorised else getattr(env, "spec", None)
    steps = getattr(spec, "max_episode_steps", None)
    return int(steps) if steps else DEFAULT_HORIZON


def _same_scene(a: PotentialField, b: PotentialField) -> bool:
    # Subprocess vector envs hand back a fresh copy at every call: compare contents, not identity.
    return a is b or (a.packed[0].shape == b.packed[0].shape and bool(np.array_equal(a.packed[0], b.packed[0])))
