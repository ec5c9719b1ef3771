"""Runs side by side: an ensemble's members trained at once, one process each.

An ensemble run (``ensemble: M`` in ``waypoint.yml`` or ``dagger.yml``) trains its members as independent runs, each
in its own folder, so that each resumes on its own after an interruption. They share nothing while they train, so
one process per member uses the machine's cores, and the ensemble's wall time is its slowest member's.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, wait
from typing import Any

#: Where an ensemble's run keeps its members' runs, one folder each (``seed_M``).
MEMBERS_DIR = "members"


def run_side_by_side(
    function: Callable[..., Any], calls: Sequence[tuple[Any, ...]], poll: Callable[[], None] = lambda: None
) -> list[Any]:
    """``[function(*args) for args in calls]``, each call in a process of its own, all at once.

    ``function`` and its arguments must pickle (a module-level function). The processes are spawned, not forked,
    so that none inherits this process's torch or PyBullet state.

    Args:
        function: What each process runs.
        calls: One argument tuple per process.
        poll: Called every 2 s while they run (a progress bar's update).

    Returns:
        The calls' results, in the order of ``calls``.

    Raises:
        BaseException: The first error a call raised, once the other calls have been stopped at once (each keeps
            whatever it had saved).
    """
    with ProcessPoolExecutor(len(calls), mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(function, *args) for args in calls]
        failed: list[BaseException] = []
        running = True
        while running and not failed:
            done, not_done = wait(futures, timeout=2.0)
            poll()
            failed = [error for future in done if (error := future.exception()) is not None]
            running = bool(not_done)
        if failed:
            # Python 3.11's pool has no public way to stop a running task; its workers are ours alone.
            for process in getattr(pool, "_processes", {}).values():
                process.terminate()
            raise failed[0]
        return [future.result() for future in futures]
