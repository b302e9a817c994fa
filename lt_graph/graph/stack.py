"""Run deep GTSAM work on a thread with a large stack.

GTSAM's Bayes-tree algorithms recurse once per clique level, and a long chain of epochs
makes a deep tree, so the recursion depth grows with the log.  The main thread's stack
(8 MB by default on Linux) bounds that depth, and running out of it kills the process with
SIGSEGV, not a Python exception.  A worker thread with a 1 GiB stack (address space,
committed only as used) lifts the bound far beyond the logs the smoother and the replay
take.  That the main stack was the limit is a suspicion, not a proven cause: the crash
that led here and what was and was not established are in ``docs/history.md``.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")
STACK_BYTES = 1 << 30


def with_large_stack(function: Callable[[], T]) -> T:
    """``function()`` on a thread with a :data:`STACK_BYTES` stack; its result or its exception."""
    outcome: dict = {}

    def target() -> None:
        try:
            outcome["value"] = function()
        except BaseException as error:  # noqa: BLE001 - re-raised in the caller's thread
            outcome["error"] = error

    previous = threading.stack_size()
    threading.stack_size(STACK_BYTES)
    try:
        worker = threading.Thread(target=target, name="lt-graph-solver", daemon=True)
        worker.start()
    finally:
        threading.stack_size(previous)
    worker.join()
    if "error" in outcome:
        raise outcome["error"]
    return outcome["value"]
