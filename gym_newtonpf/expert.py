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
treatment. The angles the policy reads are the observation's, rounded to float32,
so the damper's certificate near contact allows for :data:`OBSERVED_ANGLE_ERROR`
(:func:`controllers.damper.certify_margin`: it keeps some 3 um more clearance).

**Lookahead.** With ``lookahead=K > 0`` (the default, 16) the policy first
runs the bounded controller in its own model, from the episode's first
observed configuration, for the episode's length
(:func:`controllers.lookahead.choose_route`). If the model says it will not
reach the goal (a local minimum of the potential), it tries up to ``K`` random
waypoints, drawn from a generator seeded anew for every plan with ``seed``
and the scene's goal (:meth:`ControllerPolicy.waypoint_rng`), and acts with
the first that leads to the goal: the same controller, heading
for the waypoint first. ``lookahead=0`` is the plain reactive controller.
Either way every action comes from the controller on the measured
configuration; the lookahead only chooses where to aim first. All methods get
the same lookahead.

The prediction and the robot part ways only by rounding (actions and
observations are float32; PyBullet tracks targets to about :math:`10^{-8}` rad),
which Newton's method damps and the heavy ball can amplify. When a joint is more
than :data:`REPLAN_TOLERANCE` from the predicted path, the policy plans the rest
of the episode again from where the arm is.

**Gains.** The expert's potential need not be the env's: ``gains="margin"``
(the default) keeps its distance from the obstacles, ``gains="paper"`` uses
the env's own gains (:data:`controllers.paper.PAPER_SETUP`'s unless the env
was built with others), and a :class:`~controllers.potentials.params.PotentialParams`
sets them outright. :data:`EXPERT_GAINS` says where the margin gains come from.

**Episodes.** A new episode is recognised by the env's ``episode_count``
(also through ``get_attr``), not by the scene, which the paper's tasks repeat
exactly.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers._validation import check_positive_int
from controllers.batch import bounded_newton_steps
from controllers.bounded import BoundedController
from controllers.controller import Controller, InCollisionError
from controllers.field import PotentialField
from controllers.gradient import GradientController
from controllers.lookahead import Route, choose_route
from controllers.momentum import MomentumController
from controllers.newton import DampingParams, NewtonController
from controllers.potentials.params import PotentialParams, RepulsionParams

#: The expert's named gains. ``"margin"``: obstacle repulsion :math:`k_{rep} = 10^{-3}`,
#: :math:`\rho_1 = 0.1` m (the env's :math:`\rho_0` and attraction). On the validation
#: scenes (``newtonpf expert-sweep``, 100 episodes a cell) it is the most successful point
#: of the front whose 10th-percentile episode-minimum clearance is at least the env's
#: 2 cm safety margin on every level: with the lookahead 97 / 91 / 84 % success on easy /
#: medium / hard at a p10 clearance of 27 / 25 / 21 mm. ``"paper"``: the env's own gains
#: (:math:`k_{rep} = 10^{-5}`): 99 / 95 / 94 %, but at about 3.4 mm, so that any small
#: error of a learner that imitates it is a collision.
EXPERT_GAINS = ("margin", "paper")
DEFAULT_GAINS = "margin"
MARGIN_REPULSION_GAIN = 1e-3
MARGIN_INFLUENCE_RADIUS = 0.1


def expert_potential_params(gains: str | PotentialParams, env_params: PotentialParams) -> PotentialParams:
    """The expert's potential parameters for ``gains`` on an env whose own are ``env_params``.

    Args:
        gains: A name in :data:`EXPERT_GAINS`, or the parameters themselves.
        env_params: The env's (``env.potential_params``); ``"margin"`` keeps its
            attraction and forbidden zone :math:`\\rho_0` and sets the obstacle repulsion.
    """
    if isinstance(gains, PotentialParams):
        return gains
    if gains == "paper":
        return env_params
    if gains == "margin":
        rho0 = env_params.obstacles.rho0
        if rho0 >= MARGIN_INFLUENCE_RADIUS:
            raise ValueError(f'gains="margin" needs the env\'s rho0 below {MARGIN_INFLUENCE_RADIUS} m, got {rho0}')
        repulsion = RepulsionParams(MARGIN_REPULSION_GAIN, rho0, MARGIN_INFLUENCE_RADIUS)
        return dataclasses.replace(env_params, obstacles=repulsion)
    raise ValueError(f"gains must be one of {EXPERT_GAINS} or PotentialParams, got {gains!r}")


