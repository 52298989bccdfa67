"""Tasks evaluated in worker processes: a long-lived ``python -m harness.worker --serve`` (one per
engine, fed task after task by :mod:`harness.executor`) or one task per process
(``python -m harness.worker TASK.json``, what a Dask worker runs).

An engine that crashes (a segfault in C++) or hangs takes only its process down: the runner records
the reason, starts a new worker for the next task and keeps every other result. Given
``<stem>.task.json``, the worker writes its :class:`~harness.results.TaskResult` to ``<stem>.npz``
(the sampled values of every quantity, each written as soon as it is computed and not kept:
:func:`run_to`) and ``<stem>.json`` (status per quantity, versions, notes, imported body parameters);
the JSON is written last, so its presence means the task completed. On a 5000-link chain the
reference's worker peaks at 604 MB, its mass matrix 200 MB of it (benchmarks/deep_chain.py).

Two kinds of task: one robot × engine × mode (:func:`run_task`, accuracy), and one robot × every engine
(:func:`run_timing`): the engines timed interleaved in rounds (:func:`harness.timing.time_rounds`),
each quantity through the engine's native call and, where it converts anything, through the adapter.

Each task runs in a thread with a :data:`STACK_BYTES` stack (engines' recursive URDF readers overflow
the main thread's 8 MB on deep trees: Pinocchio's segfaults on a 5000-link chain), and its result
carries the worker's peak resident memory during it (``peak_rss_mb``, from ``/proc/self/status``).
"""

from __future__ import annotations

import functools
import json
import os
import resource
import socket
import sys
import tempfile
import threading
import time
import traceback
import warnings
from pathlib import Path
from typing import NoReturn

import numpy as np

import reference as rd
from harness import engines, envs
from harness.errors import one_line
from harness.quantities import QUANTITIES
from harness.memory import cpu_seconds, status_mb
from harness.results import ArrayFile, TaskResult
from harness.sampling import read_model, sample_states, stacked
from harness.timing import loop_overhead, time_rounds

TIMED = ["mass_matrix", "bias", "gravity", "inverse_dynamics", "forward_dynamics", "link_poses", "jacobian"]
TIMING_STATES = 8  # the prepared states a timing cycles through
# the reference's batch when timed: 256 states. Per state it is as fast as 1024 or faster (its results stay in
# the cache: talos_reduced's crba 4.3 µs a state at 256, 7.1 at 1024; panda's 0.85 and 1.04), and a round's call is
# a quarter as long (at 1024 the three batch calls were about a third of panda's rounds)
BATCH = 256
# CPU seconds of rounds per robot at most (the report states where it stopped short of ±3 %). 2 s was tried with
# the adapters' paths in 9 rounds: benchmarks.repeatability gave 92 and 94 % of ratios within 10 % at load 2-3.5,
# then 82 and 83 % in a later phase of the VM in which 2.5 s gave 70 and 73 % (2.5 s: 95-99 % in its other
# runs, two sessions; what moved there was Pinocchio's own time from one process to the next, not the rounds)
TIMING_BUDGET = 2.5
BASELINE = "pinocchio"  # the engine every timing ratio is taken to
# a task's thread stack: Pinocchio's URDF reader recurses once per link and overflows the main thread's
# 8 MB at a 5000-link chain (signal 11); 256 MB was measured to suffice there. Only the pages used are resident.
STACK_BYTES = 512 * 2**20
# the reference evaluates a quantity for every state at once only while the results take at most this
# (its batch temporaries are a few times that; a 5000-link chain's mass matrix is 200 MB per state)
BATCH_BYTES = 64 * 2**20
# the quantities whose computation is one call of the engine at a state: the reference takes them as a batch
BATCHED = ("mass_matrix", "bias", "gravity", "inverse_dynamics", "forward_dynamics", "kinetic_energy",
           "potential_energy", "center_of_mass")


def _timed_call(engine, name: str, link: str):
    if name == "link_poses":
        return lambda s: engine.link_poses(s.q)
    if name == "jacobian":
        return lambda s: engine.jacobian(s.q, link, "world")
    return lambda s: QUANTITIES[name].compute(engine, s, [link])


def _call(fn):
    return fn()


def _first_call_error(fn, args) -> str | None:
    try:
        fn(*args[0])
    except Exception as exc:  # noqa: BLE001 - unsupported or failing: no timing, with the reason
        return one_line(exc)
    return None


