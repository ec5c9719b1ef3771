"""Does an imitation learner collide because its steps are too large? (README, imitation).

    .venv/bin/python studies/learner_slowdown.py --scales 1 0.75 0.5 0.25 --episodes 200 \
        --json results/learner_slowdown.json

Drives ``--episodes`` validation scenes of ``--env`` (seeds from ``--seed``) with a trained agent
(``--agent``, default the shipped DAgger learner ``pretrained:dagger-medium``) whose every action is
multiplied by a scale ``s`` in (0, 1], for each ``s`` of ``--scales``, and reports its success and
collision rates with their 95 % intervals (the evaluator's summary, as ``newtonpf eval`` writes it) and its
timeouts (the 300-tick limit). One tick of full action turns each joint by 0.02 rad, so
``s`` < 1 is the same policy moving ``s`` times as fast. If the learner crashed because one tick's error
closes a gap before the next tick can correct it, as noise does to the expert (``studies/expert_noise.py``),
a slower learner would crash less; if it steers into the obstacles, it crashes all the same, only later.

``--env`` defaults to the env the agent trained on (its card's); an agent that acts through a wrapper
is refused. The default seeds (908,000 on) are validation scenes that no training run or model choice had
used when this study was written. A study, not a test: its figures depend on the episode count. The command
above took 7 min on one core of the 2-core CI machine (AMD EPYC), the scales one after another.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

import gym_newtonpf  # noqa: F401  (registers the envs)
from agents.evaluation import format_outcomes, make_env, score_policy
from agents.loading import load_agent, read_agent_card
from agents.seeds import check_validation_scenes


class ScaledPolicy:
    """A loaded SB3 model whose deterministic action is multiplied by ``scale``.

    Its ``predict`` has the signature the evaluator calls (:func:`agents.evaluation.run_episode`); it always acts
    deterministically, and ignores ``episode_start`` (the learners here have no memory).
    """

    def __init__(self, model: Any, scale: float) -> None:
        self.model, self.scale = model, scale

    def predict(self, observation: Any, episode_start: Any = None, deterministic: bool = True) -> tuple[np.ndarray, None]:
        action, _ = self.model.predict(observation, deterministic=True)
        return (self.scale * np.asarray(action)).astype(np.float32), None


def scale_value(text: str) -> float:
    """A scale in (0, 1] (an ``argparse`` type).

    Raises:
        argparse.ArgumentTypeError: If ``text`` is not a number in (0, 1].
    """
    try:
        value = float(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"a scale is a number in (0, 1], got {text!r}") from error
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"a scale must lie in (0, 1], got {value}")
    return value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agent", default="pretrained:dagger-medium", help="PATH, ALGO:PATH or pretrained:NAME")
    parser.add_argument("--env", help="one of our ids (default: the env the agent trained on, from its card)")
    parser.add_argument("--scales", type=scale_value, nargs="+", default=[1.0, 0.75, 0.5, 0.25])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=908_000, help="the first validation scene (default 908,000)")
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()
    try:
        check_validation_scenes(args.seed, args.episodes)
    except ValueError as error:
        parser.error(f"--seed and --episodes: {error}")
    card = read_agent_card(args.agent)
    if card.get("env_wrapper") is not None:
        # Through a wrapper (a residual on the expert, end-effector actions) a scaled action is no slower arm.
        parser.error(f"{args.agent} acts through the wrapper {card['env_wrapper']!r}; this study scales joint actions")
    env_id = args.env or card.get("env_id", "NewtonPF/PlanarReach-v1")
    env = make_env(env_id, **card.get("env_kwargs", {}))
    _, model = load_agent(args.agent, env)
    result: dict[str, Any] = {"agent": args.agent, "env": env_id, "first_seed": args.seed, "scales": []}
    for scale in args.scales:
        # The evaluator's own summary, so that the rates and their 95 % intervals are computed as everywhere else.
        summary = score_policy(env, env_id, f"{args.agent} x {scale}", ScaledPolicy(model, scale), args.seed, args.episodes)
        summary["scale"] = scale
        result["scales"].append(summary)
        print(f"scale {scale:.2f}: {format_outcomes(summary)}", flush=True)
    env.close()
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
