"""The package layering: controllers is simulator-agnostic, agents sits on top."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN_IN_CONTROLLERS = {
    "pybullet",
    "pybullet_data",
    "gymnasium",
    "gym",
    "torch",
    "stable_baselines3",
    "matplotlib",
    "imageio",
}
ALLOWED_THIRD_PARTY_IN_CONTROLLERS = {"numpy", "numba", "scipy", "fcl"}


def imported_top_level_modules(package: str) -> dict[str, set[str]]:
    """Top-level module names imported by each file of ``package``, found by parsing (not importing)."""
    found: dict[str, set[str]] = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        names: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names.add(node.module.split(".")[0])
        found[str(path.relative_to(ROOT))] = names
    return found


def test_importing_controllers_loads_no_simulator_or_learning_library() -> None:
    code = (
        "import sys, controllers, controllers.paper, controllers.planner\n"
        f"bad = sorted(m for m in {sorted(FORBIDDEN_IN_CONTROLLERS)!r} if m in sys.modules)\n"
        "print(','.join(bad))\n"
    )
    output = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert output.stdout.strip() == ""


def test_controllers_sources_import_only_numpy_numba_scipy_fcl_and_the_standard_library() -> None:
    allowed = ALLOWED_THIRD_PARTY_IN_CONTROLLERS | set(sys.stdlib_module_names) | {"controllers"}
    offenders = {path: names - allowed for path, names in imported_top_level_modules("controllers").items() if names - allowed}
    assert offenders == {}


@pytest.mark.parametrize("package, forbidden", [("controllers", {"gym_newtonpf", "agents"}), ("gym_newtonpf", {"agents"})])
def test_lower_layers_never_import_higher_ones(package: str, forbidden: set[str]) -> None:
    offenders = {path: names & forbidden for path, names in imported_top_level_modules(package).items() if names & forbidden}
    assert offenders == {}


def test_only_the_simulation_module_imports_pybullet() -> None:
    importers = {
        path for path, names in imported_top_level_modules("gym_newtonpf").items() if names & {"pybullet", "pybullet_utils"}
    }
    assert importers == {"gym_newtonpf/simulation.py"}


def test_the_command_line_starts_without_the_rl_extra() -> None:
    # The README's first command installs only the core: the parser, and reproduce with it, must not need
    # torch, stable-baselines3, pyyaml, rich or tensorboard. A subprocess with them blocked stands in for that install.
    import subprocess
    import sys

    blocked = ("torch", "stable_baselines3", "yaml", "rich", "tensorboard", "rl_zoo3")
    code = (
        "import sys\n"
        f"for name in {blocked!r}: sys.modules[name] = None\n"
        "from agents.cli import build_parser\n"
        "args = build_parser().parse_args(['reproduce', '--out', 'x'])\n"
        "import agents.reproduction.run, agents.evaluation, agents.training, agents.imitation, agents.waypoints\n"
        "print(args.command)\n"
    )
    finished = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert finished.returncode == 0, finished.stderr[-2000:]
    assert finished.stdout.strip().endswith("reproduce")
