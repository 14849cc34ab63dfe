"""One helper thread for the chain relaxation: its DP's two passes, and its new cells'
branch and bounds, side by side on two cores (the tree search is compiled with nogil,
and numpy releases the GIL in its array loops). Never for a solver: Ipopt runs in
processes (:mod:`nlpsec.parallel`).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

__all__ = ["side_by_side"]

_EXECUTOR: ThreadPoolExecutor | None = None


def _executor() -> ThreadPoolExecutor:
    """One thread beside the caller's, started on first use."""
    global _EXECUTOR
    if _EXECUTOR is None:
        _EXECUTOR = ThreadPoolExecutor(max_workers=1, thread_name_prefix="nlpsec-chain")
    return _EXECUTOR


def side_by_side(threaded: bool, first, second) -> tuple:
    """(first(), second()): with ``threaded``, second runs in the chain's thread while
    first runs in the caller's; else one after the other. An exception of either
    propagates."""
    if not threaded:
        return first(), second()
    other = _executor().submit(second)
    return first(), other.result()


def _forget_executor() -> None:
    # a forked child has the executor but not its thread (fork copies only the calling
    # thread): it would wait on it for ever, so the child starts its own
    global _EXECUTOR
    _EXECUTOR = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_executor)
