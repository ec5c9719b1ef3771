"""Trained SB3 agents through ``newtonpf eval``: loaded by algorithm, scored like the controllers and like SB3."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import DummyVecEnv

from agents.cli import main
from agents.evaluation import evaluate
from agents.loading import infer_algorithm, load_agent
from gym_newtonpf.expert import ControllerPolicy

ENV_ID = "NewtonPF/PlanarReachTest2-v1"


@pytest.fixture(scope="module")
def tiny_agents(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A PPO and a SAC agent after a few dozen steps: smoke-sized, but real SB3 zips."""
    folder = tmp_path_factory.mktemp("agents")
    env = gym.make(ENV_ID)
    ppo = PPO("MultiInputPolicy", env, n_steps=32, batch_size=32, n_epochs=1, policy_kwargs={"net_arch": [16]}, seed=0)
    sac = SAC(
        "MultiInputPolicy", env, learning_starts=16, batch_size=16, buffer_size=200, policy_kwargs={"net_arch": [16]}, seed=0
    )
    paths = {}
    for name, model in (("ppo", ppo), ("sac", sac)):
        model.learn(32)
        model.save(folder / f"{name}.zip")
        paths[name] = folder / f"{name}.zip"
    env.close()
    return paths


def test_the_algorithm_is_read_from_the_zip(tiny_agents: dict[str, Path], tmp_path: Path) -> None:
    assert infer_algorithm(tiny_agents["ppo"]) == "ppo" and infer_algorithm(tiny_agents["sac"]) == "sac"
    assert load_agent(f"sac:{tiny_agents['sac']}")[0] == "sac"
    (tmp_path / "not.zip").write_text("hello")
    with pytest.raises(ValueError, match="is not a stable-baselines3 model zip"):
        infer_algorithm(tmp_path / "not.zip")
    with pytest.raises(ValueError, match="is not a file"):
        load_agent(str(tmp_path / "missing.zip"))


def test_loading_an_agent_leaves_torch_one_thread(tiny_agents: dict[str, Path]) -> None:
    import torch

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        load_agent(str(tiny_agents["ppo"]))
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)


def test_eval_scores_an_agent_as_sb3_does_on_the_same_seeds(tiny_agents: dict[str, Path]) -> None:
    summary = evaluate(ENV_ID, "agent", episodes=2, seed=5, progress=False, agent=str(tiny_agents["ppo"]))
    assert summary["controller"] == f"agent:{tiny_agents['ppo']}" and summary["algorithm"] == "ppo"
    model = PPO.load(tiny_agents["ppo"], device="cpu")
    expert = evaluate(ENV_ID, "newton", episodes=2, seed=5, progress=False)
    for policy, ours in ((model, summary), (None, expert)):
        returns, lengths = [], []
        for episode in ours["per_episode"]:
            venv = DummyVecEnv([lambda: gym.make(ENV_ID)])
            venv.seed(episode["seed"])  # the next reset uses the episode's seed, as newtonpf eval's does
            scorer = ControllerPolicy(venv, "newton", seed=5) if policy is None else policy
            rewards, steps = evaluate_policy(scorer, venv, n_eval_episodes=1, return_episode_rewards=True, warn=False)  # type: ignore[arg-type]
            returns += rewards
            lengths += steps
            venv.close()
        assert [e["steps"] for e in ours["per_episode"]] == lengths
        np.testing.assert_allclose([e["episode_return"] for e in ours["per_episode"]], returns, rtol=1e-6, atol=1e-6)
        assert ours["mean_return"] == pytest.approx(np.mean(returns), abs=1e-6)


def test_cli_eval_takes_agents_beside_controllers(tiny_agents: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "eval.json"
    code = main(["eval", "--env", ENV_ID, "--controller", "zero", "--agent", str(tiny_agents["sac"]), "--episodes", "1",
                 "--json", str(out), "--quiet"])  # fmt: skip
    document = json.loads(out.read_text())
    assert code == 0 and [d["controller"] for d in document] == ["zero", f"agent:{tiny_agents['sac']}"]
    assert document[1]["algorithm"] == "sac"
    with pytest.raises(SystemExit) as exit_info:
        main(["eval", "--env", ENV_ID, "--agent", str(tmp_path / "nothing.zip"), "--quiet"])
    assert exit_info.value.code == 2


def test_score_policy_summarises_as_the_evaluator_does_and_counts_the_timeouts() -> None:
    from agents.evaluation import ZeroPolicy, format_outcomes, make_env, score_policy

    env = make_env("NewtonPF/PlanarReachEasy-v1")
    # The zero action never moves the arm: every episode runs to the step limit, neither success nor collision.
    summary = score_policy(env, "NewtonPF/PlanarReachEasy-v1", "zero", ZeroPolicy(env), 900_000, 2)
    env.close()
    reference = evaluate("NewtonPF/PlanarReachEasy-v1", "zero", 2, 900_000, progress=False)
    for key in ("success_rate", "collision_rate", "mean_steps", "mean_return"):
        assert summary[key] == reference[key], key
    assert summary["timeout_rate"] == 1.0 and summary["mean_steps"] == env.spec.max_episode_steps
    assert format_outcomes(summary).startswith("success 0.0% [") and "timeouts 100.0 %" in format_outcomes(summary)


def test_check_validation_scenes_refuses_scenes_outside_the_validation_seeds() -> None:
    from agents.seeds import VALIDATION_END, VALIDATION_SEED, check_validation_scenes

    check_validation_scenes(VALIDATION_SEED, VALIDATION_END - VALIDATION_SEED)  # all of them
    for first, episodes in ((VALIDATION_SEED - 1, 1), (VALIDATION_END - 10, 11), (2_000_000, 5), (VALIDATION_SEED, 0)):
        with pytest.raises(ValueError, match=rf"got a first seed of {first:,} and {episodes:,} episodes"):
            check_validation_scenes(first, episodes)
