"""Do several DAgger learners, averaged, keep off the obstacles that each alone runs into? (README, imitation).

    .venv/bin/python studies/learner_ensemble.py --agents pretrained:dagger-medium runs/dagger_s1/best_model.zip \
        runs/dagger_s2/best_model.zip --slowdowns 0 5 --episodes 400 --json results/learner_ensemble.json

Drives ``--episodes`` validation scenes of ``--env`` (seeds from ``--seed``) with each agent of ``--agents`` alone,
then with their ensemble (:class:`agents.ensemble.EnsemblePolicy`) for each ``k`` of ``--slowdowns``: the
members' mean deterministic action divided by :math:`1 + k\\sigma`, :math:`\\sigma` their spread (``k = 0``: the
plain mean). Fitted learners err most where they disagree (on held-out states the members' spread ranks with
their mean's error at Spearman's rho 0.69, ``studies/imitation_fit.py --ensemble``), so the question is whether
the mean, or a mean that slows where it is unsure, crashes less in closed loop than its members. It reports each
policy's success and collision rates with their 95 % intervals (the evaluator's summary, as ``newtonpf eval``
writes it) and its timeouts.

The members must share an env and act on its joints (no wrapper). The runs in the command are the
``dagger.yml`` recipe with ``--seed 1`` and ``--seed 2`` (README, Imitation: ``newtonpf train --algo dagger
--env NewtonPF/PlanarReach-v1 --seed S --steps 1000000 --out runs/dagger_sS``), beside the shipped seed-0
learner. The default seeds (910,000 on) are validation scenes that no training run or model choice had used when
this study was written. A study, not a test: its figures depend on the episode count. The command above, with
``--slowdowns 0 2 5 10``, took 9 min on one core of the 2-core CI machine (AMD EPYC), nothing beside it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

import gym_newtonpf  # noqa: F401  (registers the envs)
from agents.ensemble import EnsemblePolicy
from agents.evaluation import format_outcomes, make_env, score_policy
from agents.loading import load_agent, read_agent_card
from agents.seeds import check_validation_scenes


def slowdown_value(text: str) -> float:
    """A slowdown ``k`` >= 0 (an ``argparse`` type).

    Raises:
        argparse.ArgumentTypeError: If ``text`` is not a finite number >= 0.
    """
    try:
        value = float(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"a slowdown is a finite number >= 0, got {text!r}") from error
    if not (np.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f"a slowdown must be a finite number >= 0, got {value}")
    return value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", nargs="+", required=True, help="two or more of PATH, ALGO:PATH or pretrained:NAME")
    parser.add_argument("--env", help="one of our ids (default: the env the first agent trained on, from its card)")
    parser.add_argument("--slowdowns", type=slowdown_value, nargs="+", default=[0.0, 5.0])
    parser.add_argument("--episodes", type=int, default=400)
    parser.add_argument("--seed", type=int, default=910_000, help="the first validation scene (default 910,000)")
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()
    try:
        check_validation_scenes(args.seed, args.episodes)
    except ValueError as error:
        parser.error(f"--seed and --episodes: {error}")
    if len(args.agents) < 2:
        parser.error(f"an ensemble needs two or more --agents, got {len(args.agents)}")
    cards = [read_agent_card(agent) for agent in args.agents]
    for agent, card in zip(args.agents, cards, strict=True):
        if card.get("env_wrapper") is not None:
            parser.error(f"{agent} acts through the wrapper {card['env_wrapper']!r}; the ensemble averages joint actions")
    kwargs = {json.dumps(card.get("env_kwargs", {}), sort_keys=True) for card in cards}
    if len(kwargs) > 1:
        parser.error(f"the agents observe differently configured envs ({sorted(kwargs)}); they cannot share one")
    env_id = args.env or cards[0].get("env_id", "NewtonPF/PlanarReach-v1")
    env = make_env(env_id, **cards[0].get("env_kwargs", {}))
    models = [load_agent(agent, env)[1] for agent in args.agents]
    members = zip(args.agents, models, strict=True)
    policies: list[tuple[str, Any]] = [(agent, EnsemblePolicy([model], 0.0)) for agent, model in members]
    policies += [(f"ensemble of {len(models)}, k {slowdown:g}", EnsemblePolicy(models, slowdown)) for slowdown in args.slowdowns]
    result: dict[str, Any] = {"agents": args.agents, "env": env_id, "first_seed": args.seed, "policies": []}
    for name, policy in policies:
        # The evaluator's own summary, so that the rates and their 95 % intervals are computed as everywhere else.
        summary = score_policy(env, env_id, name, policy, args.seed, args.episodes)
        result["policies"].append(summary)
        print(f"{name}: {format_outcomes(summary)}", flush=True)
    env.close()
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
