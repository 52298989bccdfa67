"""Run robots × engines × modes in worker processes (:mod:`harness.executor`), time the engines, and
compare the results.

Results are cached per task under ``cache_dir`` (keyed by everything that changes them, checked by
their checksum when read back), so an interrupted run resumes where it stopped and a crashed or hung
engine costs only its own row.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness import envs, urdf_prep
from harness.engines import ENGINES
from harness.executor import Job, LocalExecutor, Outcome
from harness.quantities import QUANTITIES
from harness.results import CorruptResult, TaskResult
from harness.sampling import read_model, states_within


@dataclass
class RunConfig:
    robots: list  # models.catalog.Robot-like: .name, .path, .floating_base, .source
    engines: list[str]
    modes: list[str] = field(default_factory=lambda: ["aligned"])
    quantities: list[str] = field(default_factory=lambda: list(QUANTITIES))
    samples: int = 100
    seed: int = 0
    timing: bool = True
    timeout: float = 300.0
    jobs: int = 1
    cache_dir: Path = Path("reports/runs")
    resume: bool = True
    executor: str = "local"  # or "dask": the accuracy tasks on the Dask cluster at ``scheduler``
    scheduler: str | None = None
    timed: list[str] | None = None  # the robots timed (None: every one)
    timing_budget: float | None = None  # seconds of timing rounds per robot (None: the worker's TIMING_BUDGET)


def _task(cfg: RunConfig, robot, engine: str, mode: str, states: tuple[int, str | None]) -> dict:
    quantities = list(cfg.quantities)
    if engine == "reference":  # what the comparisons need of the reference (M_ref for forward dynamics)
        quantities += [n for q in cfg.quantities for n in QUANTITIES[q].needs_from_reference if n not in quantities]
    samples, fewer = states
    return {"robot": robot.name, "urdf": str(robot.path), "floating_base": robot.floating_base,
            "engine": engine, "mode": mode, "samples": samples, "seed": cfg.seed,
            "quantities": quantities, **({"fewer_states": fewer} if fewer else {})}


def _states(cfg: RunConfig, robot) -> tuple[int, str | None]:
    """``(states, why fewer)`` for the tasks of ``robot``: ``cfg.samples``, or fewer for a robot whose
    sampled values would not fit (:func:`harness.sampling.states_within`); a URDF the reference cannot
    read: as asked (its tasks say why)."""
    try:
        model = read_model(robot.path, robot.floating_base)
    except Exception:  # noqa: BLE001 - the tasks report the reason
        return cfg.samples, None
    return states_within(model, cfg.samples)


def _code_hash() -> bytes:
    """The code that computes results (not the report's): a change to it invalidates the cache."""
    here = Path(__file__).parent
    src = [here / "worker.py", here / "executor.py", here / "quantities.py", here / "sampling.py", here / "results.py",
           here / "errors.py",
           here / "timing.py", here / "urdf_prep.py",
           *(here / "engines").glob("*.py"), *(here.parent / "reference").glob("*.py")]
    return hashlib.sha1("".join(sorted(p.read_text() for p in src)).encode()).digest()


def _stem(cfg: RunConfig, task: dict, code: bytes) -> Path:
    try:
        urdf = Path(task["urdf"]).read_bytes()
    except OSError:
        urdf = b""
    key = hashlib.sha1(json.dumps(task, sort_keys=True).encode() + urdf + code).hexdigest()[:12]
    return Path(cfg.cache_dir) / f"{task['robot']}__{task['engine']}__{task['mode']}__{key}"


def _cached(cfg: RunConfig, stem: Path) -> TaskResult | None:
    """The stored result at ``stem`` if resuming and it is intact; a corrupt one is named in a warning,
    removed, and ``None`` returned (the task runs again)."""
    if not (cfg.resume and Path(f"{stem}.json").is_file()):
        return None
    try:
        return TaskResult.read(stem)
    except CorruptResult as exc:
        print(f"warning: {exc}; discarded, computing it again", file=sys.stderr)
        for suffix in (".json", ".npz"):
            Path(f"{stem}{suffix}").unlink(missing_ok=True)
        return None


def _execute(cfg: RunConfig, executor, tasks: list[dict], stems: list[Path], key, on_result,
             reuse: bool = True) -> None:
    """Each task's result from the cache (``reuse``) or ``executor`` (as one :class:`~harness.executor.Job`
    per task whose worker is ``key(task)``); ``on_result(index, result, seconds)`` as each is known."""
    jobs = {}
    for i, (task, stem) in enumerate(zip(tasks, stems)):
        result = _cached(cfg, stem) if reuse else None
        if result is not None:
            on_result(i, dataclasses.replace(result, task=task, cached=True), 0.0)
        else:
            Path(f"{stem}.task.json").write_text(json.dumps(task))
            jobs[len(jobs)] = (i, Job(task, stem, key(task)))

    def done(j: int, outcome: Outcome):
        i, job = jobs[j]
        result = TaskResult(job.task, failure=outcome.failure) if outcome.failure else _read_fresh(job)
        if outcome.note:
            result.notes.append(outcome.note)
        on_result(i, result, outcome.seconds)

    executor.run([job for _, job in jobs.values()], done)


def _read_fresh(job: Job) -> TaskResult:
    try:
        return TaskResult.read(job.stem)
    except CorruptResult as exc:  # written by this run's worker: a disk or concurrency fault
        return TaskResult(job.task, failure=f"its result could not be read back: {exc}")


def accuracy_executor(cfg: RunConfig):
    """Where the accuracy tasks run: worker processes here, or the Dask cluster at ``cfg.scheduler``."""
    if cfg.executor == "dask":
        from harness.executor import DaskExecutor

        return DaskExecutor(cfg.scheduler, jobs=cfg.jobs, timeout=cfg.timeout)  # jobs 0: as the cluster takes
    return LocalExecutor(jobs=cfg.jobs, timeout=cfg.timeout, log_dir=Path(cfg.cache_dir), interpreter=_interpreter)


def _prepare_envs(labels: list[str]) -> dict[str, str]:
    """Find or build the environment of every pinned label (``mujoco==4.1.0``) once, before any work
    (a build: a line on stderr before it and one with its time after); ``{label: reason}`` of those
    that could not get one (their rows fail with that reason)."""
    failed = {}
    for label in labels:
        spec = envs.parse_spec(label)
        if spec.version is None:
            continue
        building = envs.read_marker(envs.env_dir(spec)) is None
        if building:
            print(f"{label}: building its environment under {envs.env_dir(spec)} (once; later runs reuse it)",
                  file=sys.stderr)
        t0 = time.perf_counter()
        try:
            envs.ensure_env(spec.engine, spec.version)
        except envs.EnvError as exc:
            failed[label] = f"no environment: {exc}"
        if building:
            print(f"{label}: {'failed' if label in failed else 'built'} in {time.perf_counter() - t0:.0f} s"
                  + (f": {failed[label]}" if label in failed else ""), file=sys.stderr)
    return failed


def _interpreter(task: dict) -> str:
    """The Python a task's worker runs in: a pinned engine's own environment, else this one's."""
    return sys.executable if task.get("kind") == "timing" else envs.worker_python(task["engine"])


def run_tasks(cfg: RunConfig, progress=None, before_timing=None) -> list[TaskResult]:
    """Every task (robots × engines × modes, ``jobs`` at a time on ``cfg.executor``), then, with
    ``cfg.timing``, the timings of every robot in ``cfg.timed`` (default: all; one robot at a time,
    alone, on this machine). ``before_timing(results)``, if given, runs between the two (work that
    must end before the timings start, so that they run alone)."""
    Path(cfg.cache_dir).mkdir(parents=True, exist_ok=True)
    if not cfg.resume:
        urdf_prep.clear()
    code = _code_hash()
    states = {r.name: _states(cfg, r) for r in cfg.robots}
    todo = [_task(cfg, r, e, m, states[r.name]) for r, e, m in itertools.product(cfg.robots, cfg.engines, cfg.modes)]
    results: dict[int, TaskResult] = {}
    timed = [r for r in cfg.robots if cfg.timing and "aligned" in cfg.modes and (cfg.timed is None or r.name in cfg.timed)]
    total = len(todo) + len(timed)

    def accuracy_done(i, result, seconds):
        if todo[i].get("fewer_states"):
            result.notes.append(f"compared on {todo[i]['fewer_states']}")
        results[i] = result
        _report(progress, len(results), total, todo[i], result, seconds)

    unbuilt = _prepare_envs(cfg.engines)
    for i, task in enumerate(todo):
        if task["engine"] in unbuilt:
            accuracy_done(i, TaskResult(task, failure=unbuilt[task["engine"]]), 0.0)
    same = _same_in_every_mode(todo)
    ready = [i for i, t in enumerate(todo) if t["engine"] not in unbuilt and i not in same]
    stems = [_stem(cfg, todo[i], code) for i in ready]
    _execute(cfg, accuracy_executor(cfg), [todo[i] for i in ready], stems, lambda t: t["engine"],
             lambda j, result, seconds: accuracy_done(ready[j], result, seconds))
    for i, j in same.items():
        accuracy_done(i, dataclasses.replace(results[j], task=todo[i], notes=list(results[j].notes)), 0.0)
    out = [results[i] for i in range(len(todo))]
    if before_timing is not None:
        before_timing(out)
    if timed:
        timing = LocalExecutor(jobs=1, timeout=cfg.timeout, log_dir=Path(cfg.cache_dir))  # alone: honest timings
        _run_timings(cfg, timing, timed, out, code, progress, total)
    return out


def _same_in_every_mode(todo: list[dict]) -> dict[int, int]:
    """``{i: j}``: task ``i`` is task ``j`` in another mode, for the reference, whose one URDF reader has
    no import modes (its results in both are the same): run once, its result given to both."""
    first: dict = {}
    out = {}
    for i, t in enumerate(todo):
        if t["engine"] != "reference":
            continue
        key = json.dumps({k: v for k, v in t.items() if k != "mode"}, sort_keys=True)
        if key in first:
            out[i] = first[key]
        else:
            first[key] = i
    return out


def _run_timings(cfg: RunConfig, executor, robots: list, out: list[TaskResult], code: bytes, progress, total) -> None:
    """One timing task per robot over the engines whose aligned task produced results; each engine's
    timings go onto its aligned :class:`TaskResult`."""
    aligned = {(r.task["robot"], r.engine): r for r in out if r.task["mode"] == "aligned" and not r.failure}
    for (_, engine), r in aligned.items():
        if envs.parse_spec(engine).version:
            r.notes.append(f"not timed: {engine} runs in its own environment, and the timings interleave the "
                           "engines of one process (their ratios need one process)")
    tasks = [{"kind": "timing", "robot": robot.name, "urdf": str(robot.path), "floating_base": robot.floating_base,
              "engine": "timing", "mode": "aligned", "seed": cfg.seed,
              "engines": [e for e in cfg.engines if (robot.name, e) in aligned and not envs.parse_spec(e).version],
              **({"budget_seconds": cfg.timing_budget} if cfg.timing_budget else {})}
             for robot in robots]

    def timing_done(i, result, seconds):
        _report(progress, total - len(robots) + i + 1, total, tasks[i], result, seconds)
        for engine in tasks[i]["engines"]:
            target = aligned[tasks[i]["robot"], engine]
            if result.failure:
                target.notes.append(f"not timed: the timing process failed ({result.failure})")
                continue
            for name, value in result.timings.get(engine, {}).items():
                setattr(target, name, value)
            target.notes += [n for n in result.notes if n.startswith(f"{engine}: ")]

    # timings are measured again in every run, resumed or not (an earlier run's were another moment's load)
    _execute(cfg, executor, tasks, [_stem(cfg, t, code) for t in tasks], lambda t: "timing", timing_done, reuse=False)


def _report(progress, done, total, task, result, seconds):
    if progress is None:
        return
    failed = result.failed_quantities()
    text = "ok" if not result.failure and not failed else (result.failure or f"errors in {', '.join(failed)}")
    resumed = " (cached)" if result.cached else f" {seconds:.1f} s"
    progress(f"[{done}/{total}] {task['robot']} × {task['engine']} ({task['mode']}){resumed}: {text[:160]}")


def _order(order: list[str], engine: str) -> int:
    return order.index(engine) if engine in order else len(order)


def compare(results: list[TaskResult], quantities=None) -> list[dict]:
    """One row per robot × mode × quantity (of ``quantities``, default all) × engine pair that both
    computed it (the worst-pair table; the verdicts are per engine: :func:`harness.verdicts.judge`)."""
    by_key: dict[tuple, dict] = {}
    for r in results:
        if not r.failure:
            by_key[(r.task["robot"], r.task["mode"], r.engine)] = r
    rows = []
    robots_modes = sorted({(k[0], k[1]) for k in by_key})
    for robot, mode in robots_modes:
        loaded = [k[2] for k in by_key if k[:2] == (robot, mode)]
        order = list(ENGINES)  # the built-in engines in their registry's order, then plugins as given
        present = sorted(loaded, key=lambda e: _order(order, envs.parse_spec(e).engine))
        ref = by_key.get((robot, mode, "reference"))  # its mass matrix weighs forward-dynamics errors
        for qname in quantities or QUANTITIES:
            for a, b in itertools.combinations(present, 2):
                row = _pair(qname, by_key[(robot, mode, a)].arrays, by_key[(robot, mode, b)].arrays, ref)
                if row is not None:
                    rows.append({"robot": robot, "mode": mode, "quantity": qname, "engine_a": a, "engine_b": b, **row})
    return rows


def _pair(qname: str, A, B, ref) -> dict | None:
    """The worst-pair table's measures of quantity ``qname`` between two engines' arrays (None where
    either lacks it, or their shapes differ, or it is empty). Each array is read once, and let go on
    return: a large one is read from its file at each access (:class:`~harness.results.StoredArrays`),
    and a process comparing several engines holds one pair."""
    if qname not in A or qname not in B:
        return None
    values_a, values_b = A[qname], B[qname]
    if values_a.shape != values_b.shape or not values_a.size:
        return None
    quantity = QUANTITIES[qname]
    abs_err, rel_err = quantity.errors(values_a, values_b, ref and ref.arrays)
    worst = float(rel_err.max())
    return {"max_abs": float(abs_err.max()), "max_rel": worst, "median_rel": float(np.median(rel_err)),
            "tolerance": quantity.tolerance, "passed": bool(worst <= quantity.tolerance),
            "samples": int(len(rel_err)), "worst_sample": int(np.argmax(rel_err))}

