"""Training throughput on ``NewtonPF/PlanarReach-v1``, expert labels per second, and decision times.

Usage::

    python benchmarks/train_throughput.py --json OUT.json

Measures, each as the median over ``--repeats``:

* env steps per second of SB3's PPO and SAC learning with their default settings
  (``MultiInputPolicy``), with 1 environment and with 2 (``SubprocVecEnv``, one
  process per env). SAC's figure counts its gradient steps, one per env step by
  default, which dominate it; PPO's includes its epochs over each rollout;
* expert labels per second: the reactive Newton expert's action for states
  visited in one scene, one :meth:`ControllerPolicy.predict` per state;
* decision time per action, batch 1, on the CPU: a PPO policy's forward pass, the
  reactive expert, and the lookahead expert, over every action and over the first
  action of each episode, where the lookahead plans (most episodes need no
  waypoint, so planning shows in the first actions' tail, not in every action's).

Nothing is pinned: the 2-environment figures use both cores. The JSON form is::

    {"train_steps_per_s": {"ppo": {"1": float, "2": float}, "sac": {"1": float, "2": float}},
     "expert_labels_per_s": float,
     "decision_time_us": {"ppo": {"median", "p95"}, "reactive": {...}, "lookahead": {...}},
     "first_decision_time_us": {...},  # the first action of each episode: the lookahead plans there
     "machine": {...}}
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from _machine import machine
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

import gym_newtonpf  # noqa: F401  (registers the ids)
from gym_newtonpf.expert import ControllerPolicy

ENV_ID = "NewtonPF/PlanarReach-v1"


def train_rate(algorithm: str, n_envs: int, steps: int, seed: int) -> float:
    """Env steps per second of ``algorithm`` learning for ``steps`` env steps (after a short warm-up)."""
    venv = make_vec_env(ENV_ID, n_envs=n_envs, seed=seed, vec_env_cls=SubprocVecEnv if n_envs > 1 else None)
    if algorithm == "ppo":
        model: Any = PPO("MultiInputPolicy", venv, seed=seed, device="cpu")
    else:
        model = SAC("MultiInputPolicy", venv, seed=seed, device="cpu", learning_starts=100)
    model.learn(max(128, n_envs * 64))  # warm up: kernels, torch, SAC's first updates
    before = model.num_timesteps
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    elapsed = time.perf_counter() - start
    venv.close()
    # PPO learns in whole rollouts (n_steps per env), so it may take more steps than asked: count what it took.
    return (model.num_timesteps - before) / elapsed


def label_rate(count: int, seed: int) -> float:
    """Reactive expert labels per second on ``count`` states of one scene, visited by seeded random actions."""
    env = gym.make(ENV_ID)
    env.action_space.seed(seed)
    observation, _ = env.reset(seed=seed)
    states = []
    for step in range(count):
        states.append(observation)
        observation, _, terminated, truncated, _ = env.step(0.3 * env.action_space.sample())
        if terminated or truncated or step % 30 == 29:
            observation, _ = env.reset(seed=seed)  # the same scene again, from the start
    policy = ControllerPolicy(env, "newton", lookahead=0)
    policy.predict(states[0])  # warm up
    start = time.perf_counter()
    for state in states:
        policy.predict(state)
    elapsed = time.perf_counter() - start
    env.close()
    return count / elapsed


def decision_times(policy_kind: str, episodes: int, seed: int) -> tuple[list[float], list[float]]:
    """Per-action decision times [us] over ``episodes`` episodes of the policy acting in the env, and the first
    action's of each episode (which holds the lookahead's planning)."""
    env = gym.make(ENV_ID)
    if policy_kind == "ppo":
        model = PPO("MultiInputPolicy", env, seed=seed, device="cpu")  # untrained: the forward pass costs the same
        policy: Any = model
    else:
        policy = ControllerPolicy(env, "newton", lookahead=0 if policy_kind == "reactive" else 16, seed=seed)
    times, firsts = [], []
    for episode in range(episodes):
        observation, _ = env.reset(seed=seed + episode)
        first = True
        while True:
            start = time.perf_counter()
            action, _ = policy.predict(observation, deterministic=True)
            elapsed = 1e6 * (time.perf_counter() - start)
            times.append(elapsed)
            if first:
                firsts.append(elapsed)
                first = False
            observation, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
    env.close()
    return times, firsts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, required=True, help="where to write the figures")
    parser.add_argument("--ppo-steps", type=int, default=8192, help="timed PPO env steps per repeat (default: 8192)")
    parser.add_argument("--sac-steps", type=int, default=600, help="timed SAC env steps per repeat (default: 600)")
    parser.add_argument("--labels", type=int, default=2000, help="states to label per repeat (default: 2000)")
    parser.add_argument("--episodes", type=int, default=40, help="episodes per decision-time measurement (default: 40)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rates: dict[str, dict[str, list[float]]] = {"ppo": {"1": [], "2": []}, "sac": {"1": [], "2": []}}
    labels = []
    for repeat in range(args.repeats):
        for algorithm, steps in (("ppo", args.ppo_steps), ("sac", args.sac_steps)):
            for n_envs in (1, 2):
                rates[algorithm][str(n_envs)].append(train_rate(algorithm, n_envs, steps, seed=repeat))
        labels.append(label_rate(args.labels, seed=repeat))
        summary = {a: {n: round(r[-1]) for n, r in by.items()} for a, by in rates.items()}
        print(f"repeat {repeat}: train steps/s {summary}, labels/s {labels[-1]:.0f}", flush=True)
    times = {kind: decision_times(kind, args.episodes, seed=0) for kind in ("ppo", "reactive", "lookahead")}

    def spread(values: list[float]) -> dict[str, float]:
        return {"median": float(np.median(values)), "p95": float(np.percentile(values, 95))}

    document = {
        "train_steps_per_s": {a: {n: statistics.median(r) for n, r in by.items()} for a, by in rates.items()},
        "expert_labels_per_s": statistics.median(labels),
        "decision_time_us": {kind: spread(every) for kind, (every, _) in times.items()},
        "first_decision_time_us": {kind: spread(firsts) for kind, (_, firsts) in times.items()},
        "machine": machine(pinned_cpus=None),
    }
    print(json.dumps(document, indent=2))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(document, indent=2) + "\n")


if __name__ == "__main__":
    main()
