"""Small-vector helpers for the compiled kernels.

Inside kernels, 3-vectors are tuples of three floats and 3x3 matrices are
row-major tuples of nine. Tuples are values: creating and passing them costs no
allocation and no reference counting, which array slices do (tens of
nanoseconds per call, most of a pair query's cost).
"""

from __future__ import annotations

import numpy as np

from controllers._jit import jit_inline

IDENTITY9 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


@jit_inline
def row3(array, i):  # type: ignore[no-untyped-def]
    """``array[i, :3]`` as a tuple."""
    return (array[i, 0], array[i, 1], array[i, 2])


@jit_inline
def add(a, b):  # type: ignore[no-untyped-def]
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@jit_inline
def sub(a, b):  # type: ignore[no-untyped-def]
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@jit_inline
def scale(a, s):  # type: ignore[no-untyped-def]
    return (a[0] * s, a[1] * s, a[2] * s)


@jit_inline
def lerp(a, b, t):  # type: ignore[no-untyped-def]
    """``a + t (b - a)``."""
    return (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2]))


@jit_inline
def dot(a, b):  # type: ignore[no-untyped-def]
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@jit_inline
def cross(a, b):  # type: ignore[no-untyped-def]
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@jit_inline
def norm(a):  # type: ignore[no-untyped-def]
    return np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@jit_inline
def outer9(a, b):  # type: ignore[no-untyped-def]
    """``a b^T`` as a row-major 9-tuple."""
    return (a[0] * b[0], a[0] * b[1], a[0] * b[2], a[1] * b[0], a[1] * b[1], a[1] * b[2], a[2] * b[0], a[2] * b[1], a[2] * b[2])
