"""Figures like the paper's: arms among obstacles, joint angles, first joint, last-link distances.

Every function takes results from :mod:`agents.reproduction.experiments` and
writes one PNG (or GIF); matplotlib runs headless (Agg).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import imageio.v3 as iio
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.cm import ScalarMappable
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Circle
from numpy.typing import NDArray

from agents.reproduction.experiments import Test1Method, Test2Method
from controllers.kinematics import forward_kinematics
from controllers.paper import PaperScene, PaperSetup

COLORS = {"newton": "tab:blue", "gradient": "tab:red", "momentum": "tab:orange"}
LABELS = {"newton": "Newton", "gradient": "Gradient descent", "momentum": "Gradient descent with momentum"}
DPI = 110
#: Sequential, so that neighbouring joints get neighbouring colours (15 joints outnumber any qualitative cycle).
JOINT_COLORMAP = "viridis"


def _arm_points(setup: PaperSetup, q: NDArray[np.float64]) -> NDArray[np.float64]:
    pose = forward_kinematics(setup.make_chain(), q)
    return np.vstack([pose.link_segments[:, 0, :2], pose.ee_position[None, :2]])


def draw_scene(ax: Axes, setup: PaperSetup, scene: PaperScene) -> None:
    """Obstacles (filled: the circle; dashed: its rho0 zone) and the goal."""
    for index, (x, y) in enumerate(scene.obstacle_centers, start=1):
        ax.add_patch(Circle((x, y), setup.obstacle_radius, color="tab:red", alpha=0.45, lw=0))
        ax.add_patch(Circle((x, y), setup.obstacle_radius + setup.rho0, fill=False, ls="--", lw=0.6, color="tab:red"))
        ax.annotate(str(index), (x, y), ha="center", va="center", fontsize=6, color="white")
    ax.add_patch(Circle(scene.goal, 0.02, color="tab:green", alpha=0.9, lw=0))
    ax.set_aspect("equal")
    ax.set_xlim(-1.2, 1.4)
    ax.set_ylim(-0.1, 3.1)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def draw_arm(ax: Axes, setup: PaperSetup, q: NDArray[np.float64], color: str, alpha: float = 1.0, **style: object) -> None:
    """The arm at ``q`` as a polyline with joints."""
    points = _arm_points(setup, q)
    style = {"ls": "-", **style}
    ax.plot(points[:, 0], points[:, 1], marker="o", color=color, alpha=alpha, ms=2, lw=1.4, **style)  # type: ignore[arg-type]


def _snapshot_indices(length: int, count: int) -> NDArray[np.int64]:
    return np.unique(np.linspace(0, length - 1, count).round().astype(np.int64))


def compute_progress_indices(distance: NDArray[np.float64], count: int) -> NDArray[np.int64]:
    """Iterations at which a run has covered equal shares of its approach to the goal.

    Snapshot ``i`` of ``count`` is the first iteration at which the distance to
    the goal has fallen by ``i / (count - 1)`` of its total fall (from the start
    to its minimum), so that a slow method's snapshots show its motion rather
    than its long final approach. The first is always iteration 0 and the last
    always the last iteration, where the run ended.

    Args:
        distance: ``(k + 1,)`` end-effector distance to the goal after each update [m], finite.
        count: Number of snapshots, at least 1.

    Returns:
        ``(count,)`` non-decreasing iterations in ``[0, k]``.

    Raises:
        ValueError: If ``distance`` is empty, not one-dimensional or not finite,
            or ``count`` is below 1.
    """
    distance = np.asarray(distance, dtype=np.float64)
    if distance.ndim != 1 or len(distance) == 0 or not np.all(np.isfinite(distance)):
        raise ValueError(f"distance must be a non-empty one-dimensional finite array, got shape {distance.shape}")
    if count < 1:
        raise ValueError(f"count must be at least 1, got {count}")
    start, end = distance[0], distance.min()
    shares = np.linspace(0.0, 1.0, count)[:-1]
    # start - share * (start - end) can round below the minimum for shares near 1; clamped, every target is met.
    targets = np.maximum(start - shares * (start - end), end)
    best_so_far = np.minimum.accumulate(distance)  # non-increasing, so the first crossing is a sorted search
    first_crossings = np.searchsorted(-best_so_far, -targets, side="left")
    return np.append(first_crossings, len(distance) - 1).astype(np.int64)


def compute_animation_frames(distances: Mapping[str, NDArray[np.float64]], frames: int) -> dict[str, NDArray[np.int64]]:
    """Iteration shown in each GIF frame, per method: :func:`compute_progress_indices` with ``frames`` snapshots."""
    return {method: compute_progress_indices(distance, frames) for method, distance in distances.items()}


def _save(fig: Figure, path: Path) -> Path:
    if fig.get_layout_engine() is None:  # a figure with a colour bar lays itself out (constrained layout)
        fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_test1_arms(setup: PaperSetup, scene: PaperScene, results: dict[str, Test1Method], path: Path) -> Path:
    """Fig. 2: both arms from the common upright start (dashed) to their final configurations."""
    fig, ax = plt.subplots(figsize=(5.2, 6))
    draw_scene(ax, setup, scene)
    draw_arm(ax, setup, setup.start_configuration(), "0.4", ls="--")
    for method, result in results.items():
        path_q = result.result.path
        for index in _snapshot_indices(len(path_q), 6)[1:-1]:
            draw_arm(ax, setup, path_q[index], COLORS[method], alpha=0.25)
        draw_arm(ax, setup, path_q[-1], COLORS[method], label=f"{LABELS[method]} ({result.iterations} it.)")
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title(f"Test 1: configurations, same alpha = {next(iter(results.values())).alpha:.3g} rad", fontsize=9)
    return _save(fig, path)


def plot_test2_timeline(setup: PaperSetup, scene: PaperScene, results: dict[str, Test2Method], path: Path) -> Path:
    """Fig. 9: a time line of each method, one row per method, at equal shares of its progress to the goal."""
    columns = 5
    fig, axes = plt.subplots(len(results), columns, figsize=(2.2 * columns, 2.6 * len(results)), squeeze=False)
    for row, (method, result) in enumerate(results.items()):
        path_q = result.result.path
        for column, index in enumerate(compute_progress_indices(result.result.distance_to_goal, columns)):
            ax = axes[row, column]
            draw_scene(ax, setup, scene)
            draw_arm(ax, setup, path_q[index], COLORS[method])
            ax.set_title(f"{LABELS[method]}\niteration {index}", fontsize=7)
            ax.tick_params(labelsize=6)
            ax.set_xlabel("")
            ax.set_ylabel("")
    return _save(fig, path)


def compute_joint_colors(n_joints: int) -> NDArray[np.float64]:
    """``(n_joints, 4)`` RGBA colours, joint 1 (the base) to joint ``n_joints`` along viridis."""
    return np.asarray(plt.get_cmap(JOINT_COLORMAP)(np.linspace(0.0, 1.0, n_joints)))


def plot_joint_angles(results: dict[str, Test1Method], path: Path) -> Path:
    """Figs. 3-4: every joint angle over the iterations, coloured by joint (colour bar: joint index)."""
    fig, axes = plt.subplots(
        1, len(results), figsize=(5 * len(results) + 1, 3.4), sharey=True, squeeze=False, layout="constrained"
    )
    n_joints = next(iter(results.values())).result.path.shape[1]
    colors = compute_joint_colors(n_joints)
    for ax, (method, result) in zip(axes[0], results.items(), strict=True):
        for joint in range(n_joints):
            ax.plot(result.result.path[:, joint], color=colors[joint], lw=0.8)
        ax.set_title(f"Test 1: joint angles ({LABELS[method]})", fontsize=9)
        ax.set_xlabel("iteration")
        ax.set_ylabel("q [rad]")
    # One discrete colour per joint, so that the bar reads as a legend of the lines.
    joint_map = ListedColormap(colors)
    norm = BoundaryNorm(np.arange(0.5, n_joints + 1.5), n_joints)
    bar = fig.colorbar(ScalarMappable(norm=norm, cmap=joint_map), ax=axes[0].tolist(), ticks=np.arange(1, n_joints + 1))
    bar.set_label("joint index (1: base)")
    bar.ax.tick_params(labelsize=7)
    return _save(fig, path)


def plot_first_joint(results: dict[str, Test1Method], path: Path) -> Path:
    """Figs. 5-6: the first joint angle close up, with the sign changes of its step counted.

    The title gives the count over the approach phase (before the run settles,
    :func:`~agents.reproduction.experiments.find_settle_iteration`, dotted line)
    and over the whole run.
    """
    fig, axes = plt.subplots(1, len(results), figsize=(5.5 * len(results), 3.4), squeeze=False)
    for ax, (method, result) in zip(axes[0], results.items(), strict=True):
        ax.plot(result.result.path[:, 0], color=COLORS[method], lw=0.9)
        if result.settle_iteration is not None:
            ax.axvline(result.settle_iteration, color="0.3", ls=":", lw=0.9)
            approach = f"settles at iteration {result.settle_iteration:,}"
        else:
            approach = "does not settle"
        ax.set_title(
            f"Test 1: first joint ({LABELS[method]}), {approach}\n"
            f"sign changes of its step: {result.approach_sign_changes:,} approaching, "
            f"{result.first_joint_sign_changes:,} in the whole run",
            fontsize=8,
        )
        ax.set_xlabel("iteration")
        ax.set_ylabel("q1 [rad]")
    return _save(fig, path)


def plot_last_link_distances(results: dict[str, Test1Method], rho0: float, path: Path) -> Path:
    """Figs. 7-8: the distance beyond rho0 between the last link and each obstacle."""
    fig, axes = plt.subplots(1, len(results), figsize=(5 * len(results), 3.4), sharey=True, squeeze=False)
    for ax, (method, result) in zip(axes[0], results.items(), strict=True):
        reach = result.last_link_distances - rho0
        for j in range(reach.shape[1]):
            ax.plot(reach[:, j], lw=0.8, label=f"obstacle {j + 1}")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylim(-0.02, min(1.0, float(reach.max()) + 0.05))
        ax.set_title(f"Test 1: last link, rho - rho0 ({LABELS[method]}); min {result.min_reach_distance:.4f} m", fontsize=9)
        ax.set_xlabel("iteration")
        ax.set_ylabel("rho(15, j) - rho0 [m]")
    axes[0, -1].legend(fontsize=6, ncol=2)
    return _save(fig, path)


def plot_test2_convergence(results: dict[str, Test2Method], path: Path) -> Path:
    """Distance to the goal over the iterations, log scales: the convergence rates of Table 4."""
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for method, result in results.items():
        distance = result.result.distance_to_goal
        ax.plot(
            np.arange(1, len(distance) + 1), distance, color=COLORS[method], label=f"{LABELS[method]} (alpha {result.alpha:.3g})"
        )
    ax.axhline(0.02, color="tab:green", ls="--", lw=0.8, label="tolerance 0.02 m")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel("end-effector distance to goal [m]")
    ax.set_title("Test 2: convergence", fontsize=9)
    ax.legend(fontsize=7)
    return _save(fig, path)


def animate_test2(setup: PaperSetup, scene: PaperScene, results: dict[str, Test2Method], path: Path, frames: int = 40) -> Path:
    """A GIF of the three methods side by side, each panel at the same share of its own progress to the goal."""
    images = []
    indices = compute_animation_frames({method: result.result.distance_to_goal for method, result in results.items()}, frames)
    for frame in range(frames):
        fig, axes = plt.subplots(1, len(results), figsize=(3.0 * len(results), 3.4), squeeze=False)
        for ax, (method, result) in zip(axes[0], results.items(), strict=True):
            path_q = result.result.path
            index = int(indices[method][frame])
            draw_scene(ax, setup, scene)
            draw_arm(ax, setup, path_q[index], COLORS[method])
            ax.set_title(f"{LABELS[method]}\niteration {index} of {len(path_q) - 1}", fontsize=7)
            ax.tick_params(labelsize=6)
        fig.tight_layout()
        fig.canvas.draw()
        images.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())  # type: ignore[attr-defined]
        plt.close(fig)
    iio.imwrite(path, np.stack(images), duration=100, loop=0)
    return path
