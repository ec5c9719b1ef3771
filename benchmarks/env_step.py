"""Environment steps per second against raw PyBullet doing the same physics.

Usage::

    python benchmarks/env_step.py --json OUT.json

Times ``NewtonPF/PlanarReach-v1`` (made with ``gym.make``, so with Gymnasium's
wrappers) under uniformly random actions, one process pinned to one CPU,
resetting whenever an episode ends (resets, including drawing and checking a
random scene, are part of the time). The floor is raw PyBullet doing what one
env step asks of it: the same arm, the same motor command, the same number of
physics substeps and the same joint-state read, with nothing else.

Each figure is the median over repeats. The JSON form is::

    {"steps_per_s": {"NewtonPF/PlanarReach-v1": float, "raw_pybullet": float},
     "overhead_ratio": float,          # raw_pybullet / env steps per second
     "reset_ms": float, "mean_episode_steps": float, "machine": {...}}

Targets (issue 3): at least 3000 env steps/s and an overhead ratio of at most 2.
"""

from __future__ import annotations

import os

for variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(variable, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
from _machine import machine  # noqa: E402

import gym_newtonpf  # noqa: E402, F401  (registers the ids)
from gym_newtonpf.simulation import BulletSim  # noqa: E402

ENV_ID = "NewtonPF/PlanarReach-v1"


def time_env(steps: int, seed: int) -> tuple[float, float, float]:
    """``(steps per second, mean reset time [ms], mean episode length)`` of random actions."""
    env = gym.make(ENV_ID)
    env.action_space.seed(seed)
    env.reset(seed=seed)
    for _ in range(50):  # warm up: compile kernels, fill the obstacle pools
        if any(env.step(env.action_space.sample())[2:4]):
            env.reset()
    actions = [env.action_space.sample() for _ in range(steps)]
    episodes, reset_time = 1, 0.0
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            before = time.perf_counter()
            env.reset()
            reset_time += time.perf_counter() - before
            episodes += 1
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed, 1e3 * reset_time / max(1, episodes - 1), steps / episodes


def time_raw(steps: int, seed: int) -> float:
    """Steps per second of raw PyBullet: motor command, physics substeps, joint read."""
    env = gym.make(ENV_ID).unwrapped
    substeps, max_step, n = env.substeps, env.max_joint_step, env.chain.n_joints
    sim = BulletSim(env.timestep)
    sim.load_arm(env.chain)
    sim.reset_joint_angles(np.zeros(n))
    env.close()
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, (steps, n))
    q = sim.get_joint_angles()
    start = time.perf_counter()
    for action in actions:
        sim.set_joint_targets(q + action * max_step)
        sim.step(substeps)
        q = sim.get_joint_angles()
    elapsed = time.perf_counter() - start
    sim.close()
    return steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, required=True, help="where to write the figures")
    parser.add_argument("--steps", type=int, default=5000, help="steps per repeat")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    env_rates, resets, lengths, raw_rates = [], [], [], []
    for repeat in range(args.repeats):
        rate, reset_ms, length = time_env(args.steps, seed=repeat)
        env_rates.append(rate)
        resets.append(reset_ms)
        lengths.append(length)
        raw_rates.append(time_raw(args.steps, seed=repeat))
        print(
            f"repeat {repeat}: env {rate:7.0f} steps/s (reset {reset_ms:.2f} ms, {length:.0f} steps/episode), "
            f"raw {raw_rates[-1]:7.0f} steps/s",
            flush=True,
        )
    env_rate, raw_rate = statistics.median(env_rates), statistics.median(raw_rates)
    document = {
        "steps_per_s": {ENV_ID: env_rate, "raw_pybullet": raw_rate},
        "overhead_ratio": raw_rate / env_rate,
        "reset_ms": statistics.median(resets),
        "mean_episode_steps": statistics.median(lengths),
        "machine": machine(pinned_cpus=1),
    }
    print(json.dumps(document, indent=2))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(document, indent=2) + "\n")


if __name__ == "__main__":
    main()
