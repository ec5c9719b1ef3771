"""``newtonpf compare``'s backends: the local pool's scaling from 1 to 2 workers, and Ray's overhead per cell.

Usage::

    python benchmarks/compare_backends.py --json OUT.json

Runs the same controller cells (``--cells`` cells of the reactive Newton controller
on easy, ``--episodes`` test episodes each, all on the same test scenes) in a
fresh folder each time: with the local backend on 1 worker (in this process) and
on 2 (a process pool), and with the Ray backend on a local Ray instance of 2 CPUs,
its start included and reported apart. Each figure is the median over ``--repeats``.
The JSON form is::

    {"wall_s": {"local_1": float, "local_2": float, "ray_2": float},
     "speedup_local_2": float,                # local_1 / local_2
     "ray_start_s": float,                    # ray.init of a local instance
     "ray_overhead_per_cell_s": float,        # (ray_2 - ray_start_s - local_2) / cells
     "cells": int, "episodes": int, "machine": {...}}
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from _machine import machine

from agents.comparison import Cell, Settings, run_comparison

ENV_ID = "NewtonPF/PlanarReachEasy-v1"


def timed(backend: str, workers: int, cells: int, episodes: int) -> float:
    """Wall time [s] of ``cells`` controller cells on ``backend``."""
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        # Cells differ only in their (unused) seed: the same work each, but distinct cells, none a rerun.
        run_comparison(
            Path(folder),
            [Cell(ENV_ID, "newton_reactive", seed=index) for index in range(cells)],
            Settings(episodes=episodes),
            backend,
            workers,
            progress=False,
        )
        return time.perf_counter() - start


def ray_start_s() -> float:
    """Seconds to start (and stop) a local Ray instance of 2 CPUs."""
    import ray

    start = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    elapsed = time.perf_counter() - start
    ray.shutdown()
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, required=True, help="where to write the figures")
    parser.add_argument("--cells", type=int, default=8, help="controller cells per run (default: 8)")
    parser.add_argument("--episodes", type=int, default=100, help="test episodes per cell (default: 100)")
    parser.add_argument("--repeats", type=int, default=3, help="repeats; figures are medians (default: 3)")
    args = parser.parse_args()
    timed("local", 1, 1, 2)  # warm up: numba's cache, imports
    walls: dict[str, list[float]] = {"local_1": [], "local_2": [], "ray_2": []}
    starts = []
    for _ in range(args.repeats):
        walls["local_1"].append(timed("local", 1, args.cells, args.episodes))
        walls["local_2"].append(timed("local", 2, args.cells, args.episodes))
        walls["ray_2"].append(timed("ray", 2, args.cells, args.episodes))
        starts.append(ray_start_s())
    wall = {name: statistics.median(values) for name, values in walls.items()}
    start = statistics.median(starts)
    result = {
        "wall_s": wall,
        "speedup_local_2": wall["local_1"] / wall["local_2"],
        "ray_start_s": start,
        "ray_overhead_per_cell_s": (wall["ray_2"] - start - wall["local_2"]) / args.cells,
        "cells": args.cells,
        "episodes": args.episodes,
        "machine": machine(None),
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
