"""How spiky are the imitation fit's gradients? (README, imitation; ``max_grad_norm`` in agents/imitation.py).

    .venv/bin/python studies/fit_gradients.py --run runs/dagger-medium --epochs 10

Resumes the fit of an imitation run from its last checkpoint (``RUN/checkpoint``: the learner, Adam's state and the
data set), with the run's own config (its damper loss included), for ``--epochs`` more passes over the data set, and
prints for each pass the gradient norms of its steps (median, p99, largest; before any clipping) and the held-out
RMS action error after it. ``--max-grad-norm G`` clips the steps to norm G, as ``max_grad_norm: G`` in the config
would. The checkpoint is read, never written. A study, not a test: a pass over the 1,000,000 pairs of a full
``dagger.yml`` run takes about 40 s on one core.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from agents.imitation import Dataset, ImitationConfig, action_rmse, fit, heldout_mask, make_damper_loss
from agents.training import make_training_env


def main() -> None:
    import torch
    from stable_baselines3 import PPO

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="a bc or dagger run's folder (newtonpf train --out)")
    parser.add_argument("--epochs", type=int, default=10, help="passes over the data set, >= 1 (default: 10)")
    parser.add_argument("--max-grad-norm", type=float, default=None, help="clip each step to this norm, > 0 (default: none)")
    parser.add_argument("--seed", type=int, default=0, help="pass k shuffles with seed SEED + k (default: 0)")
    args = parser.parse_args()
    if args.epochs < 1:
        parser.error(f"--epochs must be >= 1, got {args.epochs}")
    if args.max_grad_norm is not None and not 0.0 < args.max_grad_norm < float("inf"):
        parser.error(f"--max-grad-norm must be a finite number > 0, got {args.max_grad_norm}")
    checkpoint = args.run / "checkpoint"
    if not (checkpoint / "state.json").is_file() or not (checkpoint / "model.zip").is_file():
        parser.error(f"{args.run} holds no fitted imitation checkpoint (no {checkpoint}/state.json and model.zip)")
    run = json.loads((args.run / "config.json").read_text())
    config = ImitationConfig.from_entry(run["hyperparams"], run["algo"])
    state = json.loads((checkpoint / "state.json").read_text())

    torch.set_num_threads(1)
    env = make_training_env(run["env_id"], dict(config.env_kwargs or {}), None, False)
    model = PPO.load(checkpoint / "model.zip", env=env, device="cpu")
    optimizer = torch.optim.Adam(model.policy.parameters(), lr=config.learning_rate)
    optimizer.load_state_dict(torch.load(checkpoint / "optimizer.pt"))
    dataset = Dataset.load(checkpoint / "dataset.npz", state["pairs"])
    heldout = heldout_mask(dataset, state["demo_episodes"])  # the run's own held-out episodes
    train_obs, train_actions = dataset.arrays(~heldout)
    held_obs, held_actions = dataset.arrays(heldout)
    damper = make_damper_loss(config, dataset, ~heldout, env.unwrapped.max_joint_step)  # type: ignore[attr-defined]
    print(
        f"{args.run}: {len(train_actions):,} training pairs, {int(heldout.sum()):,} held out, "
        f"held-out RMS {action_rmse(model, held_obs, held_actions):.3f} at the checkpoint"
    )
    for epoch in range(args.epochs):
        norms: list[float] = []
        fit(
            model,
            optimizer,
            train_obs,
            train_actions,
            1,
            config.batch_size,
            args.seed + epoch,
            damper,
            args.max_grad_norm,
            norms,
        )
        median = float(np.median(norms))
        print(
            f"pass {epoch + 1}: gradient norm median {median:.3f}, p99 {np.percentile(norms, 99):.2f}, "
            f"largest {max(norms):.1f} ({max(norms) / median:.0f} x the median); "
            f"held-out RMS {action_rmse(model, held_obs, held_actions):.3f}"
        )


if __name__ == "__main__":
    main()
