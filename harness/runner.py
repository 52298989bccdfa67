"""Run robots × engines × modes, each in its own worker process, and compare the results.

Results are cached per task under ``cache_dir`` (keyed by everything that changes them), so an
interrupted run resumes where it stopped and a crashed or hung engine costs only its own row.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness.engines import ENGINES
from harness.quantities import QUANTITIES
from harness.results import TaskResult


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


def _task(cfg: RunConfig, robot, engine: str, mode: str) -> dict:
    quantities = list(cfg.quantities)
    if engine == "reference":  # what the comparisons need of the reference (M_ref for forward dynamics)
        quantities += [n for q in cfg.quantities for n in QUANTITIES[q].needs_from_reference if n not in quantities]
    return {"robot": robot.name, "urdf": str(robot.path), "floating_base": robot.floating_base,
            "engine": engine, "mode": mode, "samples": cfg.samples, "seed": cfg.seed,
            "quantities": quantities, "timing": cfg.timing and mode == "aligned"}


def _code_hash() -> bytes:
    """The code that computes results (not the report's): a change to it invalidates the cache."""
    here = Path(__file__).parent
    src = [here / "worker.py", here / "quantities.py", here / "sampling.py", here / "results.py", here / "errors.py",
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


def _finish(stem: Path, task: dict, reason: str | None) -> TaskResult:
    """The task's result as its worker wrote it, or one carrying why there is none."""
    return TaskResult(task, failure=reason) if reason is not None else TaskResult.read(stem)


def _crash_reason(stem: Path, code: int) -> str:
    log = Path(f"{stem}.stderr.log")
    err = log.read_text(errors="replace").strip().splitlines() if log.is_file() else []
    signal = f"killed by signal {-code}" if code < 0 else f"exit code {code}"
    return f"the worker process crashed ({signal})" + (f": {err[-1]}" if err else "")


def run_tasks(cfg: RunConfig, progress=None) -> list[TaskResult]:
    """Run every task (``jobs`` at a time), in the order robots × engines × modes."""
    Path(cfg.cache_dir).mkdir(parents=True, exist_ok=True)
    code = _code_hash()
    todo = [_task(cfg, r, e, m) for r, e, m in itertools.product(cfg.robots, cfg.engines, cfg.modes)]
    results: dict[int, TaskResult] = {}
    pending = list(enumerate(todo))
    running: dict[int, tuple] = {}
    env = dict(os.environ, PYTHONWARNINGS="ignore", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    done = 0
    while pending or running:
        while pending and len(running) < max(1, cfg.jobs):
            i, task = pending.pop(0)
            stem = _stem(cfg, task, code)
            if cfg.resume and Path(f"{stem}.json").is_file():
                results[i] = dataclasses.replace(TaskResult.read(stem), task=task, cached=True)
                done += 1
                _report(progress, done, len(todo), task, results[i], 0.0)
                continue
            Path(f"{stem}.task.json").write_text(json.dumps(task))
            # stderr to a file, not a pipe: an engine that writes a lot (DART warns per link) would
            # fill a pipe nobody reads before the end, and block
            with open(f"{stem}.stderr.log", "wb") as log:
                proc = subprocess.Popen([sys.executable, "-m", "harness.worker", f"{stem}.task.json"],
                                        stdout=subprocess.DEVNULL, stderr=log, env=env)
            running[i] = (proc, stem, task, time.monotonic())
        time.sleep(0.02)
        for i, (proc, stem, task, t0) in list(running.items()):
            elapsed = time.monotonic() - t0
            if proc.poll() is None and elapsed < cfg.timeout:
                continue
            reason = None
            if proc.poll() is None:
                proc.kill()
                proc.wait()
                reason = f"timed out after {cfg.timeout:.0f} s (the engine hung or is too slow)"
            elif not Path(f"{stem}.json").is_file():
                reason = _crash_reason(stem, proc.returncode)
            results[i] = _finish(stem, task, reason)
            if reason is None and proc.returncode != 0:  # results written, then a crash at exit
                results[i].notes.append(
                    f"the worker exited abnormally after writing its results ({_crash_reason(stem, proc.returncode)})")
            del running[i]
            done += 1
            _report(progress, done, len(todo), task, results[i], elapsed)
    return [results[i] for i in range(len(todo))]


def _report(progress, done, total, task, result, seconds):
    if progress is None:
        return
    failed = result.failed_quantities()
    text = "ok" if not result.failure and not failed else (result.failure or f"errors in {', '.join(failed)}")
    resumed = " (cached)" if result.cached else f" {seconds:.1f} s"
    progress(f"[{done}/{total}] {task['robot']} × {task['engine']} ({task['mode']}){resumed}: {text[:160]}")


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
        present = sorted(loaded, key=lambda e: order.index(e) if e in order else len(order))
        ref = by_key.get((robot, mode, "reference"))  # its mass matrix weighs forward-dynamics errors
        for qname in quantities or QUANTITIES:
            for a, b in itertools.combinations(present, 2):
                A, B = by_key[(robot, mode, a)].arrays, by_key[(robot, mode, b)].arrays
                if qname not in A or qname not in B or A[qname].shape != B[qname].shape or not A[qname].size:
                    continue
                quantity = QUANTITIES[qname]
                abs_err, rel_err = quantity.errors(A[qname], B[qname], ref and ref.arrays)
                worst = float(rel_err.max())
                rows.append({"robot": robot, "mode": mode, "quantity": qname, "engine_a": a, "engine_b": b,
                             "max_abs": float(abs_err.max()), "max_rel": worst, "median_rel": float(np.median(rel_err)),
                             "tolerance": quantity.tolerance, "passed": bool(worst <= quantity.tolerance),
                             "samples": int(len(rel_err)), "worst_sample": int(np.argmax(rel_err))})
    return rows

