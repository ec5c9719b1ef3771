"""Input checks shared by the package.

Every public constructor and entry point validates what it is given and raises
:class:`ValueError` with a message that names the offending argument, shows the
bad value and states the valid range. Nothing is clamped silently.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray


def as_finite_array(name: str, value: ArrayLike, shape: tuple[int | None, ...]) -> NDArray[np.float64]:
    """Return ``value`` as a read-only float64 array of the given shape.

    Args:
        name: Argument name used in the error message.
        value: Anything :func:`numpy.asarray` accepts.
        shape: Expected shape; ``None`` entries accept any length on that axis.

    Raises:
        ValueError: If the shape differs or an entry is NaN or infinite.
    """
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be numeric, got {value!r}") from error
    if array.ndim != len(shape) or any(
        expected is not None and actual != expected for actual, expected in zip(array.shape, shape, strict=True)
    ):
        wanted = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
        raise ValueError(f"{name} must have shape {wanted}, got shape {array.shape}")
    if not np.isfinite(array).all():
        bad = np.argwhere(~np.isfinite(array))[0]
        index = tuple(int(i) for i in bad)
        raise ValueError(f"{name} must be finite, got {array[index]} at index {index if len(index) > 1 else index[0]}")
    array.setflags(write=False)
    return array


def check_finite_scalar(name: str, value: Any) -> float:
    """Return ``value`` as a finite float, or raise :class:`ValueError`."""
    try:
        number = float(value)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be a real number, got {value!r}") from error
    if not math.isfinite(number):
        raise ValueError(f"{name} must be finite, got {number}")
    return number


def check_positive(name: str, value: Any) -> float:
    """Return ``value`` as a float in (0, inf), or raise :class:`ValueError`."""
    number = check_finite_scalar(name, value)
    if number <= 0.0:
        raise ValueError(f"{name} must be > 0, got {number}")
    return number


def check_non_negative(name: str, value: Any) -> float:
    """Return ``value`` as a float in [0, inf), or raise :class:`ValueError`."""
    number = check_finite_scalar(name, value)
    if number < 0.0:
        raise ValueError(f"{name} must be >= 0, got {number}")
    return number


def check_in_range(name: str, value: Any, low: float, high: float, *, low_open: bool = False, high_open: bool = False) -> float:
    """Return ``value`` as a float in the given interval, or raise :class:`ValueError`."""
    number = check_finite_scalar(name, value)
    below = number <= low if low_open else number < low
    above = number >= high if high_open else number > high
    if below or above:
        interval = f"{'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"
        raise ValueError(f"{name} must lie in {interval}, got {number}")
    return number


def check_positive_int(name: str, value: Any, minimum: int = 1) -> int:
    """Return ``value`` as an int >= ``minimum``, or raise :class:`ValueError`."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value}")
    return int(value)


def freeze(array: NDArray[Any]) -> NDArray[Any]:
    """Mark ``array`` read-only and return it (frozen dataclasses hold arrays)."""
    array.setflags(write=False)
    return array