def _timing_calls(engine, states: list, link: str) -> tuple[dict, dict]:
    """``{(path, quantity): (fn, args)}`` of one engine (native, and adapter where it converts
    anything: not the reference's), and ``{(path, quantity): reason}`` of those that fail."""
    args = [(s,) for s in states]
    calls, errors = {}, {}
    if engine.name != "reference":
        for name in TIMED:
            calls["adapter", name] = (_timed_call(engine, name, link), args)
    try:
        native = [engine.native_calls(s.q, s.v, s.a, s.tau, link) for s in states]
    except Exception as exc:  # noqa: BLE001 - no native timing, with the reason
        native, errors = [], {("native", name): one_line(exc) for name in TIMED}
    for name in TIMED if native else ():
        if name in native[0]:
            calls["native", name] = (_call, [(c[name],) for c in native])
        else:
            errors["native", name] = "no native equivalent"
    if engine.name == "reference":
        calls.update(_reference_batch(engine.model, states))
    for key, (fn, a) in list(calls.items()):
        reason = _first_call_error(fn, a)
        if reason:
            errors[key] = reason
            del calls[key]
    return calls, errors


def _reference_batch(model, states: list) -> dict:
    """The reference given a batch of :data:`BATCH` states at once (its time per state: the time / BATCH)."""
    reps = -(-BATCH // len(states))
    q = np.array([s.q for s in states] * reps)[:BATCH]
    v = np.array([s.v for s in states] * reps)[:BATCH]
    return {("batch", "mass_matrix"): (lambda: rd.crba(model, q), [()]),
            ("batch", "inverse_dynamics"): (lambda: rd.rnea(model, q, v, v), [()]),
            ("batch", "forward_dynamics"): (lambda: rd.forward_dynamics(model, q, v, v), [()])}


PATH_FIELD = {"adapter": "timings", "native": "timings_native", "batch": "timings_batch"}


def run_timing(task: dict) -> TaskResult:
    """One robot's timings of every engine in ``task["engines"]`` (aligned mode), interleaved in
    rounds: ``result.timings[engine]`` holds that engine's ``timings`` (through the adapter),
    ``timings_native`` and ``timings_batch`` as a :class:`TaskResult` of the engine would."""
    result = TaskResult(task)
    model = read_model(task["urdf"], task["floating_base"])
    states = sample_states(model, TIMING_STATES, task["seed"])
    link = model.leaf_links[0]
    loaded, calls, out = {}, {}, {}
    try:
        for name in task["engines"]:
            out[name] = {field: {} for field in PATH_FIELD.values()}
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    loaded[name] = engines.load(name, task["urdf"], task["floating_base"], "aligned", task["robot"])
            except Exception as exc:  # noqa: BLE001 - the accuracy task has the reason; here: no timings
                result.notes.append(f"{name}: not timed: {one_line(exc)}")
                continue
            mine, errors = _timing_calls(loaded[name], states, link)
            calls.update({(name, *k): c for k, c in mine.items()})
            for (path, q), reason in errors.items():
                out[name][PATH_FIELD[path]][q] = {"error": reason}
        base = {k: _baseline(k, calls) for k in calls}
        stats = time_rounds(calls, base, {k: k[2] for k in calls}, brief={k for k in calls if k[1] == "adapter"},
                            seed=task["seed"], budget_seconds=task.get("budget_seconds", TIMING_BUDGET))
    finally:
        for engine in loaded.values():
            engine.close()
    for (name, path, q), s in stats.items():
        if path == "batch":  # per state of the batch
            s = {k: (v / BATCH if k in ("median", "q1", "q3", "min", "ratio", "ratio_lo", "ratio_hi") else v)
                 for k, v in s.items()}
        out[name][PATH_FIELD[path]][q] = s
    overhead = _loop_overhead()
    for name in loaded:
        out[name]["timings"]["_loop_overhead"] = overhead
    result.timings = out
    return result


@functools.cache
def _loop_overhead() -> dict:
    """The timing loop's own overhead, measured once per timing process (a function that does nothing,
    given one argument as the timed calls are: it is the same loop for every robot; 40 ms a robot before)."""
    return loop_overhead([(None,)] * TIMING_STATES)


def _baseline(key: tuple, calls: dict) -> tuple | None:
    """The baseline's call a timing's ratio is taken to: the same path (a batch: the native call), or
    none for the baseline itself or when it has no such call."""
    name, path, q = key
    base = (BASELINE, "native" if path == "batch" else path, q)
    return base if name != BASELINE and base in calls else None


def _evaluate(engine, name: str, states: list, links: list[str]) -> np.ndarray:
    """A quantity at every state: the reference at once for :data:`BATCHED` (checked against its
    single-state value at the first state; else, and for every other engine, state by state).
    Unsupported, the engine not asked, where the quantity is not defined on the robot
    (:meth:`~harness.quantities.Quantity.undefined_on`: romeo's forward dynamics)."""
    quantity = QUANTITIES[name]
    undefined = quantity.undefined_on(engine.model)
    if undefined:
        raise engines.Unsupported(engine.name, engine.robot, undefined)
    first = quantity.of(engine, states[0], links)
    if engine.name == "reference" and name in BATCHED and 1 < len(states) <= BATCH_BYTES // max(first.nbytes, 1):
        try:
            values = np.asarray(quantity.compute(engine, stacked(states), links))
        except (TypeError, ValueError):  # this quantity's adapter method takes one state only
            values = np.empty(0)
        if values.shape == (len(states), *first.shape) and np.allclose(values[0], first, rtol=1e-12, atol=1e-12):
            return values
    if len(states) == 1:  # its values as they are: stacking would copy them (200 MB of M at nv = 5000)
        return first[np.newaxis]
    return np.array([first] + [quantity.of(engine, s, links) for s in states[1:]])


def run_task(task: dict, arrays: ArrayFile | None = None) -> TaskResult:
    """The :class:`~harness.results.TaskResult` of one task (see the module docstring); each quantity's
    values go into ``arrays`` as soon as they are computed (and are not kept), or else into ``result.arrays``."""
    result = TaskResult(task)
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            spec = envs.parse_spec(task["engine"])  # a pinned label runs in its version's environment
            engine = engines.load(spec.engine, task["urdf"], task["floating_base"], task["mode"], task["robot"])
    except Exception as exc:  # noqa: BLE001 - any failure to load is the row's result
        result.failure = one_line(exc)
        return result
    result.load_seconds = time.perf_counter() - t0
    # the reference's reading of the URDF the adapter holds (read once a task: 3 s and 120 MB at 5000 links)
    model = engine.model
    states = sample_states(model, task["samples"], task["seed"])
    links = model.leaf_links
    result.version = engine.version()  # the version really loaded (a pinned label's: its environment's)
    result.leaf_links = links
    for name in task["quantities"]:
        try:
            values = _evaluate(engine, name, states, links)
            if not np.all(np.isfinite(values)):
                raise FloatingPointError("the engine returned NaN or infinite values")
            if arrays is None:
                result.arrays[name] = values
            else:
                arrays.add(name, values)
            del values  # not held while the next quantity is computed (a 5000-link chain's M: 200 MB)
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
    result.notes, result.memory = list(engine.notes), engine.memory
    engine.close()
    return result


def _run(task: dict, arrays: ArrayFile | None) -> TaskResult:
    try:
        return run_timing(task) if task.get("kind") == "timing" else run_task(task, arrays)
    except Exception as exc:  # noqa: BLE001 - the runner reads the reason from the JSON
        return TaskResult(task, failure=one_line(exc), traceback=traceback.format_exc())


def _reset_peak_rss() -> None:
    """Start this process's peak resident memory (VmHWM) afresh from what it holds now (Linux)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def peak_rss_mb() -> float:
    """This process's peak resident memory, MB: since the last :func:`_reset_peak_rss` (VmHWM), or over
    its life where /proc has none."""
    peak = status_mb("VmHWM")
    if peak is not None:
        return peak
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / (2**20 if sys.platform == "darwin" else 1024)  # B / KB


def on_deep_stack(fn, *args):
    """``fn(*args)`` in a thread with a :data:`STACK_BYTES` stack (waited for); ``None`` if it raised."""
    out = []
    threading.stack_size(STACK_BYTES)
    thread = threading.Thread(target=lambda: out.append(fn(*args)), name="task")
    thread.start()
    thread.join()
    return out[0] if out else None


def run(task: dict, arrays: ArrayFile | None = None) -> TaskResult:
    """The task's result, computed :func:`on_deep_stack` (the sampled values into ``arrays`` as they come,
    where given); an exception becomes its failure, with the traceback kept. ``peak_rss_mb``, ``seconds``:
    the worker's peak resident memory during the task, and its wall time."""
    _reset_peak_rss()
    t0 = time.perf_counter()
    result = on_deep_stack(_run, task, arrays) or TaskResult(task, failure="the task's thread ended without a result")
    result.peak_rss_mb, result.seconds = round(peak_rss_mb(), 1), round(time.perf_counter() - t0, 3)
    return result


