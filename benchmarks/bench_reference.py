"""The reference's speed against Pinocchio: time per state for CRBA, RNEA and forward dynamics.

``harness bench`` (or ``python -m benchmarks.bench_reference [robot ...]``). Per robot and algorithm,
in each of ``rounds`` rounds, interleaved so that the machine's load hits both sides alike:

1. Pinocchio's ``crba`` / ``rnea`` / ``aba``, one Python call per state over the batch's states;
2. the reference on one state (B = 1), a few calls;
3. the reference on the whole batch in one call (B = ``batch``), per state;

and the ratios reference / Pinocchio are taken **within the round**; the table gives their median
and spread (min–max over the rounds). ``rneaInParallel`` / ``abaInParallel`` (a ``pinocchio.ModelPool``,
one thread) are shown as the fastest any engine offers from Python, as a ratio to the same
one-call-per-state loop. BLAS is pinned to one thread (threadpoolctl) for the whole benchmark.
Target (issue 11): ratio ≤ 1 at B = 1024 for every row (stretch: ≤ 0.67).

Times are the CPU time of this thread (``time.thread_time``), not wall time: on a loaded machine
a wall clock also counts the time the process waits for a core, which hits one side of a round and
not the other (everything timed is single-threaded, BLAS included). States are converted to
Pinocchio's coordinates by the Pinocchio adapter's ``to_engine_state`` (its model and data too).
"""

from __future__ import annotations

import gc
import sys
import time
import warnings

import numpy as np
from threadpoolctl import threadpool_limits

import reference as rd
from models.catalog import get

ROUNDS = 21
B1_CALLS = 20  # calls of the reference on one state per round (it costs ~0.2-1 ms a call)


def _seconds(fn) -> float:
    """CPU seconds of this thread that ``fn()`` takes."""
    start = time.thread_time()
    fn()
    return time.thread_time() - start


def _each(call, n: int) -> None:
    """``call(i)`` for i < n, each result dropped at once (as a loop over states would: a list of all
    of them grows the heap by a batch of fresh matrices, which Pinocchio's time would then include)."""
    for i in range(n):
        call(i)


def bench_robot(name: str, batch: int, rounds: int = ROUNDS) -> list[dict]:
    from harness import engines

    robot = get(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = rd.load_urdf(robot.path, robot.floating_base)
        engine = engines.load("pinocchio", robot.path, robot.floating_base, robot=name)
    rng = np.random.default_rng(0)
    q = rd.random_configuration(model, rng, batch)
    v, a = rng.normal(size=(2, batch, model.nv))
    per_state, parallel = engine.batch_calls(q, v, a, threads=1)
    reference = {"crba": lambda B: rd.crba(model, q[:B]), "rnea": lambda B: rd.rnea(model, q[:B], v[:B], a[:B]),
                 "forward_dynamics": lambda B: rd.forward_dynamics(model, q[:B], v[:B], a[:B])}
    cases = {name: (reference[name], per_state[name], parallel.get(name)) for name in reference}
    rows = []
    for algo, (ref, pin_call, parallel) in cases.items():
        ref(1), ref(batch), pin_call(0), parallel and parallel()  # warm-up
        per_round = []
        for _ in range(rounds):
            t_pin = _seconds(lambda: _each(pin_call, batch)) / batch
            t_1 = _seconds(lambda: _each(lambda _: ref(1), B1_CALLS)) / B1_CALLS
            t_B = _seconds(lambda: ref(batch)) / batch
            t_par = _seconds(parallel) / batch if parallel else np.nan
            per_round.append((t_pin, t_1, t_B, t_par, t_1 / t_pin, t_B / t_pin, t_par / t_pin))
        r = np.array(per_round)
        med = np.median(r, axis=0)
        rows.append({"robot": name, "nv": model.nv, "algorithm": algo, "pinocchio_us": med[0] * 1e6,
                     "reference_B1_us": med[1] * 1e6, "reference_B_us": med[2] * 1e6, "parallel_us": med[3] * 1e6,
                     "ratio_B1": med[4], "ratio_B1_range": (r[:, 4].min(), r[:, 4].max()),
                     "ratio_B": med[5], "ratio_B_range": (r[:, 5].min(), r[:, 5].max()),
                     "ratio_parallel": med[6]})
    return rows


def main(robots=("panda", "talos_reduced"), batch: int = 1024, rounds: int = ROUNDS) -> int:
    print(f"µs per state; ratio = reference / Pinocchio's one call per state, median [min–max] of {rounds} "
          f"interleaved rounds; BLAS on one thread; pinocchio ‖ = rneaInParallel / abaInParallel, 1 thread")
    print(f"{'robot':14} {'nv':>3} {'algorithm':17} {'pinocchio':>9} {'ref B=1':>8} {f'ref B={batch}':>10} "
          f"{'ratio B=1':>18} {f'ratio B={batch}':>18} {'pinocchio ‖':>11}")
    enabled = gc.isenabled()
    gc.disable()
    try:
        with threadpool_limits(limits=1):
            for name in robots:
                for r in bench_robot(name, batch, rounds):
                    lo1, hi1 = r["ratio_B1_range"]
                    lo, hi = r["ratio_B_range"]
                    par = "" if np.isnan(r["ratio_parallel"]) else f"{r['ratio_parallel']:.2f}"
                    print(f"{r['robot']:14} {r['nv']:3} {r['algorithm']:17} {r['pinocchio_us']:9.2f} "
                          f"{r['reference_B1_us']:8.1f} {r['reference_B_us']:10.2f} "
                          f"{r['ratio_B1']:6.0f} [{lo1:4.0f}–{hi1:4.0f}] {r['ratio_B']:6.2f} [{lo:4.2f}–{hi:4.2f}] "
                          f"{par:>11}", flush=True)
    finally:
        if enabled:
            gc.enable()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:] or ("panda", "talos_reduced")))
