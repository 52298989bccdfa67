"""Time per call from Python: repeated blocks after warm-up, the garbage collector paused.

A block calls the function ``n`` times, cycling through a few prepared states (so no engine
answers from a cache), with ``n`` chosen so that a block lasts about ``block_seconds``; each block
goes on in the cycle from where the last one ended. (Blocks that each restarted at the first state
gave an engine that skips work on unchanged input the same state block after block whenever a block
held one call: DART's mass matrix of talos_reduced then timed 5 µs instead of 200 µs, in some
runs and not others.) The
statistics are over blocks: median and interquartile range of the time per call. The same loop
around a function that does nothing gives the loop's own overhead, reported next to the times
(not subtracted: it is what any caller pays too, and it is small next to them).

:func:`time_rounds` times several calls **interleaved**: each round runs one block of every call, the
calls of one quantity next to each other, so that a ratio of two calls (an engine to the baseline)
comes from the same moments of the machine's load, round after round. A round's time of a call is
the fastest of ``sub_blocks`` short blocks (one block for a call ten blocks long or more): on a
shared machine a block the scheduler interrupted only gets slower, so the fastest is the call's own
cost. A call leaves the rounds once the 95 % confidence interval of its median ratio is within
±``target``; the rounds stop when none is left (or at a round cap or a budget of the process's CPU
seconds), so the time goes to the calls that are still uncertain. The budget is CPU time too: on a
loaded machine the rounds take longer on the clock, but are as many as on a quiet one (a budget on
the clock gave fewer rounds exactly when they were noisier). Five blocks of 0.2 ms: of the
shapes tried (panda and talos_reduced, every engine, four timing processes per shape, taken in
turn while other jobs loaded the 2-core machine to 2-3), the one whose 158 ratios moved least from
the first process to the others: within ±10 % 98-99 % (78 % in the one pair a burst of load hit);
three of 0.5 ms (the former default) 91-96 %, two of 0.3 ms 82-93 %, eight of 0.1 ms 82-96 %.

Times are **CPU time of the process** (``time.process_time``: every thread of it, so an engine
that computes on several threads is charged for all of them), not wall time: on a shared machine
the wall clock also counts the moments the process waits for a core, which land on one call and
not on the next, and do not repeat from one run to the next. Measured with two identical
``benchmarks.repeatability`` runs (panda and talos_reduced, every engine, while other jobs loaded
the 2-core machine, load 3 to 5): with wall time 94 % of the 170 ratios to Pinocchio repeated within
±10 % and the reference's 4 ms batch calls moved up to 77 %; with CPU time 93-100 % (four pairs of
runs; median change 0.8-1.6 %, largest 16 %). What still moves is mostly the baseline itself: Pinocchio's
own time shifts a few percent from one process to the next, and every ratio of that quantity with it.
With the rounds as they were then (each call leaving at ±3 %, five blocks of 0.2 ms, 2.5 CPU s a robot),
three runs each: 95 and 99 % at load 1-2, 92 and 96 % at load 4-7; at 2 CPU s a robot 98 and 89 %. With
the adapters' paths in 9 rounds only (``brief``; the worker's choice) and the reference's batch of 256,
three runs at load 1-2: 97 and 95 % (the native calls 97 and 94 %, the adapters' paths 98 and 95 %); in a
noisier phase of the VM an hour later 70 and 73 %: every ratio of talos_reduced in one run 25-50 % below the
other runs', the baseline's own time having moved from one process to the next.
"""

from __future__ import annotations

import gc
import math
import random
import time

import numpy as np


def _block(fn, args, n: int, start: int) -> float:
    """CPU seconds of this process that ``n`` calls take, the ``i``-th at state ``start + i`` of the
    cycle (see the module's docstring: why not wall time)."""
    k = len(args)
    begin = time.process_time()
    for i in range(start, start + n):
        fn(*args[i % k])
    return time.process_time() - begin


def _calibrate(fn, args, block_seconds: float) -> tuple[int, int]:
    """Calls per block so that a block lasts about ``block_seconds`` (after a warm-up of a few calls),
    and where in the states' cycle the calibration ended (the next block goes on from there)."""
    at = min(3, len(args))
    for a in args[:at]:  # warm-up: first-call allocations, lazy initialization
        fn(*a)
    n = 1
    while True:
        t = _block(fn, args, n, at)
        at += n
        if t >= block_seconds / 4 or n >= 1 << 20:
            break
        n *= 2
    return max(1, int(n * block_seconds / max(t, 1e-9))), at


def _noop(*_):
    return None


def time_per_call(fn, args: list[tuple], block_seconds: float = 0.02, blocks: int = 7) -> dict:
    """``{"median", "q1", "q3", "min", "calls_per_block", "blocks"}`` in seconds per call."""
    n, at = _calibrate(fn, args, block_seconds)
    enabled = gc.isenabled()
    gc.disable()
    try:
        per_call = np.array([_block(fn, args, n, at + b * n) / n for b in range(blocks)])
    finally:
        if enabled:
            gc.enable()
    return _statistics(per_call) | {"calls_per_block": n, "blocks": blocks}


def _statistics(per_call: np.ndarray) -> dict:
    q1, median, q3 = np.percentile(per_call, [25, 50, 75])
    return {"median": float(median), "q1": float(q1), "q3": float(q3), "min": float(per_call.min())}


def loop_overhead(args: list[tuple], block_seconds: float = 0.005, blocks: int = 7) -> dict:
    """The same measurement around a function that does nothing (blocks of 5 ms: tens of thousands of calls each)."""
    return time_per_call(_noop, args, block_seconds, blocks)


