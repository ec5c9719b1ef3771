"""How large an action error does the expert itself survive? (README, imitation).

    .venv/bin/python studies/expert_noise.py --episodes 200 --json results/expert_noise.json \
        --plot docs/images/expert_noise.png --mark 0.30

The reactive Newton expert (margin gains, the labeller of the DAgger learner)
drives ``--episodes`` validation scenes of ``--env`` (seeds from 900,000) with
independent Gaussian noise of standard deviation sigma added to every joint's
action each tick (in the [-1, 1] action units, then clipped), for each sigma of
``--sigmas``. It measures how large an action error the expert's margin
absorbs, as a yardstick for an imitation learner whose error has an RMS of
sigma on the expert's states. A yardstick, not a bound: a learner's error is not
independent noise (one trained with the damper loss errs away from closing
gaps, and collides less than noise of its size; one that errs the same way
tick after tick can collide more). ``--mark`` draws vertical lines at given
errors (e.g. the held-out RMS of ``studies/imitation_fit.py``) on the plot.

A study, not a test: it reads no test scene, and its figures depend on the
episode count. 200 episodes per sigma on medium took about 8 s per sigma on the
2-core CI machine.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import gym_newtonpf  # noqa: F401  (registers the envs)
from agents.evaluation import run_episode
from agents.seeds import VALIDATION_SEED
from agents.statistics import wilson_interval
from gym_newtonpf.expert import ControllerPolicy

DEFAULT_SIGMAS = (0.0, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4)


class NoisyExpert:
    """The expert's action plus Gaussian noise of ``sigma`` on every joint, clipped to [-1, 1].

    ``seed_episode`` draws the noise afresh for each scene, so that the same scene and sigma get the same noise
    whatever ran before.
    """

    def __init__(self, expert: ControllerPolicy, sigma: float) -> None:
        self.expert, self.sigma = expert, sigma
        self.rng = np.random.default_rng()

    def seed_episode(self, seed: int) -> None:
        self.rng = np.random.default_rng([seed, round(1e6 * self.sigma)])

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True) -> Any:
        action, _ = self.expert.predict(observation)
        noisy = np.clip(action + self.sigma * self.rng.standard_normal(action.shape), -1.0, 1.0)
        return noisy.astype(np.float32), state


def noisy_episodes(env_id: str, sigma: float, episodes: int, first_seed: int) -> dict[str, Any]:
    """The expert's figures over ``episodes`` scenes with action noise ``sigma`` (noise seeded by scene and sigma)."""
    env = gym.make(env_id)
    policy = NoisyExpert(ControllerPolicy(env, "newton", lookahead=0), sigma)
    records = []
    for seed in range(first_seed, first_seed + episodes):
        policy.seed_episode(seed)
        records.append(run_episode(env, policy, seed))
    env.close()
    successes, collisions = sum(r.success for r in records), sum(r.collision for r in records)
    clearances = [r.min_clearance for r in records]
    return {
        "sigma": sigma,
        "episodes": episodes,
        "success_rate": successes / episodes,
        "success_ci95": wilson_interval(successes, episodes),
        "collision_rate": collisions / episodes,
        "collision_ci95": wilson_interval(collisions, episodes),
        "min_clearance_p10": float(np.percentile(clearances, 10)),
        "min_clearance_median": float(np.median(clearances)),
    }


def plot(rows: list[dict[str, Any]], marks: list[float], env_id: str, path: Path) -> None:
    """Success and collision rates against sigma, with their 95 % intervals and the ``marks``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sigmas = np.array([row["sigma"] for row in rows])
    figure, axes = plt.subplots(figsize=(6.0, 3.8))
    for key, label, colour in (("success", "success", "tab:green"), ("collision", "collision", "tab:red")):
        rate = 100 * np.array([row[f"{key}_rate"] for row in rows])
        low, high = (100 * np.array([row[f"{key}_ci95"][side] for row in rows]) for side in (0, 1))
        axes.plot(sigmas, rate, "o-", color=colour, label=label)
        axes.fill_between(sigmas, low, high, color=colour, alpha=0.2)
    for mark in marks:
        axes.axvline(mark, color="grey", linestyle="--", linewidth=1)
    if marks:
        axes.text(max(marks), 92, " learner's held-out error", color="grey", fontsize=8, va="center")
    axes.axhline(2, color="tab:red", linestyle=":", linewidth=1)
    axes.text(sigmas[0], 4, "2 %", color="tab:red", fontsize=8)
    axes.set_xlabel("sigma of the Gaussian noise on every joint's action (action units)")
    axes.set_ylabel("% of episodes")
    axes.set_title(f"Reactive expert under action noise\n{env_id}, {rows[0]['episodes']} validation scenes", fontsize=9)
    axes.set_ylim(0, 100)
    axes.legend(loc="lower left", bbox_to_anchor=(0.0, 0.12))
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=100)
    plt.close(figure)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="NewtonPF/PlanarReach-v1", help="a registered id (default: medium)")
    parser.add_argument("--episodes", type=int, default=100, help="validation scenes per sigma (default 100)")
    parser.add_argument("--sigmas", type=float, nargs="+", default=list(DEFAULT_SIGMAS), help="noise levels")
    parser.add_argument("--json", type=Path, help="write the figures here")
    parser.add_argument("--plot", type=Path, help="write a PNG of the figures here")
    parser.add_argument("--mark", type=float, action="append", default=[], help="an error to mark on the plot")
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if any(not 0.0 <= sigma <= 2.0 for sigma in args.sigmas):
        parser.error(f"every sigma must lie in [0, 2] (the action range is [-1, 1]), got {args.sigmas}")
    rows = []
    for sigma in sorted(args.sigmas):
        row = noisy_episodes(args.env, sigma, args.episodes, VALIDATION_SEED)
        rows.append(row)
        print(
            f"sigma {sigma:.2f}: success {100 * row['success_rate']:5.1f} %, collisions {100 * row['collision_rate']:5.1f} %, "
            f"p10 closest approach {1000 * row['min_clearance_p10']:6.1f} mm",
            flush=True,
        )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"env": args.env, "expert": "newton, reactive, margin gains", "rows": rows}, indent=2))
    if args.plot is not None:
        plot(rows, args.mark, args.env, args.plot)


if __name__ == "__main__":
    main()
