"""Time per call from Python: repeated blocks after warm-up, the garbage collector paused.

A block calls the function ``n`` times, cycling through a few prepared states (so no engine
answers from a cache), with ``n`` chosen so that a block lasts about ``block_seconds``. The
statistics are over blocks: median and interquartile range of the time per call. The same loop
around a function that does nothing gives the loop's own overhead, reported next to the times
(not subtracted: it is what any caller pays too, and it is small next to them).

:func:`time_rounds` times several calls **interleaved**: each round runs one block of every call, the
calls of one quantity next to each other, so that a ratio of two calls (an engine to the baseline)
comes from the same moments of the machine's load, round after round. A round's time of a call is
the fastest of ``sub_blocks`` short blocks (one block for a call ten blocks long or more): on a
shared machine a block the scheduler interrupted only gets slower, so the fastest is the call's own
cost. It stops when the 95 % confidence interval of every
median ratio is within ±``target`` (or at a round cap or a time budget).

Times are **CPU time of the process** (``time.process_time``: every thread of it, so an engine
that computes on several threads is charged for all of them), not wall time: on a shared machine
the wall clock also counts the moments the process waits for a core, which land on one call and
not on the next, and do not repeat from one run to the next. Measured with two identical
``benchmarks.repeatability`` runs (panda and talos_reduced, every engine, while other jobs loaded
the 2-core machine, load 3 to 5): with wall time 94 % of the 170 ratios to Pinocchio repeated within
±10 % and the reference's 4 ms batch calls moved up to 77 %; with CPU time 93-100 % (four pairs of
runs; median change 0.8-1.6 %, largest 16 %). What still moves is mostly the baseline itself: Pinocchio's
own time shifts a few percent from one process to the next, and every ratio of that quantity with it.
"""

from __future__ import annotations

import gc
import random
import time

import numpy as np


def _block(fn, args, n: int) -> float:
    """CPU seconds of this process that ``n`` calls take (see the module's docstring: why not wall time)."""
    k = len(args)
    start = time.process_time()
    for i in range(n):
        fn(*args[i % k])
    return time.process_time() - start


def _calibrate(fn, args, block_seconds: float) -> int:
    """Calls per block so that a block lasts about ``block_seconds`` (after a warm-up of a few calls)."""
    for a in args[:3]:  # warm-up: first-call allocations, lazy initialization
        fn(*a)
    n = 1
    while True:
        t = _block(fn, args, n)
        if t >= block_seconds / 4 or n >= 1 << 20:
            break
        n *= 2
    return max(1, int(n * block_seconds / max(t, 1e-9)))


def _noop(*_):
    return None


def time_per_call(fn, args: list[tuple], block_seconds: float = 0.02, blocks: int = 7) -> dict:
    """``{"median", "q1", "q3", "min", "calls_per_block", "blocks"}`` in seconds per call."""
    n = _calibrate(fn, args, block_seconds)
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


def median_ci(x, z: float = 1.96) -> tuple[float, float, float]:
    """Median of ``x`` and its distribution-free confidence interval (order statistics of the binomial
    B(n, 1/2), normal approximation; ``z = 1.96``: 95 %)."""
    x = np.sort(np.asarray(x, dtype=float))
    n = len(x)
    h = z * np.sqrt(n) / 2
    lo, hi = max(0, int(np.floor(n / 2 - h))), min(n - 1, int(np.ceil(n / 2 + h)) - 1)
    return float(np.median(x)), float(x[lo]), float(x[hi])


def time_rounds(calls: dict, baseline: dict, groups: dict, *, block_seconds: float = 0.0005, sub_blocks: int = 3,
                target: float = 0.03, min_rounds: int = 9, max_rounds: int = 41, budget_seconds: float = 20.0,
                seed: int = 0) -> dict:
    """Interleaved timing of ``calls`` (``{key: (fn, args)}``).

    ``baseline[key]``: the key each call's ratio is taken to (``None``: no ratio); ``groups[key]``:
    the calls timed next to each other in a round (one quantity), in a fresh random order each round.
    Returns per key the statistics of :func:`time_per_call` over rounds, plus ``ratio``, ``ratio_lo``,
    ``ratio_hi`` (median of the per-round ratios and its 95 % interval) where there is a baseline,
    and ``converged`` (every interval within ±``target``, else the cap or the budget stopped it).
    """
    rng = random.Random(seed)
    n = {k: _calibrate(fn, args, block_seconds) for k, (fn, args) in calls.items()}
    # a call far longer than a block (the reference, a batch) is timed once a round: its fastest of
    # several would cost most of the round, and an interruption is a small part of it
    subs = {k: 1 if n[k] == 1 and _block(*calls[k], 1) > 10 * block_seconds else sub_blocks for k in calls}
    order: dict = {}
    for k in calls:
        order.setdefault(groups[k], []).append(k)
    times = {k: [] for k in calls}
    start, converged = time.perf_counter(), False
    enabled = gc.isenabled()
    gc.disable()
    try:
        for r in range(max_rounds):
            for keys in order.values():
                for k in rng.sample(keys, len(keys)):
                    fn, args = calls[k]
                    times[k].append(min(_block(fn, args, n[k]) for _ in range(subs[k])) / n[k])
            if r + 1 >= min_rounds:
                gc.collect()  # between rounds, not inside a block
                converged = all(_within(_ratio(times, k, baseline[k]), target) for k in calls if baseline.get(k))
                if converged or time.perf_counter() - start > budget_seconds:
                    break
    finally:
        if enabled:
            gc.enable()
    out = {}
    for k, t in times.items():
        t = np.array(t)
        q1, median, q3 = np.percentile(t, [25, 50, 75])
        out[k] = {"median": float(median), "q1": float(q1), "q3": float(q3), "min": float(t.min()),
                  "calls_per_block": n[k], "blocks": len(t), "converged": converged}
        if baseline.get(k):
            out[k]["ratio"], out[k]["ratio_lo"], out[k]["ratio_hi"] = median_ci(_ratio(times, k, baseline[k]))
    return out


def _ratio(times: dict, key, base) -> np.ndarray:
    return np.array(times[key]) / np.array(times[base])


def _within(ratios: np.ndarray, target: float) -> bool:
    median, lo, hi = median_ci(ratios)
    return max(median - lo, hi - median) <= target * median
