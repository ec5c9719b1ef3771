"""The figures of a comparison: one row per env x method (x safety filter), with bootstrap intervals.

Every figure of a row stands on its cells (one per training seed; one for a
controller or a shipped agent) and their test episodes. It is the mean over the
seeds of a per-seed statistic of the episodes, with the 95 % hierarchical
percentile-bootstrap interval of :func:`agents.statistics.bootstrap_interval`
(seeds resampled, then episodes within each seed). The per-episode values:

| figure | per episode | statistic over a seed's episodes |
|---|---|---|
| ``success``, ``collision`` | 0 or 1 | mean (a rate) |
| ``min_clearance`` | episode-minimum clearance [m] | mean |
| ``min_clearance_p05``, ``min_clearance_p10`` | the same | 5th / 10th percentile |
| ``cost`` | steps below the env's safety margin | mean |
| ``steps_to_goal`` | steps, successful episodes only | mean |
| ``path_length`` | end-effector path [m] | mean |
| ``oscillation`` | :func:`agents.evaluation.oscillation_index` | mean |
| ``time_median_us``, ``time_p95_us`` | median / p95 decision time per action [us] | mean |

Episodes without obstacles (infinite clearance) are left out of the clearance
figures, and seeds without a success out of ``steps_to_goal``; a figure with no
value left is ``None``. Failed cells count in no figure; the row says how many failed.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.statistics import bootstrap_interval, wilson_interval

#: Resamples of every bootstrap interval.
RESAMPLES = 2000


def _percentile(q: float) -> Callable[[NDArray[np.float64]], NDArray[np.float64]]:
    def statistic(values: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(np.percentile(values, q, axis=-1))

    return statistic


def _values(episode: dict[str, Any], name: str) -> float | None:
    value: Any
    if name == "success":
        value = float(episode["success"])
    elif name == "collision":
        value = float(episode["collision"])
    elif name.startswith("min_clearance"):
        value = episode["min_clearance"]
    elif name == "cost":
        value = episode.get("cost")
    elif name == "steps_to_goal":
        value = episode["steps"] if episode["success"] else None
    elif name == "path_length":
        value = episode["path_length"]
    elif name == "oscillation":
        value = episode["oscillation_index"]
    elif name == "time_median_us":
        value = episode.get("median_step_time_us")
    elif name == "time_p95_us":
        value = episode.get("p95_step_time_us")
    else:
        raise ValueError(f"unknown figure {name!r}")
    return None if value is None else float(value)


#: Every figure of a row, with its per-seed statistic (the module docstring's table).
FIGURES: dict[str, Callable[[NDArray[np.float64]], NDArray[np.float64]] | None] = {
    "success": None,
    "collision": None,
    "min_clearance": None,
    "min_clearance_p05": _percentile(5),
    "min_clearance_p10": _percentile(10),
    "cost": None,
    "steps_to_goal": None,
    "path_length": None,
    "oscillation": None,
    "time_median_us": None,
    "time_p95_us": None,
}


def figure(cells: Sequence[dict[str, Any]], name: str, seed: int = 0) -> dict[str, Any] | None:
    """``{"mean", "ci95": [low, high]}`` of figure ``name`` over the finished ``cells`` (``None`` if no value)."""
    groups = []
    for cell in cells:
        values = [_values(e, name) for e in cell["summary"]["per_episode"]]
        kept = [v for v in values if v is not None and np.isfinite(v)]
        if kept:
            groups.append(np.array(kept))
    if not groups:
        return None
    statistic = FIGURES[name]
    if statistic is None:
        estimate, (low, high) = bootstrap_interval(groups, RESAMPLES, seed)
    else:
        estimate, (low, high) = bootstrap_interval(groups, RESAMPLES, seed, statistic=statistic)
    return {"mean": estimate, "ci95": [low, high]}


RowKey = tuple[str, str, bool | str, str | None]


def row_key(document: dict[str, Any]) -> RowKey:
    """The row a cell's result belongs to: env, method, safety filter (:func:`~agents.evaluation.safety_filter_setting`)
    and, for a shipped agent, its name (one algorithm may ship twice, behind either filter)."""
    from agents.evaluation import safety_filter_setting

    cell = document["cell"]
    return cell["env_id"], cell["method"], safety_filter_setting(cell["safety_filter"]), cell.get("pretrained")


def key_of_row(row: dict[str, Any]) -> RowKey:
    """The :func:`row_key` of a row of :func:`build_rows`."""
    return row["env_id"], row["method"], row["safety_filter"], row["pretrained"]


def filter_label(setting: bool | str) -> str:
    """How a table names a row's safety filter."""
    return {False: "off", True: "on", "project": "project"}[setting]


def _budget(documents: Sequence[dict[str, Any]]) -> str:
    first = documents[0]
    if first["kind"] == "controller":
        return "-"
    if first["kind"] == "pretrained":
        from agents.comparison import read_shipped_card

        card = read_shipped_card(first["cell"]["pretrained"])
        return f"shipped {first['cell']['pretrained']}: {card['budget']}"
    steps = sorted({d["training"]["steps"] for d in documents if d.get("training")} - {None})
    if first["cell"]["method"] == "waypoint":
        return "waypoint config's training scenes"
    return ", ".join(f"{s:,} steps" for s in steps) if steps else "config's steps"


