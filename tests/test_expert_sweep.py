"""The expert sweep: its grid, its front, and a resumable run."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

import agents.expert_sweep as sweep
from agents.cli import main
from agents.seeds import TEST_SEED, TRAINING_SEEDS


def result(env: str, lookahead: int, success: float, p10: float) -> dict[str, Any]:
    return {"cell": {"env_id": env, "lookahead": lookahead, "repulsion_gain": 1e-5, "rho1": 0.1},
            "success_rate": success, "min_clearance": {"p10": p10}}  # fmt: skip


def test_the_front_keeps_what_nothing_beats_on_both_axes() -> None:
    results = [
        result("a", 0, 0.9, 0.003),  # best success
        result("a", 0, 0.8, 0.010),  # a trade-off
        result("a", 0, 0.7, 0.005),  # beaten by the one above
        result("a", 0, 0.8, 0.010),  # a tie is not beaten
        result("a", 16, 0.5, 0.001),  # another mode: its own front
        result("b", 0, 0.1, 0.001),  # another level
    ]
    assert sweep.on_front(results) == [True, True, False, True, True, True]


def test_the_grid_holds_the_papers_gains_and_validation_is_apart_from_test() -> None:
    cells = sweep.sweep_cells()
    assert len(cells) == 3 * 2 * len(sweep.REPULSION_GAINS) * len(sweep.INFLUENCE_RADII) == len({c.key for c in cells})
    paper = [c for c in cells if c.repulsion_gain == 1e-5 and c.rho1 == 0.1]
    assert len(paper) == 6 and paper[0].potential_params() == sweep.PAPER_SETUP.potential_params
    # Design (< 1,000), training, validation and test ranges never overlap.
    assert 1000 <= TRAINING_SEEDS[0] < TRAINING_SEEDS[1] <= sweep.VALIDATION_SEED and sweep.VALIDATION_SEED + 100_000 <= TEST_SEED


def test_a_sweep_resumes_without_redoing_finished_cells(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cells = sweep.sweep_cells(["NewtonPF/PlanarReachEasy-v1"], [0])[:3]
    first = sweep.run_sweep(tmp_path, cells, episodes=1, progress=False)
    (tmp_path / "cells" / f"{cells[1].key}_n1_s{sweep.VALIDATION_SEED}.json").unlink()  # as if killed before it finished
    calls: list[str] = []
    original = sweep.run_cell

    def counting(cell: sweep.SweepCell, episodes: int, seed: int) -> dict[str, Any]:
        calls.append(cell.key)
        return original(cell, episodes, seed)

    monkeypatch.setattr(sweep, "run_cell", counting)
    second = sweep.run_sweep(tmp_path, cells, episodes=1, progress=False)
    assert calls == [cells[1].key]
    timings = ("step_time_us", "plan_time_ms", "first_step_time_ms")
    strip = lambda rs: [{k: v for k, v in r.items() if k not in timings} for r in rs]  # noqa: E731
    assert strip(first) == strip(second)  # the same seeds give the same episodes
    assert sweep.run_sweep(tmp_path, cells[:1], episodes=2, progress=False)[0]["episodes"] == 2  # never the 1-episode cell
    paths = sweep.write_outputs(tmp_path, second)
    assert json.loads(paths["json"].read_text())["front"] and paths["plot"].stat().st_size > 0
    assert "k_rep" in paths["markdown"].read_text()


def test_cli_expert_sweep_rejects_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    for arguments, message in (
        (["--episodes", "0"], "episodes must be an integer >= 1, got 0"),
        (["--envs", "CartPole-v1"], "--envs takes our ids"),
        (["--lookahead", "-2"], "lookahead must be an integer >= 0, got -2"),
    ):
        with pytest.raises(SystemExit) as exit_info:
            main(["expert-sweep", *arguments, "--quiet"])
        assert exit_info.value.code == 2 and message in capsys.readouterr().err
