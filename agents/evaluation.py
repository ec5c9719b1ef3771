"""``newtonpf eval``: score controllers (and, later, agents) on an environment, episode by episode.

Episode ``i`` is reset with seed ``seed + i``, so every controller meets the same
scenes. Per episode it records success, collision, the smallest clearance, the
number of steps, the end-effector path length, the oscillation count and the
policy's decision time per step; the summary has the form::

    {"env_id", "controller", "episodes", "seed", "success_rate", "success_ci95": [low, high],
     "collision_rate", "collision_ci95": [low, high], "min_clearance": {"mean", "p05", "p10", "min"},
     "mean_return", "mean_cost", "mean_steps", "mean_path_length", "oscillation_index", "step_time_us": {"median", "p95"},
     "first_step_time_ms": {"median", "p95"},
     "per_episode": [...]}

The ``*_ci95`` entries are 95 % Wilson score intervals over the episodes
(:func:`agents.statistics.wilson_interval`); the table prints them. For a rate
known to within ±3 points whatever it turns out to be, take about 1,100
episodes (the interval is widest at 50 %); near 0 % or 100 %, 130 suffice.

plus ``"lookahead"``, ``"plan_time_ms": {"median", "p95"}``, ``"routes"`` and ``"replans"``
(episodes per route kind; ``null`` without lookahead), described below.

**Oscillation index.** The sign flips of every joint's measured step
:math:`q_{t+1} - q_t` along an episode (steps under 1e-6 rad are ignored), summed
over the joints and divided by the number of chances to flip,
:math:`n (T - 1)` for :math:`T` steps: 0 for motion that never reverses, 1 if
every joint reverses at every tick. The reported figure is the mean over episodes.

**Lookahead.** The controllers plan at the start of each episode in their own model and may
pass a waypoint first (:mod:`gym_newtonpf.expert`); ``lookahead`` (default
:data:`~gym_newtonpf.expert.DEFAULT_LOOKAHEAD`) is how many waypoints they may
try, 0 for the plain reactive controllers. Each episode records its ``route``:
``"direct"``, ``"waypoint"``, or ``"none found"`` (then it runs the direct
route); it is ``null`` for ``zero``, ``random`` and ``lookahead=0``; ``replans``
counts how often the episode was planned again after the arm left the predicted
path (the summary's ``replans`` sums them). The first plan happens in the first
step's ``predict`` (``plan_time_ms``), a re-plan in a later one; both show in
the p95 step time, not in the median.
"""

from __future__ import annotations

import inspect
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray
from tqdm.auto import tqdm

import gym_newtonpf  # (registers the ids)
from agents.statistics import wilson_interval
from agents.zoo_config import WrapperSpec, apply_wrappers
from controllers._validation import check_positive_int
from controllers.newton import DampingParams
from controllers.potentials.params import PotentialParams
from gym_newtonpf.expert import DEFAULT_GAINS, DEFAULT_LOOKAHEAD, METHODS, ControllerPolicy, uniform_damping
from gym_newtonpf.reach_env import ReachEnv
from gym_newtonpf.recording import record_episode
from gym_newtonpf.safety_filter import SAFETY_FILTER_MODES, SECURITY_DISTANCE, SafetyFilter

CONTROLLERS = (*METHODS, "zero", "random")
#: Joint steps smaller than this [rad] carry no sign for the oscillation count.
STILL = 1e-6


def _batch_shape(observation: Any, action_shape: tuple[int, ...]) -> tuple[int, ...]:
    """The action shape for ``observation``: one action, or one per env of a batch (as SB3's VecEnv passes)."""
    vector = np.asarray(observation["observation"])
    return action_shape if vector.ndim == 1 else (len(vector), *action_shape)


class ZeroPolicy:
    """Always the zero action: the arm holds still (a floor for every metric)."""

    def __init__(self, env: Any) -> None:
        self.shape = env.action_space.shape

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[NDArray[np.float32], Any]:
        return np.zeros(_batch_shape(observation, self.shape), dtype=np.float32), state


