"""``newtonpf expert-sweep``: the Newton expert's success against its clearance, over its repulsion gains.

At the paper's gains (:math:`k_{rep} = 10^{-5}`, :math:`\\rho_1 = 0.1` m) the expert
passes obstacles a few millimetres outside their forbidden zones: fine for a
controller, fatal for a learner that imitates it, whose small errors then become
collisions. A stronger or wider barrier keeps the arm farther away but leaves it
in local minima more often. This sweep measures that trade-off.

**Cells.** Every combination of :data:`REPULSION_GAINS` and :data:`INFLUENCE_RADII`
(the forbidden zone :math:`\\rho_0` stays the env's), for the lookahead and the
reactive expert, on each random level, is one cell: ``episodes`` episodes on the
validation scenes (seeds from :data:`agents.seeds.VALIDATION_SEED`, disjoint from
the test and design seeds; :mod:`agents.seeds` lists the ranges).
Each finished cell is written to ``OUT/cells/<key>_n<episodes>_s<seed>.json`` at once
(atomically), and a rerun with the same episodes and seed skips it, so an
interrupted sweep loses nothing it had finished.

**Outputs** in ``OUT``: ``sweep.json`` (every cell), ``sweep.md`` (a table per
level and mode, the Pareto front marked) and ``front.png`` (success against the
10th percentile of the episode-minimum clearance, one panel per level).

**The front.** A cell is on the front when no other cell of its level and mode
has both a higher success rate and a higher p10 clearance.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from agents.seeds import VALIDATION_SEED
from agents.training import _write_json
from controllers.paper import PAPER_SETUP
from controllers.potentials.params import PotentialParams, RepulsionParams

#: Obstacle repulsion gains :math:`k_{rep}` [potential units x m]; the paper's is 1e-5.
REPULSION_GAINS = (1e-5, 1e-4, 1e-3, 1e-2)
#: Influence radii :math:`\rho_1` [m]; the paper's setup uses 0.1.
INFLUENCE_RADII = (0.10, 0.15, 0.20)
#: The random levels.
SWEEP_ENVS = ("NewtonPF/PlanarReachEasy-v1", "NewtonPF/PlanarReach-v1", "NewtonPF/PlanarReachHard-v1")


@dataclass(frozen=True)
class SweepCell:
    """One point of the sweep on one level.

    Attributes:
        env_id: A random level.
        lookahead: 16 (the lookahead expert) or 0 (reactive).
        repulsion_gain: :math:`k_{rep}`.
        rho1: :math:`\\rho_1` [m].
    """

    env_id: str
    lookahead: int
    repulsion_gain: float
    rho1: float

    @property
    def key(self) -> str:
        """A file-name-safe identifier."""
        name = self.env_id.split("/")[-1]
        return f"{name}_la{self.lookahead}_k{self.repulsion_gain:g}_r{self.rho1:g}"

    def potential_params(self) -> PotentialParams:
        """The paper's attraction with this cell's obstacle repulsion (the env's :math:`\\rho_0`)."""
        paper = PAPER_SETUP.potential_params
        return PotentialParams(paper.attraction, RepulsionParams(self.repulsion_gain, paper.obstacles.rho0, self.rho1))


def sweep_cells(envs: Sequence[str] = SWEEP_ENVS, lookaheads: Sequence[int] = (16, 0)) -> list[SweepCell]:
    """Every cell of the grid, in a fixed order."""
    grid = itertools.product(envs, lookaheads, REPULSION_GAINS, INFLUENCE_RADII)
    return [SweepCell(env, la, gain, rho1) for env, la, gain, rho1 in grid]


def run_cell(cell: SweepCell, episodes: int, seed: int) -> dict[str, Any]:
    """Evaluate Newton on one cell; the summary of :func:`agents.evaluation.evaluate` without the per-episode list."""
    from agents.evaluation import evaluate

    summary = evaluate(
        cell.env_id,
        "newton",
        episodes,
        seed,
        progress=False,
        lookahead=cell.lookahead,
        gains=cell.potential_params(),
    )
    summary.pop("per_episode")
    return {"cell": cell.__dict__, **summary}


def run_sweep(
    out: Path,
    cells: Sequence[SweepCell],
    episodes: int = 100,
    seed: int = VALIDATION_SEED,
    workers: int = 1,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Run every cell not yet in ``out/cells`` (``workers`` processes), then return all the cells' results in order."""
    folder = out / "cells"
    folder.mkdir(parents=True, exist_ok=True)

    def path(cell: SweepCell) -> Path:
        # The sample size and seeds are part of the name: a rerun with others never mixes in these cells.
        return folder / f"{cell.key}_n{episodes}_s{seed}.json"

    todo = [cell for cell in cells if not path(cell).exists()]
    with tqdm(total=len(cells), initial=len(cells) - len(todo), desc="expert sweep", unit="cell", disable=not progress) as bar:
        if workers == 1:
            for cell in todo:
                _write_json(path(cell), run_cell(cell, episodes, seed))
                bar.update(1)
        else:
            with ProcessPoolExecutor(workers) as pool:
                futures = {pool.submit(run_cell, cell, episodes, seed): cell for cell in todo}
                for future in as_completed(futures):
                    _write_json(path(futures[future]), future.result())
                    bar.set_postfix_str(futures[future].key)
                    bar.update(1)
    return [json.loads(path(cell).read_text()) for cell in cells]


def on_front(results: Sequence[dict[str, Any]]) -> list[bool]:
    """Per result, whether no other result of its level and mode beats it on both success and p10 clearance."""

    def group(r: dict[str, Any]) -> tuple[str, int]:
        return r["cell"]["env_id"], r["cell"]["lookahead"]

    def score(r: dict[str, Any]) -> tuple[float, float]:
        return r["success_rate"], r["min_clearance"]["p10"]

    flags = []
    for r in results:
        s, c = score(r)
        beaten = any(group(o) == group(r) and score(o)[0] >= s and score(o)[1] >= c and score(o) != (s, c) for o in results)
        flags.append(not beaten)
    return flags


def format_markdown(results: Sequence[dict[str, Any]]) -> str:
    """One table per level and mode: gains, success [95 % CI], collisions, p10 and mean clearance, front."""
    from agents.evaluation import format_rate

    flags = on_front(results)
    lines = []
    keys = sorted({(r["cell"]["env_id"], r["cell"]["lookahead"]) for r in results}, key=lambda k: (k[0], -k[1]))
    for env_id, lookahead in keys:
        mode = f"lookahead {lookahead}" if lookahead else "reactive"
        lines += [
            f"### {env_id}, {mode}",
            "",
            "| k_rep | rho1 [m] | success [95% CI] | collisions | p10 clearance [mm] | mean clearance [mm] | front |",
            "|---|---|---|---|---|---|---|",
        ]
        for r, front in zip(results, flags, strict=True):
            if (r["cell"]["env_id"], r["cell"]["lookahead"]) != (env_id, lookahead):
                continue
            clearance, success = r["min_clearance"], format_rate(r["success_rate"], r["success_ci95"])
            lines.append(
                f"| {r['cell']['repulsion_gain']:g} | {r['cell']['rho1']:g} | {success} "
                f"| {100 * r['collision_rate']:.1f}% | {1000 * clearance['p10']:.1f} | "
                f"{1000 * clearance['mean']:.1f} | {'yes' if front else ''} |"
            )
        lines.append("")
    return "\n".join(lines)


def plot_front(results: Sequence[dict[str, Any]], path: Path, safety_margin: float = 0.02) -> Path:
    """Success against p10 clearance, one panel per level, lookahead and reactive; the fronts joined by lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    flags = on_front(results)
    envs = sorted({r["cell"]["env_id"] for r in results})
    fig, axes = plt.subplots(1, len(envs), figsize=(4.2 * len(envs), 3.6), squeeze=False, sharey=True)
    for ax, env_id in zip(axes[0], envs, strict=True):
        for lookahead, color in ((16, "tab:blue"), (0, "tab:orange")):
            mine = [
                (r, f)
                for r, f in zip(results, flags, strict=True)
                if r["cell"]["env_id"] == env_id and r["cell"]["lookahead"] == lookahead
            ]
            if not mine:
                continue
            x = [1000 * r["min_clearance"]["p10"] for r, _ in mine]
            y = [100 * r["success_rate"] for r, _ in mine]
            ax.scatter(x, y, color=color, s=14, alpha=0.6, label="lookahead" if lookahead else "reactive")
            front = sorted((1000 * r["min_clearance"]["p10"], 100 * r["success_rate"]) for r, f in mine if f)
            ax.plot(*zip(*front, strict=True), color=color, lw=1.2)
            for r, _ in mine:
                if r["cell"]["repulsion_gain"] == 1e-5 and r["cell"]["rho1"] == 0.1:
                    ax.annotate("paper", (1000 * r["min_clearance"]["p10"], 100 * r["success_rate"]), fontsize=7, color=color)
        ax.axvline(1000 * safety_margin, color="0.4", ls=":", lw=0.9)
        ax.set_title(env_id.split("/")[-1], fontsize=9)
        ax.set_xlabel("p10 episode-min clearance [mm]")
    axes[0, 0].set_ylabel("success [%]")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_outputs(out: Path, results: Iterable[dict[str, Any]]) -> dict[str, Path]:
    """``sweep.json``, ``sweep.md`` and ``front.png`` in ``out``."""
    results = list(results)
    paths = {"json": out / "sweep.json", "markdown": out / "sweep.md", "plot": out / "front.png"}
    _write_json(paths["json"], {"cells": results, "front": on_front(results)})
    paths["markdown"].write_text(format_markdown(results))
    plot_front(results, paths["plot"])
    return paths
