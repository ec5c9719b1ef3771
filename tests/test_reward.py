"""The rewards keep the order a user means: a crash below any safe episode, a success above any failure."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from numpy.typing import NDArray
from stable_baselines3.common.evaluation import evaluate_policy

from agents.evaluation import RandomPolicy, ZeroPolicy
from gym_newtonpf import ENV_IDS
from gym_newtonpf.expert import ControllerPolicy
from gym_newtonpf.reward import RewardParams, compute_reward

REWARD_TYPES = ("dense", "sparse")
#: The arm's reach [m] and the tolerance [m] of the built-in environments.
REACH, TOLERANCE = 3.0, 0.02


def episode_return(
    transitions: list[tuple[NDArray[np.float32], NDArray[np.float32], dict[str, Any]]], params: RewardParams
) -> float:
    """The undiscounted return of recorded ``(achieved, desired, info)`` transitions, batched as HER computes them."""
    achieved = np.array([t[0] for t in transitions])
    desired = np.array([t[1] for t in transitions])
    return float(np.sum(compute_reward(achieved, desired, [t[2] for t in transitions], params)))


def assert_order(episodes: list[dict[str, Any]]) -> None:
    """Both orderings over ``episodes`` (dicts with ``scene``, ``return``, ``collision``, ``success``)."""
    crashes = [e["return"] for e in episodes if e["collision"]]
    safe = [e["return"] for e in episodes if not e["collision"]]
    assert crashes and safe, "the pool must hold both kinds, or the check is empty"
    assert max(crashes) < min(safe)
    checked = 0
    for scene in {e["scene"] for e in episodes}:
        same = [e for e in episodes if e["scene"] == scene]
        successes = [e["return"] for e in same if e["success"]]
        failures = [e["return"] for e in same if not e["success"]]
        if successes and failures:
            assert min(successes) > max(failures), scene
            checked += 1
    assert checked > 0, "no scene had both a success and a failure"


# -- the reward as a function, on synthetic episodes -------------------------------------------


def point_within_reach(rng: np.random.Generator, radius: float = REACH) -> NDArray[np.float32]:
    angle, r = rng.uniform(0.0, 2.0 * np.pi), radius * np.sqrt(rng.uniform())
    return np.array([r * np.cos(angle), r * np.sin(angle), 0.0], dtype=np.float32)


def synthetic_episode(rng: np.random.Generator, goal: NDArray[np.float32], end: str, length: int) -> list[tuple[Any, ...]]:
    """``length`` transitions between end-effector positions anywhere within reach, ending as ``end``.

    Clearances are anywhere in (0, 0.1] m while safe; the colliding tick has any clearance in [-0.01, 0.1] m (a
    collision found on the way between two ticks can end on a clear tick).
    """
    positions = [np.array([0.0, REACH, 0.0], dtype=np.float32)] + [point_within_reach(rng) for _ in range(length)]
    if end == "success":
        positions[-1] = (goal + point_within_reach(rng, 0.99 * TOLERANCE)).astype(np.float32)
    while end == "timeout" and np.linalg.norm(positions[-1] - goal) <= TOLERANCE:
        positions[-1] = point_within_reach(rng)
    clearances = [float(rng.uniform(1e-6, 0.1)) for _ in range(length + 1)]
    if end == "collision":
        clearances[-1] = float(rng.uniform(-0.01, 0.1))
    return [
        (
            positions[t],
            goal,
            {
                "previous_achieved_goal": positions[t - 1],
                "min_clearance": clearances[t],
                "previous_min_clearance": clearances[t - 1],
                "collision": end == "collision" and t == length,
            },
        )
        for t in range(1, length + 1)
    ]


@pytest.mark.parametrize("reward_type", REWARD_TYPES)
def test_orders_hold_over_random_and_adversarial_synthetic_episodes(reward_type: str) -> None:
    rng = np.random.default_rng(7)
    params = RewardParams(reward_type, distance_scale=REACH)
    episodes = []
    for scene in range(40):
        goal = point_within_reach(rng)
        for end in ("success", "collision", "timeout"):
            for length in (1, 2, int(rng.integers(3, 300)), 300):
                transitions = synthetic_episode(rng, goal, end, length)
                episodes.append(
                    {
                        "scene": scene,
                        "return": episode_return(transitions, params),
                        "collision": end == "collision",
                        "success": end == "success",
                    }
                )
        # The crafted extremes: a crash on the goal itself after the best possible approach and shaping, against a
        # timeout as far from the goal as the arm can be, with the worst shaping.
        far = (-goal / max(float(np.linalg.norm(goal)), 1e-9) * REACH).astype(np.float32)
        arrive = {"previous_achieved_goal": far, "min_clearance": 1.0, "previous_min_clearance": 1e-9, "collision": True}
        crash = [(goal, goal, arrive)]
        leave = {"previous_achieved_goal": goal, "min_clearance": 1e-9, "previous_min_clearance": 1.0, "collision": False}
        timeout = [(far, goal, leave)]
        episodes.append({"scene": scene, "return": episode_return(crash, params), "collision": True, "success": False})
        episodes.append({"scene": scene, "return": episode_return(timeout, params), "collision": False, "success": False})
    assert_order(episodes)


def test_reward_params_refuse_weights_that_break_the_order() -> None:
    with pytest.raises(ValueError, match=r"collision_penalty must be > 2 \* \(2.0 \+ clearance_weight\) = 4.2, got 4.2"):
        RewardParams(collision_penalty=4.2)
    with pytest.raises(ValueError, match=r"success_bonus must be > 2 \* clearance_weight = 1.0, got 1.0"):
        RewardParams(clearance_weight=0.5, success_bonus=1.0, collision_penalty=10.0)
    with pytest.raises(ValueError, match="reward_type must be one of"):
        RewardParams("shaped")


def test_compute_reward_without_the_infos_it_needs_says_how_to_get_them() -> None:
    goal = np.zeros((2, 3), dtype=np.float32)
    with pytest.raises(ValueError, match=r"copy_info_dict"):
        compute_reward(goal, goal, [{}, {}], RewardParams("sparse"))


def test_a_collision_on_the_goal_is_not_a_success() -> None:
    goal = np.array([0.5, 1.0, 0.0], dtype=np.float32)
    info = {"previous_achieved_goal": goal, "min_clearance": -0.001, "previous_min_clearance": 0.01, "collision": True}
    assert compute_reward(goal, goal, info, RewardParams("sparse")) == -1.0
    assert compute_reward(goal, goal, info, RewardParams("dense")) < -4.0


# -- the reward in the environments, on real episodes --------------------------------------------


def all_ones(env: gym.Env[Any, Any]) -> Callable[[Any], NDArray[np.float32]]:
    return lambda _: np.ones(env.action_space.shape, dtype=np.float32)


def record(
    env: gym.Env[Any, Any], seed: int, act: Callable[[Any], NDArray[np.float32]]
) -> tuple[list[tuple[Any, ...]], list[float], dict[str, Any]]:
    observation, _ = env.reset(seed=seed)
    transitions, rewards = [], []
    while True:
        observation, reward, terminated, truncated, info = env.step(act(observation))
        transitions.append((observation["achieved_goal"], observation["desired_goal"], info))
        rewards.append(float(reward))
        if terminated or truncated:
            return transitions, rewards, info


def policies(env: gym.Env[Any, Any], seed: int) -> dict[str, Callable[[Any], NDArray[np.float32]]]:
    """Zero, random, all-ones and all-minus-ones actions, the reactive and the lookahead expert, and the expert that
    swerves into the clutter once it is 0.15 m from the goal (a crash just before arriving)."""
    reactive, lookahead = ControllerPolicy(env, "newton", lookahead=0), ControllerPolicy(env, "newton", seed=seed)
    random = RandomPolicy(env, seed)
    state = {"swerve": False}

    def swerving(observation: Any) -> NDArray[np.float32]:
        state["swerve"] |= bool(np.linalg.norm(observation["achieved_goal"] - observation["desired_goal"]) < 0.15)
        return -np.ones(env.action_space.shape, dtype=np.float32) if state["swerve"] else lookahead.predict(observation)[0]

    return {
        "zero": lambda _: np.zeros(env.action_space.shape, dtype=np.float32),
        "random": lambda o: random.predict(o)[0],
        "ones": all_ones(env),
        "minus ones": lambda _: -np.ones(env.action_space.shape, dtype=np.float32),
        "reactive": lambda o: reactive.predict(o)[0],
        "lookahead": lambda o: lookahead.predict(o)[0],
        "swerving": swerving,
    }


@pytest.mark.slow
def test_orders_hold_over_real_episodes_of_every_id_and_reward_type() -> None:
    pools: dict[str, list[dict[str, Any]]] = {kind: [] for kind in REWARD_TYPES}
    for env_id in ENV_IDS:
        env = gym.make(env_id)
        base = env.unwrapped
        for seed in range(3):
            for name, act in policies(env, seed).items():
                transitions, rewards, info = record(env, seed, act)
                # Every step reward, crashes and arrivals included, is what HER's batched form recomputes, bit for bit.
                achieved, desired = np.array([t[0] for t in transitions]), np.array([t[1] for t in transitions])
                batch = compute_reward(achieved, desired, [t[2] for t in transitions], base.reward_params)
                np.testing.assert_array_equal(batch, rewards)
                for kind in REWARD_TYPES:
                    params = RewardParams(
                        kind, base.reward_params.tolerance, base.reward_params.safety_margin, base.reward_params.distance_scale
                    )
                    pools[kind].append(
                        {
                            "scene": (env_id, seed),
                            "return": episode_return(transitions, params),
                            "collision": bool(info["collision"]),
                            "success": bool(info["is_success"]),
                            "policy": name,
                        }
                    )
        env.close()
    for pool in pools.values():
        assert_order(pool)
        assert {e["policy"] for e in pool if e["collision"]} >= {"ones", "swerving"}


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_evaluate_policy_ranks_the_expert_above_random_zero_and_all_ones(env_id: str) -> None:
    env = gym.make(env_id)
    episodes = 6

    class Constant:
        def __init__(self, value: float) -> None:
            self.value = value

        def predict(self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True) -> Any:
            batch = np.asarray(observation["observation"]).shape[:-1]  # evaluate_policy passes a batch of one
            return np.full((*batch, *env.action_space.shape), self.value, dtype=np.float32), state

    scores = {}
    for name, policy in {
        "newton": ControllerPolicy(env, "newton", seed=0),
        "random": RandomPolicy(env, 0),
        "zero": ZeroPolicy(env),
        "ones": Constant(1.0),
    }.items():
        env.reset(seed=0)  # every policy meets the same sequence of scenes
        scores[name], _ = evaluate_policy(policy, env, n_eval_episodes=episodes, warn=False)  # type: ignore[arg-type]
    env.close()
    assert scores["newton"] > max(scores["random"], scores["zero"], scores["ones"]), scores


@pytest.mark.slow
@pytest.mark.parametrize("reward_type", REWARD_TYPES)
def test_sb3_her_relabels_with_the_env_reward(reward_type: str, tmp_path: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    # SB3's HerReplayBuffer calls env.compute_reward on stored infos: every key it needs must be there.
    from stable_baselines3 import SAC, HerReplayBuffer

    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path))  # SB3's logger makes a folder even when it writes nothing

    env = gym.make("NewtonPF/PlanarReachEasy-v1", reward_type=reward_type)
    her = {"copy_info_dict": True}  # the reward reads the stored infos
    model = SAC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer, replay_buffer_kwargs=her, learning_starts=300,
                batch_size=16, buffer_size=1000, policy_kwargs={"net_arch": [16]}, seed=0)  # fmt: skip
    model.learn(320)  # past the first episode, which can last the whole 300 steps
    batch = model.replay_buffer.sample(256)  # type: ignore[union-attr]
    rewards = batch.rewards.numpy().ravel()
    achieved, desired = batch.next_observations["achieved_goal"].numpy(), batch.observations["desired_goal"].numpy()
    reached = np.linalg.norm(achieved - desired, axis=-1) <= TOLERANCE
    assert reached.any()  # HER's "future" goals: some relabelled transitions reach their goal
    if reward_type == "sparse":
        # A relabelled goal reached pays +1, or -1 if that tick collided; one not reached pays 0, or -1.
        assert set(np.unique(rewards[reached])) <= {-1.0, 1.0} and 1.0 in rewards[reached]
        assert set(np.unique(rewards[~reached])) <= {-1.0, 0.0}
    else:
        bonus = env.unwrapped.reward_params.success_bonus
        assert np.all(np.isfinite(rewards)) and rewards.max() > 0.5 * bonus and rewards[~reached].max() < 0.5 * bonus
    env.close()
