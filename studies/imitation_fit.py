"""How well can a network fit the reactive expert's actions, and does what it sees matter? (README, imitation).

    .venv/bin/python studies/imitation_fit.py --pairs 150000 --epochs 40 --json results/imitation_fit.json

Collects ``--pairs`` (observation, label) pairs on medium training scenes: the reactive
Newton expert (margin gains) drives with Gaussian noise of sigma 0, 0.1 or 0.2 on its
actions (one drawn per episode, so that the states leave its own path), and labels
every state with its clean action. Then, for each observation variant (the default
keys; plus ``gap_rows``; plus the obstacle list; plus both), it fits the learner's
network (3 x 256, ReLU, Adam 1e-3, batch 256, inputs standardised) for ``--epochs``
passes, and reports the root-mean-square action error (in the [-1, 1]
action units, after clipping) on its training pairs and on the held-out tenth of the
episodes. A study, not a test: the figures depend on the budget. It took 27 minutes
on the 2-core CI machine beside three training runs.

With ``--curve`` it fits instead the ``gap_rows`` variant on 1/16, 1/8, 1/4, 1/2
and all of the training episodes, each for as many gradient steps as ``--epochs``
passes over all of them take, and reports the best held-out RMS of each: how the
error falls as the data grow. ``--data PATH`` keeps the collected pairs in an
``.npz`` (written if absent, read if present), so a second study skips the collection::

    .venv/bin/python studies/imitation_fit.py --curve --epochs 10 --data results/pairs.npz --json results/curve.json

With ``--nets WIDTHxDEPTH ...`` it fits the ``gap_rows`` variant on all of the training episodes with each of these
networks instead (the learner's is ``256x3``): does a larger network close the gap between the training and the
held-out error? ::

    .venv/bin/python studies/imitation_fit.py --nets 256x3 512x3 1024x3 --data results/pairs.npz --json results/nets.json

With ``--ensemble K`` it fits the ``gap_rows`` variant K times instead, with torch seeds ``--seed`` to ``--seed`` +
K - 1, and scores the mean of their actions on the held-out pairs: does averaging independent fits close the gap? It
also reports how the members' disagreement on a held-out pair (the RMS of their actions about their mean) ranks with
the mean's error there (Spearman's rho), which decides whether a learner could tell its own large errors apart::

    .venv/bin/python studies/imitation_fit.py --ensemble 5 --data results/pairs.npz --json results/ensemble.json

``--method gradient`` has reactive gradient descent (margin gains) drive and label instead of Newton's method, and
``--damping L`` gives Newton's method the damping :math:`\\bar\\lambda_{max} = \\bar\\epsilon = L` [m^2] (its default: 1),
with everything else the same: is a step that turns less sharply with the state easier to fit? ::

    .venv/bin/python studies/imitation_fit.py --method gradient --nets 256x3 --epochs 10 --json results/fit_gradient.json
    .venv/bin/python studies/imitation_fit.py --damping 10 --nets 256x3 --epochs 10 --json results/fit_damping10.json
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import gym_newtonpf  # noqa: F401  (registers the envs)
from agents.imitation import LABELLING_METHODS
from agents.seeds import TRAINING_SEEDS
from gym_newtonpf.expert import ControllerPolicy, uniform_damping

BASE_KEYS = ("observation", "achieved_goal", "desired_goal")
VARIANTS = {
    "default": BASE_KEYS,
    "gap_rows": (*BASE_KEYS, "gap_rows"),
    "obstacle list": (*BASE_KEYS, "obstacles"),
    "both": (*BASE_KEYS, "gap_rows", "obstacles"),
}
NOISE_LEVELS = (0.0, 0.1, 0.2)
#: The DAgger learner's hidden layers (its policy's ``pi`` network in agents/configs/dagger.yml).
LEARNER_NET = (256, 256, 256)
OBSTACLE_SLOTS = 16


def collect(
    pairs: int, seed: int, method: str = "newton", damping: float | None = None
) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """``(observations by key, labels (N, 15), episode ids (N,))`` of noisy episodes of the reactive ``method``.

    ``damping`` sets Newton's :math:`\\bar\\lambda_{max} = \\bar\\epsilon` [m^2] (``None``: its default).
    """
    env = gym.make("NewtonPF/PlanarReach-v1", gap_rows=True, obstacle_slots=OBSTACLE_SLOTS)
    expert = ControllerPolicy(env, method, lookahead=0, damping=uniform_damping(damping))
    rng = np.random.default_rng(seed)
    scene_seeds = rng.integers(*TRAINING_SEEDS, size=pairs)  # far more than needed: every episode is >= 1 step
    observations: dict[str, list[np.ndarray]] = {}
    labels: list[np.ndarray] = []
    episodes: list[int] = []
    episode = 0
    while len(labels) < pairs:
        observation, _ = env.reset(seed=int(scene_seeds[episode]))
        sigma = rng.choice(NOISE_LEVELS)
        while True:
            action, _ = expert.predict(observation)
            for key, value in observation.items():
                observations.setdefault(key, []).append(value)
            labels.append(action)
            episodes.append(episode)
            noisy = np.clip(action + sigma * rng.standard_normal(action.shape), -1.0, 1.0).astype(np.float32)
            observation, _, terminated, truncated, _ = env.step(noisy)
            if terminated or truncated:
                break
        episode += 1
    env.close()
    return {key: np.asarray(value) for key, value in observations.items()}, np.asarray(labels), np.asarray(episodes)


CURVE_FRACTIONS = (1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0)


def fit(
    inputs: np.ndarray,
    labels: np.ndarray,
    held: np.ndarray,
    epochs: int,
    seed: int,
    used: np.ndarray | None = None,
    hidden: tuple[int, ...] = LEARNER_NET,
    predictions: list[np.ndarray] | None = None,
) -> dict[str, Any]:
    """Fit a ReLU network to the labels; its RMS action errors on the training and the held-out pairs.

    It trains on the ``used`` pairs (default: every pair not ``held``) for as many gradient steps as
    ``epochs`` passes over all the unheld pairs take, so that a smaller training set gets more passes, not fewer steps.
    It scores the held-out pairs after each such pass's worth of steps, ``epochs`` times whatever the set's size, so
    that the best of them is picked from as many chances for a small set as for a large one. The inputs are
    standardised by the training pairs' own statistics.

    Args:
        inputs: The observations, flattened and stacked, shape ``(N, D)``.
        labels: The expert's actions, shape ``(N, 15)``, in the [-1, 1] action units.
        held: Which pairs are held out, shape ``(N,)``, bool.
        epochs: Passes over all the unheld pairs that the gradient steps amount to.
        seed: Seeds torch's initialisation and the batches' order.
        used: Which pairs may be trained on, shape ``(N,)``, bool (default: all).
        hidden: The hidden layers' widths (default: the DAgger learner's 3 x 256).
        predictions: If given, the final network's clipped actions on the held-out pairs, shape ``(held.sum(), 15)``,
            are appended to it.

    Returns:
        ``epochs``, ``gradient_steps``, ``training_pairs``, ``inputs`` (D), ``hidden``, and the RMS errors after
        clipping to [-1, 1]: ``train_rms``, ``heldout_rms`` (at the end) and ``best_heldout_rms`` (the best score).
    """
    import torch

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    train = np.flatnonzero(~held if used is None else used & ~held)
    test = np.flatnonzero(held)
    mean, scale = inputs[train].mean(0), inputs[train].std(0) + 1e-6
    x = torch.as_tensor(((inputs - mean) / scale).astype(np.float32))
    y = torch.as_tensor(labels.astype(np.float32))
    per_pass = -(-int((~held).sum()) // 256)  # the gradient steps of one pass over all the unheld pairs
    steps = epochs * per_pass
    layers: list[torch.nn.Module] = []
    width = inputs.shape[1]
    for size in hidden:
        layers += [torch.nn.Linear(width, size), torch.nn.ReLU()]
        width = size
    network = torch.nn.Sequential(*layers, torch.nn.Linear(width, labels.shape[1]))
    optimizer = torch.optim.Adam(network.parameters(), lr=1e-3)
    rng = np.random.default_rng(seed)

    def rms(index: np.ndarray) -> float:
        with torch.no_grad():
            return float(torch.sqrt(((torch.clamp(network(x[index]), -1.0, 1.0) - y[index]) ** 2).mean()))

    best, taken = np.inf, 0
    while taken < steps:
        order = torch.as_tensor(rng.permutation(train))
        for first in range(0, len(order), 256):
            batch = order[first : first + 256]
            loss = torch.nn.functional.mse_loss(network(x[batch]), y[batch])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            taken += 1
            if taken % per_pass == 0:
                best = min(best, rms(test))
            if taken == steps:
                break
    if predictions is not None:
        with torch.no_grad():
            predictions.append(torch.clamp(network(x[test]), -1.0, 1.0).numpy())
    return {
        "epochs": epochs,
        "gradient_steps": steps,
        "training_pairs": len(train),
        "inputs": int(inputs.shape[1]),
        "hidden": list(hidden),
        "train_rms": rms(train),
        "heldout_rms": rms(test),
        "best_heldout_rms": best,
    }


def ensemble_figures(actions: np.ndarray, labels: np.ndarray) -> dict[str, float]:
    """The RMS error of the members' mean action against the expert's, and how their disagreement ranks with it.

    Args:
        actions: The members' clipped actions on the N held-out pairs, shape ``(K, N, 15)``, in the [-1, 1] action
            units.
        labels: The expert's actions there, shape ``(N, 15)``, in the same units.

    Returns:
        ``heldout_rms``, the RMS over all pairs and joints of the mean action minus the label;
        ``spearman_disagreement_error``, the rank correlation over the N pairs between the members' disagreement
        (the RMS of their actions about their mean) and the mean's RMS error; and ``heldout_rms_agreed_half`` and
        ``heldout_rms_other_half``, the mean's RMS error on the N // 2 pairs where the members disagree least and
        on the rest.

    Raises:
        ValueError: If the shapes do not match.
    """
    from scipy.stats import spearmanr

    if actions.ndim != 3 or actions.shape[1:] != labels.shape:
        raise ValueError(f"actions must have shape (K, *labels.shape) = (K, {labels.shape}), got {actions.shape}")
    mean = actions.mean(axis=0)
    error = np.sqrt(((mean - labels) ** 2).mean(axis=1))
    disagreement = np.sqrt(((actions - mean) ** 2).mean(axis=(0, 2)))
    agreed = np.zeros(len(labels), dtype=bool)
    agreed[np.argsort(disagreement, kind="stable")[: len(labels) // 2]] = True
    return {
        "heldout_rms": float(np.sqrt(((mean - labels) ** 2).mean())),
        "spearman_disagreement_error": float(spearmanr(disagreement, error).statistic),
        "heldout_rms_agreed_half": float(np.sqrt((error[agreed] ** 2).mean())),
        "heldout_rms_other_half": float(np.sqrt((error[~agreed] ** 2).mean())),
    }


def fit_line(name: str, figures: dict[str, Any]) -> str:
    """One line of a fit's RMS errors (:func:`fit`'s figures) for the console."""
    train, heldout, best = figures["train_rms"], figures["heldout_rms"], figures["best_heldout_rms"]
    return f"{name:>14}: train {train:.3f}, held out {heldout:.3f} (best {best:.3f})"


def damping_flag(damping: float | None) -> str:
    """The ``--damping`` option that gives ``damping`` (none for Newton's default), for a message."""
    return "" if damping is None else f" --damping {damping:g}"


def network_widths(text: str) -> tuple[int, ...]:
    """``"512x3"`` -> ``(512, 512, 512)``: hidden layers of one width (an ``argparse`` type).

    Raises:
        argparse.ArgumentTypeError: If ``text`` is not WIDTHxDEPTH with a width in [1, 4096] and a depth in [1, 8].
    """
    match = re.fullmatch(r"(\d+)x(\d+)", text)
    if match is None:
        raise argparse.ArgumentTypeError(f"a network is WIDTHxDEPTH, e.g. 512x3, got {text!r}")
    size, count = int(match[1]), int(match[2])
    if not (1 <= size <= 4096 and 1 <= count <= 8):
        raise argparse.ArgumentTypeError(f"a network's width must lie in [1, 4096] and its depth in [1, 8], got {text!r}")
    return (size,) * count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=150_000, help="labelled states to collect (default 150,000)")
    parser.add_argument("--epochs", type=int, default=40, help="passes over the training pairs per variant")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", type=Path, help="write the figures here")
    parser.add_argument(
        "--method",
        choices=LABELLING_METHODS,
        default="newton",
        help="the reactive expert that drives and labels (default newton; gradient: gradient descent, margin gains)",
    )
    parser.add_argument("--damping", type=float, help="Newton's max damping and its threshold [m^2] (default 1)")
    study = parser.add_mutually_exclusive_group()
    study.add_argument("--curve", action="store_true", help="the learning curve of the gap_rows variant instead")
    study.add_argument(
        "--nets",
        type=network_widths,
        nargs="+",
        metavar="WIDTHxDEPTH",
        help="fit the gap_rows variant with each of these networks instead (e.g. 256x3 512x3 1024x3)",
    )
    study.add_argument(
        "--ensemble",
        type=int,
        metavar="K",
        help="fit the gap_rows variant K times (torch seeds --seed to --seed + K - 1) and score their mean instead",
    )
    parser.add_argument(
        "--data",
        type=Path,
        help=(
            "an .npz of the pairs: read if it exists (collected with the same --pairs, --seed, --method and --damping), "
            "else collected and written"
        ),
    )
    args = parser.parse_args()
    if args.pairs < 100 or args.epochs < 1:
        parser.error(f"--pairs must be >= 100 and --epochs >= 1, got {args.pairs} and {args.epochs}")
    try:
        uniform_damping(args.damping, "--damping", args.method)
    except ValueError as error:
        parser.error(str(error))
    if args.ensemble is not None and not 2 <= args.ensemble <= 32:
        parser.error(f"--ensemble must lie in [2, 32], got {args.ensemble}")
    if args.data is not None and args.data.exists():
        with np.load(args.data) as stored:
            # A file from another collection would give figures that the command line does not describe.
            made = [int(v) for v in stored["collection"]] if "collection" in stored.files else None
            # Files written before --method and --damping existed hold default Newton's labels.
            method = str(stored["method"]) if "method" in stored.files else "newton"
            damping = float(stored["damping"]) if "damping" in stored.files else np.nan
            stored_damping = None if np.isnan(damping) else damping
            asked = f"--pairs {args.pairs} --seed {args.seed} --method {args.method}{damping_flag(args.damping)}"
            if made != [args.pairs, args.seed] or method != args.method or stored_damping != args.damping:
                written = "an older version of this study"
                if made is not None:
                    written = f"--pairs {made[0]} --seed {made[1]} --method {method}{damping_flag(stored_damping)}"
                parser.error(f"{args.data} was collected by {written}, not {asked}")
            observations = {key[len("obs_") :]: stored[key] for key in stored.files if key.startswith("obs_")}
            labels, episodes = stored["actions"], stored["episode_ids"]
        print(f"read {len(labels)} pairs from {args.data} ({asked})")
    else:
        observations, labels, episodes = collect(args.pairs, args.seed, args.method, args.damping)
        if args.data is not None:
            args.data.parent.mkdir(parents=True, exist_ok=True)
            arrays = {"actions": labels, "episode_ids": episodes, **{f"obs_{k}": v for k, v in observations.items()}}
            arrays["collection"] = np.array([args.pairs, args.seed])
            arrays["method"] = np.array(args.method)
            arrays["damping"] = np.array(np.nan if args.damping is None else args.damping)
            np.savez(args.data, **arrays)  # type: ignore[arg-type]  # numpy types allow_pickle among the kwargs
    rng = np.random.default_rng(0)
    unique = np.unique(episodes)
    held = np.isin(episodes, rng.choice(unique, max(1, len(unique) // 10), replace=False))
    constant = float(np.sqrt(((labels[held] - labels[~held].mean(0)) ** 2).mean()))
    result: dict[str, Any] = {
        "method": args.method,
        "damping": args.damping,
        "pairs": len(labels),
        "episodes": len(unique),
        "constant_rms": constant,
        "variants": {},
    }
    print(f"{len(labels)} pairs from {len(unique)} episodes; the best constant action's held-out RMS: {constant:.3f}")

    def stacked(keys: tuple[str, ...]) -> np.ndarray:
        return np.concatenate([observations[key].reshape(len(labels), -1) for key in keys], axis=1)

    if args.curve:
        inputs = stacked(VARIANTS["gap_rows"])
        training = np.setdiff1d(unique, np.unique(episodes[held]))
        result["curve"] = []
        for fraction in CURVE_FRACTIONS:
            chosen = rng.choice(training, max(1, round(fraction * len(training))), replace=False)
            figures = fit(inputs, labels, held, args.epochs, args.seed, used=np.isin(episodes, chosen))
            figures["training_episodes"] = len(chosen)
            result["curve"].append(figures)
            pairs, best = figures["training_pairs"], figures["best_heldout_rms"]
            print(f"{len(chosen):>6} training episodes ({pairs} pairs): best held out {best:.3f}")
    elif args.nets:
        inputs = stacked(VARIANTS["gap_rows"])
        result["nets"] = []
        for hidden in args.nets:
            figures = fit(inputs, labels, held, args.epochs, args.seed, hidden=hidden)
            result["nets"].append(figures)
            print(fit_line(f"{hidden[0]} x {len(hidden)}", figures), flush=True)
    elif args.ensemble:
        inputs = stacked(VARIANTS["gap_rows"])
        actions: list[np.ndarray] = []
        result["members"] = []
        for member in range(args.ensemble):
            figures = fit(inputs, labels, held, args.epochs, args.seed + member, predictions=actions)
            result["members"].append(figures)
            print(fit_line(f"member {member}", figures), flush=True)
        result["ensemble"] = ensemble_figures(np.stack(actions), labels[held])
        figures = result["ensemble"]
        rho, agreed, other = (
            figures[key] for key in ("spearman_disagreement_error", "heldout_rms_agreed_half", "heldout_rms_other_half")
        )
        print(f"the mean of {args.ensemble}: held out {figures['heldout_rms']:.3f}; disagreement vs its error: rho {rho:.2f}")
        print(f"  where the members agree most (half of the pairs): {agreed:.3f}; on the rest: {other:.3f}")
    else:
        for name, keys in VARIANTS.items():
            figures = fit(stacked(keys), labels, held, args.epochs, args.seed)
            result["variants"][name] = figures
            print(fit_line(name, figures), flush=True)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