class RandomPolicy:
    """Uniform random actions from a seeded generator."""

    def __init__(self, env: Any, seed: int) -> None:
        self.space = env.action_space
        self.rng = np.random.default_rng(seed)

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[NDArray[np.float32], Any]:
        low, high = self.space.low, self.space.high
        return self.rng.uniform(low, high, _batch_shape(observation, self.space.shape)).astype(np.float32), state


def make_policy(
    name: str,
    env: Any,
    seed: int,
    lookahead: int = DEFAULT_LOOKAHEAD,
    gains: str | PotentialParams = DEFAULT_GAINS,
    damping: DampingParams | None = None,
) -> Any:
    """The policy called ``name`` (one of :data:`CONTROLLERS`) acting in ``env``.

    ``lookahead``, ``gains`` and ``damping`` (:class:`~gym_newtonpf.expert.ControllerPolicy`'s) apply to the
    controllers.
    """
    if name in METHODS:
        return ControllerPolicy(env, name, lookahead=lookahead, seed=seed, gains=gains, damping=damping)
    if name == "zero":
        return ZeroPolicy(env)
    if name == "random":
        return RandomPolicy(env, seed)
    raise ValueError(f"controller must be one of {CONTROLLERS}, got {name!r}")


def oscillation_index(joint_steps: NDArray[np.float64]) -> float:
    """Sign flips of ``(T, n)`` joint steps per chance to flip (see the module docstring)."""
    steps = np.where(np.abs(joint_steps) < STILL, 0.0, np.sign(joint_steps))
    if len(steps) < 2:
        return 0.0
    flips = (steps[1:] * steps[:-1]) < 0.0
    return float(flips.sum() / flips.size)


@dataclass
class EpisodeRecord:
    """One evaluated episode."""

    seed: int
    success: bool
    collision: bool
    steps: int
    min_clearance: float
    path_length: float
    oscillation_index: float
    final_distance: float
    step_times_us: list[float]
    route: str | None = None
    replans: int = 0
    episode_return: float = 0.0
    cost: float = 0.0

    def to_json(self) -> dict[str, Any]:
        record = {k: v for k, v in self.__dict__.items() if k != "step_times_us"}
        record["min_clearance"] = _finite_or_none(self.min_clearance)
        record["median_step_time_us"] = float(np.median(self.step_times_us)) if self.step_times_us else None
        record["p95_step_time_us"] = float(np.percentile(self.step_times_us, 95)) if self.step_times_us else None
        return record


