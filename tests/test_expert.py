"""The classical expert inside the environments, SB3's evaluator, and ``newtonpf eval``."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import imageio.v3 as iio
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from agents.cli import main
from agents.evaluation import evaluate, oscillation_index, parse_env_kwargs
from controllers.newton import DampingParams
from gym_newtonpf import ReachEnv
from gym_newtonpf.expert import OBSERVED_ANGLE_ERROR, ControllerPolicy
from gym_newtonpf.recording import record_episode, write_video


def run(env: gym.Env, policy: ControllerPolicy, seed: int) -> dict[str, object]:
    observation, info = env.reset(seed=seed)
    for step in range(1000):
        action, _ = policy.predict(observation, episode_start=np.array([step == 0]))
        assert env.action_space.contains(action)
        observation, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    return info


def test_newton_expert_reaches_the_test2_goal_inside_the_env() -> None:
    env = gym.make("NewtonPF/PlanarReachTest2-v1")
    info = run(env, ControllerPolicy(env, "newton"), seed=0)
    assert info["is_success"] and not info["collision"]
    env.close()


def test_newton_expert_reaches_the_test1_goal_inside_the_env_by_a_waypoint() -> None:
    env = gym.make("NewtonPF/PlanarReachTest1-v1")
    policy = ControllerPolicy(env, "newton")
    info = run(env, policy, seed=0)
    assert info["is_success"] and not info["collision"]
    route = policy.routes[0]
    assert route is not None and route.found and route.waypoint is not None
    env.close()


def test_the_expert_plans_every_episode_afresh_and_alike_without_episode_start() -> None:
    # The paper's scenes repeat exactly: the policy must still see a new episode (and reseed its waypoints).
    # The paper's gains, under which Test 1's direct route stalls and Newton never leaves its predicted path.
    env = gym.make("NewtonPF/PlanarReachTest1-v1")
    policy = ControllerPolicy(env, "newton", seed=3, gains="paper")
    episodes = []
    for _ in range(2):
        observation, _ = env.reset(seed=0)
        actions, info = [], {}
        for _ in range(300):
            action, _ = policy.predict(observation)
            actions.append(action)
            observation, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        route = policy.routes[0]
        assert info["is_success"] and route is not None and route.waypoint is not None
        assert policy.replans == [0]  # Newton stays on its predicted path
        episodes.append((route.waypoint, np.array(actions)))
    np.testing.assert_array_equal(episodes[0][0], episodes[1][0])
    np.testing.assert_array_equal(episodes[0][1], episodes[1][1])
    env.close()


def test_the_expert_plans_again_when_the_arm_leaves_the_predicted_path() -> None:
    env = gym.make("NewtonPF/PlanarReachTest1-v1")
    policy = ControllerPolicy(env, "newton")
    observation, _ = env.reset(seed=0)
    for _ in range(5):
        action, _ = policy.predict(observation)
        observation, *_ = env.step(action)
    first_route = policy.routes[0]
    assert policy.replans == [0]
    pushed = {**observation, "observation": observation["observation"].copy()}
    pushed["observation"][3] += 0.01  # as if joint 3 had not tracked its target
    policy.predict(pushed)
    assert policy.replans == [1] and policy.routes[0] is not first_route
    env.close()


def test_the_expert_in_a_gymnasium_vector_env_recognises_new_episodes() -> None:
    envs = gym.make_vec("NewtonPF/PlanarReachTest1-v1", num_envs=2, vectorization_mode="sync")
    policy = ControllerPolicy(envs, "newton")
    observations, _ = envs.reset(seed=[0, 1])
    successes = np.zeros(2, dtype=int)
    for _ in range(2 * 300):
        actions, _ = policy.predict(observations)
        observations, _, terminated, truncated, infos = envs.step(actions)
        successes += np.asarray(infos["is_success"]) & (terminated | truncated)
        if successes.min() >= 2:
            break
    assert successes.min() >= 2  # the second episode of each env reached the goal too
    envs.close()


def test_the_angle_error_the_experts_damper_allows_for_bounds_what_they_read() -> None:
    # The expert certifies its step from the observation's float32 angles, and the env moves the arm from its own:
    # OBSERVED_ANGLE_ERROR must cover the rounding of an angle within the limits, of the action, and the tracking.
    env = ReachEnv(n_obstacles=0)
    assert np.all(np.abs(env.chain.joint_limits) <= np.pi)
    rounding = float(np.spacing(np.float32(np.pi))) / 2 + float(np.spacing(np.float32(1.0))) / 2 * env.max_joint_step
    assert rounding < OBSERVED_ANGLE_ERROR
    # Four joints bent beyond 2 rad, where float32 rounds to 2.4e-7 rad and its error can exceed 1e-7.
    start = np.zeros(15)
    start[[2, 5, 8, 11]] = [2.6, -2.6, 2.6, -2.6]
    observation, _ = env.reset(seed=0, options={"start": start})
    policy = ControllerPolicy(env, "newton", lookahead=0)
    worst = 0.0
    for _ in range(100):
        q_read = observation["observation"][: env.chain.n_joints].astype(np.float64)
        arm = env.joint_angles
        action, _ = policy.predict(observation)
        observation, _, terminated, truncated, _ = env.step(action)
        # The straight motion the damper certified, against the one the arm made, at both ends.
        intended_end = q_read + env.chain.stop_at_limits(q_read, action.astype(np.float64) * env.max_joint_step)
        worst = max(worst, np.abs(arm - q_read).max(), np.abs(env.joint_angles - intended_end).max())
        if terminated or truncated:
            break
    assert 1e-7 < worst <= OBSERVED_ANGLE_ERROR
    env.close()


def test_the_expert_checks_its_arguments() -> None:
    env = gym.make("NewtonPF/PlanarReachTest1-v1")
    assert ControllerPolicy(env, "newton").horizon == 300  # the registered max_episode_steps
    with pytest.raises(ValueError, match="lookahead"):
        ControllerPolicy(env, "newton", lookahead=-1)
    with pytest.raises(ValueError, match="horizon"):
        ControllerPolicy(env, "newton", horizon=0)
    with pytest.raises(ValueError, match="lookahead"):
        evaluate("NewtonPF/PlanarReachTest1-v1", "zero", episodes=1, seed=0, progress=False, lookahead=-1)
    env.close()


@pytest.mark.parametrize("method", ["newton", "gradient", "momentum"])
def test_sb3_evaluate_policy_scores_the_expert(method: str) -> None:
    venv = make_vec_env("NewtonPF/PlanarReachTest2-v1", n_envs=2, seed=0)
    policy = ControllerPolicy(venv, method)
    rewards, lengths = evaluate_policy(policy, venv, n_eval_episodes=2, return_episode_rewards=True)  # type: ignore[arg-type]
    assert len(rewards) == len(lengths) == 2
    assert all(np.isfinite(rewards)) and all(length >= 1 for length in lengths)
    venv.close()


def test_expert_acts_in_a_gymnasium_vector_env() -> None:
    envs = gym.make_vec("NewtonPF/PlanarReach-v1", num_envs=2, vectorization_mode="sync")
    policy = ControllerPolicy(envs, "momentum")
    observations, _ = envs.reset(seed=[5, 6])
    actions, _ = policy.predict(observations, episode_start=np.array([True, True]))
    assert actions.shape == (2, 15) and np.all(np.abs(actions) <= 1.0)
    # Different scenes give different actions.
    assert not np.allclose(actions[0], actions[1])
    envs.close()


def test_bad_method_raises() -> None:
    env = gym.make("NewtonPF/PlanarReachTest2-v1")
    with pytest.raises(ValueError, match="method must be one of"):
        ControllerPolicy(env, "rrt")
    with pytest.raises(ValueError, match=r"damping must be DampingParams or None, got 10\.0"):
        ControllerPolicy(env, "newton", damping=10.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="damping applies to the newton method only, got it for 'gradient'"):
        ControllerPolicy(env, "gradient", damping=DampingParams())
    env.close()


def test_heavier_damping_turns_the_experts_step_towards_the_gradients() -> None:
    env = gym.make("NewtonPF/PlanarReach-v1")
    observation, _ = env.reset(seed=3)

    def direction(method: str, damping: DampingParams | None = None) -> np.ndarray:
        action = ControllerPolicy(env, method, lookahead=0, damping=damping).predict(observation)[0].astype(np.float64)
        return action / np.linalg.norm(action)

    gradient = direction("gradient")
    # The limit holds wherever no joint of the gradient's step is clipped alone: the bound scales the whole step.
    cosines = [float(direction("newton", DampingParams(value, value)) @ gradient) for value in (1.0, 10.0, 1e4)]
    assert cosines[0] < cosines[1] < cosines[2] and cosines[2] > 0.999, cosines
    # The lookahead plans its route with the same damped controller (its compiled routes read the damping too).
    paths = []
    for damping in (None, DampingParams(10.0, 10.0)):
        policy = ControllerPolicy(env, "newton", lookahead=1, damping=damping)
        policy.predict(observation)
        route = policy.routes[0]
        assert route is not None
        paths.append(route.prediction.path)
    ticks = min(len(paths[0]), len(paths[1]), 50)
    assert not np.allclose(paths[0][:ticks], paths[1][:ticks])
    env.close()


def test_oscillation_index_counts_reversals() -> None:
    steady = np.ones((10, 3))
    zigzag = np.array([[1.0, -1.0, 0.0], [-1.0, 1.0, 0.0]] * 5)
    assert oscillation_index(steady) == 0.0
    assert oscillation_index(zigzag) == pytest.approx(2.0 / 3.0)
    assert oscillation_index(np.zeros((1, 3))) == 0.0


def test_evaluate_summary_has_the_documented_form_and_is_repeatable(tmp_path: Path) -> None:
    first = evaluate("NewtonPF/PlanarReachEasy-v1", "newton", episodes=2, seed=11, progress=False)
    second = evaluate("NewtonPF/PlanarReachEasy-v1", "newton", episodes=2, seed=11, progress=False)
    keys = {"env_id", "controller", "episodes", "seed", "success_rate", "collision_rate", "min_clearance", "mean_steps",
            "mean_path_length", "oscillation_index", "step_time_us", "per_episode",
            "lookahead", "plan_time_ms", "routes"}  # fmt: skip
    assert keys <= set(first)
    assert first["lookahead"] == 16 and sum(first["routes"].values()) == 2
    assert all(e["route"] in ("direct", "waypoint", "none found") for e in first["per_episode"])
    assert set(first["min_clearance"]) == {"mean", "p05", "p10", "min"} and set(first["step_time_us"]) == {"median", "p95"}
    assert [e["seed"] for e in first["per_episode"]] == [11, 12]
    plain = evaluate("NewtonPF/PlanarReachEasy-v1", "newton", episodes=1, seed=11, progress=False, lookahead=0)
    assert plain["lookahead"] == 0 and plain["plan_time_ms"] is None and plain["routes"] is None
    assert plain["per_episode"][0]["route"] is None
    timings = ("median_step_time_us", "p95_step_time_us")
    strip = lambda s: [{k: v for k, v in e.items() if k not in timings} for e in s["per_episode"]]  # noqa: E731
    assert strip(first) == strip(second)  # only the timings differ between runs


def test_eval_gives_newton_the_damping_it_is_asked_for(tmp_path: Path) -> None:
    out = tmp_path / "damped.json"
    code = main(["eval", "--env", "NewtonPF/PlanarReachEasy-v1", "--controller", "newton", "--lookahead", "0",
                 "--damping", "10", "--episodes", "1", "--seed", "11", "--json", str(out), "--quiet"])  # fmt: skip
    assert code == 0
    damped = json.loads(out.read_text())
    plain = evaluate("NewtonPF/PlanarReachEasy-v1", "newton", episodes=1, seed=11, progress=False, lookahead=0)
    assert damped["damping"] == 10.0 and plain["damping"] is None
    assert damped["per_episode"][0]["path_length"] != plain["per_episode"][0]["path_length"]
    for controller in ("gradient", "zero"):
        with pytest.raises(ValueError, match=f"damping applies to the newton method only, got it for '{controller}'"):
            evaluate("NewtonPF/PlanarReachEasy-v1", controller, episodes=1, seed=11, progress=False, damping=10.0)
    with pytest.raises(ValueError, match=r"damping must be a finite number > 0 \[m\^2\], got -1\.0"):
        evaluate("NewtonPF/PlanarReachEasy-v1", "newton", episodes=1, seed=11, progress=False, damping=-1.0)


def test_cli_eval_writes_a_comparison(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "eval.json"
    code = main(["eval", "--env", "NewtonPF/PlanarReachTest2-v1", "--controller", "newton", "zero", "--episodes", "1",
                 "--json", str(out), "--gif", str(tmp_path), "--quiet"])  # fmt: skip
    assert code == 0
    table = capsys.readouterr().out
    assert "newton" in table and "zero" in table
    assert "success [95% CI]" in table and "100.0% [20.7, 100.0]" in table  # Wilson's interval for 1 of 1
    assert "95% Wilson intervals; the widest success interval is" in table
    document = json.loads(out.read_text())
    assert [d["controller"] for d in document] == ["newton", "zero"]
    assert document[0]["lookahead"] == 16 and document[1]["lookahead"] is None
    assert document[0]["success_rate"] == 1.0 and document[1]["success_rate"] == 0.0
    gifs = sorted(tmp_path.glob("*.gif"))
    assert len(gifs) == 2 and iio.imread(gifs[0], index=0).ndim == 3


def test_env_kwargs_parsing() -> None:
    assert parse_env_kwargs(["n_obstacles=4", "difficulty=hard", "sensing_range=0.3"]) == {
        "n_obstacles": 4,
        "difficulty": "hard",
        "sensing_range": 0.3,
    }
    with pytest.raises(ValueError, match="key=value"):
        parse_env_kwargs(["n_obstacles"])


def test_recording_writes_a_gif_and_rejects_bad_paths(tmp_path: Path) -> None:
    env = gym.make("NewtonPF/PlanarReachTest2-v1", render_mode="rgb_array", render_width=96, render_height=96)
    path = record_episode(env, ControllerPolicy(env, "newton"), seed=0, path=tmp_path / "episode.gif", every=5)
    frames = iio.imread(path)
    assert frames.shape[0] > 3 and frames.shape[1:] == (96, 96, 3)
    with pytest.raises(ValueError, match=r"must end in \.gif or \.mp4"):
        write_video([frames[0]], tmp_path / "episode.avi", fps=10)
    with pytest.raises(ValueError, match="frames must not be empty"):
        write_video([], tmp_path / "episode.gif", fps=10)
    env.close()


def test_overlay_writes_the_state_and_holds_the_outcome(tmp_path: Path) -> None:
    from gym_newtonpf.overlay import annotate, outcome_of
    from gym_newtonpf.recording import episode_frames

    env = gym.make("NewtonPF/PlanarReachTest2-v1", render_mode="rgb_array", render_width=160, render_height=160)
    plain, fps = episode_frames(env, ControllerPolicy(env, "newton"), 0, every=5)
    marked, _ = episode_frames(env, ControllerPolicy(env, "newton"), 0, every=5, overlay=True, hold_s=0.5)
    assert fps == env.metadata["render_fps"] / 5
    assert len(marked) == len(plain) + round(0.5 * fps) - 1  # the last frame is held
    assert np.all(marked[-1] == marked[-2])
    corner = (slice(0, 40), slice(0, 100))
    assert np.any(marked[0][corner] != plain[0][corner])  # the text
    bottom = (slice(120, 160), slice(40, 120))
    assert np.any(marked[-1][bottom] != plain[-1][bottom]) and np.all(marked[0][bottom] == plain[0][bottom])  # the banner
    env.close()
    assert outcome_of({"collision": True, "is_success": False}, False) == "collision"
    assert outcome_of({"collision": False, "is_success": True}, False) == "success"
    assert outcome_of({"collision": False, "is_success": False}, True) == "time out"
    assert outcome_of({"collision": False, "is_success": False}, False) is None
    with pytest.raises(ValueError, match="outcome must be one of"):
        annotate(plain[0], [], outcome="crash")


def test_the_expert_can_bring_its_own_gains() -> None:
    from controllers.paper import PAPER_SETUP
    from controllers.potentials.params import PotentialParams, RepulsionParams
    from gym_newtonpf.expert import MARGIN_INFLUENCE_RADIUS, MARGIN_REPULSION_GAIN

    env = gym.make("NewtonPF/PlanarReachTest2-v1")
    paper = PAPER_SETUP.potential_params
    wide = PotentialParams(paper.attraction, RepulsionParams(1e-2, paper.obstacles.rho0, 0.15))

    def clearance(policy: ControllerPolicy) -> tuple[list[np.ndarray], float]:
        observation, _ = env.reset(seed=0)
        actions, closest = [], np.inf
        for _ in range(40):
            action, _ = policy.predict(observation)
            observation, _, terminated, truncated, info = env.step(action)
            actions.append(action)
            closest = min(closest, info["min_clearance"])
            if terminated or truncated:
                break
        return actions, closest

    named, same = (
        clearance(ControllerPolicy(env, "newton", gains="paper")),
        clearance(ControllerPolicy(env, "newton", gains=paper)),
    )
    assert all(np.array_equal(a, b) for a, b in zip(named[0], same[0], strict=True))
    margin_policy = ControllerPolicy(env, "newton")
    assert margin_policy.gains == "margin"
    assert margin_policy.potential_params.obstacles == RepulsionParams(
        MARGIN_REPULSION_GAIN, paper.obstacles.rho0, MARGIN_INFLUENCE_RADIUS
    )
    assert margin_policy.potential_params.attraction == paper.attraction
    margin = clearance(margin_policy)
    keeping = clearance(ControllerPolicy(env, "newton", gains=wide))
    assert keeping[1] > margin[1] > named[1]  # a stronger, wider barrier keeps the arm farther from the circles
    with pytest.raises(ValueError, match=r"gains must be one of \('margin', 'paper'\) or PotentialParams, got 'skim'"):
        ControllerPolicy(env, "newton", gains="skim")
    with pytest.raises(ValueError, match="gains must be one of"):
        ControllerPolicy(env, "newton", gains={"gain": 1.0})  # type: ignore[arg-type]
    env.close()


def test_each_scene_draws_its_own_waypoints_the_same_every_time() -> None:
    env = gym.make("NewtonPF/PlanarReach-v1")
    policy = ControllerPolicy(env, "newton", seed=3)
    env.reset(seed=0)
    first = env.unwrapped.field
    draw = policy.waypoint_rng(first).random(4)
    np.testing.assert_array_equal(draw, policy.waypoint_rng(first).random(4))  # the same scene, the same draws
    env.reset(seed=1)
    assert not np.array_equal(draw, policy.waypoint_rng(env.unwrapped.field).random(4))  # another scene, others
    assert not np.array_equal(draw, ControllerPolicy(env, "newton", seed=4).waypoint_rng(first).random(4))
    env.close()
