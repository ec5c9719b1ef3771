"""``ReverseStarts``: training starts on the way to a configuration at the goal, and ``--reverse-starts``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from test_training import tiny_config

import agents.training
import gym_newtonpf  # noqa: F401  (registers the envs)
from agents.training import RunSpec, train, train_any
from controllers.kinematics import forward_kinematics
from gym_newtonpf.reverse_starts import ReverseStarts
from gym_newtonpf.scene_sampler import goal_configuration

ENV_ID = "NewtonPF/PlanarReachEasy-v1"


def test_the_goal_configuration_reaches_the_goal_clear_of_every_obstacle() -> None:
    env = gym.make(ENV_ID)
    for seed in range(5):
        env.reset(seed=seed)
        base = env.unwrapped
        q = goal_configuration(np.random.default_rng(seed), base.chain, base.scene, base.potential_params)
        assert q is not None and q.shape == (base.chain.n_joints,)
        tip = forward_kinematics(base.chain, q).ee_position
        assert np.linalg.norm(tip - base.scene.goal) <= 0.01
        assert base.field.evaluate(q, with_gradient=False).violation is None
    env.close()


def test_probability_zero_leaves_every_episode_as_the_env_has_it() -> None:
    plain, wrapped = gym.make(ENV_ID), ReverseStarts(gym.make(ENV_ID), probability=0.0)
    first, _ = plain.reset(seed=11)
    again, info = wrapped.reset(seed=11)
    assert info["start_fraction"] == 0.0
    for _ in range(4):
        np.testing.assert_array_equal(first["observation"], again["observation"])
        np.testing.assert_array_equal(first["desired_goal"], again["desired_goal"])
        first, _ = plain.reset()
        again, _ = wrapped.reset()
    plain.close()
    wrapped.close()


def _starts(env: ReverseStarts, seed: int, resets: int) -> list[tuple[float, np.ndarray, Any]]:
    """Each reset's fraction, start and goal; every start checked clear of the forbidden zones on the way."""
    env.reset(seed=seed)
    out = []
    for _ in range(resets):
        _, info = env.reset()
        base = env.unwrapped
        assert base.field.evaluate(base.scene.start, with_gradient=False).violation is None
        out.append((info["start_fraction"], base.scene.start.copy(), base.scene))
    return out


def test_probability_one_starts_clear_between_upright_and_the_goal_and_a_seed_repeats_them() -> None:
    env = ReverseStarts(gym.make(ENV_ID), probability=1.0)
    starts = _starts(env, 3, 12)
    moved = [(fraction, start) for fraction, start, _ in starts if fraction > 0.0]
    assert len(moved) >= 6  # a start falls back to upright only where it would sit in a forbidden zone
    for fraction, start in moved:
        assert 0.0 < fraction < 1.0 and np.abs(start).max() > 0.0
        limits = env.unwrapped.chain.joint_limits
        assert np.all((start >= limits[:, 0]) & (start <= limits[:, 1]))
    for (fraction, start, _), (now_fraction, now_start, _) in zip(starts, _starts(env, 3, 12), strict=True):
        assert fraction == now_fraction
        np.testing.assert_array_equal(start, now_start)
    # The starts come from the wrapper's own draws: the scenes are the env's, seed for seed.
    plain = gym.make(ENV_ID)
    plain.reset(seed=3)
    for _, _, scene in starts:
        plain.reset()
        np.testing.assert_array_equal(plain.unwrapped.scene.goal, scene.goal)
        for mine, theirs in zip(plain.unwrapped.scene.obstacles, scene.obstacles, strict=True):
            np.testing.assert_array_equal(mine.center, theirs.center)
            assert mine.radius == theirs.radius
    plain.close()
    env.close()


def test_the_episode_runs_from_the_start_it_reports() -> None:
    env = ReverseStarts(gym.make(ENV_ID), probability=1.0)
    env.reset(seed=5)
    for _ in range(6):
        observation, info = env.reset()
        if info["start_fraction"] > 0.0:
            break
    else:
        pytest.fail("no start on the way in six resets")
    base = env.unwrapped
    n = base.chain.n_joints
    np.testing.assert_allclose(observation["observation"][:n], base.scene.start, atol=1e-6)
    assert base.field.evaluate(base.scene.start, with_gradient=False).violation is None
    env.close()


def test_a_callers_start_is_left_alone() -> None:
    env = ReverseStarts(gym.make(ENV_ID), probability=1.0)
    env.reset(seed=0)
    scene = env.unwrapped.scene
    start = np.full(scene.start.shape, 0.01)
    _, info = env.reset(options={"scene": scene, "start": start})
    assert info["start_fraction"] == 0.0
    np.testing.assert_array_equal(env.unwrapped.scene.start, start)
    env.close()


def test_a_numpy_probability_is_a_number() -> None:
    env = ReverseStarts(gym.make(ENV_ID), probability=np.float32(0.25))
    assert env.probability == 0.25
    env.close()