def with_params(field: PotentialField, params: PotentialParams) -> PotentialField:
    """``field``'s arm, goal and obstacles under ``params`` (``field`` itself when they agree)."""
    return field if field.params == params else dataclasses.replace(field, params=params)


#: Step sizes of the built-in experts. Far from the goal all three propose steps larger
#: than the action bound and are limited by it alike; near the goal Newton's full step
#: (alpha = 1) converges in a few ticks, and the first-order methods get the alpha
#: whose raw step is of the same size there (unit gain on the gradient; the heavy
#: ball's alpha / (1 - beta) = 1).
EXPERT_STEP_SIZES = {"newton": 1.0, "gradient": 1.0, "momentum": 0.1}
METHODS = tuple(EXPERT_STEP_SIZES)
#: The damper's eta: at most half of any gap closes in one tick.
DAMPER_FRACTION = 0.5
#: How far [rad] the angles the expert reads may be from the arm's, for its damper's certificate
#: (:func:`controllers.damper.certify_margin`): the observation rounds each angle, within the joint limits
#: :math:`\pm\pi`, to float32 (at most 1.19e-7 rad off), the action rounds the step it commands to float32 (at most
#: 6e-8 of ``max_joint_step``, 1.2e-9 rad), and PyBullet tracks the target to some 5e-13 rad (measured over 20
#: episodes). Without it the certificate, judged on the rounded angles, let a pressed arm into a zone (README).
OBSERVED_ANGLE_ERROR = 1.25e-7
#: Waypoints the lookahead may try per episode by default.
DEFAULT_LOOKAHEAD = 16
#: Horizon of the lookahead when the env has no registered ``max_episode_steps``.
DEFAULT_HORIZON = 300
#: A found route is planned again once a joint is this far from its predicted path [rad].
REPLAN_TOLERANCE = 1e-3


def uniform_damping(damping: Any, name: str = "damping", method: str = "newton") -> DampingParams | None:
    """Newton's damping with :math:`\\bar\\lambda_{max} = \\bar\\epsilon` = ``damping`` [m^2]; ``None`` keeps its defaults.

    The one number the imitation configs and the studies take for the expert's damping; ``name`` is what the error
    calls it, and ``method`` the controller it is for.

    Raises:
        ValueError: If ``damping`` is not a finite number > 0 (a bool is not one), or is given for another method
            than ``"newton"``; the message names it.
    """
    if damping is None:
        return None
    if method != "newton":
        raise ValueError(f"{name} applies to the newton method only, got it for {method!r}")
    try:
        value = float(damping)
    except (TypeError, ValueError):
        value = math.nan
    if isinstance(damping, bool) or not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a finite number > 0 [m^2], got {damping!r}")
    return DampingParams(value, value)


