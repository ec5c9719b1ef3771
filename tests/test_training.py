"""``newtonpf train``: the zoo-format configs, smoke runs of every SB3 algorithm, and resuming after a kill."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from agents.cli import main
from agents.imitation import ImitationSpec
from agents.loading import load_agent
from agents.seeds import VALIDATION_END, VALIDATION_SEED
from agents.training import INIT_RUNS, SB3_RUNS, RunSpec, resolve_run, train, train_any
from agents.zoo_config import CONFIG_DIR, apply_wrappers, read_entry, resolve, wrapper_chain
from conftest import kill_when_checkpointed
from gym_newtonpf import ENV_IDS

RANDOM_IDS = [env_id for env_id in ENV_IDS if "Test" not in env_id]

TINY = {
    "ppo": {"policy": "MultiInputPolicy", "n_timesteps": 256, "n_steps": 64, "batch_size": 64, "n_epochs": 1},
    "sac": {"policy": "MultiInputPolicy", "n_timesteps": 256, "learning_starts": 64, "buffer_size": 1000, "batch_size": 32},
    "td3": {
        "policy": "MultiInputPolicy",
        "n_timesteps": 256,
        "learning_starts": 64,
        "buffer_size": 1000,
        "batch_size": 32,
        "noise_type": "normal",
        "noise_std": 0.1,
    },
}
HER = {
    "replay_buffer_class": "HerReplayBuffer",
    "replay_buffer_kwargs": "dict(n_sampled_goal=2, goal_selection_strategy='future', copy_info_dict=True)",
}


def tiny_config(tmp_path: Path, algo: str, env_id: str) -> Path:
    algorithm = SB3_RUNS[algo][0]
    entry = {**TINY[algorithm], "policy_kwargs": "dict(net_arch=[32, 32])", **(HER if algo.endswith("_her") else {})}
    path = tmp_path / f"{algo}.yml"
    path.write_text(yaml.safe_dump({env_id: entry}))
    return path


DENSE_RANDOM_IDS = [env_id for env_id in RANDOM_IDS if "Sparse" not in env_id]


def test_every_shipped_config_resolves_and_covers_the_random_levels() -> None:
    from agents.imitation import ImitationConfig
    from agents.waypoints import WaypointConfig

    names = {path.stem for path in CONFIG_DIR.glob("*.yml")}
    # dagger_ensemble.yml is a second DAgger recipe (--algo dagger --config), the shipped ensemble's.
    assert {SB3_RUNS[algo][1] for algo in SB3_RUNS} | {"bc", "dagger", "dagger_ensemble", "waypoint"} == names
    for name in sorted(names):
        document = yaml.safe_load((CONFIG_DIR / f"{name}.yml").read_text())
        assert set(DENSE_RANDOM_IDS) <= set(document), name
        for env_id in document:
            entry = read_entry(CONFIG_DIR / f"{name}.yml", env_id)
            if name in ("bc", "dagger", "dagger_ensemble"):
                assert ImitationConfig.from_entry(entry, name.split("_")[0]).n_timesteps > 0
            elif name == "waypoint":
                assert WaypointConfig.from_entry(entry).n_scenes > 0
            else:
                hyper = resolve(entry)
                assert hyper.model_kwargs["policy"] == "MultiInputPolicy"  # the observation is a Dict
                assert hyper.n_timesteps > 0 and hyper.n_envs >= 1


def test_bad_configs_and_specs_are_refused_with_a_clear_message(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "c.yml"
    path.write_text(yaml.safe_dump({"NewtonPF/PlanarReach-v1": {"policy": "MultiInputPolicy", "n_timesteps": 10}}))
    with pytest.raises(ValueError, match="has no entry for 'NewtonPF/PlanarReachHard-v1'"):
        read_entry(path, "NewtonPF/PlanarReachHard-v1")
    with pytest.raises(ValueError, match="is not a file"):
        read_entry(tmp_path / "missing.yml", "NewtonPF/PlanarReach-v1")
    with pytest.raises(ValueError, match="normalize"):
        resolve({"policy": "MultiInputPolicy", "n_timesteps": 10, "normalize": True})
    with pytest.raises(ValueError, match="cannot evaluate policy_kwargs"):
        resolve({"policy": "MultiInputPolicy", "n_timesteps": 10, "policy_kwargs": "__import__('os')"})
    with pytest.raises(ValueError, match="schedules are written lin_"):
        resolve({"policy": "MultiInputPolicy", "n_timesteps": 10, "learning_rate": "exp_0.1"})
    with pytest.raises(ValueError, match="algo must be one of"):
        RunSpec("a2c", "NewtonPF/PlanarReach-v1", 0, tmp_path)
    with pytest.raises(ValueError, match=r"seed must be in \[0, 398\]"):
        RunSpec("ppo", "NewtonPF/PlanarReach-v1", 399, tmp_path)
    most = VALIDATION_END - VALIDATION_SEED
    too_many = rf"eval_episodes must be at most {most:,}, the validation seeds, got {most + 1:,}"
    with pytest.raises(ValueError, match=too_many):
        RunSpec("ppo", "NewtonPF/PlanarReach-v1", 0, tmp_path, eval_episodes=most + 1)
    assert RunSpec("ppo", "NewtonPF/PlanarReach-v1", 0, tmp_path, eval_episodes=most).eval_episodes == most

    # Imitation and waypoint runs validate on the same seeds, so the same bound holds there, before any work
    # (a waypoint run that got as far as making its env would run for minutes: fail at once instead).
    def no_env(*args: object) -> None:
        raise AssertionError("train_waypoints made its env before refusing its arguments")

    monkeypatch.setattr("agents.waypoints.make_training_env", no_env)
    with pytest.raises(ValueError, match=too_many):
        ImitationSpec("bc", "NewtonPF/PlanarReach-v1", 0, tmp_path, eval_episodes=most + 1)
    with pytest.raises(ValueError, match=too_many):
        train_any("waypoint", "NewtonPF/PlanarReach-v1", 0, tmp_path / "waypoint", eval_episodes=most + 1)
    with pytest.raises(ValueError, match=r"seed must be an integer >= 0, got -1"):
        train_any("waypoint", "NewtonPF/PlanarReach-v1", -1, tmp_path / "waypoint")
    assert not (tmp_path / "waypoint").exists()
    schedule = resolve({"policy": "MultiInputPolicy", "n_timesteps": 10, "learning_rate": "lin_0.001"}).model_kwargs
    assert schedule["learning_rate"](1.0) == pytest.approx(1e-3) and schedule["learning_rate"](0.5) == pytest.approx(5e-4)


SHAPING = "gym_newtonpf.discounted_shaping.DiscountedShaping"
GOAL_SCRIPT = "gym_newtonpf.end_effector_action.EndEffectorShapeTowardGoal"


def _stack(env: object) -> list[tuple[str, dict[str, object]]]:
    """The wrappers around the env, outermost first, with the attributes our wrappers keep their arguments in."""
    stack = []
    while hasattr(env, "env"):
        keys = ("gamma", "shape_modes", "toward_goal", "probability")
        stack.append((type(env).__name__, {key: getattr(env, key) for key in keys if key in vars(env)}))
        env = env.env
    return stack


@pytest.mark.parametrize(
    "spec",
    [
        GOAL_SCRIPT,
        {"gym_newtonpf.end_effector_action.EndEffectorAction": {"shape_modes": 2, "toward_goal": True}},
        [GOAL_SCRIPT, {SHAPING: {"gamma": 0.9}}],
        ["gym_newtonpf.scaled_observation.ScaledObservation", GOAL_SCRIPT],
    ],
)
def test_env_wrapper_takes_the_zoos_forms_and_builds_what_the_zoo_builds(spec: object) -> None:
    import gymnasium as gym
    from rl_zoo3.utils import get_wrapper_class

    ours = apply_wrappers(gym.make("NewtonPF/PlanarReachEasy-v1"), spec)
    zoos = get_wrapper_class({"env_wrapper": spec})(gym.make("NewtonPF/PlanarReachEasy-v1"))
    assert _stack(ours) == _stack(zoos)
    assert len(_stack(ours)) > len(wrapper_chain(spec))  # ours on top of gymnasium's own wrappers
    for env in (ours, zoos):
        env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(5):
        action = rng.uniform(-1, 1, ours.action_space.shape).astype(np.float32)
        a, b = ours.step(action), zoos.step(action)
        assert a[1] == b[1] and a[2:4] == b[2:4]
    for env in (ours, zoos):
        env.close()


def test_bad_env_wrappers_are_refused_naming_the_bad_part() -> None:
    import gymnasium as gym

    base = {"policy": "MultiInputPolicy", "n_timesteps": 10}
    with pytest.raises(ValueError, match="each wrapper is a dotted class name or a one-key mapping"):
        resolve({**base, "env_wrapper": [GOAL_SCRIPT, {SHAPING: {"gamma": 0.9}, GOAL_SCRIPT: {}}]})
    with pytest.raises(ValueError, match=r"each wrapper is a dotted class name or a one-key mapping .*got 42"):
        resolve({**base, "env_wrapper": 42})
    with pytest.raises(ValueError, match=re.escape("expected a dotted name package.module.Class, got 'ScaledObservation'")):
        resolve({**base, "env_wrapper": ["ScaledObservation"]})
    with pytest.raises(ValueError, match=re.escape(f"the keyword arguments of {SHAPING} must be a mapping of names, got None")):
        resolve({**base, "env_wrapper": [{SHAPING: None}]})  # YAML's bare "- Class:"
    with pytest.raises(ValueError, match=re.escape("expected a dotted name package.module.Class, got '.end_effector_action.X'")):
        resolve({**base, "env_wrapper": ".end_effector_action.X"})
    with pytest.raises(ValueError, match=re.escape("env_wrapper 'math.pi' is not a class that takes an env")):
        resolve({**base, "env_wrapper": "math.pi"})
    env = gym.make("NewtonPF/PlanarReachEasy-v1")
    bad_keyword = f"env_wrapper {SHAPING} cannot be called with the keyword arguments {{'gama': 0.9}}"
    with pytest.raises(ValueError, match=re.escape(bad_keyword) + r".*beside the env it takes gamma$"):
        apply_wrappers(env, {SHAPING: {"gama": 0.9}})
    with pytest.raises(ValueError, match=re.escape("cannot import 'gym_newtonpf.nowhere.Wrapper'")):
        apply_wrappers(env, "gym_newtonpf.nowhere.Wrapper")
    env.close()


def test_a_wrapper_without_its_arguments_is_refused_before_the_run_writes_anything(tmp_path: Path) -> None:
    env_id = "NewtonPF/PlanarReachEasy-v1"
    path = tmp_path / "c.yml"
    path.write_text(yaml.safe_dump({env_id: {**TINY["ppo"], "env_wrapper": [GOAL_SCRIPT, SHAPING]}}))
    with pytest.raises(ValueError, match=f"env_wrapper {re.escape(SHAPING)} cannot be called with the keyword arguments"):
        train(RunSpec("ppo_ee_goal", env_id, 0, tmp_path / "run", config=path), progress=False)
    assert not (tmp_path / "run").exists()  # so the corrected command is not refused as another run


@pytest.mark.parametrize(("learner", "shown"), [({"gamma": 0.995}, "0.995"), ({}, "0.99")])
def test_a_shaping_wrapper_at_another_discount_than_the_learners_is_refused(
    tmp_path: Path, learner: dict[str, float], shown: str
) -> None:
    env_id = "NewtonPF/PlanarReachEasy-v1"
    entry = {**TINY["ppo"], **learner, "env_wrapper": [GOAL_SCRIPT, {SHAPING: {"gamma": 0.9}}]}
    path = tmp_path / "c.yml"
    path.write_text(yaml.safe_dump({env_id: entry}))
    message = re.escape(f"DiscountedShaping's gamma 0.9 differs from the learner's gamma {shown}")
    with pytest.raises(ValueError, match=message):
        train(RunSpec("ppo_ee_goal", env_id, 0, tmp_path / "run", config=path), progress=False)
    assert not (tmp_path / "run").exists()


def test_smoke_a_run_through_a_wrapper_list_is_scored_through_the_same(tmp_path: Path) -> None:
    from agents.evaluation import evaluate
    from agents.loading import read_agent_card

    env_id = "NewtonPF/PlanarReachEasy-v1"
    wrappers = [GOAL_SCRIPT, {SHAPING: {"gamma": 0.9}}]
    entry = {**TINY["ppo"], "gamma": 0.9, "policy_kwargs": "dict(net_arch=[32, 32])", "env_wrapper": wrappers}
    path = tmp_path / "c.yml"
    path.write_text(yaml.safe_dump({env_id: entry}))
    out = tmp_path / "run"
    train(RunSpec("ppo_ee_goal", env_id, 0, out, config=path, steps=128, eval_freq=128, eval_episodes=1), progress=False)
    assert read_agent_card(str(out / "model.zip"))["env_wrapper"] == wrappers
    summary = evaluate(env_id, "agent", 1, VALIDATION_SEED, progress=False, agent=str(out / "model.zip"))
    assert summary["env_wrapper"] == wrappers and summary["episodes"] == 1


@pytest.mark.parametrize("algo", [algo for algo in SB3_RUNS if algo not in INIT_RUNS])
def test_smoke_every_sb3_algorithm_trains_saves_loads_and_predicts(tmp_path: Path, algo: str) -> None:
    env_id = "NewtonPF/PlanarReachSparse-v1" if algo.endswith("_her") else "NewtonPF/PlanarReachEasy-v1"
    out = tmp_path / "run"
    spec = RunSpec(algo, env_id, 0, out, config=tiny_config(tmp_path, algo, env_id), eval_freq=128, eval_episodes=2)
    result = train(spec, progress=False)
    metrics = json.loads((out / "metrics.json").read_text())
    assert [record["timesteps"] for record in metrics] == [128, 256]
    assert all(0.0 <= record["success_rate"] <= 1.0 and record["episodes"] == 2 for record in metrics)
    assert result["final"] == metrics[-1]
    config = json.loads((out / "config.json").read_text())
    assert config["algo"] == algo and config["validation_seed"] == VALIDATION_SEED
    assert {"stable-baselines3", "torch", "gymnasium", "pybullet", "numpy"} <= set(config["versions"])
    assert any((out / "tensorboard").rglob("events.out.tfevents.*"))
    from agents.evaluation import make_env

    env = make_env(env_id)
    name, model = load_agent(str(out / "model.zip"), env)
    assert name == SB3_RUNS[algo][0] and model.num_timesteps == 256
    observation, _ = env.reset(seed=VALIDATION_SEED)
    action, _ = model.predict(observation, deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))
    env.close()


def test_a_finished_run_is_not_trained_again_and_a_different_one_is_refused(tmp_path: Path) -> None:
    env_id = "NewtonPF/PlanarReachEasy-v1"
    config = tiny_config(tmp_path, "ppo", env_id)
    out = tmp_path / "run"
    spec = RunSpec("ppo", env_id, 0, out, config=config, steps=128, eval_freq=128, eval_episodes=1)
    first = train(spec, progress=False)
    stamp = (out / "model.zip").stat().st_mtime_ns
    assert train(spec, progress=False) == first
    assert (out / "model.zip").stat().st_mtime_ns == stamp
    with pytest.raises(ValueError, match="holds a run with other seed"):
        train(RunSpec("ppo", env_id, 1, out, config=config, steps=128, eval_freq=128, eval_episodes=1), progress=False)


def test_a_larger_budget_extends_a_finished_run_from_its_last_checkpoint(tmp_path: Path) -> None:
    env_id = "NewtonPF/PlanarReachEasy-v1"
    config = tiny_config(tmp_path, "ppo", env_id)
    out = tmp_path / "run"
    train(RunSpec("ppo", env_id, 0, out, config=config, steps=128, eval_freq=128, eval_episodes=1), progress=False)
    first = json.loads((out / "metrics.json").read_text())
    train(RunSpec("ppo", env_id, 0, out, config=config, steps=256, eval_freq=128, eval_episodes=1), progress=False)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics[: len(first)] == first and metrics[-1]["timesteps"] == 256  # went on, kept what it had
    saved = json.loads((out / "config.json").read_text())
    assert saved["steps"] == 256 and [e["from_steps"] for e in saved["extended"]] == [128]
    with pytest.raises(ValueError, match="holds a run with other steps"):
        train(RunSpec("ppo", env_id, 0, out, config=config, steps=192, eval_freq=128, eval_episodes=1), progress=False)
    with pytest.raises(ValueError, match="holds a run with other eval_freq"):
        train(RunSpec("ppo", env_id, 0, out, config=config, steps=512, eval_freq=64, eval_episodes=1), progress=False)


def test_the_cli_refuses_an_unknown_env_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--algo", "ppo", "--env", "NewtonPF/PlanarReach-v0", "--out", str(tmp_path / "x")])
    assert exit_info.value.code == 2
    error = capsys.readouterr().err.strip()
    assert "NewtonPF/PlanarReach-v0" in error and len(error.splitlines()) == 1


def test_resolve_run_fills_the_run_from_the_config(tmp_path: Path) -> None:
    hyper, document = resolve_run(RunSpec("sac_her", "NewtonPF/PlanarReachSparse-v1", 3, tmp_path))
    assert document["steps"] == hyper.n_timesteps and document["eval_freq"] == hyper.n_timesteps // 20
    assert hyper.model_kwargs["replay_buffer_kwargs"]["copy_info_dict"] is True


@pytest.mark.slow
def test_a_killed_run_resumes_and_loses_nothing_it_had_finished(tmp_path: Path) -> None:
    env_id = "NewtonPF/PlanarReachEasy-v1"
    config = tiny_config(tmp_path, "sac", env_id)
    out = tmp_path / "run"
    command = [sys.executable, "-m", "agents.cli", "train", "--algo", "sac", "--env", env_id, "--config", str(config)]
    command += ["--steps", "1200", "--eval-freq", "200", "--eval-episodes", "1", "--out", str(out), "--quiet"]
    state = out / "checkpoint" / "state.json"
    saved = kill_when_checkpointed(command, state, lambda checkpoint: checkpoint["timesteps"] >= 400, timeout_s=120)
    finished = json.loads((out / "metrics.json").read_text())[: saved["metrics"]]
    assert saved["timesteps"] < 1200 and not (out / "model.zip").exists()
    assert (out / "checkpoint" / "replay_buffer.pkl").is_file()

    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics[: len(finished)] == finished  # what had finished is kept as it was
    steps = [record["timesteps"] for record in metrics]
    assert steps == sorted(set(steps)) and steps[-1] == 1200
    assert json.loads(state.read_text())["restarts"] == 1
    _, model = load_agent(str(out / "model.zip"))
    assert model.num_timesteps == 1200


ZOO_RUNS = [(algo, SB3_RUNS[algo][0], SB3_RUNS[algo][1]) for algo in SB3_RUNS]


@pytest.mark.slow
@pytest.mark.parametrize(("algo", "algorithm", "config"), ZOO_RUNS)
def test_the_zoo_trainer_runs_on_every_shipped_rl_config(tmp_path: Path, algo: str, algorithm: str, config: str) -> None:
    env_id = "NewtonPF/PlanarReachSparse-v1" if algo.endswith("_her") else "NewtonPF/PlanarReach-v1"
    # Tiny: a few hundred steps, learning from the 100th (off-policy) or in rollouts of 64 (PPO).
    params = ["n_steps:64", "batch_size:32"] if algorithm == "ppo" else ["learning_starts:100", "batch_size:32"]
    command = [sys.executable, "-m", "rl_zoo3.train", "--algo", algorithm, "--env", env_id, "--gym-packages", "gym_newtonpf"]
    command += ["-conf", str(CONFIG_DIR / f"{config}.yml"), "-n", "300", "--eval-freq", "-1", "-f", str(tmp_path)]
    command += ["--seed", "0", "-params", *params]
    finished = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert finished.returncode == 0, finished.stderr[-2000:]
    saved = list(tmp_path.rglob(f"{env_id.replace('/', '-')}.zip"))
    assert len(saved) == 1
    from agents.training import make_training_env

    hyper = resolve(read_entry(CONFIG_DIR / f"{config}.yml", env_id))
    env = make_training_env(env_id, hyper.env_kwargs, hyper.env_wrapper, False)  # as the agent saw it
    name, model = load_agent(str(saved[0]), env)  # HER models load only with their env
    assert name == algorithm and model.num_timesteps >= 300
    env.close()


def test_smoke_ppo_from_dagger_starts_from_the_imitation_weights(tmp_path: Path) -> None:
    from agents.imitation import ImitationSpec, train_imitation
    from agents.training import Run

    env_id = "NewtonPF/PlanarReachEasy-v1"
    net = "dict(net_arch=dict(pi=[32, 32], vf=[32]), log_std_init=-2.0)"
    imitation = tmp_path / "dagger.yml"
    imitation.write_text(
        yaml.safe_dump(
            {
                env_id: {
                    "n_timesteps": 400,
                    "demo_timesteps": 200,
                    "round_timesteps": 200,
                    "epochs": 1,
                    "policy_kwargs": net,
                    "expert_lookahead": 0,
                }
            }
        )
    )
    train_imitation(ImitationSpec("dagger", env_id, 0, tmp_path / "dagger", config=imitation, eval_episodes=1), progress=False)
    init = tmp_path / "dagger" / "model.zip"
    config = tmp_path / "ppo_from_dagger.yml"
    config.write_text(yaml.safe_dump({env_id: {**TINY["ppo"], "policy_kwargs": net}}))
    spec = RunSpec("ppo_from_dagger", env_id, 0, tmp_path / "ppo", config=config, init=init, eval_freq=128, eval_episodes=1)
    from agents.evaluation import make_env

    env = make_env(env_id)
    observation, _ = env.reset(seed=VALIDATION_SEED)
    _, start = load_agent(str(init), env)
    model = Run(spec)._new_model(env)
    np.testing.assert_array_equal(
        model.predict(observation, deterministic=True)[0], start.predict(observation, deterministic=True)[0]
    )
    env.close()
    result = train(spec, progress=False)
    assert result["final"]["timesteps"] == 256
    with pytest.raises(ValueError, match=r"init .* goes with ppo_from_dagger and only then"):
        RunSpec("ppo_from_dagger", env_id, 0, tmp_path / "x", config=config)
    other = tmp_path / "other.yml"
    other.write_text(yaml.safe_dump({env_id: {**TINY["ppo"], "policy_kwargs": "dict(net_arch=[16])"}}))
    with pytest.raises(ValueError, match="has another network than the config's policy_kwargs build"):
        train(RunSpec("ppo_from_dagger", env_id, 0, tmp_path / "y", config=other, init=init, eval_freq=128), progress=False)


def test_imitation_and_waypoints_refuse_the_rl_options_by_name(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"^--safety-filter and --steps are for RL; waypoint reads n_scenes from its config$"):
        train_any("waypoint", "NewtonPF/PlanarReach-v1", 0, tmp_path / "w", steps=10, safety_filter=True)
    with pytest.raises(ValueError, match=r"^--n-envs, --eval-freq and --keep-checkpoints are for RL; bc validates every round$"):
        train_any("bc", "NewtonPF/PlanarReach-v1", 0, tmp_path / "b", n_envs=2, eval_freq=10, keep_checkpoints=True)
    assert not (tmp_path / "w").exists() and not (tmp_path / "b").exists()  # refused before anything was written