@pytest.mark.parametrize("probability", [-0.1, 1.5, float("nan"), "half", True])
def test_bad_probabilities_are_refused_by_value(probability: Any) -> None:
    env = gym.make(ENV_ID)
    with pytest.raises(ValueError, match=r"probability must be a number in \[0, 1\], got"):
        ReverseStarts(env, probability=probability)
    env.close()
    with pytest.raises(TypeError, match="ReverseStarts wraps a gym_newtonpf ReachEnv"):
        ReverseStarts(gym.make("Pendulum-v1"))


def test_training_applies_it_to_the_training_envs_only_and_records_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    made: list[ReverseStarts] = []

    class Counted(ReverseStarts):
        def __init__(self, env: gym.Env[Any, Any], probability: float = 0.5) -> None:
            super().__init__(env, probability)
            made.append(self)

    monkeypatch.setattr(agents.training, "ReverseStarts", Counted)
    config = tiny_config(tmp_path, "ppo", ENV_ID)
    out = tmp_path / "run"
    spec = RunSpec("ppo", ENV_ID, 0, out, config=config, steps=128, n_envs=2, eval_freq=128, eval_episodes=2, reverse_starts=0.5)
    train(spec, progress=False)
    assert len(made) == 2 and all(env.probability == 0.5 for env in made)  # the two training envs; validation has none
    assert json.loads((out / "config.json").read_text())["reverse_starts"] == 0.5
    with pytest.raises(ValueError, match="holds a run with other reverse_starts"):
        train(RunSpec("ppo", ENV_ID, 0, out, config=config, steps=128, n_envs=2, eval_freq=128, eval_episodes=2), progress=False)
    with pytest.raises(ValueError, match=r"reverse_starts must be a share in \[0, 1\], got 2"):
        RunSpec("ppo", ENV_ID, 0, out, reverse_starts=2)
    with pytest.raises(ValueError, match="--reverse-starts is for RL; bc validates every round"):
        train_any("bc", ENV_ID, 0, tmp_path / "bc", reverse_starts=0.5)


def test_the_filter_penalty_goes_to_the_training_envs_only_and_is_recorded(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import agents.evaluation
    from gym_newtonpf.safety_filter import SafetyFilter

    made: list[SafetyFilter] = []

    class Counted(SafetyFilter):
        def __init__(self, env: gym.Env[Any, Any], **kwargs: Any) -> None:
            super().__init__(env, **kwargs)
            made.append(self)

    monkeypatch.setattr(agents.evaluation, "SafetyFilter", Counted)
    config = tiny_config(tmp_path, "ppo", ENV_ID)
    out = tmp_path / "run"
    options = {"config": config, "steps": 128, "n_envs": 2, "eval_freq": 128, "eval_episodes": 2, "safety_filter": True}
    train(RunSpec("ppo", ENV_ID, 0, out, filter_penalty=0.002, **options), progress=False)
    # The probe that checks its bound and the two training envs pay it; the validation env, made last, does not.
    assert [env.intervention_penalty for env in made] == [0.002, 0.002, 0.002, 0.0]
    assert json.loads((out / "config.json").read_text())["filter_penalty"] == 0.002
    with pytest.raises(ValueError, match="holds a run with other filter_penalty"):
        train(RunSpec("ppo", ENV_ID, 0, out, **options), progress=False)
    with pytest.raises(ValueError, match=r"filter_penalty 0\.002 needs safety_filter"):
        RunSpec("ppo", ENV_ID, 0, out, filter_penalty=0.002)
    with pytest.raises(ValueError, match=r"filter_penalty must be >= 0, got -1"):
        RunSpec("ppo", ENV_ID, 0, out, safety_filter=True, filter_penalty=-1)
    with pytest.raises(ValueError, match="--filter-penalty is for RL; dagger validates every round"):
        train_any("dagger", ENV_ID, 0, tmp_path / "dagger", filter_penalty=0.002)


def test_a_refused_filter_penalty_leaves_no_run_behind_and_the_command_line_passes_it_on(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from agents.cli import main
    from agents.evaluation import wrap_env

    out = tmp_path / "run"
    spec = RunSpec("ppo", ENV_ID, 0, out, config=tiny_config(tmp_path, "ppo", ENV_ID), safety_filter=True, filter_penalty=0.003)
    with pytest.raises(ValueError, match=r"^--filter-penalty 0\.003: intervention_penalty must be < 0\.8 / 300 steps"):
        train(spec, progress=False)
    assert not out.exists()  # so the corrected command starts afresh rather than being refused
    with pytest.raises(ValueError, match=r"intervention_penalty 0\.002 needs the safety filter"):
        wrap_env(gym.make(ENV_ID), None, False, 0.002)
    given: dict[str, Any] = {}
    monkeypatch.setattr(agents.training, "train_any", lambda *args, **kwargs: given.update(kwargs) or {})
    argv = ["train", "--algo", "ppo", "--env", ENV_ID, "--out", str(out), "--safety-filter", "--filter-penalty", "0.002"]
    assert main(argv) == 0
    assert given["filter_penalty"] == 0.002 and given["safety_filter"] == "scale"  # the mode; RunSpec stores it as True
