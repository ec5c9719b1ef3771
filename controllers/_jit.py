"""The one place that configures compiled kernels.

Why numba: one Newton update sums a partial Jacobian, a Cartesian gradient and a
Cartesian Hessian over every active link-obstacle pair, after a closest-point
query for every pair. That is branchy scalar code over ``n_links * n_obstacles``
pairs; written as numpy calls it costs a microsecond of dispatch per call and
misses the 50 us budget of the benchmark by a wide margin (see
``benchmarks/controller_step.py``). numba compiles the same plain-Python loops to
machine code at first use, ships wheels for every major platform, needs no
compiler at install time and caches what it compiles (``cache=True``), so only
the first process on a machine pays the compile time. It brings SciPy along only
because numba takes LAPACK (``numpy.linalg.eigh``) from SciPy's bindings.

``fastmath`` stays off so that results are bit-for-bit repeatable.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

F = TypeVar("F", bound=Callable[..., Any])


def jit(function: F) -> F:
    """Compile ``function`` in nopython mode, caching the machine code on disk."""
    return cast(F, numba.njit(cache=True, nogil=True)(function))


def jit_inline(function: F) -> F:
    """Like :func:`jit`, and inlined into compiled callers.

    For the small per-pair helpers: a call that passes array slices costs tens of
    nanoseconds of reference counting unless it is inlined, which is most of a
    pair's work.
    """
    return cast(F, numba.njit(cache=True, nogil=True, inline="always")(function))