def run_to(stem: str) -> None:
    """Run the task at ``<stem>.task.json`` and write its result at ``stem``, the values as they come."""
    arrays = ArrayFile(stem)
    run(json.loads(Path(f"{stem}.task.json").read_text()), arrays).write(stem, arrays)


def serve() -> NoReturn:
    """Run the tasks whose stems arrive one per line on stdin; answer each on the original stdout
    once its result is written. The engines' own output (C++ banners, warnings) goes to stderr.
    Its input closed, the process ends at once (``os._exit``, its output flushed): every result is
    written and every engine closed by then, and the interpreter's teardown took 0.3-0.6 s a worker
    (measured on panda, one worker per engine), which the runner waited for before the diagnosis
    (2.8 s for a default report's 8 workers) and after the timings."""
    reply = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    for line in sys.stdin:
        stem = line.strip()
        run_to(stem)
        reply.write(f"done {stem}\n")
    reply.flush()
    sys.stderr.flush()
    os._exit(0)


def _warm() -> None:
    """Every reference quantity evaluated once, state by state and as a batch, on a small random tree of
    every joint type (:func:`models.synthetic.random_tree_urdf`) on a fixed and on a free base (so the reference's compiled loops are loaded from numba's cache, the URDF
    reader's imports done): what a worker otherwise paid before its first task, 1.3 CPU s (import of
    this module 0.5 s, the reference's first task 0.8 s: numba's cached loops, yourdfpy → trimesh, scipy)."""
    from models import synthetic

    with tempfile.TemporaryDirectory() as tmp:
        path = synthetic.write(synthetic.random_tree_urdf(np.random.default_rng(0), n_links=3), Path(tmp) / "warm.urdf")
        for floating in (False, True):
            run_task({"robot": "warm", "urdf": str(path), "floating_base": floating, "engine": "reference",
                      "mode": "aligned", "samples": 2, "seed": 0, "quantities": list(QUANTITIES)})


