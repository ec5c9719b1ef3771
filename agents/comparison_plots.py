"""The pictures of a comparison (PNG, and a GIF of the expert beside the best agent).

* ``success_vs_clearance.png``: per env, success against the 10th percentile of the
  episode-minimum clearance, one point per method with both 95 % intervals; with
  an expert-sweep result (``newtonpf expert-sweep``'s ``sweep.json``), the Newton
  expert's gain sweep on that level drawn as its front. The trade-off this benchmark is about.
* ``learning_curves.png``: per env, validation success and p10 clearance of the trained
  cells against env steps, the mean over seeds and the band between the lowest and
  the highest seed; each controller's test figure as a horizontal line.
* ``clearances.png``: the distribution of the episode-minimum clearance per method.
* ``success_by_level.png``: success per difficulty level, per method, with its interval.
* ``side_by_side.gif``: the Newton expert (left: the reactive one, whose local minima
  an agent may avoid, or the lookahead one if only it was compared) and the best learned
  agent (right) on the same scene of the hardest level compared: the first test scene
  where the agent succeeds and the expert does not, or else the first one.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: Levels in the order the plots show them.
LEVELS = ("NewtonPF/PlanarReachEasy-v1", "NewtonPF/PlanarReach-v1", "NewtonPF/PlanarReachHard-v1")


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _legend(fig: Any, axes: Any) -> None:
    """One legend for the figure, right of the panels, with every label of every panel once."""
    seen: dict[str, Any] = {}
    for ax in np.ravel(axes):
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(label, handle)
    if seen:
        fig.legend(seen.values(), seen.keys(), fontsize=7, loc="outside right center")


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=110, bbox_inches="tight")
    _pyplot().close(fig)
    return path


def _label(row: dict[str, Any]) -> str:
    return row["method"] + {False: "", True: " + filter", "project": " + projecting filter"}[row["safety_filter"]]


def _colours(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    plt = _pyplot()
    labels = list(dict.fromkeys(_label(r) for r in rows))
    # tab20's even entries are tab10's colours, its odd ones their lighter twins: the first ten methods get tab10 and
    # the next ten its twins, so that a comparison of every shipped agent and controller (more than ten methods)
    # still gives each its own colour.
    cycle = plt.get_cmap("tab20")
    order = [*range(0, 20, 2), *range(1, 20, 2)]
    return {label: cycle(order[i % 20]) for i, label in enumerate(labels)}


def _envs(rows: Sequence[dict[str, Any]]) -> list[str]:
    envs = list(dict.fromkeys(r["env_id"] for r in rows))
    return sorted(envs, key=lambda e: LEVELS.index(e) if e in LEVELS else len(LEVELS))


def plot_success_vs_clearance(rows: Sequence[dict[str, Any]], path: Path, sweep: dict[str, Any] | None = None) -> Path:
    """Success [%] against p10 episode-minimum clearance [mm], one panel per env."""
    from agents.expert_sweep import on_front

    plt = _pyplot()
    envs, colours = _envs(rows), _colours(rows)
    fig, axes = plt.subplots(1, len(envs), figsize=(4.6 * len(envs), 4.0), squeeze=False, layout="constrained")
    for ax, env_id in zip(axes[0], envs, strict=True):
        if sweep is not None:
            cells = sweep["cells"]
            flags = on_front(cells)
            for lookahead, style in ((16, "-"), (0, "--")):
                front = sorted(
                    (1000 * c["min_clearance"]["p10"], 100 * c["success_rate"])
                    for c, f in zip(cells, flags, strict=True)
                    if f and c["cell"]["env_id"] == env_id and c["cell"]["lookahead"] == lookahead
                )
                if front:
                    name = "lookahead" if lookahead else "reactive"
                    ax.plot(
                        *zip(*front, strict=True),
                        style,
                        color="0.6",
                        lw=1.0,
                        label=f"Newton gain sweep, {name} (validation scenes)",
                    )
        for row in rows:
            if row["env_id"] != env_id:
                continue
            success, clearance = row["figures"]["success"], row["figures"]["min_clearance_p10"]
            if success is None or clearance is None:
                continue
            x, y = 1000 * clearance["mean"], 100 * success["mean"]
            xerr = [[x - 1000 * clearance["ci95"][0]], [1000 * clearance["ci95"][1] - x]]
            yerr = [[y - 100 * success["ci95"][0]], [100 * success["ci95"][1] - y]]
            label = _label(row)
            marker = "s" if row["kind"] == "controller" else "o"
            ax.errorbar(x, y, xerr=xerr, yerr=yerr, fmt=marker, color=colours[label], ms=5, capsize=2, label=label)
        ax.axvline(20.0, color="0.4", ls=":", lw=0.9)  # the env's default safety margin, 2 cm
        ax.set_title(env_id.split("/")[-1], fontsize=9)
        ax.set_xlabel("p10 episode-min clearance [mm]")
        ax.set_ylim(-3, 103)
    axes[0, 0].set_ylabel("success [%]")
    _legend(fig, axes)
    return _save(fig, path)


def plot_learning_curves(documents: Sequence[dict[str, Any]], rows: Sequence[dict[str, Any]], path: Path) -> Path | None:
    """Validation success and p10 clearance against env steps per trained method; ``None`` without trained cells."""
    from agents.comparison_report import key_of_row, row_key

    # Runs measured in env steps: a waypoint run's one record counts training scenes instead.
    trained = [
        d
        for d in documents
        if d["status"] == "done"
        and d.get("training")
        and d["training"]["metrics"]
        and all("timesteps" in m for m in d["training"]["metrics"])
    ]
    if not trained:
        return None
    plt = _pyplot()
    envs, colours = _envs(rows), _colours(rows)
    fig, axes = plt.subplots(2, len(envs), figsize=(4.6 * len(envs), 6.4), squeeze=False, sharex="col", layout="constrained")
    for column, env_id in enumerate(envs):
        top, bottom = axes[0, column], axes[1, column]
        for row in rows:
            if row["env_id"] != env_id:
                continue
            label = _label(row)
            if row["kind"] == "controller":
                for ax, name, scale in ((top, "success", 100), (bottom, "min_clearance_p10", 1000)):
                    if row["figures"][name] is not None:
                        ax.axhline(scale * row["figures"][name]["mean"], color=colours[label], ls=":", lw=1, label=label)
                continue
            runs = [d for d in trained if row_key(d) == key_of_row(row)]
            if not runs:
                continue
            length = min(len(d["training"]["metrics"]) for d in runs)
            steps = np.array([m["timesteps"] for m in runs[0]["training"]["metrics"][:length]])
            for ax, key, scale in ((top, "success_rate", 100), (bottom, "min_clearance_p10", 1000)):
                curves = np.array(
                    [[np.nan if m[key] is None else scale * m[key] for m in d["training"]["metrics"][:length]] for d in runs]
                )
                # Markers: a run validated once (BC) is a single point, which a line alone would not show.
                mean = np.nanmean(curves, axis=0)
                ax.plot(steps, mean, color=colours[label], marker="o", ms=3, label=f"{label} ({len(runs)} seeds)")
                if len(runs) > 1:
                    ax.fill_between(steps, np.nanmin(curves, axis=0), np.nanmax(curves, axis=0), color=colours[label], alpha=0.2)
        top.set_title(env_id.split("/")[-1], fontsize=9)
        bottom.set_xlabel("env steps")
    axes[0, 0].set_ylabel("validation success [%]")
    axes[1, 0].set_ylabel("p10 episode-min clearance [mm]")
    _legend(fig, axes)
    return _save(fig, path)


def plot_clearances(documents: Sequence[dict[str, Any]], rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """Box plots of the episode-minimum clearance [mm] per method, one panel per env."""
    from agents.comparison_report import key_of_row, row_key

    plt = _pyplot()
    envs = _envs(rows)
    fig, axes = plt.subplots(1, len(envs), figsize=(4.6 * len(envs), 4.0), squeeze=False, layout="constrained")
    for ax, env_id in zip(axes[0], envs, strict=True):
        labels, data = [], []
        for row in rows:
            if row["env_id"] != env_id:
                continue
            key = key_of_row(row)
            values = [
                1000 * e["min_clearance"]
                for d in documents
                if d["status"] == "done" and row_key(d) == key
                for e in d["summary"]["per_episode"]
                if e["min_clearance"] is not None
            ]
            if values:
                labels.append(_label(row))
                data.append(values)
        if data:
            # Matplotlib 3.10 renamed vert=False to orientation="horizontal" (and 3.11 warns on the old name).
            import inspect

            sideways = (
                {"orientation": "horizontal"} if "orientation" in inspect.signature(ax.boxplot).parameters else {"vert": False}
            )
            ax.boxplot(data, whis=(5, 95), showfliers=False, **sideways)
            ax.set_yticks(range(1, len(labels) + 1), labels, fontsize=7)
        ax.axvline(0.0, color="tab:red", lw=0.8)
        ax.set_title(env_id.split("/")[-1], fontsize=9)
        ax.set_xlabel("episode-min clearance [mm] (whiskers p5-p95)")
    return _save(fig, path)


def plot_success_by_level(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """Grouped bars: success [%] per level, one bar per method, with its 95 % interval."""
    plt = _pyplot()
    envs, colours = _envs(rows), _colours(rows)
    labels = list(colours)
    width = 0.8 / max(1, len(labels))
    fig, ax = plt.subplots(figsize=(max(5.0, 1.6 * len(envs) + 0.25 * len(labels)), 3.8), layout="constrained")
    for index, label in enumerate(labels):
        for position, env_id in enumerate(envs):
            row = next((r for r in rows if r["env_id"] == env_id and _label(r) == label), None)
            if row is None or row["figures"]["success"] is None:
                continue
            success = row["figures"]["success"]
            y = 100 * success["mean"]
            err = [[y - 100 * success["ci95"][0]], [100 * success["ci95"][1] - y]]
            x = position - 0.4 + width * (index + 0.5)
            ax.bar(x, y, width, yerr=err, color=colours[label], capsize=2, label=label)
    ax.set_xticks(range(len(envs)), [e.split("/")[-1] for e in envs], fontsize=8)
    ax.set_ylabel("success [%]")
    ax.set_ylim(0, 105)
    _legend(fig, [ax])
    return _save(fig, path)


def _best_learned(rows: Sequence[dict[str, Any]], env_id: str) -> dict[str, Any] | None:
    learned = [r for r in rows if r["env_id"] == env_id and r["kind"] != "controller" and r["figures"]["success"] is not None]
    return max(learned, key=lambda r: r["figures"]["success"]["mean"], default=None)


def write_side_by_side_gif(documents: Sequence[dict[str, Any]], rows: Sequence[dict[str, Any]], path: Path) -> Path | None:
    """The expert and the best learned agent on one scene of the hardest env, side by side; ``None`` if either is missing."""
    from agents.comparison import CONTROLLER_METHODS
    from agents.comparison_report import key_of_row, row_key
    from agents.evaluation import make_env, make_policy, wrap_env
    from agents.loading import load_agent, read_agent_card
    from gym_newtonpf.recording import episode_frames, write_video

    envs = _envs(rows)
    for env_id in reversed(envs):
        best = _best_learned(rows, env_id)
        finished = [d for d in documents if d["status"] == "done"]
        # The reactive expert first: it is the one with the local minima that a learned agent may avoid.
        expert = next(
            (d for name in ("newton_reactive", "newton") for d in finished if row_key(d) == (env_id, name, False, None)), None
        )
        if best is None or expert is None:
            continue
        agent_doc = next(d for d in finished if row_key(d) == key_of_row(best))
        expert_success = {e["seed"]: e["success"] for e in expert["summary"]["per_episode"]}
        seeds = [e["seed"] for e in agent_doc["summary"]["per_episode"]]
        wins = [
            e["seed"] for e in agent_doc["summary"]["per_episode"] if e["success"] and not expert_success.get(e["seed"], True)
        ]
        seed = wins[0] if wins else seeds[0]
        expert_name = expert["cell"]["method"]
        controller, lookahead, gains = CONTROLLER_METHODS[expert_name]
        panels = []
        left = make_env(env_id, render_mode="rgb_array")
        try:
            # Seeded as the evaluation seeded it (its first test seed), so that the lookahead draws the same waypoints.
            policy = make_policy(controller, left, int(expert["summary"]["seed"]), lookahead, gains)
            panels.append(episode_frames(left, policy, seed, every=2, overlay=True, title=expert_name))
        finally:
            left.close()
        agent = agent_doc["summary"]["controller"].removeprefix("agent:")
        card = read_agent_card(agent)
        right = wrap_env(
            make_env(env_id, render_mode="rgb_array", **card.get("env_kwargs", {})),
            card.get("env_wrapper"),
            best["safety_filter"],
        )
        try:
            _, model = load_agent(agent, right)
            panels.append(episode_frames(right, model, seed, every=2, overlay=True, title=_label(best)))
        finally:
            right.close()
        (frames_a, fps), (frames_b, _) = panels
        length = max(len(frames_a), len(frames_b))
        # The shorter episode holds its last frame, so both end on their outcome.
        frames_a += [frames_a[-1]] * (length - len(frames_a))
        frames_b += [frames_b[-1]] * (length - len(frames_b))
        return write_video([np.concatenate([a, b], axis=1) for a, b in zip(frames_a, frames_b, strict=True)], path, fps)
    return None


def write_plots(
    out: Path, documents: Sequence[dict[str, Any]], rows: Sequence[dict[str, Any]], sweep: Path | None = None, gif: bool = True
) -> dict[str, Path]:
    """Every picture of the module docstring that the results allow, in ``out``; their paths by name."""
    sweep_document = json.loads(sweep.read_text()) if sweep is not None else None
    paths: dict[str, Path | None] = {
        "success_vs_clearance": plot_success_vs_clearance(rows, out / "success_vs_clearance.png", sweep_document),
        "learning_curves": plot_learning_curves(documents, rows, out / "learning_curves.png"),
        "clearances": plot_clearances(documents, rows, out / "clearances.png"),
        "success_by_level": plot_success_by_level(rows, out / "success_by_level.png"),
    }
    if gif:
        try:
            paths["side_by_side"] = write_side_by_side_gif(documents, rows, out / "side_by_side.gif")
        except (OSError, ValueError) as error:
            # A trained cell's model may live on the Ray node that trained it; the figures above stand without it.
            print(f"side_by_side.gif skipped: {error}")
    return {name: path for name, path in paths.items() if path is not None}
