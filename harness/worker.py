"""One robot × engine × mode, evaluated in its own process (``python -m harness.worker TASK.json``).

An engine that crashes (a segfault in C++) or hangs takes only this process down: the runner
records the reason and keeps every other result. Given ``<stem>.task.json``, the worker writes its
:class:`~harness.results.TaskResult` to ``<stem>.npz`` (the sampled values of every quantity) and
``<stem>.json`` (status per quantity, timings through the adapter and of the engine's native calls,
versions, notes, imported body parameters); the JSON is written last, so its presence means the task
completed.
"""

from __future__ import annotations

import json
import sys
import time
import traceback
import warnings
from pathlib import Path

import numpy as np

import reference as rd
from harness import engines
from harness.errors import one_line
from harness.quantities import QUANTITIES
from harness.results import TaskResult
from harness.sampling import sample_states
from harness.timing import loop_overhead, time_per_call

TIMED = ["mass_matrix", "bias", "gravity", "inverse_dynamics", "forward_dynamics", "link_poses", "jacobian"]
TIMING_STATES = 8  # the prepared states a timing cycles through
BATCH = 1024


def _timed_call(engine, name: str, link: str):
    if name == "link_poses":
        return lambda s: engine.link_poses(s.q)
    if name == "jacobian":
        return lambda s: engine.jacobian(s.q, link, "world")
    return lambda s: QUANTITIES[name].compute(engine, s, [link])


def _timed(fn, args: list[tuple]) -> dict:
    """:func:`time_per_call` of ``fn`` over ``args``, or ``{"error": reason}`` if its first call fails."""
    try:
        fn(*args[0])
    except Exception as exc:  # noqa: BLE001 - unsupported or failing: no timing, with the reason
        return {"error": one_line(exc)}
    return time_per_call(fn, args)


def _time_engine(engine, states: list[dict], links: list[str]) -> dict:
    """Each quantity through the adapter (project convention in and out), cycling through the states."""
    args = [(s,) for s in states[:TIMING_STATES]]
    out = {"_loop_overhead": loop_overhead(args)}
    for name in TIMED:
        out[name] = _timed(_timed_call(engine, name, links[0]), args)
    return out


def _call(fn):
    return fn()


def _time_native(engine, states: list[dict], links: list[str]) -> dict:
    """Each quantity by the engine's own API (:meth:`~harness.engines.base.Engine.native_calls`): one
    closure per state of :func:`_time_engine`, called in turn."""
    try:
        calls = [engine.native_calls(s.q, s.v, s.a, s.tau, links[0]) for s in states[:TIMING_STATES]]
    except Exception as exc:  # noqa: BLE001 - no native timing, with the reason
        return {name: {"error": one_line(exc)} for name in TIMED}
    return {name: _timed(_call, [(c[name],) for c in calls]) if name in calls[0]
            else {"error": "no native equivalent"} for name in TIMED}


def _time_reference_batch(model, states: list[dict]) -> dict:
    """The reference's time per state when a batch of 1024 states is passed at once."""
    reps = -(-BATCH // len(states))
    q = np.array([s.q for s in states] * reps)[:BATCH]
    v = np.array([s.v for s in states] * reps)[:BATCH]
    calls = {"mass_matrix": lambda: rd.crba(model, q), "inverse_dynamics": lambda: rd.rnea(model, q, v, v),
             "forward_dynamics": lambda: rd.forward_dynamics(model, q, v, v)}
    out = {}
    for name, fn in calls.items():
        t = time_per_call(lambda _: fn(), [(None,)], block_seconds=0.05, blocks=5)
        out[name] = {k: (val / BATCH if k in ("median", "q1", "q3", "min") else val) for k, val in t.items()}
    return out


def run_task(task: dict) -> TaskResult:
    """The :class:`~harness.results.TaskResult` of one task (see the module docstring)."""
    result = TaskResult(task)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = rd.load_urdf(task["urdf"], task["floating_base"])
    states = sample_states(model, task["samples"], task["seed"])
    links = model.leaf_links
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            engine = engines.load(task["engine"], task["urdf"], task["floating_base"], task["mode"], task["robot"])
    except Exception as exc:  # noqa: BLE001 - any failure to load is the row's result
        result.failure = one_line(exc)
        return result
    result.load_seconds = time.perf_counter() - t0
    result.version = engine.version()
    result.leaf_links = links
    for name in task["quantities"]:
        try:
            values = np.array([QUANTITIES[name].of(engine, s, links) for s in states])
            if not np.all(np.isfinite(values)):
                raise FloatingPointError("the engine returned NaN or infinite values")
            result.arrays[name] = values
            result.quantities[name] = {"status": "ok"}
        except engines.Unsupported as exc:
            result.quantities[name] = {"status": "unsupported", "reason": exc.reason}
        except Exception as exc:  # noqa: BLE001 - recorded with its reason, other quantities go on
            result.quantities[name] = {"status": "error", "reason": one_line(exc)}
    try:
        result.body_parameters = {
            body: {k: np.asarray(v).tolist() for k, v in p.items()} for body, p in engine.body_parameters().items()}
    except Exception as exc:  # noqa: BLE001
        result.body_parameters_error = one_line(exc)
    result.notes = list(engine.notes)
    if task.get("timing"):
        result.timings = _time_engine(engine, states, links)
        result.timings_native = _time_native(engine, states, links)
        if task["engine"] == "reference":
            result.timings_batch = _time_reference_batch(model, states)
    return result


def main(argv=None) -> int:
    task_path = Path((argv or sys.argv[1:])[0])
    task = json.loads(task_path.read_text())
    try:
        result = run_task(task)
    except Exception as exc:  # noqa: BLE001 - the runner reads the reason from the JSON
        result = TaskResult(task, failure=one_line(exc), traceback=traceback.format_exc())
    result.write(str(task_path).removesuffix(".task.json"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