def zygote(fd: int) -> NoReturn:
    """The fork server (``python -m harness.worker --zygote FD``, :class:`harness.executor.ForkServer`):
    :func:`_warm`, then one request at a time on the Unix socket ``FD`` (SOCK_SEQPACKET): ``fork`` with
    three file descriptors (the worker's stdin, stdout and stderr) forks a :func:`serve` worker in a session
    of its own and answers its pid; ``wait PID`` answers that worker's exit code (asked once it has ended:
    a signal's as its negative number, as ``subprocess`` gives it) and its CPU seconds. Each answer ends
    with this process's own CPU seconds so far (the workers are not the caller's children: it counts
    their CPU from these). Its socket closed, it ends.
    This process is single-threaded when it forks (the engines are imported in the workers, after)."""
    _warm()
    sock = socket.socket(fileno=fd)
    while True:
        message, fds, _, _ = socket.recv_fds(sock, 256, 3)
        if not message:
            os._exit(0)
        command, *args = message.decode().split()
        if command == "wait":
            _, status, usage = os.wait4(int(args[0]), 0)
            sock.send(f"{os.waitstatus_to_exitcode(status)} {cpu_seconds(usage)} {_own_cpu()}".encode())
            continue
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            sock.close()
            os.setsid()
            for target, f in enumerate(fds):
                os.dup2(f, target)
                os.close(f)
            serve()
        for f in fds:
            os.close(f)
        sock.send(f"{pid} {_own_cpu()}".encode())


def _own_cpu() -> float:
    return cpu_seconds(resource.getrusage(resource.RUSAGE_SELF))


def main(argv=None) -> int:
    argv = argv or sys.argv[1:]
    if argv[0] == "--serve":
        serve()
    if argv[0] == "--zygote":
        zygote(int(argv[1]))
    run_to(argv[0].removesuffix(".task.json"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
