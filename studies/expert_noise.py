r"""How large an action error does the expert itself survive? (README, imitation).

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

``--repulsion GAIN RHO1`` (repeatable) gives the expert other obstacle
repulsion: the gain :math:`k` and influence radius :math:`\rho_1` [m] of
:class:`~controllers.potentials.params.RepulsionParams`, on the env's forbidden
zone :math:`\rho_0` and attraction. Without it the expert has its margin gains
(:math:`k = 10^{-3}`, :math:`\rho_1 = 0.1` m). It asks whether an expert that
keeps a wider berth survives a larger error::

    .venv/bin/python studies/expert_noise.py --episodes 200 --sigmas 0 0.1 0.2 0.3 \
        --repulsion 1e-3 0.1 --repulsion 1e-2 0.15 --repulsion 3e-2 0.2 --repulsion 1e-1 0.3 \
        --json results/expert_noise_gains.json --plot docs/images/expert_noise_gains.png

``--method gradient`` drives with reactive gradient descent (margin gains) instead of Newton's method, and
``--damping L`` gives Newton's method the damping :math:`\bar\lambda_{max} = \bar\epsilon = L` [m^2] (its
default: 1), which turns its step towards the gradient's: the experts of ``studies/imitation_fit.py`` with the same
options and of DAgger with ``expert_method`` and ``expert_damping``::

    .venv/bin/python studies/expert_noise.py --method gradient --episodes 200 --sigmas 0 0.1 0.15 0.2 \
        --json results/expert_noise_gradient.json
    .venv/bin/python studies/expert_noise.py --damping 10 --episodes 200 --sigmas 0 0.1 0.15 0.2 \
        --json results/expert_noise_damping10.json

A study, not a test: it reads no test scene, and its figures depend on the
episode count. 200 episodes per sigma on medium took about 8 s per sigma on the
2-core CI machine, after a first minute of compilation.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import gym_newtonpf  # noqa: F401  (registers the envs)
from agents.evaluation import run_episode
from agents.imitation import LABELLING_METHODS
from agents.seeds import VALIDATION_SEED
from agents.statistics import wilson_interval
from controllers.potentials.params import PotentialParams, RepulsionParams
from gym_newtonpf.expert import ControllerPolicy, expert_potential_params, uniform_damping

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


def expert_gains(env: Any, repulsion: tuple[float, float] | None) -> PotentialParams:
    """The expert's potential: its margin gains, or the obstacle repulsion ``(gain, rho1)`` on the env's ``rho0``.

    Args:
        env: The env, for its potential (attraction and forbidden zone).
        repulsion: The expert's obstacle gain and influence radius [-, m]; ``None`` for its margin gains.

    Raises:
        ValueError: If the gain is not positive and finite, ``rho1`` is not beyond the env's ``rho0``, or (margin
            gains) the env's ``rho0`` is not below their ``rho1``; the message names the value.
    """
    env_params = env.unwrapped.potential_params
    if repulsion is None:
        return expert_potential_params("margin", env_params)
    gain, rho1 = repulsion
    return dataclasses.replace(env_params, obstacles=RepulsionParams(gain, env_params.obstacles.rho0, rho1))


def noisy_episodes(
    env_id: str,
    sigma: float,
    episodes: int,
    first_seed: int,
    repulsion: tuple[float, float] | None = None,
    method: str = "newton",
    damping: float | None = None,
) -> dict[str, Any]:
    """The expert's figures over ``episodes`` scenes with action noise ``sigma`` (noise seeded by scene and sigma).

    Args:
        env_id: A registered id.
        sigma: The noise's standard deviation on every joint's action, in action units.
        episodes: Scenes, seeded from ``first_seed`` on.
        first_seed: The first scene's seed.
        repulsion: The expert's obstacle ``(gain, rho1)`` [-, m]; ``None`` for its margin gains.
        method: The reactive controller, ``"newton"`` or ``"gradient"``.
        damping: Newton's :math:`\\bar\\lambda_{max} = \\bar\\epsilon` [m^2]; ``None`` for its default.
    """
    env = gym.make(env_id)
    gains = expert_gains(env, repulsion)
    policy = NoisyExpert(ControllerPolicy(env, method, lookahead=0, gains=gains, damping=uniform_damping(damping)), sigma)
    records = []
    for seed in range(first_seed, first_seed + episodes):
        policy.seed_episode(seed)
        records.append(run_episode(env, policy, seed))
    env.close()
    successes, collisions = sum(r.success for r in records), sum(r.collision for r in records)
    clearances = [r.min_clearance for r in records]
    return {
        "method": method,
        "damping": damping,
        "sigma": sigma,
        "repulsion_gain": gains.obstacles.gain,
        "rho1": gains.obstacles.rho1,
        "episodes": episodes,
        "success_rate": successes / episodes,
        "success_ci95": wilson_interval(successes, episodes),
        "collision_rate": collisions / episodes,
        "collision_ci95": wilson_interval(collisions, episodes),
        "min_clearance_p10": float(np.percentile(clearances, 10)),
        "min_clearance_median": float(np.median(clearances)),
    }


def plot(rows: list[dict[str, Any]], marks: list[float], env_id: str, path: Path, *, name_gains: bool = False) -> None:
    """Success and collision rates against sigma, with their 95 % intervals and the ``marks``.

    Args:
        rows: One record of :func:`noisy_episodes` per sigma, of one repulsion setting.
        marks: Errors to draw as vertical lines, in action units (e.g. a learner's held-out RMS).
        env_id: The env's id, for the title.
        path: Where to write the PNG.
        name_gains: Put the expert's repulsion gain and influence radius in the title (a ``--repulsion`` run; without
            one the expert has its margin gains, as the README's plot says).
    """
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
    gains = f", k = {rows[0]['repulsion_gain']:g}, rho1 = {rows[0]['rho1']:g} m" if name_gains else ""
    expert = "Reactive expert" if rows[0]["method"] == "newton" else f"Reactive {rows[0]['method']} expert"
    if rows[0]["damping"] is not None:
        expert += f" (damping {rows[0]['damping']:g} m^2)"
    axes.set_title(f"{expert} under action noise{gains}\n{env_id}, {rows[0]['episodes']} validation scenes", fontsize=9)
    axes.set_ylim(0, 100)
    axes.legend(loc="lower left", bbox_to_anchor=(0.0, 0.12))
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=100)
    plt.close(figure)


def plot_gains(rows: list[dict[str, Any]], env_id: str, path: Path) -> None:
    """Success (left) and collision rates (right) against sigma, one line per repulsion setting."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    settings = list(dict.fromkeys((row["repulsion_gain"], row["rho1"]) for row in rows))
    figure, axes = plt.subplots(1, 2, figsize=(9.0, 3.8), sharey=True)
    for index, (gain, rho1) in enumerate(settings):
        colour = f"C{index % 10}"
        group = [row for row in rows if (row["repulsion_gain"], row["rho1"]) == (gain, rho1)]
        sigmas = [row["sigma"] for row in group]
        for panel, key in zip(axes, ("success", "collision"), strict=True):
            panel.plot(
                sigmas, [100 * row[f"{key}_rate"] for row in group], "o-", color=colour, label=f"k = {gain:g}, rho1 = {rho1:g} m"
            )
    axes[1].axhline(2, color="tab:red", linestyle=":", linewidth=1)
    axes[1].text(rows[0]["sigma"], 4, "2 %", color="tab:red", fontsize=8)
    for panel, title in zip(axes, ("success", "collisions"), strict=True):
        panel.set_title(title, fontsize=9)
        panel.set_xlabel("sigma of the noise on every joint's action")
        panel.set_ylim(0, 100)
    axes[0].set_ylabel("% of episodes")
    axes[0].legend(fontsize=8)
    figure.suptitle(
        f"Reactive expert under action noise, by obstacle repulsion: {env_id}, {rows[0]['episodes']} validation scenes",
        fontsize=9,
    )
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
    parser.add_argument("--method", choices=LABELLING_METHODS, default="newton", help="the reactive expert (default newton)")
    parser.add_argument("--damping", type=float, help="Newton's max damping and its threshold [m^2] (default 1)")
    parser.add_argument(
        "--repulsion",
        type=float,
        nargs=2,
        action="append",
        metavar=("GAIN", "RHO1"),
        help="the expert's obstacle repulsion gain and influence radius [m] (repeatable; default: its margin gains)",
    )
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    try:
        uniform_damping(args.damping, "--damping", args.method)
    except ValueError as error:
        parser.error(str(error))
    if any(not 0.0 <= sigma <= 2.0 for sigma in args.sigmas):
        parser.error(f"every sigma must lie in [0, 2] (the action range is [-1, 1]), got {args.sigmas}")
    repulsions = list(dict.fromkeys((gain, rho1) for gain, rho1 in args.repulsion or []))
    if len(repulsions) > 1 and args.mark:
        parser.error("--mark draws on the single-setting plot; give one --repulsion at most with it")
    if repulsions:
        # Every setting is checked before the first episode, so that a bad one does not end a run half done.
        probe = gym.make(args.env)
        for gain, rho1 in repulsions:
            try:
                expert_gains(probe, (gain, rho1))
            except ValueError as error:
                parser.error(f"--repulsion {gain:g} {rho1:g}: {error}")
        probe.close()
    settings: list[tuple[float, float] | None] = list(repulsions) or [None]
    rows = []
    for repulsion, sigma in ((r, sigma) for r in settings for sigma in sorted(args.sigmas)):
        row = noisy_episodes(args.env, sigma, args.episodes, VALIDATION_SEED, repulsion, args.method, args.damping)
        rows.append(row)
        print(
            f"k {row['repulsion_gain']:g}, rho1 {row['rho1']:g} m, sigma {sigma:.2f}: "
            f"success {100 * row['success_rate']:5.1f} %, collisions {100 * row['collision_rate']:5.1f} %, "
            f"p10 closest approach {1000 * row['min_clearance_p10']:6.1f} mm",
            flush=True,
        )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        expert = f"{args.method}, reactive, " + ("margin gains" if args.repulsion is None else "obstacle repulsion per row")
        if args.damping is not None:
            expert += f", damping {args.damping:g} m^2"
        args.json.write_text(json.dumps({"env": args.env, "expert": expert, "rows": rows}, indent=2))
    if args.plot is not None and len(settings) > 1:
        plot_gains(rows, args.env, args.plot)
    elif args.plot is not None:
        plot(rows, args.mark, args.env, args.plot, name_gains=bool(repulsions))


if __name__ == "__main__":
    main()
