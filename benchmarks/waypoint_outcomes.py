"""Time the work that sets `newtonpf train --algo waypoint`'s wall time: running every candidate route of a scene.

Usage::

    python benchmarks/waypoint_outcomes.py --json OUT.json

For each of ``medium`` and ``hard`` it takes the first ``--scenes`` training scenes of
seed 0 (the shipped cards' own), resets the env on each and runs what the training
runs there (:func:`agents.waypoints.route_outcomes` with ``waypoint.yml``'s 16
candidates and margin gains): the direct route and 16 waypoint routes, each planned
with the reactive expert's per-tick rule (:class:`controllers.bounded.BoundedController`)
until the goal, a collision or the expert's horizon. That per-tick rule is also what
the lookahead expert and the learned-waypoint agents run at every action.

Each figure is the median of ``--repeats`` passes over the same scenes, on one core
(the process is pinned to one CPU, BLAS to one thread), as each of the training's
scorer processes has one. The JSON form is::

    {"seconds_per_scene": {"medium": float, "hard": float},
     "us_per_tick": {"medium": float, "hard": float},
     "ticks_per_scene": {"medium": float, "hard": float},
     "scenes": int, "repeats": int, "machine": {...}}

The training's outcome phase takes about ``n_scenes * seconds_per_scene`` per scorer
process (8,000 scenes per scorer for the shipped cards); the fit and the validation
come on top.
"""

from __future__ import annotations

import os

# One core, one BLAS thread: set before numpy loads its BLAS.
for variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(variable, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

from _machine import machine  # noqa: E402

from agents.training import make_training_env  # noqa: E402
from agents.waypoints import WaypointConfig, _scene_seeds, make_route, route_outcomes  # noqa: E402
from agents.zoo_config import config_path, read_entry  # noqa: E402
from controllers.lookahead import sample_waypoints  # noqa: E402
from controllers.planner import plan  # noqa: E402
from gym_newtonpf.expert import ControllerPolicy  # noqa: E402

LEVELS = {"medium": "NewtonPF/PlanarReach-v1", "hard": "NewtonPF/PlanarReachHard-v1"}


def time_level(env_id: str, scenes: int, repeats: int) -> dict[str, float]:
    """Median seconds per scene and microseconds per planned tick over ``repeats`` passes of ``scenes`` scenes."""
    config = WaypointConfig.from_entry(read_entry(config_path("waypoint"), env_id))
    env = make_training_env(env_id, {}, None, False)
    policy = ControllerPolicy(env, "newton", lookahead=config.n_candidates, gains=config.gains, seed=0)
    starts = []
    for scene_seed in _scene_seeds(0, scenes):
        env.reset(seed=int(scene_seed))
        base: Any = env.unwrapped
        starts.append((policy.expert_field(base.field), base.joint_angles))
    ticks = 0
    # One untimed pass, route by route as route_outcomes runs them, counts the ticks (the configurations a controller
    # stepped from: every row of the diagnostics but the one recorded inside a zone after a collision) and compiles
    # the kernels on a fresh clone.
    for field, q0 in starts:
        for waypoint in [None, *sample_waypoints(field, config.n_candidates, policy.waypoint_rng(field))]:
            route = make_route(policy, field, waypoint)
            result = plan(route, q0, tolerance=policy.tolerance, max_iterations=policy.horizon)
            ticks += len(result.distance_to_goal) - int(result.collided)
    passes = []
    for _ in range(repeats):
        start = time.perf_counter()
        for field, q0 in starts:
            route_outcomes(policy, field, q0, config.n_candidates)
        passes.append((time.perf_counter() - start) / scenes)
    env.close()
    per_scene = statistics.median(passes)
    return {"seconds_per_scene": per_scene, "ticks_per_scene": ticks / scenes, "us_per_tick": 1e6 * per_scene * scenes / ticks}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, required=True, help="where to write the figures")
    parser.add_argument("--scenes", type=int, default=30, help="training scenes per level (default 30)")
    parser.add_argument("--repeats", type=int, default=3, help="timed passes over them (default 3)")
    args = parser.parse_args()
    if args.scenes < 1 or args.repeats < 1:
        parser.error(f"--scenes and --repeats must be >= 1, got {args.scenes} and {args.repeats}")
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    figures = {level: time_level(env_id, args.scenes, args.repeats) for level, env_id in LEVELS.items()}
    for level, row in figures.items():
        print(
            f"{level:>6}: {row['seconds_per_scene']:.3f} s per scene, {row['ticks_per_scene']:.0f} ticks, "
            f"{row['us_per_tick']:.1f} us per tick",
            flush=True,
        )
    document = {
        **{
            key: {level: row[key] for level, row in figures.items()}
            for key in ("seconds_per_scene", "us_per_tick", "ticks_per_scene")
        },
        "scenes": args.scenes,
        "repeats": args.repeats,
        "machine": machine(pinned_cpus=1),
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(document, indent=2) + "\n")


if __name__ == "__main__":
    main()
