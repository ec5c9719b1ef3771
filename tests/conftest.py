"""Shared helpers: random chains and scenes, central finite differences, and killing a run mid-training."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from controllers import SerialChain


def central_difference(
    function: Callable[[NDArray[np.float64]], NDArray[np.float64] | float], x: NDArray[np.float64], h: float = 1e-6
) -> NDArray[np.float64]:
    """Jacobian of ``function`` at ``x`` by central differences, shape ``output.shape + x.shape``."""
    x = np.asarray(x, dtype=np.float64)
    columns = []
    for index in range(x.size):
        step = np.zeros_like(x)
        step.flat[index] = h
        columns.append((np.asarray(function(x + step)) - np.asarray(function(x - step))) / (2.0 * h))
    return np.stack(columns, axis=-1).reshape(np.shape(function(x)) + x.shape)


def random_rotation(rng: np.random.Generator) -> NDArray[np.float64]:
    """A uniformly random rotation matrix."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def random_chain(rng: np.random.Generator, n: int, link_radius: float = 0.02) -> SerialChain:
    """A general 3D serial chain: random axes, offsets and link segments."""
    offsets = rng.normal(scale=0.15, size=(n, 3))
    offsets[0] = rng.normal(scale=0.05, size=3)
    segments = np.zeros((n, 2, 3))
    segments[:, 1] = np.roll(offsets, -1, axis=0)
    segments[-1, 1] = rng.normal(scale=0.15, size=3)
    return SerialChain(
        joint_positions=offsets,
        joint_rotations=np.stack([random_rotation(rng) for _ in range(n)]),
        joint_axes=rng.normal(size=(n, 3)),
        link_segments=segments,
        link_radii=np.full(n, link_radius),
        ee_point=segments[-1, 1],
        joint_limits=np.tile([-np.pi, np.pi], (n, 1)),
        base_position=rng.normal(scale=0.1, size=3),
        base_rotation=random_rotation(rng),
    )


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20260213)


@pytest.fixture(autouse=True, scope="session")
def _sb3_logs_in_a_temporary_folder(tmp_path_factory: pytest.TempPathFactory) -> None:
    # SB3's logger makes a dated folder under the system's temp directory for every model, even when it writes nothing.
    import os

    os.environ["SB3_LOGDIR"] = str(tmp_path_factory.mktemp("sb3_logs"))


def kill_when_checkpointed(
    command: list[str], state: Path, ready: Callable[[dict[str, Any]], bool], timeout_s: float
) -> dict[str, Any]:
    """Start ``command``, SIGKILL it once its checkpoint ``state`` (a JSON file) satisfies ``ready``; that state.

    Fails the test if the run ends on its own first, or if the checkpoint is not ready within ``timeout_s``.
    """
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and process.poll() is None:
        if state.is_file() and ready(json.loads(state.read_text())):
            break
        time.sleep(0.05)
    assert process.poll() is None, "the run ended before it could be killed"
    process.send_signal(signal.SIGKILL)
    process.wait()
    saved: dict[str, Any] = json.loads(state.read_text())
    assert ready(saved), f"the checkpoint was not ready within {timeout_s} s: {saved}"
    return saved
