"""``newtonpf`` answers bad input with one line and exit status 2; the Wilson interval covers as it should."""

from __future__ import annotations

import json
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from agents.cli import main
from agents.evaluation import evaluate, wrap_env
from agents.statistics import bootstrap_interval, half_width, wilson_interval


@pytest.mark.parametrize(
    "arguments, message",
    [
        (
            ["--env", "NewtonPF/NoSuchTask-v1"],
            r"env 'NewtonPF/NoSuchTask-v1' is not registered; ours are NewtonPF/PlanarReach-v1",
        ),
        (["--env", "NewtonPF/PlanarReach-v0"], r"env 'NewtonPF/PlanarReach-v0' is not registered"),
        (["--env", "CartPole-v1"], r"env 'CartPole-v1' is not a gym_newtonpf environment \(.*CartPoleEnv\)"),
        (["--env", "CartPole-v1", "--env-kwargs", "n_links=3"], "env 'CartPole-v1' is not a gym_newtonpf environment"),
        (["--env", "NewtonPF/PlanarReach-v1", "--env-kwargs", "difficulty=[1]"], r"difficulty must be one of .* got \[1\]"),
        (["--env", "NewtonPF/PlanarReach-v1", "--episodes", "0"], "episodes must be an integer >= 1, got 0"),
        (["--env", "NewtonPF/PlanarReach-v1", "--seed", "-1"], "seed must be an integer >= 0, got -1"),
        (["--env", "NewtonPF/PlanarReach-v1", "--lookahead", "-1"], "lookahead must be an integer >= 0, got -1"),
        (
            ["--env", "NewtonPF/PlanarReach-v1", "--env-kwargs", "n_links"],
            "--env-kwargs entries must look like key=value, got 'n_links'",
        ),
        (
            ["--env", "NewtonPF/PlanarReach-v1", "--env-kwargs", "colour=1"],
            r"env kwargs \['colour'\] are not arguments of .*valid: n_links",
        ),
        (["--env", "NewtonPF/PlanarReach-v1", "--env-kwargs", "n_links=1"], "the arm is too short for 'medium' scenes"),
        (
            ["--env", "NewtonPF/PlanarReach-v1", "--env-kwargs", "n_links=500"],
            r"n_links must be an integer in \[1, 126\], got 500",
        ),
        (["--env", "NewtonPF/PlanarReachTest1-v1", "--env-kwargs", "n_obstacles=3"], "n_obstacles applies to random scenes only"),
        (["--env", "NewtonPF/PlanarReach-v1", "--episodes", "many"], "argument --episodes: invalid int value: 'many'"),
        (["--env", "NewtonPF/PlanarReach-v1", "--damping", "0"], r"--damping must be a finite number > 0 \[m\^2\], got 0\.0"),
        # The pairing is checked before any episode runs, whatever the order of the controllers.
        (
            ["--env", "NewtonPF/PlanarReach-v1", "--controller", "newton", "gradient", "--damping", "10"],
            r"--damping applies to Newton's method only: .* got the controllers: newton, gradient",
        ),
        (
            ["--env", "NewtonPF/PlanarReach-v1", "--agent", "pretrained:dagger-medium", "--damping", "10"],
            r"--damping applies to Newton's method only: .* got the controllers: none \(only --agent\)",
        ),
        (
            ["--env", "NewtonPF/PlanarReach-v1", "--safety-filter", "slide"],
            r"argument --safety-filter: invalid choice: 'slide' \(choose from '?scale'?, '?project'?\)",
        ),
    ],
)
def test_eval_reports_bad_input_in_one_line_with_status_2(
    arguments: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(
            ["eval", *arguments, "--episodes", "1", "--quiet"]
            if "--episodes" not in arguments
            else ["eval", *arguments, "--quiet"]
        )
    assert exit_info.value.code == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and error.startswith("newtonpf eval: error: ")
    assert "Traceback" not in error
    assert re.search(message, error), error


def test_wilson_interval_matches_the_closed_form_and_its_ends() -> None:
    # 97 of 100, by the formula of Wilson (1927) worked by hand: centre (0.97 + 1.92/200) / 1.0384.
    z = 1.959963984540054
    centre, spread = 0.97 + z * z / 200, z * np.sqrt(0.97 * 0.03 / 100 + z * z / 40000)
    low, high = wilson_interval(97, 100)
    assert low == pytest.approx((centre - spread) / (1 + z * z / 100), abs=1e-12)
    assert high == pytest.approx((centre + spread) / (1 + z * z / 100), abs=1e-12)
    assert 0.91 < low < 0.92 and 0.98 < high < 0.99
    assert wilson_interval(0, 50)[0] == 0.0 and wilson_interval(50, 50)[1] == 1.0
    assert wilson_interval(0, 50)[1] > 0.0 and wilson_interval(50, 50)[0] < 1.0  # never a point at 0 % or 100 %
    # The README's sample sizes: 1,100 episodes give at most ±3 points anywhere; 130 suffice at 0 % or 100 %.
    assert max(half_width(wilson_interval(k, 1100), k / 1100) for k in range(1101)) <= 0.03
    assert half_width(wilson_interval(0, 130), 0.0) <= 0.03 and half_width(wilson_interval(130, 130), 1.0) <= 0.03
    assert max(half_width(wilson_interval(k, 1000), k / 1000) for k in range(1001)) > 0.03


@pytest.mark.parametrize("p, n", [(0.5, 200), (0.9, 400), (0.97, 150)])
def test_wilson_interval_covers_the_true_rate_about_95_percent_of_the_time(p: float, n: int) -> None:
    rng = np.random.default_rng(11)
    draws = rng.binomial(n, p, size=4000)
    covered = np.mean([low <= p <= high for low, high in (wilson_interval(int(k), n) for k in draws)])
    # 4,000 repeats: the coverage is estimated to about ±0.7 points; Wilson's is close to nominal at these n.
    assert 0.93 <= covered <= 0.975, covered


@pytest.mark.parametrize(
    "successes, trials, message",
    [
        (3, 0, "trials must be an integer >= 1"),
        (5, 4, r"successes must lie in \[0, trials = 4\], got 5"),
        (-1, 4, "successes must be an integer >= 0"),
    ],
)
def test_wilson_interval_rejects_bad_counts(successes: int, trials: int, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        wilson_interval(successes, trials)


def test_evaluate_writes_the_intervals() -> None:
    summary = evaluate("NewtonPF/PlanarReachTest2-v1", "zero", episodes=3, seed=0, progress=False)
    assert summary["success_rate"] == 0.0 and summary["success_ci95"] == list(wilson_interval(0, 3))
    assert summary["collision_ci95"] == list(wilson_interval(0, 3))


def test_eval_records_which_safety_filter_it_ran_behind(tmp_path: Path) -> None:
    for flags, recorded in (([], False), (["--safety-filter"], True), (["--safety-filter", "project"], "project")):
        out = tmp_path / "eval.json"
        arguments = ["eval", "--env", "NewtonPF/PlanarReachTest2-v1", "--controller", "random", "--episodes", "1"]
        assert main([*arguments, *flags, "--json", str(out), "--quiet"]) == 0
        assert json.loads(out.read_text())["safety_filter"] == recorded, flags
    for setting, mode in ((True, "scale"), ("scale", "scale"), ("project", "project")):
        assert wrap_env(gym.make("NewtonPF/PlanarReachTest2-v1"), None, setting).mode == mode
    with pytest.raises(ValueError, match=r"safety_filter must be a bool or one of 'scale', 'project', got 'on'"):
        evaluate("NewtonPF/PlanarReachTest2-v1", "zero", episodes=1, seed=0, progress=False, safety_filter="on")


def test_the_bootstrap_interval_covers_a_known_mean_about_95_percent_of_the_time() -> None:
    # Three seeds of 200 Bernoulli(0.3) episodes, 300 times over: the true mean is 0.3.
    rng = np.random.default_rng(7)
    trials = 300
    covered = 0
    for trial in range(trials):
        groups = [rng.random(200) < 0.3 for _ in range(3)]
        estimate, (low, high) = bootstrap_interval(groups, resamples=1000, seed=trial)
        assert low <= estimate <= high
        covered += low <= 0.3 <= high
    # 95 % coverage gives 285 of 300 on average, with a standard deviation of 3.8: 3 sigmas either side.
    assert 273 <= covered <= 297


def test_the_bootstrap_resamples_seeds_then_their_episodes() -> None:
    # Two seeds that disagree completely: the per-seed means are 0 and 1, so resampled means span [0, 1].
    estimate, (low, high) = bootstrap_interval([np.zeros(50), np.ones(50)], resamples=2000, seed=0)
    assert estimate == 0.5 and low == 0.0 and high == 1.0
    # One seed: the ordinary bootstrap, close to the normal interval of a mean.
    values = np.random.default_rng(1).normal(2.0, 1.0, 400)
    estimate, (low, high) = bootstrap_interval([values], resamples=4000, seed=0)
    assert estimate == pytest.approx(values.mean())
    assert high - low == pytest.approx(2 * 1.96 * values.std() / np.sqrt(400), rel=0.1)
    assert bootstrap_interval([values], seed=3) == bootstrap_interval([values], seed=3)
    with pytest.raises(ValueError, match="groups must hold at least one seed's values"):
        bootstrap_interval([])
    with pytest.raises(ValueError, match=r"groups\[1\] must be a non-empty array of finite values, got 0 values"):
        bootstrap_interval([values, []])
    with pytest.raises(ValueError, match=r"level must lie in \(0, 1\), got 1.5"):
        bootstrap_interval([values], level=1.5)