def median_ci(x, z: float = 1.96) -> tuple[float, float, float]:
    """Median of ``x`` and its distribution-free confidence interval (order statistics of the binomial
    B(n, 1/2), normal approximation; ``z = 1.96``: 95 %)."""
    x = np.sort(np.asarray(x, dtype=float))
    n = len(x)
    h = z * np.sqrt(n) / 2
    lo, hi = max(0, int(np.floor(n / 2 - h))), min(n - 1, int(np.ceil(n / 2 + h)) - 1)
    return float(np.median(x)), float(x[lo]), float(x[hi])


# the rounds every call gets, and the cap. Over 21 rounds the median's interval is a few percent wide for a call
# whose per-round ratios spread by ±5-8 %; a cap of 41 gave such calls 20 more rounds for a third of the interval.
# Measured (the 12 default robots, every engine, alternating timing processes, load 1.6-2.9 beside other jobs):
# 41 → 21 rounds took the timings from 30.0 and 29.4 to 23.6 and 22.1 CPU s, and of the native calls' ratios at one
# speed of the machine 94-98 % repeated within ±10 % between any two of the runs (41 with 41: 95.8 %)
MIN_ROUNDS, MAX_ROUNDS = 9, 21


def time_rounds(calls: dict, baseline: dict, groups: dict, *, brief=frozenset(), block_seconds: float = 0.0002,
                sub_blocks: int = 5, target: float = 0.03, min_rounds: int = MIN_ROUNDS, max_rounds: int = MAX_ROUNDS,
                budget_seconds: float = 20.0, seed: int = 0) -> dict:
    """Interleaved timing of ``calls`` (``{key: (fn, args)}``).

    ``baseline[key]``: the key each call's ratio is taken to (``None``: no ratio); ``groups[key]``:
    the calls timed next to each other in a round (one quantity), in a fresh random order each round.
    After ``min_rounds``, a call leaves the rounds once the 95 % interval of its median ratio is
    within ±``target`` (a baseline stays while a call is still taken to it; a call with no ratio
    leaves at once), so the rounds left go to the calls still uncertain. The calls in ``brief`` are timed
    in the first ``min_rounds`` rounds only, whatever their interval (their time is wanted, not a ratio
    to ±``target``; a baseline of theirs stays no longer for them). Returns per key the
    statistics of :func:`time_per_call` over its rounds, plus ``ratio``, ``ratio_lo``, ``ratio_hi``
    (median of the per-round ratios and its 95 % interval) where there is a baseline, and
    ``converged`` (its interval within ±``target``; else the cap or the budget stopped it).
    ``budget_seconds``: CPU seconds of this process, like the times.
    """
    rng = random.Random(seed)
    n, cycle = {}, {}  # calls per block; where each call is in its states' cycle (every block goes on from the last)
    for k, (fn, args) in calls.items():
        n[k], cycle[k] = _calibrate(fn, args, block_seconds)
    # a call far longer than a block (the reference, a batch) is timed once a round: its fastest of
    # several would cost most of the round, and an interruption is a small part of it
    subs = {}
    for k, (fn, args) in calls.items():
        subs[k] = 1 if n[k] == 1 and _block(fn, args, 1, cycle[k]) > 10 * block_seconds else sub_blocks
        cycle[k] += 1
    order: dict = {}
    for k in calls:
        order.setdefault(groups[k], []).append(k)
    times = {k: [] for k in calls}
    done: set = set()  # calls whose interval is within the target
    active = set(calls)
    start = time.process_time()
    enabled = gc.isenabled()
    gc.disable()
    try:
        for r in range(max_rounds):
            for keys in order.values():
                for k in rng.sample(keys, len(keys)):
                    if k not in active:
                        continue
                    fn, args = calls[k]
                    best = math.inf
                    for _ in range(subs[k]):
                        best = min(best, _block(fn, args, n[k], cycle[k]))
                        cycle[k] += n[k]
                    times[k].append(best / n[k])
            if r + 1 >= min_rounds:
                gc.collect(0)  # between rounds, not inside a block; the youngest generation only (a full
                # collection took 0.17 s a round with seven engines loaded: a quarter of the rounds' time)
                done |= {k for k in active - brief if baseline.get(k) and _within(_ratio(times, k, baseline[k]), target)}
                active = _still_timed(calls, baseline, done | brief)
                if not active or time.process_time() - start > budget_seconds:
                    break
    finally:
        if enabled:
            gc.enable()
    out = {}
    for k, t in times.items():
        out[k] = _statistics(np.array(t)) | {"calls_per_block": n[k], "blocks": len(t), "converged": k in done}
        if baseline.get(k):
            out[k]["ratio"], out[k]["ratio_lo"], out[k]["ratio_hi"] = median_ci(_ratio(times, k, baseline[k]))
    return out


def _still_timed(calls, baseline: dict, left: set) -> set:
    """The calls still uncertain (not in ``left``), and the baselines they are taken to."""
    open_ = {k for k in calls if baseline.get(k) and k not in left}
    return open_ | {baseline[k] for k in open_}


def _ratio(times: dict, key, base) -> np.ndarray:
    """Per-round ratios over the rounds both were timed in (both from the first round on, one may leave first)."""
    m = min(len(times[key]), len(times[base]))
    return np.array(times[key][:m]) / np.array(times[base][:m])


def _within(ratios: np.ndarray, target: float) -> bool:
    median, lo, hi = median_ci(ratios)
    return max(median - lo, hi - median) <= target * median