def _finite_or_none(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def run_episode(env: gym.Env[Any, Any], policy: Any, seed: int) -> EpisodeRecord:
    """One episode from ``reset(seed=seed)`` to its end."""
    observation, info = env.reset(seed=seed)
    joint_steps, times = [], []
    base = env.unwrapped
    ee = np.asarray(observation["achieved_goal"], dtype=np.float64)
    path_length, steps, total, cost = 0.0, 0, 0.0, 0.0
    route: str | None = None
    while True:
        start = time.perf_counter()
        action, _ = policy.predict(observation, episode_start=np.array([steps == 0]), deterministic=True)
        times.append(1e6 * (time.perf_counter() - start))
        if steps == 0:
            route = _route_name(policy)
        observation, reward, terminated, truncated, info = env.step(action)
        # A wrapper that computes part of the decision (gym_newtonpf.residual) reports its share.
        times[-1] += float(info.get("policy_time_us", 0.0))
        steps += 1
        total += float(reward)
        cost += float(info["cost"])
        # From the env, not the observation, which a wrapper may rescale; in float32, as the observation holds it.
        joint_steps.append(base.last_joint_step.astype(np.float32).astype(np.float64))  # type: ignore[attr-defined]
        next_ee = np.asarray(observation["achieved_goal"], dtype=np.float64)
        path_length += float(np.linalg.norm(next_ee - ee))
        ee = next_ee
        if terminated or truncated:
            break
    return EpisodeRecord(
        seed=seed,
        success=bool(info["is_success"]),
        collision=bool(info["collision"]),
        steps=steps,
        min_clearance=float(info["episode_min_clearance"]),
        path_length=path_length,
        oscillation_index=oscillation_index(np.array(joint_steps)),
        final_distance=float(info["distance_to_goal"]),
        step_times_us=times,
        route=route,
        replans=int(sum(getattr(policy, "replans", [0]))),
        episode_return=total,
        cost=cost,
    )


def _route_name(policy: Any) -> str | None:
    routes = getattr(policy, "routes", None)
    if not routes or routes[0] is None:
        return None
    if not routes[0].found:
        return "none found"
    return "direct" if routes[0].waypoint is None else "waypoint"


def summarise(
    env_id: str, controller: str, seed: int, records: Sequence[EpisodeRecord], lookahead: int | None = None
) -> dict[str, Any]:
    """The summary document of :func:`evaluate` (module docstring); ``lookahead`` is ``None`` for non-controllers."""
    clearances = np.array([r.min_clearance for r in records if np.isfinite(r.min_clearance)])
    times = np.concatenate([r.step_times_us for r in records]) if records else np.zeros(0)
    # The first predict of an episode includes the lookahead's planning.
    first = np.array([r.step_times_us[0] / 1e3 for r in records if r.route is not None])
    # Every policy's first action, where a planner plans (the lookahead; a learned waypoint scores its candidates).
    first_any = np.array([r.step_times_us[0] / 1e3 for r in records if r.step_times_us])
    successes, collisions = sum(r.success for r in records), sum(r.collision for r in records)
    return {
        "env_id": env_id,
        "controller": controller,
        "episodes": len(records),
        "seed": seed,
        "lookahead": lookahead,
        "success_rate": successes / len(records),
        "success_ci95": list(wilson_interval(successes, len(records))),
        "collision_rate": collisions / len(records),
        "collision_ci95": list(wilson_interval(collisions, len(records))),
        "min_clearance": {
            "mean": float(clearances.mean()) if clearances.size else None,
            "p05": float(np.percentile(clearances, 5)) if clearances.size else None,
            "p10": float(np.percentile(clearances, 10)) if clearances.size else None,
            "min": float(clearances.min()) if clearances.size else None,
        },
        "mean_return": float(np.mean([r.episode_return for r in records])),
        "mean_cost": float(np.mean([r.cost for r in records])),
        "mean_steps": float(np.mean([r.steps for r in records])),
        "mean_path_length": float(np.mean([r.path_length for r in records])),
        "oscillation_index": float(np.mean([r.oscillation_index for r in records])),
        "step_time_us": {"median": float(np.median(times)), "p95": float(np.percentile(times, 95))},
        "plan_time_ms": {"median": float(np.median(first)), "p95": float(np.percentile(first, 95))} if first.size else None,
        "first_step_time_ms": {"median": float(np.median(first_any)), "p95": float(np.percentile(first_any, 95))}
        if first_any.size
        else None,
        "routes": {name: sum(r.route == name for r in records) for name in ("direct", "waypoint", "none found")}
        if lookahead
        else None,
        "replans": sum(r.replans for r in records) if lookahead else None,
        "per_episode": [r.to_json() for r in records],
    }


def score_policy(env: gym.Env[Any, Any], env_id: str, name: str, policy: Any, first_seed: int, episodes: int) -> dict[str, Any]:
    """:func:`summarise` of ``policy`` on the scenes ``first_seed + i``, ``i < episodes``, plus its ``"timeout_rate"``.

    ``policy`` is anything with SB3's ``predict`` (:func:`run_episode`), e.g. a study's wrapped agent; a timeout is
    an episode that ends in neither success nor collision (the step limit).
    """
    records = [run_episode(env, policy, first_seed + index) for index in range(episodes)]
    summary = summarise(env_id, name, first_seed, records)
    summary["timeout_rate"] = float(np.mean([not (record.success or record.collision) for record in records]))
    return summary


def format_outcomes(summary: dict[str, Any]) -> str:
    """One line of a :func:`score_policy` summary: success and collisions with their 95 % intervals, timeouts, ticks."""
    success = format_rate(summary["success_rate"], summary["success_ci95"])
    collisions = format_rate(summary["collision_rate"], summary["collision_ci95"])
    return (
        f"success {success}, collisions {collisions}, timeouts {100 * summary['timeout_rate']:.1f} %, "
        f"mean ticks {summary['mean_steps']:.0f}"
    )


def evaluate(
    env_id: str,
    controller: str,
    episodes: int,
    seed: int,
    env_kwargs: dict[str, Any] | None = None,
    gif_dir: Path | None = None,
    progress: bool = True,
    on_episode: Callable[[EpisodeRecord], None] | None = None,
    lookahead: int = DEFAULT_LOOKAHEAD,
    gains: str | PotentialParams = DEFAULT_GAINS,
    agent: str | None = None,
    safety_filter: bool | str = False,
    damping: float | None = None,
) -> dict[str, Any]:
    """Evaluate ``controller`` on ``episodes`` episodes of ``env_id``, episode ``i`` seeded ``seed + i``.

    With ``gif_dir``, the first episode is also written as a GIF (rendered in a
    second env, so that rendering never slows the timed steps). Interrupted with
    Ctrl-C, it returns the summary of the finished episodes, marked ``"interrupted"``.
    ``lookahead`` and ``gains`` are passed to the controllers
    (:class:`~gym_newtonpf.expert.ControllerPolicy`); the summary records them
    (``"gains"`` is the name, or ``"custom"``). ``damping`` [m^2] gives Newton's method the damping
    :math:`\\bar\\lambda_{max} = \\bar\\epsilon` (:func:`~gym_newtonpf.expert.uniform_damping`; ``None``, the default,
    keeps its own), recorded in Newton's summary as ``"damping"`` (``None`` for its own). With
    ``safety_filter``, every action passes :class:`~gym_newtonpf.safety_filter.SafetyFilter` first
    (``"project"``: the projecting filter); the summary's ``"safety_filter"`` says which
    (:func:`safety_filter_setting`). With ``controller="agent"``, ``agent`` names a trained SB3 model (``PATH`` or ``ALGO:PATH``,
    :func:`agents.loading.load_agent`), scored on the same seeds, metrics and JSON;
    its summary's ``controller`` is ``"agent:<spec>"``, with its ``algorithm``.
    """
    # Checked here, before the env exists, because zero and random never build a ControllerPolicy.
    check_positive_int("episodes", episodes)
    check_positive_int("seed", seed, minimum=0)
    lookahead = check_positive_int("lookahead", lookahead, minimum=0)
    if controller not in (*CONTROLLERS, "agent"):
        raise ValueError(f"controller must be one of {CONTROLLERS} or 'agent', got {controller!r}")
    if (controller == "agent") != (agent is not None):
        raise ValueError(f"agent (a model to load) goes with controller='agent' and only then, got {controller!r} and {agent!r}")
    damping_params = uniform_damping(damping, "damping", controller)
    safety_filter = safety_filter_setting(safety_filter)
    kwargs = dict(env_kwargs or {})
    extra: dict[str, Any] = {
        "safety_filter": safety_filter,
        "security_distance": SECURITY_DISTANCE if safety_filter else None,
    }
    wrapper: WrapperSpec = None
    if agent is not None:
        from agents.loading import read_agent_card

        # An agent that trained through a wrapper (a residual on the expert), or with env kwargs (the obstacle
        # list), is scored through the same.
        card = read_agent_card(agent)
        wrapper = card.get("env_wrapper")
        if wrapper is not None:
            extra["env_wrapper"] = wrapper
        for key, value in card.get("env_kwargs", {}).items():
            if key in kwargs and kwargs[key] != value:
                raise ValueError(f"the agent was trained with {key}={value!r}; env kwargs give {kwargs[key]!r}")
            kwargs[key] = value
    env = wrap_env(make_env(env_id, **kwargs), wrapper, safety_filter)
    if agent is not None:
        from agents.loading import load_agent

        try:
            extra["algorithm"], policy = load_agent(agent, env)
        except BaseException:
            env.close()
            raise
        controller = f"agent:{agent}"
    else:
        policy = make_policy(controller, env, seed, lookahead, gains, damping_params)
        if isinstance(policy, ControllerPolicy):
            extra["gains"] = policy.gains if isinstance(policy.gains, str) else "custom"
            if controller == "newton":
                extra["damping"] = None if damping_params is None else damping_params.max_damping
    reported_lookahead = lookahead if controller in METHODS else None
    records: list[EpisodeRecord] = []
    interrupted = False
    try:
        for index in tqdm(range(episodes), desc=f"{controller} on {env_id}", unit="episode", disable=not progress):
            record = run_episode(env, policy, seed + index)
            records.append(record)
            if on_episode is not None:
                on_episode(record)
    except KeyboardInterrupt:
        # Keep what finished: the summary covers the completed episodes and says it was cut short.
        interrupted = True
    finally:
        env.close()
    if not records:
        raise KeyboardInterrupt
    if interrupted:
        return {**summarise(env_id, controller, seed, records, reported_lookahead), **extra, "interrupted": True}
    if gif_dir is not None and agent is None:
        render_env = wrap_env(make_env(env_id, render_mode="rgb_array", **kwargs), None, safety_filter)
        try:
            suffix = "" if damping_params is None else f"_damping{damping_params.max_damping:g}"
            name = env_id.replace("/", "_") + suffix
            record_episode(
                render_env,
                make_policy(controller, render_env, seed, lookahead, gains, damping_params),
                seed,
                gif_dir / f"{name}_{controller}_seed{seed}.gif",
                every=2,
                overlay=True,
                title=f"{controller} on {env_id}",
            )
        finally:
            render_env.close()
    return {**summarise(env_id, controller, seed, records, reported_lookahead), **extra}


def safety_filter_setting(value: bool | str | None) -> bool | str:
    """A safety-filter setting as results record it: ``False`` (none), ``True`` (the scale) or ``"project"``.

    ``True`` stays the scale's name, so that the results and agent cards from before the projecting filter
    read as they did; ``"scale"`` and ``"project"`` are :class:`~gym_newtonpf.safety_filter.SafetyFilter`'s modes.

    Raises:
        ValueError: If ``value`` is none of ``None``, a bool or one of the modes.
    """
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if value is None:
        return False
    if value == "scale":
        return True
    if value == "project":
        return "project"
    raise ValueError(f"safety_filter must be a bool or one of {', '.join(map(repr, SAFETY_FILTER_MODES))}, got {value!r}")


def wrap_env(
    env: gym.Env[Any, Any], wrapper: WrapperSpec, safety_filter: bool | str, intervention_penalty: float = 0.0
) -> gym.Env[Any, Any]:
    """``env`` inside the safety filter, if asked, and then the wrappers ``wrapper`` names, as training wraps it.

    ``wrapper`` is a config's ``env_wrapper`` (:data:`~agents.zoo_config.WrapperSpec`: a dotted class name, one
    with its keyword arguments, or a list of those, the first innermost). The filter judges the joint action the
    env takes, so it goes inside a wrapper that maps the agent's action to another (end-effector displacements, a
    residual on the expert's action); observation wrappers commute with it. ``safety_filter`` is a
    :func:`safety_filter_setting`. ``intervention_penalty`` is the filter's
    (:class:`~gym_newtonpf.safety_filter.SafetyFilter`), for training only.

    Raises:
        ValueError: If ``safety_filter`` is not a setting, the penalty comes without the filter (or with the
            projecting one), or ``wrapper`` is malformed or names a class that does not import or does not take
            its keyword arguments.
    """
    if intervention_penalty and not safety_filter:
        raise ValueError(f"intervention_penalty {intervention_penalty} needs the safety filter, which it penalises")
    setting = safety_filter_setting(safety_filter)
    if setting:
        mode = "project" if setting == "project" else "scale"
        env = SafetyFilter(env, intervention_penalty=intervention_penalty, mode=mode)
    wrapped: gym.Env[Any, Any] = apply_wrappers(env, wrapper)
    return wrapped


def make_env(env_id: str, **kwargs: Any) -> gym.Env[Any, Any]:
    """``gym.make(env_id, **kwargs)`` for one of our environments, with one-line errors for anything else.

    Raises:
        ValueError: If ``env_id`` is not registered, is not a :class:`~gym_newtonpf.ReachEnv`,
            or ``kwargs`` holds an argument the env does not take (or a bad value).
    """
    if env_id not in gym.registry:
        raise ValueError(f"env {env_id!r} is not registered; ours are {', '.join(gym_newtonpf.ENV_IDS)}")
    entry_point = gym.spec(env_id).entry_point
    if entry_point not in (ReachEnv, f"{ReachEnv.__module__}:{ReachEnv.__name__}"):
        # Checked before making it: another env's constructor would fail on our kwargs, or not at all.
        raise ValueError(
            f"env {env_id!r} is not a gym_newtonpf environment ({entry_point}); ours are {', '.join(gym_newtonpf.ENV_IDS)}"
        )
    try:
        env = gym.make(env_id, **kwargs)
    except TypeError as error:
        # ReachEnv.__init__ with an unknown keyword; name the valid ones rather than Python's message alone.
        valid = [name for name in inspect.signature(ReachEnv.__init__).parameters if name != "self"]
        unknown = sorted(set(kwargs) - set(valid))
        if not unknown:
            raise
        raise ValueError(f"env kwargs {unknown} are not arguments of {env_id}; valid: {', '.join(valid)}") from error
    return env


def format_rate(rate: float, interval: Sequence[float]) -> str:
    """``"93.5% [91.9, 94.9]"``: a rate and its 95 % interval, in percent."""
    return f"{100 * rate:.1f}% [{100 * interval[0]:.1f}, {100 * interval[1]:.1f}]"


def format_table(summaries: Sequence[dict[str, Any]]) -> str:
    """A plain-text comparison table, one row per controller; rates with their 95 % Wilson intervals."""
    header = (
        f"{'controller':<10} {'success [95% CI]':>20} {'collision [95% CI]':>20} {'min clear [m]':>14} {'steps':>7} "
        f"{'path [m]':>9} {'oscillation':>11} {'step [us]':>10} {'via waypoint':>12}"
    )
    rows = [header, "-" * len(header)]
    for s in summaries:
        clearance = s["min_clearance"]["min"]
        rows.append(
            f"{s['controller']:<10} {format_rate(s['success_rate'], s['success_ci95']):>20} "
            f"{format_rate(s['collision_rate'], s['collision_ci95']):>20} "
            f"{(f'{clearance:.4f}' if clearance is not None else '-'):>14} {s['mean_steps']:>7.1f} "
            f"{s['mean_path_length']:>9.2f} {s['oscillation_index']:>11.3f} {s['step_time_us']['median']:>10.0f} "
            f"{(str(s['routes']['waypoint']) if s['lookahead'] else '-'):>12}"
        )
    return "\n".join(rows)


def parse_env_kwargs(pairs: Sequence[str]) -> dict[str, Any]:
    """``["k=v", ...]`` to keyword arguments; values are read as JSON when they parse (numbers, booleans, null)."""
    kwargs: dict[str, Any] = {}
    for pair in pairs:
        key, separator, value = pair.partition("=")
        if not separator or not key:
            raise ValueError(f"--env-kwargs entries must look like key=value, got {pair!r}")
        try:
            kwargs[key] = json.loads(value)
        except json.JSONDecodeError:
            kwargs[key] = value
    return kwargs