def make_expert_controller(
    method: str, field: PotentialField, step_size: float | None = None, damping: DampingParams | None = None
) -> Controller:
    """The controller ``method`` on ``field``.

    Args:
        method: ``"newton"``, ``"gradient"`` or ``"momentum"``.
        field: The scene and potential.
        step_size: :math:`\\alpha` > 0; :data:`EXPERT_STEP_SIZES` by default.
        damping: Newton's :class:`~controllers.newton.DampingParams` (its defaults if ``None``). The first-order
            methods have none, and refuse it.

    Raises:
        ValueError: For an unknown method, or a damping given to another method than Newton's.
    """
    if method not in EXPERT_STEP_SIZES:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if damping is not None and method != "newton":
        raise ValueError(f"damping applies to the newton method only, got it for {method!r}")
    alpha = EXPERT_STEP_SIZES[method] if step_size is None else step_size
    if method == "newton":
        return NewtonController(field, alpha, damping=damping)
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
        seed: Seeds the waypoint draws with the scene's goal, anew for every
            plan, so the same scene always gets the same route and different
            scenes get their own candidates.
        horizon: Steps per episode the lookahead plans for, >= 1; by default the
            env's registered ``max_episode_steps`` (:data:`DEFAULT_HORIZON` if none).
        gains: The expert's gains and radii on the env's scene: ``"margin"`` (the
            default), ``"paper"`` (the env's own) or a ``PotentialParams``
            (:func:`expert_potential_params`). Its :math:`\\rho_0` is where the
            expert and its damper believe the forbidden zones begin.
        replan: Plan again when the arm leaves the predicted path (the default).
            ``False`` keeps each episode's first plan whatever the arm does: the
            expert then labels the states another policy drives it to with the
            route it chose at the start (:mod:`agents.imitation`).
        damping: Newton's damping (:class:`~controllers.newton.DampingParams`; its
            defaults if ``None``). A larger :math:`\\bar\\lambda_{max}` turns the step
            towards the gradient's, more smoothly with the state and more slowly
            to the goal (README, imitation). Newton only.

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
        gains: str | PotentialParams = DEFAULT_GAINS,
        replan: bool = True,
        damping: DampingParams | None = None,
    ) -> None:
        if method not in EXPERT_STEP_SIZES:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if damping is not None and not isinstance(damping, DampingParams):
            raise ValueError(f"damping must be DampingParams or None, got {damping!r}")
        if damping is not None and method != "newton":
            raise ValueError(f"damping applies to the newton method only, got it for {method!r}")
        self.damping = damping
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
        self.gains = gains if isinstance(gains, PotentialParams) else str(gains)
        #: The expert's potential parameters (:func:`expert_potential_params`).
        self.potential_params = expert_potential_params(gains, base.potential_params)
        self.replan = bool(replan)
        self._episodes: list[_Episode | None] = []

    @property
    def routes(self) -> list[Route | None]:
        """Per environment, the current :class:`~controllers.lookahead.Route` (``None`` without lookahead)."""
        return [None if episode is None else episode.route for episode in self._episodes]

    @property
    def replans(self) -> list[int]:
        """Per environment, how often the current episode was planned again after leaving its predicted path."""
        return [0 if episode is None else episode.replans for episode in self._episodes]

    def make_controller(self, field: PotentialField) -> BoundedController:
        """The controller as it acts on ``field``: the method, bounded to one tick and damped."""
        inner = make_expert_controller(self.method, field, self.step_size, self.damping)
        return BoundedController(inner, self.max_joint_step, DAMPER_FRACTION, OBSERVED_ANGLE_ERROR)

    def expert_field(self, field: PotentialField) -> PotentialField:
        """``field``'s scene with the expert's potential parameters (``field`` itself when they agree)."""
        return with_params(field, self.potential_params)

    def _current_scenes(self) -> tuple[list[PotentialField], list[int]]:
        if self._vectorised:
            return list(self.env.get_attr("field")), [int(count) for count in self.env.get_attr("episode_count")]
        base = self.env.unwrapped
        return [base.field], [int(base.episode_count)]

    def reset(self) -> None:
        """Forget the controllers' state (momentum, route)."""
        self._episodes = []

    def waypoint_rng(self, field: PotentialField) -> np.random.Generator:
        """The generator of a plan's waypoints: seeded by ``seed`` and the bits of ``field``'s goal.

        Seeded anew for every plan, so the same scene and configuration always get the
        same route. The goal is in the seed so that each scene draws its own candidates:
        with ``seed`` alone every scene tried the same draws, and the expert's success
        on a set of scenes hung on that one draw (94.5 % to 99 % on the same 200 medium
        test scenes for four seeds).
        """
        goal_words = np.frombuffer(np.ascontiguousarray(field.goal, dtype=np.float64).tobytes(), dtype=np.uint32)
        return np.random.default_rng([self.seed, *goal_words.tolist()])

    def _plan(self, field: PotentialField, q: NDArray[np.float64], horizon: int) -> tuple[Controller, Route | None]:
        if self.lookahead == 0:
            return self.make_controller(field), None
        rng = self.waypoint_rng(field)
        route = choose_route(
            self.make_controller, field, q, rng, n_waypoints=self.lookahead, horizon=horizon, tolerance=self.tolerance
        )
        return route.controller, route

    def predict(
        self,
        observation: dict[str, NDArray[np.float32]],
        state: Any = None,
        episode_start: NDArray[np.bool_] | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """Actions for ``observation`` (a batch for a vectorised env); ``state`` is passed through.

        A new episode is recognised by the env's ``episode_count``, so
        ``episode_start`` (SB3's signature) is accepted but not needed.
        """
        q_batch = np.asarray(observation["observation"], dtype=np.float64)
        single = q_batch.ndim == 1
        q_batch = np.atleast_2d(q_batch)[:, : self.n_joints]
        fields, counts = self._current_scenes()
        if len(fields) != len(q_batch):
            raise ValueError(f"observation holds {len(q_batch)} environments but the env has {len(fields)}")
        if len(self._episodes) != len(fields):
            self._episodes = [None] * len(fields)
        actions = np.zeros((len(fields), self.n_joints), dtype=np.float32)
        for index, (field, count, q) in enumerate(zip(fields, counts, q_batch, strict=True)):
            if field is None:
                raise RuntimeError("the environment has no scene yet: call reset() first")
            episode = self._episodes[index]
            if episode is None or episode.count != count:
                # A new episode: a fresh controller, so no momentum or route carries over.
                field = self.expert_field(field)
                controller, route = self._plan(field, q, self.horizon)
                episode = self._episodes[index] = _Episode(count, controller, route)
            elif self.replan and episode.off_course(q):
                # The robot left the predicted path (chaotic methods amplify float32 rounding): plan the rest again.
                field = episode.controller.field
                episode.controller, episode.route = self._plan(field, q, max(1, self.horizon - episode.tick))
                episode.route_tick, episode.replans = episode.tick, episode.replans + 1
            actions[index] = self._action(episode.controller, q)
            episode.tick += 1
        return (actions[0] if single else actions), state

    def _action(self, controller: Controller, q: NDArray[np.float64]) -> NDArray[np.float32]:
        try:
            step = controller.compute_step(q).step
        except InCollisionError:
            return np.zeros(self.n_joints, dtype=np.float32)  # the episode is over; any valid action will do
        return (step / self.max_joint_step).astype(np.float32)


@dataclass
class _Episode:
    """What the policy keeps of one environment's current episode."""

    count: int
    controller: Controller
    route: Route | None
    tick: int = 0
    route_tick: int = 0
    replans: int = 0

    def off_course(self, q: NDArray[np.float64]) -> bool:
        """Whether ``q`` is more than :data:`REPLAN_TOLERANCE` from where the found route predicted it now."""
        if self.route is None or not self.route.found:
            return False
        path = self.route.prediction.path
        ticks = self.tick - self.route_tick
        return ticks < len(path) and float(np.abs(q - path[ticks]).max()) > REPLAN_TOLERANCE


def _registered_horizon(env: Any, vectorised: bool) -> int:
    spec = env.get_attr("spec")[0] if vectorised else getattr(env, "spec", None)
    steps = getattr(spec, "max_episode_steps", None)
    return int(steps) if steps else DEFAULT_HORIZON


def reactive_labels(
    fields: Sequence[PotentialField],
    q: NDArray[np.float64],
    max_joint_step: float,
    gains: str | PotentialParams = DEFAULT_GAINS,
    threads: int = 2,
) -> NDArray[np.float32]:
    """The reactive Newton expert's actions at a batch of states, in one call.

    Equal, entry for entry, to ``ControllerPolicy(env, "newton", lookahead=0,
    gains=gains).predict`` in the env of each state
    (:func:`controllers.batch.bounded_newton_steps` computes them), many times faster.

    Args:
        fields: ``B`` scenes (``env.field`` of each state's episode); repeated objects are grouped.
        q: ``(B, n)`` configurations [rad].
        max_joint_step: The env's ``max_joint_step`` [rad].
        gains: As :class:`ControllerPolicy`'s, applied to each scene's own parameters.
        threads: Threads to share the work among.

    Returns:
        ``(B, n)`` actions in [-1, 1]; zero rows for states inside a forbidden zone.
    """
    expert_fields: dict[int, PotentialField] = {}
    for field in fields:
        if id(field) not in expert_fields:
            if not isinstance(field, PotentialField):
                raise ValueError(f"fields must hold PotentialField objects, got {type(field).__name__}")
            params = expert_potential_params(gains, field.params)
            expert_fields[id(field)] = with_params(field, params)
    steps = bounded_newton_steps(
        [expert_fields[id(field)] for field in fields],
        q,
        max_joint_step,
        DAMPER_FRACTION,
        EXPERT_STEP_SIZES["newton"],
        threads=threads,
        angle_error=OBSERVED_ANGLE_ERROR,
    )
    return (steps / max_joint_step).astype(np.float32)
