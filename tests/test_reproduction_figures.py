"""The reproduction's figures, on crafted runs: which iterations they show, and how they colour the joints."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import imageio.v3 as iio
import numpy as np
import pytest
from matplotlib.figure import Figure
from numpy.typing import NDArray

from agents.reproduction import experiments, figures
from controllers.paper import PAPER_SETUP, TEST2
from controllers.planner import PlanResult

# A Test 2 run that ends just inside the goal tolerance: start - (start - end) rounds below end.
ROUNDING_START, ROUNDING_END = 2.82, 0.0199
ROUNDING_DISTANCE = np.array([ROUNDING_START, 2.5, 2.0, 1.5, 1.0, 0.5, 0.1, ROUNDING_END])


def make_plan_result(distance: NDArray[np.float64], n_joints: int = 15) -> PlanResult:
    """A run whose configuration ``k`` is the upright start with every joint turned by ``0.01 k`` rad."""
    k = len(distance) - 1
    path = PAPER_SETUP.start_configuration()[None, :] + 0.01 * np.arange(k + 1)[:, None] * np.ones(n_joints)
    zeros = np.zeros(k + 1)
    return PlanResult(
        path=path,
        steps=np.diff(path, axis=0),
        potential=zeros,
        gradient_norm=zeros,
        min_clearance=zeros + 0.1,
        n_active_pairs=np.zeros(k + 1, dtype=np.int64),
        damping=zeros,
        distance_to_goal=np.asarray(distance, dtype=np.float64),
        iterations=k,
        reached=True,
        collided=False,
        collision=None,
    )


def make_test2(distance: NDArray[np.float64]) -> experiments.Test2Method:
    result = make_plan_result(distance)
    return experiments.Test2Method(0.1, result.iterations, True, False, experiments.AlphaSearch(0.1, True, ()), result)


def make_test1(n_iterations: int = 30, approach: int = 7, whole: int = 123, settle: int | None = 12) -> experiments.Test1Method:
    result = make_plan_result(np.linspace(1.0, 0.5, n_iterations + 1))
    distances = np.full((n_iterations + 1, 10), 0.2)
    return experiments.Test1Method(0.01, 0.05, whole, approach, settle, n_iterations, False, False, result, distances)


def test_the_rounding_case_is_real() -> None:
    # The old last target, start - 1.0 * (start - end), fell below every distance, and argmax of all-False is 0.
    assert ROUNDING_START - np.linspace(0.0, 1.0, 5)[-1] * (ROUNDING_START - ROUNDING_END) < ROUNDING_END


@pytest.mark.parametrize(
    ("distance", "count", "expected"),
    [
        # Targets 2.82, 2.12, 1.42, 0.72 [m] are first met at 0, 2, 4, 5; the last snapshot is the last iteration.
        (ROUNDING_DISTANCE, 5, [0, 2, 4, 5, 7]),
        # A run that drifts back from its minimum still ends on its last iteration, not on the minimum.
        (np.array([1.0, 0.5, 0.0, 0.5]), 3, [0, 1, 3]),
        (np.array([0.2, 0.2, 0.2, 0.2]), 3, [0, 0, 3]),  # no progress at all
        (np.array([0.5]), 3, [0, 0, 0]),  # a run that never stepped
        (ROUNDING_DISTANCE, 1, [7]),
        (ROUNDING_DISTANCE, 2, [0, 7]),
    ],
)
def test_progress_indices_end_on_the_last_iteration(distance: NDArray[np.float64], count: int, expected: list[int]) -> None:
    indices = figures.compute_progress_indices(distance, count)
    assert indices.tolist() == expected
    assert indices.dtype == np.int64


def test_progress_indices_are_ordered_and_in_range_for_any_run() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        distance = rng.uniform(0.0, 3.0, size=int(rng.integers(1, 60)))
        count = int(rng.integers(1, 45))
        indices = figures.compute_progress_indices(distance, count)
        assert len(indices) == count
        assert indices[0] == (0 if count > 1 else len(distance) - 1) and indices[-1] == len(distance) - 1
        assert np.all(np.diff(indices) >= 0) and np.all(indices < len(distance))


@pytest.mark.parametrize(
    ("distance", "count"),
    [(np.array([]), 3), (np.ones((2, 2)), 3), (np.array([1.0, np.nan]), 3), (np.array([1.0, 0.5]), 0)],
)
def test_progress_indices_reject_bad_input(distance: NDArray[np.float64], count: int) -> None:
    with pytest.raises(ValueError, match=r"distance|count"):
        figures.compute_progress_indices(distance, count)


def test_the_last_gif_frame_shows_each_methods_last_iteration() -> None:
    distances = {"newton": ROUNDING_DISTANCE, "gradient": np.linspace(2.82, 0.0199, 400), "momentum": np.array([1.0, 0.3, 0.6])}
    frames = figures.compute_animation_frames(distances, 40)
    assert {method: int(indices[-1]) for method, indices in frames.items()} == {"newton": 7, "gradient": 399, "momentum": 2}
    assert all(len(indices) == 40 and indices[0] == 0 for indices in frames.values())


@pytest.fixture
def drawn_arms(monkeypatch: pytest.MonkeyPatch) -> list[NDArray[np.float64]]:
    """Every configuration the figures draw, in order."""
    drawn: list[NDArray[np.float64]] = []
    monkeypatch.setattr(figures, "draw_arm", lambda ax, setup, q, *args, **kwargs: drawn.append(np.array(q)))
    return drawn


def test_the_timelines_last_panel_is_the_last_iteration(tmp_path: Path, drawn_arms: list[NDArray[np.float64]]) -> None:
    results = {"newton": make_test2(ROUNDING_DISTANCE), "gradient": make_test2(np.linspace(2.82, 0.0199, 50))}
    figures.plot_test2_timeline(PAPER_SETUP, TEST2, results, tmp_path / "timeline.png")
    assert (tmp_path / "timeline.png").stat().st_size > 0
    columns = 5
    for row, result in enumerate(results.values()):
        last_panel = drawn_arms[row * columns + columns - 1]
        np.testing.assert_array_equal(last_panel, result.result.path[-1])
        assert not np.array_equal(last_panel, result.result.path[0])


def test_the_gifs_last_frame_is_the_last_iteration(tmp_path: Path, drawn_arms: list[NDArray[np.float64]]) -> None:
    results = {"newton": make_test2(ROUNDING_DISTANCE), "gradient": make_test2(np.linspace(2.82, 0.0199, 50))}
    path = figures.animate_test2(PAPER_SETUP, TEST2, results, tmp_path / "test2.gif", frames=3)
    assert iio.imread(path, index=None).shape[0] == 3
    last_frame = drawn_arms[-len(results) :]
    for drawn, result in zip(last_frame, results.values(), strict=True):
        np.testing.assert_array_equal(drawn, result.result.path[-1])


@pytest.fixture
def closed_figures(monkeypatch: pytest.MonkeyPatch) -> list[Figure]:
    """Figures the plotting functions close, kept open for inspection."""
    kept: list[Figure] = []

    def keep(fig: Any = None) -> None:
        kept.append(fig)

    monkeypatch.setattr(figures.plt, "close", keep)
    return kept


def test_joint_angles_have_one_distinct_colour_per_joint_and_a_colour_bar(tmp_path: Path, closed_figures: list[Figure]) -> None:
    path = figures.plot_joint_angles({"newton": make_test1(), "gradient": make_test1()}, tmp_path / "joints.png")
    assert iio.imread(path).shape[0] > 100
    (fig,) = closed_figures
    plots, (bar,) = fig.axes[:2], fig.axes[2:]
    for ax in plots:
        colors = [tuple(line.get_color()) for line in ax.get_lines()]
        assert len(colors) == 15 and len(set(colors)) == 15
        assert colors == [tuple(c) for c in figures.compute_joint_colors(15)]
    assert "joint index" in bar.get_ylabel()
    assert [tick.get_text() for tick in bar.get_yticklabels()] == [str(j) for j in range(1, 16)]


def test_first_joint_titles_give_both_sign_change_counts(tmp_path: Path, closed_figures: list[Figure]) -> None:
    results = {
        "newton": make_test1(approach=7, whole=123, settle=12),
        "gradient": make_test1(approach=456, whole=456, settle=None),
    }
    figures.plot_first_joint(results, tmp_path / "first.png")
    (fig,) = closed_figures
    newton_title, gradient_title = (ax.get_title() for ax in fig.axes)
    assert "settles at iteration 12" in newton_title and "7 approaching" in newton_title
    assert "123 in the whole run" in newton_title
    assert "does not settle" in gradient_title and "456 approaching" in gradient_title
    assert "456 in the whole run" in gradient_title
