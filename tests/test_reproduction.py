"""The paper reproduction: its acceptance list, its outputs, and resuming an interrupted run."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import imageio.v3 as iio
import pytest

from agents.cli import main
from agents.reproduction import experiments
from agents.reproduction.report import FIRST_ORDER_FACTOR, NEWTON_MAX_ITERATIONS
from agents.reproduction.run import reproduce

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("reproduction")
    outcome = reproduce(out, show_progress=False)
    return out, outcome


def load(out: Path) -> dict[str, Any]:
    return json.loads((out / "results.json").read_text())


def test_results_json_has_the_documented_form(reproduction: tuple[Path, dict[str, Any]]) -> None:
    results = load(reproduction[0])
    assert set(results["test1"]) == {"newton", "gradient"}
    assert set(results["test2"]) == {"newton", "gradient", "momentum"}
    for entry in results["test1"].values():
        assert set(entry) >= {"min_reach_distance", "first_joint_sign_changes", "iterations", "collided", "alpha"}
        assert isinstance(entry["first_joint_sign_changes"], int) and isinstance(entry["collided"], bool)
    for entry in results["test2"].values():
        assert set(entry) >= {"iterations", "reached", "collided", "alpha"}
        assert entry["iterations"] is None or isinstance(entry["iterations"], int)


def test_newton_reaches_test2_goal_within_100_iterations(reproduction: tuple[Path, dict[str, Any]]) -> None:
    newton = load(reproduction[0])["test2"]["newton"]
    assert newton["reached"] and not newton["collided"]
    assert newton["iterations"] <= NEWTON_MAX_ITERATIONS


@pytest.mark.parametrize("method", ["gradient", "momentum"])
def test_first_order_methods_need_ten_times_newtons_iterations(reproduction: tuple[Path, dict[str, Any]], method: str) -> None:
    test2 = load(reproduction[0])["test2"]
    needed = test2[method]["iterations"]
    floor = needed if needed is not None else experiments.ReproductionConfig().first_order_budget
    assert not test2[method]["collided"]
    assert floor >= FIRST_ORDER_FACTOR * test2["newton"]["iterations"]


def test_newton_keeps_farther_from_obstacles_and_oscillates_less_in_test1(reproduction: tuple[Path, dict[str, Any]]) -> None:
    test1 = load(reproduction[0])["test1"]
    assert not test1["newton"]["collided"] and not test1["gradient"]["collided"]
    assert test1["newton"]["alpha"] == test1["gradient"]["alpha"]
    assert test1["newton"]["min_reach_distance"] > test1["gradient"]["min_reach_distance"]
    assert test1["newton"]["first_joint_sign_changes"] < test1["gradient"]["first_joint_sign_changes"]


def test_report_and_figures_are_written(reproduction: tuple[Path, dict[str, Any]]) -> None:
    out, outcome = reproduction
    report = (out / "report.md").read_text()
    for needle in ("Table 2", "Table 4", "0.0540", "18,073", "7,928", "## Parameters", "repulsion_gain"):
        assert needle in report
    assert all(holds for _, holds, _ in outcome["acceptance"])
    for figure in outcome["figures"]:
        image = iio.imread(figure, index=0 if figure.suffix == ".gif" else None)
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100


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