def build_rows(documents: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per env x method x filter (x shipped agent), in the cells' order, with every figure of :data:`FIGURES`."""
    groups: dict[RowKey, list[dict[str, Any]]] = {}
    for document in documents:
        groups.setdefault(row_key(document), []).append(document)
    rows = []
    for (env_id, method, safety_filter, pretrained), members in groups.items():
        done = [d for d in members if d["status"] == "done"]
        row: dict[str, Any] = {
            "env_id": env_id,
            "method": method,
            "kind": members[0]["kind"],
            "safety_filter": safety_filter,
            "pretrained": pretrained,
            "seeds": [d["cell"]["seed"] for d in done],
            "episodes": len(done[0]["summary"]["per_episode"]) if done else 0,
            "failed": [{"seed": d["cell"]["seed"], "error": d.get("error")} for d in members if d["status"] != "done"],
            "budget": _budget(members),
        }
        row["figures"] = {name: figure(done, name) for name in FIGURES} if done else {name: None for name in FIGURES}
        rows.append(row)
    return rows


def _fmt(value: dict[str, Any] | None, scale: float = 1.0, digits: int = 1) -> str:
    if value is None:
        return "-"
    low, high = value["ci95"]
    return f"{scale * value['mean']:.{digits}f} [{scale * low:.{digits}f}, {scale * high:.{digits}f}]"


#: The markdown table's columns: header, figure, scale, digits.
COLUMNS = (
    ("success [%]", "success", 100.0, 1),
    ("collisions [%]", "collision", 100.0, 1),
    ("min clearance mean [mm]", "min_clearance", 1000.0, 1),
    ("min clearance p05 [mm]", "min_clearance_p05", 1000.0, 1),
    ("cost [steps]", "cost", 1.0, 1),
    ("steps to goal", "steps_to_goal", 1.0, 0),
    ("path [m]", "path_length", 1.0, 2),
    ("oscillation", "oscillation", 1.0, 3),
    ("time/action, episode median [us]", "time_median_us", 1.0, 0),
    ("time/action, episode p95 [us]", "time_p95_us", 1.0, 0),
)


def format_markdown(rows: Sequence[dict[str, Any]], settings: dict[str, Any]) -> str:
    """``comparison.md``: a table per env, every figure as mean [95 % CI]."""
    total = int(settings["episodes"])
    lines = [
        "# Comparison",
        "",
        f"Test scenes: {settings['episodes']} episodes per cell, seeds {settings['test_seed']:,} to "
        f"{settings['test_seed'] + settings['episodes'] - 1:,}. Each figure is the mean over training seeds of "
        "the per-seed figure, with its 95 % hierarchical bootstrap interval (seeds, then episodes); "
        "`n` gives the seeds x episodes it stands on. A rate with no event at all (no collision) has the "
        "degenerate bootstrap interval [0, 0]: resampling cannot draw an event that never happened. Its 95 % "
        f"Wilson upper bound is {100 * wilson_interval(0, total)[1]:.2f} % for the {total:,} episodes of one seed. "
        "Decision times are each episode's median and 95th percentile per action, averaged over the episodes: "
        "the first action's planning shows in an episode's p95 only where the episode is short.",
        "",
    ]
    for env_id in dict.fromkeys(r["env_id"] for r in rows):
        lines += [f"## {env_id}", ""]
        header = ["method", "filter", "n", *(c[0] for c in COLUMNS), "training budget"]
        lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for row in rows:
            if row["env_id"] != env_id:
                continue
            n = f"{len(row['seeds'])} x {row['episodes']}"
            if row["failed"]:
                n += f" ({len(row['failed'])} failed)"
            cells = [_fmt(row["figures"][name], scale, digits) for _, name, scale, digits in COLUMNS]
            lines.append("| " + " | ".join([row["method"], filter_label(row["safety_filter"]), n, *cells, row["budget"]]) + " |")
        lines.append("")
    failures = [(r, f) for r in rows for f in r["failed"]]
    if failures:
        lines += ["## Failed cells", ""]
        lines += [f"- {r['env_id']} {r['method']} seed {f['seed']}: {f['error']}" for r, f in failures]
        lines.append("")
    return "\n".join(lines)


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """A terminal table: success, collisions, clearance and decision time per row."""
    header = (
        f"{'env':<22} {'method':<18} {'filter':<7} {'n':>9} {'success [%]':>20} {'collisions [%]':>20} "
        f"{'p05 clear [mm]':>20} {'ep. p95 time [us]':>17}"
    )
    lines = [header, "-" * len(header)]
    for row in rows:
        f = row["figures"]
        time_p95 = f["time_p95_us"]
        time_text = f"{time_p95['mean']:.0f}" if time_p95 else "-"
        lines.append(
            f"{row['env_id'].split('/')[-1]:<22} {row['method']:<18} {filter_label(row['safety_filter']):<7} "
            f"{len(row['seeds'])}x{row['episodes']:<7} {_fmt(f['success'], 100.0):>20} {_fmt(f['collision'], 100.0):>20} "
            f"{_fmt(f['min_clearance_p05'], 1000.0):>20} {time_text:>17}"
        )
    return "\n".join(lines)
