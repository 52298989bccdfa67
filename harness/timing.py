"""Time per call from Python: repeated blocks after warm-up, the garbage collector paused.

A block calls the function ``n`` times, cycling through a few prepared states (so no engine
answers from a cache), with ``n`` chosen so that a block lasts about ``block_seconds``. The
statistics are over blocks: median and interquartile range of the time per call. The same loop
around a function that does nothing gives the loop's own overhead, reported next to the times
(not subtracted: it is what any caller pays too, and it is small next to them).
"""

from __future__ import annotations

import gc
import time

import numpy as np


def _block(fn, args, n: int) -> float:
    k = len(args)
    start = time.perf_counter()
    for i in range(n):
        fn(*args[i % k])
    return time.perf_counter() - start


def _noop(*_):
    return None


def time_per_call(fn, args: list[tuple], block_seconds: float = 0.02, blocks: int = 7) -> dict:
    """``{"median", "q1", "q3", "min", "calls_per_block", "blocks"}`` in seconds per call."""
    for a in args[:3]:  # warm-up: first-call allocations, lazy initialization
        fn(*a)
    n = 1
    while True:
        t = _block(fn, args, n)
        if t >= block_seconds / 4 or n >= 1 << 20:
            break
        n *= 2
    n = max(1, int(n * block_seconds / max(t, 1e-9)))
    enabled = gc.isenabled()
    gc.disable()
    try:
        per_call = np.array([_block(fn, args, n) / n for _ in range(blocks)])
    finally:
        if enabled:
            gc.enable()
    q1, median, q3 = np.percentile(per_call, [25, 50, 75])
    return {"median": float(median), "q1": float(q1), "q3": float(q3), "min": float(per_call.min()),
            "calls_per_block": n, "blocks": blocks}


def loop_overhead(args: list[tuple], block_seconds: float = 0.02, blocks: int = 7) -> dict:
    """The same measurement around a function that does nothing."""
    return time_per_call(_noop, args, block_seconds, blocks)
