"""Do the expert's own labels keep the damper loss's bound? (README, training agents).

    .venv/bin/python studies/damper_label_charge.py --run runs/dagger-medium --distances 0 0.005 0.01 0.015 0.02

Reads the data set an imitation run stored with ``safety_weight`` > 0 (``RUN/checkpoint/dataset.npz``: each state's
gaps, their closing rows and the expert's label), draws ``--sample`` of its pairs (seeded by ``--seed``), and for
each safety distance :math:`d_s` [m] prints the share of those pairs whose label the damper loss charges (a term
above ``1e-4``) and the mean loss of the labels, the term the fit pays at weight 1 for copying the expert exactly.
The expert's damper keeps the bound with :math:`d_s = 0`, so there only float rounding is charged; a larger
:math:`d_s` asks the learner for more clearance than its expert kept, and the loss and the labels then disagree.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import gym_newtonpf  # noqa: F401  (registers the envs)
from agents.imitation import DAMPER_LOSS_FORMS, DamperLoss, Dataset
from gym_newtonpf.expert import DAMPER_FRACTION

#: A term below this counts as float rounding of the stored labels.
CHARGE_TOLERANCE = 1e-4


def main() -> None:
    import torch

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="an imitation run's folder (newtonpf train --out)")
    parser.add_argument("--distances", type=float, nargs="+", default=[0.0, 0.005, 0.01], help="d_s values [m], >= 0")
    parser.add_argument("--form", choices=DAMPER_LOSS_FORMS, default="hinge", help="the loss's form (default: hinge)")
    parser.add_argument("--sample", type=int, default=200_000, help="pairs to draw, >= 1 (default: 200,000)")
    parser.add_argument("--seed", type=int, default=0, help="the draw's seed (default: 0)")
    args = parser.parse_args()
    if args.sample < 1:
        parser.error(f"--sample must be >= 1, got {args.sample}")
    if any(not distance >= 0.0 for distance in args.distances):
        parser.error(f"--distances must all be >= 0 [m], got {args.distances}")
    state_path = args.run / "checkpoint" / "state.json"
    if not state_path.is_file():
        parser.error(f"{args.run} holds no imitation checkpoint ({state_path} is missing)")
    state = json.loads(state_path.read_text())
    dataset = Dataset.load(args.run / "checkpoint" / "dataset.npz", state["pairs"])
    extras = dataset.extra_arrays()
    if "gaps" not in extras:
        parser.error(f"{args.run} stored no gaps: it trained with safety_weight 0")
    labels = dataset.actions
    env_id = json.loads((args.run / "config.json").read_text())["env_id"]
    env = gym.make(env_id)
    max_joint_step = env.unwrapped.max_joint_step  # type: ignore[attr-defined]
    env.close()
    index = np.random.default_rng(args.seed).choice(len(labels), min(args.sample, len(labels)), replace=False)
    actions, gaps, rows = (torch.as_tensor(array[index]) for array in (labels, extras["gaps"], extras["rows"]))
    print(f"{len(index):,} of the {len(labels):,} pairs of {args.run} ({env_id}), the {args.form} loss:")
    for distance in args.distances:
        loss = DamperLoss(extras["gaps"], extras["rows"], 1.0, DAMPER_FRACTION, max_joint_step, args.form, distance)
        excess = loss.excess(actions, gaps, rows)
        charged = float((excess.max(dim=1).values > CHARGE_TOLERANCE).double().mean())
        mean_loss = float((excess * excess).mean())
        print(f"  d_s {distance * 1000:5.1f} mm: labels charged in {100 * charged:5.2f} % of pairs, mean loss {mean_loss:.2e}")


if __name__ == "__main__":
    main()
