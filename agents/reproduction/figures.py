"""Figures like the paper's: arms among obstacles, joint angles, first joint, last-link distances.

Every function takes results from :mod:`agents.reproduction.experiments` and
writes one PNG (or GIF); matplotlib runs headless (Agg).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import imageio.v3 as iio
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle
from numpy.typing import NDArray

from agents.reproduction.experiments import Test1Method, Test2Method
from controllers.kinematics import forward_kinematics
from controllers.paper import PaperScene, PaperSetup

COLORS = {"newton": "tab:blue", "gradient": "tab:red", "momentum": "tab:orange"}
LABELS = {"newton": "Newton", "gradient": "Gradient descent", "momentum": "Gradient descent with momentum"}
DPI = 110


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


def _progress_indices(distance: NDArray[np.float64], count: int) -> NDArray[np.int64]:
    # First iterations at which the distance to the goal has covered equal shares of its total decrease,
    # so that a slow method's snapshots show its motion rather than its long final approach.
    start, end = distance[0], distance.min()
    targets = start - np.linspace(0.0, 1.0, count) * (start - end)
    return np.array([int(np.argmax(distance <= target)) for target in targets])


def _save(fig: Figure, path: Path) -> Path:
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
        for column, index in enumerate(_progress_indices(result.result.distance_to_goal, columns)):
            ax = axes[row, column]
            draw_scene(ax, setup, scene)
            draw_arm(ax, setup, path_q[index], COLORS[method])
            ax.set_title(f"{LABELS[method]}\niteration {index}", fontsize=7)
            ax.tick_params(labelsize=6)
            ax.set_xlabel("")
            ax.set_ylabel("")
    return _save(fig, path)


def plot_joint_angles(results: dict[str, Test1Method], path: Path) -> Path:
    """Figs. 3-4: every joint angle over the iterations."""
    fig, axes = plt.subplots(1, len(results), figsize=(5 * len(results), 3.4), sharey=True, squeeze=False)
    for ax, (method, result) in zip(axes[0], results.items(), strict=True):
        ax.plot(result.result.path, lw=0.8)
        ax.set_title(f"Test 1: joint angles ({LABELS[method]})", fontsize=9)
        ax.set_xlabel("iteration")
        ax.set_ylabel("q [rad]")
    return _save(fig, path)


def plot_first_joint(results: dict[str, Test1Method], path: Path) -> Path:
    """Figs. 5-6: the first joint angle close up, with the sign changes of its step counted."""
    fig, axes = plt.subplots(1, len(results), figsize=(5 * len(results), 3.2), squeeze=False)
    for ax, (method, result) in zip(axes[0], results.items(), strict=True):
        ax.plot(result.result.path[:, 0], color=COLORS[method], lw=0.9)
        ax.set_title(
            f"Test 1: first joint ({LABELS[method]}), {result.first_joint_sign_changes} sign changes of its step", fontsize=9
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
    indices = {method: _progress_indices(result.result.distance_to_goal, frames) for method, result in results.items()}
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
