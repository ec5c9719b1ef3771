"""What a benchmark's figures were measured on, shared by the scripts in this folder."""

from __future__ import annotations

import platform
from pathlib import Path

import numpy as np


def machine(pinned_cpus: int | None) -> dict[str, object]:
    """The CPU model, the Python and numpy versions, and how many CPUs the run was pinned to (``None``: not pinned)."""
    model = ""
    if Path("/proc/cpuinfo").exists():
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        model = next((line.split(":", 1)[1].strip() for line in lines if "model name" in line), "")
    return {
        "cpu": model or platform.processor(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "pinned_cpus": pinned_cpus,
    }
