"""Engine versions side by side (issue 10): the default catalog on several pinned versions of one
engine, each in its own environment (:mod:`harness.envs`), compared with the reference and with
each other (``python -m benchmarks.version_matrix [--specs ...] [--out DIR]``).

For each spec it states the time to build its environment once (the marker's ``build_seconds``) and
the time of the second, reused :func:`~harness.envs.ensure_env` call; then it runs one worker per
robot × mode × spec (the reference in the running environment) and writes ``version_matrix.md`` and
``version_matrix.csv``: per robot × mode × quantity, each version's error to the reference and the
largest difference between two versions of one engine, with the loads, quantities and imported
body parameters that differ between versions.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from harness import envs
from harness.quantities import DOUBLE_PRECISION, QUANTITIES, errors
from harness.results import TaskResult
from models.catalog import DEFAULT_ROBOTS, get

SPECS = ["mujoco==3.3.7", "mujoco==4.0.1", "mujoco==4.1.0", "pinocchio==3.9.0", "pinocchio==4.1.0"]
MODES = ["aligned", "as_loaded"]


def worker_task(robot, engine: str, mode: str, samples: int, seed: int = 0) -> dict:
    """A task for ``python -m harness.worker`` (the fields :mod:`harness.runner` writes), untimed."""
    return {"robot": robot.name, "urdf": str(robot.path), "floating_base": robot.floating_base, "engine": engine,
            "mode": mode, "samples": samples, "seed": seed, "quantities": list(QUANTITIES), "timing": False}


def run_worker(python, task: dict, stem: Path, timeout: float = 600.0) -> dict:
    """Run one worker task with the interpreter ``python``: its :class:`~harness.results.TaskResult`
    as a dict (``arrays``: the sampled values), or ``{"failure": reason}``."""
    stem.parent.mkdir(parents=True, exist_ok=True)
    Path(f"{stem}.task.json").write_text(json.dumps(task))
    Path(f"{stem}.json").unlink(missing_ok=True)
    env = dict(os.environ, PYTHONWARNINGS="ignore", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    try:
        proc = subprocess.run([str(python), "-m", "harness.worker", f"{stem}.task.json"], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"failure": f"timed out after {timeout:.0f} s"}
    if not Path(f"{stem}.json").is_file():
        last = (proc.stderr.strip().splitlines() or [f"exit code {proc.returncode}"])[-1]
        return {"failure": f"the worker crashed: {last}"}
    return vars(TaskResult.read(stem))


def build_envs(specs: list[envs.EngineSpec], cache_dir) -> list[dict]:
    """Per spec: the build time (the first call, from the marker), this run's first call and the
    reused second call's time, or the reason there is no environment."""
    rows = []
    for spec in specs:
        t0 = time.perf_counter()
        try:
            env = envs.ensure_env(spec.engine, spec.version, cache_dir)
        except envs.EnvError as exc:
            rows.append({"spec": spec.label, "error": str(exc)})
            continue
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        envs.ensure_env(spec.engine, spec.version, cache_dir)
        marker = envs.read_marker(env)
        rows.append({"spec": spec.label, "tool": marker["tool"],
                     "build_seconds": marker["build_seconds"], "this_call_seconds": round(first, 2),
                     "reuse_seconds": round(time.perf_counter() - t0, 4), "engine_version": marker["engine_version"]})
    return rows


def _status(result: dict) -> str:
    return result.get("failure") or "loaded"


def _max_rel(name: str, a: dict, b: dict, ref: dict | None) -> tuple[float, float] | None:
    A, B = a.get("arrays", {}), b.get("arrays", {})
    if name not in A or name not in B or A[name].shape != B[name].shape:
        return None
    abs_err, rel_err = errors(name, A[name], B[name], (ref or {}).get("arrays", {}).get("mass_matrix"))
    return float(abs_err.max()), float(rel_err.max())


def _body_difference(a: dict, b: dict) -> str | None:
    """The largest relative difference (over the exact tolerance) between two versions' imported body
    parameters, in words."""
    pa, pb = a.get("body_parameters") or {}, b.get("body_parameters") or {}
    if set(pa) != set(pb):
        return f"bodies differ: {sorted(set(pa) ^ set(pb))[:4]}"
    worst = (DOUBLE_PRECISION, None)
    for body, key in itertools.product(pa, ("mass", "com", "inertia")):
        x, y = np.asarray(pa[body][key]), np.asarray(pb[body][key])
        rel = float(np.max(np.abs(x - y)) / max(np.max(np.abs(x)), np.max(np.abs(y)), 1e-300))
        worst = max(worst, (rel, f"{body}.{key}"), key=lambda t: t[0])
    return f"{worst[1]} (relative {worst[0]:.2g})" if worst[1] else None


