"""Training throughput on ``NewtonPF/PlanarReach-v1``, expert labels per second, and decision times.

Usage::

    python benchmarks/train_throughput.py --json OUT.json

Measures, each as the median over ``--repeats``:

* env steps per second of SB3's PPO and SAC learning with their default settings
  (``MultiInputPolicy``), with 1 environment and with 2 (``SubprocVecEnv``, one
  process per env). SAC's figure counts its gradient steps, one per env step by
  default, which dominate it; PPO's includes its epochs over each rollout;
* expert labels per second: the reactive Newton expert's action for states
  visited in 20 scenes, one :meth:`ControllerPolicy.predict` per state, and all
  of them in one batched :func:`~gym_newtonpf.expert.reactive_labels` call on 1
  and 2 threads;
* decision time per action, batch 1, on the CPU: a PPO policy's forward pass, the
  reactive expert, and the lookahead expert, over every action and over the first
  action of each episode, where the lookahead plans (most episodes need no
  waypoint, so planning shows in the first actions' tail, not in every action's).

Nothing is pinned: the 2-environment figures use both cores. The JSON form is::

    {"train_steps_per_s": {"ppo": {"1": float, "2": float}, "sac": {"1": float, "2": float}},
     "expert_labels_per_s": {"predict": float, "batched_1": float, "batched_2": float},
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
from gym_newtonpf.expert import ControllerPolicy, reactive_labels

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


def label_rates(count: int, seed: int) -> dict[str, float]:
    """Reactive expert labels per second for ``count`` states of 20 scenes, visited by seeded noisy actions.

    ``predict``: one :meth:`ControllerPolicy.predict` per state, as in the env; ``batched_1``
    and ``batched_2``: one :func:`~gym_newtonpf.expert.reactive_labels` call for all of them,
    on 1 and 2 threads.
    """
    env = gym.make(ENV_ID)
    env.action_space.seed(seed)
    fields, observations = [], []
    per_scene = max(1, count // 20)
    for scene in range(20):
        observation, _ = env.reset(seed=seed * 100 + scene)
        for step in range(per_scene):
            fields.append(env.unwrapped.field)
            observations.append(observation)
            observation, _, terminated, truncated, _ = env.step(0.3 * env.action_space.sample())
            if terminated or truncated or step % 30 == 29:
                observation, _ = env.reset(seed=seed * 100 + scene)  # the same scene again, from the start
    policy = ControllerPolicy(env, "newton", lookahead=0)
    states = np.array([o["observation"][:15] for o in observations], dtype=np.float64)
    max_step = env.unwrapped.max_joint_step
    reactive_labels(fields[:2], states[:2], max_step)  # warm up: kernels
    rates = {}
    elapsed = 0.0
    for scene in range(20):
        env.reset(seed=seed * 100 + scene)  # the policy reads this scene; the reset is not timed
        start = time.perf_counter()
        for observation in observations[scene * per_scene : (scene + 1) * per_scene]:
            policy.predict(observation)
        elapsed += time.perf_counter() - start
    rates["predict"] = len(states) / elapsed
    for threads in (1, 2):
        start = time.perf_counter()
        reactive_labels(fields, states, max_step, threads=threads)
        rates[f"batched_{threads}"] = len(states) / (time.perf_counter() - start)
    env.close()
    return rates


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
    parser.add_argument("--labels", type=int, default=20000, help="states to label per repeat (default: 20000)")
    parser.add_argument("--episodes", type=int, default=40, help="episodes per decision-time measurement (default: 40)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rates: dict[str, dict[str, list[float]]] = {"ppo": {"1": [], "2": []}, "sac": {"1": [], "2": []}}
    labels: list[dict[str, float]] = []
    for repeat in range(args.repeats):
        for algorithm, steps in (("ppo", args.ppo_steps), ("sac", args.sac_steps)):
            for n_envs in (1, 2):
                rates[algorithm][str(n_envs)].append(train_rate(algorithm, n_envs, steps, seed=repeat))
        labels.append(label_rates(args.labels, seed=repeat))
        summary = {a: {n: round(r[-1]) for n, r in by.items()} for a, by in rates.items()}
        label_summary = {kind: round(rate) for kind, rate in labels[-1].items()}
        print(f"repeat {repeat}: train steps/s {summary}, labels/s {label_summary}", flush=True)
    times = {kind: decision_times(kind, args.episodes, seed=0) for kind in ("ppo", "reactive", "lookahead")}

    def spread(values: list[float]) -> dict[str, float]:
        return {"median": float(np.median(values)), "p95": float(np.percentile(values, 95))}

    document = {
        "train_steps_per_s": {a: {n: statistics.median(r) for n, r in by.items()} for a, by in rates.items()},
        "expert_labels_per_s": {kind: statistics.median(r[kind] for r in labels) for kind in labels[0]},
        "decision_time_us": {kind: spread(every) for kind, (every, _) in times.items()},
        "first_decision_time_us": {kind: spread(firsts) for kind, (_, firsts) in times.items()},
        "machine": machine(pinned_cpus=None),
    }
    print(json.dumps(document, indent=2))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(document, indent=2) + "\n")


if __name__ == "__main__":
    main()
