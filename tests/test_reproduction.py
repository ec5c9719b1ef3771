"""The paper reproduction: its acceptance list, its outputs, resuming an interrupted run, the settle rule and the progress bar."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, ClassVar

import imageio.v3 as iio
import numpy as np
import pytest
from numpy.typing import NDArray

from agents.cli import main
from agents.reproduction import experiments, run
from agents.reproduction.report import FIRST_ORDER_FACTOR, NEWTON_MAX_ITERATIONS
from agents.reproduction.run import count_experiments, reproduce

slow = pytest.mark.slow


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("reproduction")
    outcome = reproduce(out, show_progress=False)
    return out, outcome


def load(out: Path) -> dict[str, Any]:
    return json.loads((out / "results.json").read_text())


@slow
def test_results_json_has_the_documented_form(reproduction: tuple[Path, dict[str, Any]]) -> None:
    results = load(reproduction[0])
    assert set(results["test1"]) == {"newton", "gradient"}
    assert set(results["test2"]) == {"newton", "gradient", "momentum"}
    for entry in results["test1"].values():
        assert set(entry) >= {
            "min_reach_distance",
            "first_joint_sign_changes",
            "first_joint_sign_changes_approach",
            "settle_iteration",
            "iterations",
            "collided",
            "alpha",
        }
        assert isinstance(entry["first_joint_sign_changes"], int) and isinstance(entry["collided"], bool)
        assert 0 <= entry["first_joint_sign_changes_approach"] <= entry["first_joint_sign_changes"]
        assert entry["settle_iteration"] is None or 0 <= entry["settle_iteration"] <= entry["iterations"]
    for entry in results["test2"].values():
        assert set(entry) >= {"iterations", "reached", "collided", "alpha"}
        assert entry["iterations"] is None or isinstance(entry["iterations"], int)


@slow
def test_newton_reaches_test2_goal_within_100_iterations(reproduction: tuple[Path, dict[str, Any]]) -> None:
    newton = load(reproduction[0])["test2"]["newton"]
    assert newton["reached"] and not newton["collided"]
    assert newton["iterations"] <= NEWTON_MAX_ITERATIONS


@slow
@pytest.mark.parametrize("method", ["gradient", "momentum"])
def test_first_order_methods_need_ten_times_newtons_iterations(reproduction: tuple[Path, dict[str, Any]], method: str) -> None:
    test2 = load(reproduction[0])["test2"]
    needed = test2[method]["iterations"]
    floor = needed if needed is not None else experiments.ReproductionConfig().first_order_budget
    assert not test2[method]["collided"]
    assert floor >= FIRST_ORDER_FACTOR * test2["newton"]["iterations"]


@slow
def test_newton_keeps_farther_from_obstacles_and_oscillates_less_in_test1(reproduction: tuple[Path, dict[str, Any]]) -> None:
    test1 = load(reproduction[0])["test1"]
    assert not test1["newton"]["collided"] and not test1["gradient"]["collided"]
    assert test1["newton"]["alpha"] == test1["gradient"]["alpha"]
    assert test1["newton"]["min_reach_distance"] > test1["gradient"]["min_reach_distance"]
    # The acceptance check counts the approach phase: once settled, a normalised step flips every iteration.
    assert test1["newton"]["first_joint_sign_changes_approach"] < test1["gradient"]["first_joint_sign_changes_approach"]


@slow
def test_report_and_figures_are_written(reproduction: tuple[Path, dict[str, Any]]) -> None:
    out, outcome = reproduction
    report = (out / "report.md").read_text()
    for needle in ("Table 2", "Table 4", "0.0540", "18,073", "7,928", "## Parameters", "repulsion_gain"):
        assert needle in report
    assert all(holds for _, holds, _ in outcome["acceptance"])
    for figure in outcome["figures"]:
        image = iio.imread(figure, index=0 if figure.suffix == ".gif" else None)
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100


@slow
def test_a_rerun_reuses_finished_runs_and_gives_the_same_results(
    reproduction: tuple[Path, dict[str, Any]], monkeypatch: pytest.MonkeyPatch
) -> None:
    out, _ = reproduction
    before = load(out)
    calls: list[str] = []
    original = experiments.run_plan

    def counting(method: str, *args: Any, **kwargs: Any) -> Any:
        calls.append(method)
        return original(method, *args, **kwargs)

    monkeypatch.setattr(experiments, "run_plan", counting)
    monkeypatch.setattr(run, "warm_up_kernels", lambda config: None)  # its runs are not cached, by design
    reproduce(out, make_figures=False, show_progress=False)
    after = load(out)
    assert after["test1"] == before["test1"] and after["test2"] == before["test2"]
    # Only the chosen runs are replayed for their paths (2 for Test 1, 3 per Test 2 form); no search run repeats.
    assert len(calls) == 2 + 3 + 3


def test_cli_reproduce_help_and_errors(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["reproduce", "--help"])
    assert exit_info.value.code == 0
    assert "--out" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_info:
        main(["reproduce", "--no-such-flag"])
    assert exit_info.value.code == 2


# A Test 1 run that arrives at iteration 300 (3 mm a step), then chatters between 0.1 m and 0.104 m.
ARRIVE_AND_CHATTER = np.concatenate([1.0 - 0.003 * np.arange(301), 0.1 + 0.004 * (np.arange(1, 301) % 2)])


@pytest.mark.parametrize(
    ("distance", "window", "progress", "expected"),
    [
        # The chatter never beats the closest approach, whatever the window's parity.
        (ARRIVE_AND_CHATTER, 100, 1e-3, 300),
        (ARRIVE_AND_CHATTER, 101, 1e-3, 300),
        (1.0 - 2e-5 * np.arange(1001), 100, 1e-3, None),  # creeps 2 mm per 100 iterations to the end: not settled
        (1.0 - 5e-6 * np.arange(1001), 100, 1e-3, 0),  # creeps 0.5 mm per 100 iterations: settled from the start
        (np.linspace(1.0, 0.5, 50), 100, 1e-3, None),  # shorter than one window
        (np.array([5.0, 4.0, 3.0, 2.0, 1.0, 2.0, 3.0, 4.0, 5.0]), 2, 0.5, 4),  # settles at its minimum, then backs off
        (np.array([3.0, 3.0, 3.0, 2.0, 2.0, 2.0]), 2, 0.5, 3),  # the last window start (K - W) is still allowed
        (np.array([3.0, 3.0, 3.0, 3.0, 2.0]), 2, 0.5, None),  # improves in its last window
        (np.array([3.0, 3.0, 3.0, 3.0, 2.0]), 2, 1.0, 0),  # by no more than progress
    ],
)
def test_find_settle_iteration_on_crafted_runs(
    distance: NDArray[np.float64], window: int, progress: float, expected: int | None
) -> None:
    assert experiments.find_settle_iteration(distance, window, progress) == expected


@pytest.mark.parametrize(
    ("distance", "window", "progress"),
    [(np.ones((3, 3)), 2, 0.1), (np.array([1.0, np.inf]), 1, 0.1), (np.ones(5), 0, 0.1), (np.ones(5), 2, -1.0)],
)
def test_find_settle_iteration_rejects_bad_input(distance: NDArray[np.float64], window: int, progress: float) -> None:
    with pytest.raises(ValueError, match=r"distance|window|progress"):
        experiments.find_settle_iteration(distance, window, progress)


def test_count_experiments() -> None:
    # 2 Test 1 methods + 3 methods in each of the 2 Test 2 forms; the sensitivity grid adds 3 x 2 x 2 sets of 3 methods.
    assert count_experiments(sensitivity=False) == 8
    assert count_experiments(sensitivity=True) == 8 + 36


class RecordingBar:
    """Stands in for tqdm: keeps the total, the updates and every postfix."""

    instances: ClassVar[list[RecordingBar]] = []

    def __init__(self, *args: Any, total: int | None = None, **kwargs: Any) -> None:
        self.total, self.n = total, 0
        self.postfixes: list[str] = []
        RecordingBar.instances.append(self)

    def __enter__(self) -> RecordingBar:
        return self

    def __exit__(self, *args: Any) -> None:
        pass

    def update(self, n: int = 1) -> None:
        self.n += n

    def set_postfix_str(self, text: str) -> None:
        self.postfixes.append(text)


@pytest.mark.parametrize("sensitivity", [False, True])
def test_progress_bar_total_matches_its_updates(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, sensitivity: bool) -> None:
    # Runs of 20 iterations at two step sizes: nothing reaches Test 2's goal, every search walks the whole grid.
    tiny = experiments.ReproductionConfig(
        test1_iterations=20, newton_budget=20, first_order_budget=20, alpha_max=0.01, alpha_min=0.005, refine_steps=1
    )
    RecordingBar.instances = []
    monkeypatch.setattr(run, "tqdm", RecordingBar)
    reproduce(tmp_path, tiny, make_figures=False, sensitivity=sensitivity)
    (bar,) = RecordingBar.instances
    assert bar.total == count_experiments(sensitivity) == bar.n
    assert bar.postfixes[0].startswith("compiling numba kernels")