def compare(results: dict, specs: list[envs.EngineSpec]) -> tuple[list[dict], dict[tuple, list[str]]]:
    """``(rows, differences)``: one row per robot × mode × quantity × pair (each spec against the
    reference, and every two versions of one engine), and per ``(robot, mode, what)`` the pairs of
    versions that differ there, in words."""
    rows, diffs = [], {}
    pairs = [(s.label, "reference") for s in specs] + [
        (a.label, b.label) for a, b in itertools.combinations(specs, 2) if a.engine == b.engine]
    for robot, mode in sorted({k[:2] for k in results}):
        ref = results.get((robot, mode, "reference"))
        for a, b in pairs:
            ra, rb = results[(robot, mode, a)], results[(robot, mode, b)]
            vs_versions = b != "reference"

            def differ(what: str, detail: str) -> None:
                if vs_versions:
                    diffs.setdefault((robot, mode, what), []).append(f"{a} vs {b}: {detail}")

            if _status(ra) != _status(rb):
                differ("load", f"{_status(ra)}; {_status(rb)}")
            if ra.get("notes", []) != rb.get("notes", []):
                differ("adapter notes", f"{ra.get('notes')}; {rb.get('notes')}")
            if body := _body_difference(ra, rb):
                differ("imported body parameters", body)
            for name, quantity in QUANTITIES.items():
                sa = ra.get("quantities", {}).get(name, {}).get("status")
                sb = rb.get("quantities", {}).get(name, {}).get("status")
                if sa != sb and _status(ra) == _status(rb) == "loaded":
                    differ(name, f"{sa}; {sb}")
                err = _max_rel(name, ra, rb, ref)
                if err is None:
                    continue
                rows.append({"robot": robot, "mode": mode, "quantity": name, "a": a, "b": b, "max_abs": err[0],
                             "max_rel": err[1], "passed": err[1] <= quantity.tolerance})
                if err[1] > quantity.tolerance:
                    differ(name, f"{err[1]:.2g} (abs {err[0]:.2g})")
    return rows, diffs


def _where(row: dict) -> str:
    return f"{row['robot']} {row['quantity']}" if row["max_rel"] > 0 else "identical everywhere"


def _markdown(builds: list[dict], rows: list[dict], diffs: dict, specs, samples: int, command: list[str]) -> str:
    out = ["# Engine versions side by side", "",
           f"Default catalog ({len(DEFAULT_ROBOTS)} robots) × {', '.join(MODES)}, {samples} sampled states, "
           f"seed 0; Python {sys.version.split()[0]}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}. Written by "
           f"`python -m benchmarks.version_matrix {' '.join(command)}`.", "",
           "## Environments", "",
           "| spec | tool | engine version | build, s (once, from the marker) | this run's first call, s | second call, s |",
           "| --- | --- | --- | --- | --- | --- |"]
    for b in builds:
        if "error" in b:
            out.append(f"| {b['spec']} | refused: {b['error']} | | | | |")
        else:
            out.append(f"| {b['spec']} | {b['tool']} | {b['engine_version']} | {b['build_seconds']} | "
                       f"{b['this_call_seconds']} | {b['reuse_seconds']} |")
    out += ["", "## Each version against the reference (worst relative error over robots and quantities)", "",
            "| spec | mode | worst max rel | where | failing rows |", "| --- | --- | --- | --- | --- |"]
    for spec, mode in itertools.product([s.label for s in specs], MODES):
        mine = [r for r in rows if r["a"] == spec and r["b"] == "reference" and r["mode"] == mode]
        if mine:
            worst = max(mine, key=lambda r: r["max_rel"])
            out.append(f"| {spec} | {mode} | {worst['max_rel']:.3g} | {_where(worst)} | "
                       f"{sum(not r['passed'] for r in mine)} of {len(mine)} |")
    out += ["", "## Between versions of one engine (largest difference per pair and mode)", "",
            "| pair | mode | worst max rel | where | rows over tolerance |", "| --- | --- | --- | --- | --- |"]
    for (a, b), mode in itertools.product(sorted({(r["a"], r["b"]) for r in rows if r["b"] != "reference"}), MODES):
        mine = [r for r in rows if (r["a"], r["b"], r["mode"]) == (a, b, mode)]
        if mine:
            worst = max(mine, key=lambda r: r["max_rel"])
            out.append(f"| {a} vs {b} | {mode} | {worst['max_rel']:.3g} | {_where(worst)} | "
                       f"{sum(not r['passed'] for r in mine)} of {len(mine)} |")
    out += ["", "## Every difference between versions of one engine (relative, over the exact tolerance)", ""]
    out += [f"- {robot} ({mode}) {what}: {'; '.join(pairs)}" for (robot, mode, what), pairs in diffs.items()] or ["none"]
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--specs", default=",".join(SPECS), help="comma-separated name==version specs")
    p.add_argument("--robots", default=",".join(DEFAULT_ROBOTS))
    p.add_argument("--samples", type=int, default=20)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--cache", default=None, help=f"environment cache (default ${envs.CACHE_VAR} or ~/.cache/...)")
    p.add_argument("--out", default="reports/versions")
    args = p.parse_args(argv)
    try:
        specs = [envs.parse_spec(s) for s in args.specs.split(",")]
    except envs.EnvError as exc:
        print(f"version_matrix: {exc}", file=sys.stderr)
        return 2
    builds = build_envs(specs, args.cache)
    specs = [s for s in specs if s.label not in {b["spec"] for b in builds if "error" in b}]
    pythons = {label: envs.worker_python(label, args.cache) for label in [s.label for s in specs] + ["reference"]}
    robots = [get(name) for name in args.robots.split(",")]
    out = Path(args.out)
    jobs = [(r, m, label) for r, m, label in itertools.product(robots, MODES, pythons)]

    def one(job, runs: Path):
        robot, mode, label = job
        engine = envs.parse_spec(label).engine
        stem = runs / f"{robot.name}__{label}__{mode}"
        return (robot.name, mode, label), run_worker(pythons[label], worker_task(robot, engine, mode, args.samples), stem)

    with tempfile.TemporaryDirectory() as runs, ThreadPoolExecutor(args.jobs) as pool:
        results = dict(pool.map(lambda job: one(job, Path(runs)), jobs))
    out.mkdir(parents=True, exist_ok=True)
    rows, diffs = compare(results, specs)
    with open(out / "version_matrix.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["robot", "mode", "quantity", "a", "b", "max_abs", "max_rel", "passed"])
        writer.writeheader()
        writer.writerows(rows)
    (out / "version_matrix.md").write_text(_markdown(builds, rows, diffs, specs, args.samples, sys.argv[1:] if argv is None else argv))
    print(out / "version_matrix.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
