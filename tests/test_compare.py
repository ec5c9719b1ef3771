"""``newtonpf compare``: cells, persistence, both backends, and agreement with ``newtonpf eval``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents import comparison
from agents.comparison import Cell, Settings, build_cells, run_comparison, write_outputs
from agents.comparison_report import FIGURES, build_rows, figure
from agents.seeds import TEST_SEED
from agents.statistics import bootstrap_interval

EASY = "NewtonPF/PlanarReachEasy-v1"
#: Figures that are timings: they depend on the machine's load, not on the method.
TIMINGS = ("time_median_us", "time_p95_us")
SETTINGS = Settings(episodes=3)


def _untimed(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{**row, "figures": {k: v for k, v in row["figures"].items() if k not in TIMINGS}} for row in rows]


def _episodes(document: dict[str, Any]) -> list[dict[str, Any]]:
    timed = ("median_step_time_us", "p95_step_time_us")
    return [{k: v for k, v in e.items() if k not in timed} for e in document["summary"]["per_episode"]]


def test_build_cells_orders_controllers_then_learned_and_names_bad_input() -> None:
    cells = build_cells([EASY], ["ppo"], ["newton_reactive", "gradient"], seeds=[0, 1], safety_filter="both")
    assert [(c.method, c.seed, c.safety_filter) for c in cells] == [
        ("newton_reactive", 0, False),
        ("gradient", 0, False),
        ("ppo", 0, False),
        ("ppo", 0, True),
        ("ppo", 1, False),
        ("ppo", 1, True),
    ]
    assert len({c.key for c in cells}) == len(cells)
    with pytest.raises(ValueError, match="NewtonPF/Nope"):
        build_cells(["NewtonPF/Nope"], None, ["newton"])
    with pytest.raises(ValueError, match="'annealing'"):
        build_cells([EASY], None, ["annealing"])
    with pytest.raises(ValueError, match="'a2c'"):
        build_cells([EASY], ["a2c"], [])
    with pytest.raises(ValueError, match="distinct"):
        build_cells([EASY], ["ppo"], [], seeds=[1, 1])
    with pytest.raises(ValueError, match="no shipped sac agent"):
        build_cells([EASY], ["sac"], [], pretrained=True)
    shipped = build_cells([EASY], None, [], pretrained=True)
    assert [(c.method, c.pretrained, c.kind, c.safety_filter) for c in shipped] == [
        ("ppo", "ppo-easy", "pretrained", False),
        ("ppo_ee_goal", "ppo-ee-goal-easy", "pretrained", True),  # shipped from behind the filter: scored behind it
        ("ppo_ee_goal", "ppo-ee-goal-project-easy", "pretrained", "project"),  # and behind the projecting one
        ("ppo_ee_shape", "ppo-ee-shape-easy", "pretrained", True),
    ]
    both = build_cells([EASY], ["ppo_ee_shape"], [], safety_filter="both", pretrained=True)
    assert [c.safety_filter for c in both] == [False, True]
    with pytest.raises(ValueError, match="test_seed"):
        Settings(test_seed=5)


@pytest.mark.parametrize(
    ("trained_behind", "expected"),
    [
        (False, {"off": [False], "on": [True], "both": [False, True]}),
        (True, {"off": [True], "on": [True], "both": [False, True]}),
        ("project", {"off": ["project"], "on": ["project"], "both": [False, "project"]}),
    ],
)
def test_a_shipped_agent_is_scored_behind_the_filter_it_trained_behind(
    trained_behind: bool | str, expected: dict[str, list[bool | str]]
) -> None:
    card = {"name": "tiny", "seed": 3, "safety_filter": trained_behind}
    for mode, settings in expected.items():
        cells = comparison.shipped_cells(EASY, "ppo_ee_goal", card, mode)
        assert [c.safety_filter for c in cells] == settings, mode
        assert all(c.seed == 3 and c.pretrained == "tiny" for c in cells)
    keys = {Cell(EASY, "ppo", 0, setting).key for setting in (False, True, "project")}
    assert len(keys) == 3  # three settings, three files


@pytest.mark.parametrize(("method", "flags"), [("newton_paper", ["--gains", "paper"]), ("gradient", ["--gains", "margin"])])
def test_a_controller_cell_gives_the_metrics_of_newtonpf_eval(tmp_path: Path, method: str, flags: list[str]) -> None:
    from agents.cli import main

    (document,) = run_comparison(tmp_path, [Cell(EASY, method)], SETTINGS, progress=False)
    assert document["status"] == "done"
    controller = comparison.CONTROLLER_METHODS[method][0]
    code = main(
        ["eval", "--env", EASY, "--controller", controller, "--lookahead", "0", *flags, "--episodes", str(SETTINGS.episodes),
         "--seed", str(SETTINGS.test_seed), "--json", str(tmp_path / "eval.json"), "--quiet"]
    )  # fmt: skip
    assert code == 0
    direct = json.loads((tmp_path / "eval.json").read_text())
    assert _episodes(document) == _episodes({"summary": direct})
    for key in ("success_rate", "collision_rate", "mean_return", "mean_steps", "mean_cost", "min_clearance", "gains"):
        assert document["summary"][key] == direct[key]
    assert document["versions"]["gym-newtonpf"]


def test_both_backends_give_the_same_figures(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    cells = build_cells([EASY], ["ppo"], ["newton_reactive"], pretrained=True)
    local = run_comparison(tmp_path / "local", cells, SETTINGS, "local", workers=2, progress=False)
    ray = run_comparison(tmp_path / "ray", cells, SETTINGS, "ray", workers=2, progress=False)
    assert all(d["status"] == "done" for d in local + ray)
    assert [_episodes(d) for d in local] == [_episodes(d) for d in ray]
    assert _untimed(build_rows(local)) == _untimed(build_rows(ray))


def test_a_rerun_skips_finished_cells_and_ends_where_an_uninterrupted_run_does(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cells = [Cell(EASY, "newton_reactive"), Cell(EASY, "gradient")]
    real = comparison.execute_cell
    calls: list[str] = []

    def interrupted(cell: Cell, *args: Any, **kwargs: Any) -> dict[str, Any]:
        if cell.method == "gradient":
            raise KeyboardInterrupt  # the run is killed in its second cell
        calls.append(cell.key)
        return real(cell, *args, **kwargs)

    monkeypatch.setattr(comparison, "execute_cell", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_comparison(tmp_path / "killed", cells, SETTINGS, progress=False)
    assert calls == [cells[0].key]
    first = comparison.cell_path(tmp_path / "killed", cells[0], SETTINGS).read_text()

    def counted(cell: Cell, *args: Any, **kwargs: Any) -> dict[str, Any]:
        calls.append(cell.key)
        return real(cell, *args, **kwargs)

    monkeypatch.setattr(comparison, "execute_cell", counted)
    resumed = run_comparison(tmp_path / "killed", cells, SETTINGS, progress=False)
    assert calls == [cells[0].key, cells[1].key]  # the finished cell was not run again
    assert comparison.cell_path(tmp_path / "killed", cells[0], SETTINGS).read_text() == first
    whole = run_comparison(tmp_path / "whole", cells, SETTINGS, progress=False)
    assert _untimed(build_rows(resumed)) == _untimed(build_rows(whole))


def test_a_failing_cell_is_recorded_and_the_others_go_on(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import agents.training

    def broken(*args: Any, **kwargs: Any) -> dict[str, Any]:
        raise RuntimeError("out of disk")

    monkeypatch.setattr(agents.training, "train_any", broken)
    cells = [Cell(EASY, "ppo", seed=0), Cell(EASY, "newton_reactive")]
    documents = run_comparison(tmp_path, cells, SETTINGS, progress=False)
    assert [d["status"] for d in documents] == ["failed", "done"]
    assert "out of disk" in documents[0]["error"]
    rows = build_rows(documents)
    assert rows[0]["failed"] == [{"seed": 0, "error": "RuntimeError: out of disk"}]
    assert all(value is None for value in rows[0]["figures"].values())
    assert rows[1]["figures"]["success"] is not None


def test_a_trained_cell_trains_then_scores_its_best_checkpoint(tmp_path: Path) -> None:
    cell = Cell(EASY, "ppo", seed=0)
    settings = Settings(episodes=2, steps=256, eval_episodes=1, eval_freq=128)
    (document,) = run_comparison(tmp_path, [cell], settings, progress=False)
    assert document["status"] == "done", document.get("traceback")
    training = document["training"]
    assert training["steps"] == 256 and training["metrics"][-1]["timesteps"] >= 256
    assert Path(training["folder"], "best_model.zip").is_file()
    assert document["summary"]["controller"].endswith("best_model.zip")
    paths = write_outputs(tmp_path, [document], settings, gif=False)
    assert "learning_curves" in paths and paths["learning_curves"].stat().st_size > 0


def test_figures_are_means_of_per_seed_statistics() -> None:
    rng = np.random.default_rng(3)
    cells = [
        {"summary": {"per_episode": [{"min_clearance": float(c), "success": True} for c in rng.normal(0.03, 0.01, 40)]}}
        for _ in range(3)
    ]
    per_seed = [np.array([e["min_clearance"] for e in c["summary"]["per_episode"]]) for c in cells]
    p05 = figure(cells, "min_clearance_p05")
    assert p05 is not None
    assert p05["mean"] == pytest.approx(np.mean([np.percentile(v, 5) for v in per_seed]))
    assert p05["ci95"][0] <= p05["mean"] <= p05["ci95"][1]
    mean = figure(cells, "min_clearance")
    assert mean is not None and mean["mean"] == pytest.approx(np.mean([v.mean() for v in per_seed]))
    assert set(FIGURES) >= {"success", "collision", "cost", "steps_to_goal", "path_length", "oscillation"}


def test_the_percentile_bootstrap_covers_a_known_quantile() -> None:
    # The 10th percentile of N(0, 1) is -1.2816; 200 samples of 150 episodes each.
    rng = np.random.default_rng(11)
    true = -1.2815515655446004
    hits = 0
    for trial in range(200):
        sample = rng.normal(size=150)
        _, (low, high) = bootstrap_interval(
            [sample], resamples=400, seed=trial, statistic=lambda v: np.percentile(v, 10, axis=-1)
        )
        hits += low <= true <= high
    assert 0.88 <= hits / 200 <= 0.99


def test_the_cli_writes_the_table_and_refuses_a_budget_with_pretrained(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from agents.cli import main

    with pytest.raises(SystemExit) as error:
        main(["compare", "--pretrained", "--steps", "10", "--out", str(tmp_path)])
    assert error.value.code == 2
    assert "--steps" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["compare", "--pretrained", "--seeds", "1", "--out", str(tmp_path)])
    assert "--seeds" in capsys.readouterr().err
    # The controllers as the issue writes them, comma-separated (spaces work too).
    arguments = ["compare", "--envs", EASY, "--controllers", "newton_reactive,gradient", "--episodes", "2"]
    code = main([*arguments, "--out", str(tmp_path), "--quiet"])
    assert code == 0
    assert "newton_reactive" in capsys.readouterr().out
    document = json.loads((tmp_path / "comparison.json").read_text())
    assert [row["method"] for row in document["rows"]] == ["newton_reactive", "gradient"]
    table = (tmp_path / "comparison.md").read_text()
    assert "| newton_reactive | off | 1 x 2 |" in table and "| gradient | off | 1 x 2 |" in table
    assert (tmp_path / "success_vs_clearance.png").is_file()


def test_budgets_are_one_for_all_or_one_per_algorithm(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from agents.cli import main

    per_algo = Settings(steps={"ppo": 1000, "sac": 50})
    assert (per_algo.budget("ppo"), per_algo.budget("sac"), per_algo.budget("td3")) == (1000, 50, None)
    assert Settings(steps=300).budget("waypoint") is None  # its budget is its config's training scenes
    assert per_algo.tag(Cell(EASY, "ppo")) != per_algo.tag(Cell(EASY, "sac"))
    with pytest.raises(ValueError, match="'a2c'"):
        Settings(steps={"a2c": 10})
    with pytest.raises(ValueError, match="steps\\['ppo'\\]"):
        Settings(steps={"ppo": 0})
    with pytest.raises(ValueError, match="waypoint takes no steps"):
        Settings(steps={"waypoint": 10})
    for bad in (["ppo=many"], ["ppo=10", "20"], ["ten"], ["ppo=10", "ppo=20"]):
        with pytest.raises(SystemExit) as error:
            main(["compare", "--envs", EASY, "--agents", "ppo", "--steps", *bad, "--out", str(tmp_path)])
        assert error.value.code == 2
        assert "--steps" in capsys.readouterr().err


def test_learning_curves_leave_out_runs_not_measured_in_env_steps(tmp_path: Path) -> None:
    from agents.comparison_plots import plot_learning_curves

    def document(method: str, metrics: list[dict[str, Any]]) -> dict[str, Any]:
        episodes = [{"seed": 1, "success": True, "collision": False, "steps": 5, "min_clearance": 0.03, "path_length": 1.0,
                     "oscillation_index": 0.0, "cost": 0.0, "median_step_time_us": 1.0, "p95_step_time_us": 2.0}]  # fmt: skip
        cell = {"env_id": EASY, "method": method, "seed": 0, "safety_filter": False, "pretrained": None}
        return {"cell": cell, "kind": "trained", "status": "done", "summary": {"per_episode": episodes},
                "training": {"metrics": metrics, "steps": None}}  # fmt: skip

    waypoint = document("waypoint", [{"scenes": 2000, "success_rate": 0.8, "min_clearance_p10": 0.02}])
    rows = build_rows([waypoint])
    assert plot_learning_curves([waypoint], rows, tmp_path / "none.png") is None
    ppo = document("ppo", [{"timesteps": t, "success_rate": 0.0, "min_clearance_p10": 0.01} for t in (10, 20)])
    path = plot_learning_curves([waypoint, ppo], build_rows([waypoint, ppo]), tmp_path / "curves.png")
    assert path is not None and path.stat().st_size > 0


def test_every_method_of_a_full_comparison_gets_its_own_colour() -> None:
    from agents.comparison_plots import _colours

    # Five controllers and the shipped agents' methods and filters: more than ten labels, as the published plot has.
    rows = [{"method": f"method_{i}", "safety_filter": (False, True, "project")[i % 3]} for i in range(20)]
    colours = _colours(rows)
    assert len(colours) == 20
    assert len(set(colours.values())) == 20


def test_two_shipped_agents_of_one_algorithm_keep_their_own_rows() -> None:
    from agents.comparison_report import format_markdown, format_table

    def document(name: str, setting: bool | str, success: bool) -> dict[str, Any]:
        episodes = [{"seed": 1, "success": success, "collision": False, "steps": 5, "min_clearance": 0.03, "path_length": 1.0,
                     "oscillation_index": 0.0, "cost": 0.0, "median_step_time_us": 1.0, "p95_step_time_us": 2.0}]  # fmt: skip
        cell = {"env_id": EASY, "method": "ppo_ee_goal", "seed": 0, "safety_filter": setting, "pretrained": name}
        return {"cell": cell, "kind": "trained", "status": "done", "summary": {"per_episode": episodes}}

    # Both scored without a filter ("--safety-filter both"): one row each, not one row of two seeds.
    rows = build_rows([document("a", False, True), document("b", False, False), document("b", "project", True)])
    expected = [("a", False, [0]), ("b", False, [0]), ("b", "project", [0])]
    assert [(r["pretrained"], r["safety_filter"], r["seeds"]) for r in rows] == expected
    assert [r["figures"]["success"]["mean"] for r in rows] == [1.0, 0.0, 1.0]
    assert "| ppo_ee_goal | project |" in format_markdown(rows, {"episodes": 1, "test_seed": TEST_SEED})
    assert " project " in format_table(rows).splitlines()[-1]


def test_the_run_folder_depends_on_training_inputs_only() -> None:
    out = Path("/nowhere")
    cell = Cell(EASY, "ppo", seed=1)
    assert comparison.run_folder(out, cell, Settings(episodes=3)) == comparison.run_folder(out, cell, Settings(episodes=1100))
    assert comparison.run_folder(out, cell, Settings(steps=10)) != comparison.run_folder(out, cell, Settings(steps=20))
    bc, bc_filtered = Cell(EASY, "bc"), Cell(EASY, "bc", safety_filter=True)
    # The two may train at once in a pool: never in one folder, though BC trains without the filter either way.
    assert comparison.run_folder(out, bc, SETTINGS) != comparison.run_folder(out, bc_filtered, SETTINGS)
    # The validation interval is RL's alone.
    assert comparison.run_folder(out, bc, SETTINGS) == comparison.run_folder(out, bc, Settings(episodes=3, eval_freq=500))
    assert comparison.run_folder(out, cell, SETTINGS) != comparison.run_folder(out, cell, Settings(episodes=3, eval_freq=500))


def test_a_cells_training_progress_counts_steps_or_waypoint_scenes(tmp_path: Path) -> None:
    from agents.waypoints import CHUNK_SCENES

    rl, waypoint = tmp_path / "rl", tmp_path / "waypoint"
    (rl / "checkpoint").mkdir(parents=True)
    (rl / "config.json").write_text(json.dumps({"algo": "ppo", "steps": 4000}))
    assert comparison._training_progress(rl) == (0, 4000)  # nothing checkpointed yet
    (rl / "checkpoint" / "state.json").write_text(json.dumps({"timesteps": 2048}))
    assert comparison._training_progress(rl) == (2048, 4000)
    (waypoint / "outcomes").mkdir(parents=True)
    (waypoint / "config.json").write_text(json.dumps({"algo": "waypoint", "hyperparams": {"n_scenes": 120}}))
    for name in ("scenes_000000.npz", "scenes_000050.npz", "scenes_000100.npz.partial.npz"):
        (waypoint / "outcomes" / name).write_bytes(b"")
    assert comparison._training_progress(waypoint) == (2 * CHUNK_SCENES, 120)  # a partial chunk is not done
    (waypoint / "outcomes" / "scenes_000100.npz").write_bytes(b"")
    assert comparison._training_progress(waypoint) == (120, 120)  # the last chunk holds the 20 left
    # An ensemble counts its members' scenes, each member's at most its n_scenes.
    ensemble = tmp_path / "ensemble"
    ensemble.mkdir()
    (ensemble / "config.json").write_text(json.dumps({"algo": "waypoint", "hyperparams": {"n_scenes": 120, "ensemble": 2}}))
    for member, chunks in (("seed_0", 3), ("seed_1", 1)):
        (ensemble / "members" / member / "outcomes").mkdir(parents=True)
        for index in range(chunks):
            (ensemble / "members" / member / "outcomes" / f"scenes_{CHUNK_SCENES * index:06d}.npz").write_bytes(b"")
    assert comparison._training_progress(ensemble) == (120 + CHUNK_SCENES, 240)
    assert comparison._training_progress(tmp_path / "missing") == (0, None)
