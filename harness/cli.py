"""harness: do Pinocchio, MuJoCo, PyBullet and DART compute the same dynamics for your robot?

Every engine is driven through an adapter into one convention (CONVENTIONS.md) and compared,
quantity by quantity, on seeded random states with the project's reference implementation.

  harness report                      the default accuracy + speed report -> reports/latest/
  harness check my_robot.urdf         a verdict per engine on your URDF (exit 0 agree or known traits only,
                                      1 unexplained or failed, 2 bad input or nothing compared)
  harness compare --robots panda ...  a chosen slice, printed as a table
  harness robots | harness engines    what is available
  harness bench                       the reference's speed against Pinocchio (batched and not)
  harness identities                  physics identities per engine (no ground truth needed)
  harness simulate                    speed versus accuracy of each engine's time stepping
  harness loops                       kinematic loops by equality constraints
"""

from __future__ import annotations

import argparse
import difflib
import math
import os
import re
import shlex
import shutil
import sys
import tempfile
import time
import warnings
from contextlib import contextmanager
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from harness import engines, identities, loops, report, simulate
from harness.engines.base import MODES, native_output
from harness.executor import children_cpu_seconds
from harness.quantities import QUANTITIES
from harness.report.files import OutputError
from harness.worker import TIMING_BUDGET

PHYSICS = ("identities", "simulate", "loops")  # the report's sections that --skip leaves out


# ------------------------------------------------------------------ list options, checked at parse time


def comma_list(text: str) -> list[str]:
    """``"a, b,,c"`` -> ``["a", "b", "c"]``: the one parser of every comma-separated option."""
    return [t.strip() for t in text.split(",") if t.strip()]


def _unknown(what: str, name: str, valid: list[str], listing: str = "") -> str:
    """``unknown robot 'pnda' (did you mean 'panda'?)`` (difflib), then the valid names or where they
    are listed."""
    close = difflib.get_close_matches(name, valid, n=3, cutoff=0.6)
    hint = f" (did you mean {' or '.join(repr(c) for c in close)}?)" if close else ""
    return f"unknown {what} {name!r}{hint}; {listing or 'valid: ' + ', '.join(valid)}"


def _choice_list(what: str, choices, listing: str = "", allow_empty: bool = False):
    """An argparse ``type``: a comma list whose every item is one of ``choices()`` (a bad one is a usage
    error naming it, the closest valid names and where to find them, exit 2); empty only if allowed."""
    def parse(text: str) -> list[str]:
        valid = list(choices())
        items = comma_list(text)
        bad = [t for t in items if t not in valid]
        if bad:
            raise argparse.ArgumentTypeError(_unknown(what, bad[0], valid, listing))
        if not items and not allow_empty:
            raise argparse.ArgumentTypeError(f"no {what} given; {listing or 'valid: ' + ', '.join(valid)}")
        return items
    return parse


def _robot_names(text: str) -> list[str]:
    """``default``, ``all`` or catalog names (``harness robots``)."""
    from models import catalog

    if text == "default":
        return list(catalog.DEFAULT_ROBOTS)
    if text == "all":
        return list(catalog.catalog())
    return _choice_list("robot", catalog.catalog, "`harness robots` lists the valid names")(text)


def _dts_ms(text: str) -> list[float]:
    try:
        return [float(t) for t in comma_list(text)]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"time steps are numbers in ms: {exc}") from None


LOCAL_JOBS = min(2, os.cpu_count() or 1)  # accuracy work two at a time; the timings run alone anyway


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (0 < value < float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive number of seconds")
    return value


def _positive_int(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number of 1 or more")
    return int(text)


def _cache_dir(text: str) -> str:
    if Path(text).exists() and not Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text} exists and is not a folder: give a folder for the cached results")
    return text


def _factor(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = 0.0
    if not value > 1:
        raise argparse.ArgumentTypeError(f"a factor is a number above 1, not {text!r}")
    return value


def _report_folder(text: str) -> str:
    from harness import diff

    try:
        diff.load(text)
    except diff.BadReport as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


ENGINE_LIST = _choice_list("engine", engines.registry)


def _engine_specs(text: str) -> list[str]:
    """An argparse ``type``: :data:`ENGINE_LIST`, where an item may pin a version (``mujoco==4.1.0``,
    run in its own environment); a malformed pin or a version outside the adapter's
    ``supported_versions`` is a usage error naming that range (exit 2), before any work."""
    from harness import envs

    items = comma_list(text)
    ENGINE_LIST(",".join(re.split("[<>=!~]", t)[0].strip() for t in items))  # unknown names: did you mean
    labels = []
    for item in items:
        try:
            spec = envs.parse_spec(item)
            supported = envs.supported_versions(spec.engine) if spec.version else None
        except envs.EnvError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        if supported is not None and spec.version not in supported:
            raise argparse.ArgumentTypeError(f"{spec.label}: version {spec.version} is outside the range the "
                                             f"{spec.engine} adapter supports ({supported})")
        labels.append(spec.label)
    return labels
MODE_LIST = _choice_list("mode", lambda: MODES)
QUANTITY_LIST = _choice_list("quantity", lambda: QUANTITIES)
SKIP_LIST = _choice_list("section", lambda: PHYSICS, allow_empty=True)


def _installed() -> list[str]:
    return [e for e, v in engines.available().items() if v]


def _compared(chosen: list[str] | None) -> list[str]:
    """The engines of a comparison: the reference first, then the chosen (default: every installed) ones."""
    if not chosen:
        return _installed()
    return ["reference"] + [e for e in chosen if e != "reference"]


# ------------------------------------------------------------------ numbers and folders, checked before any work

# options that must be finite and > 0 -> what they count
# (--timeout and --jobs are checked by their parse-time types)
POSITIVE = {"samples": "sampled states", "batch": "states", "duration": "simulated seconds"}
FOLDERS = ("out", "cache")  # options naming a folder the command writes to


def _unwritable(folder: str) -> str | None:
    """Why ``folder`` cannot take the command's files (created if missing, a file tried in it), or None."""
    path = Path(folder)
    if path.exists() and not path.is_dir():
        return "it exists and is not a folder"
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def _option_problem(args) -> str | None:
    """The first bad option value, as ``--name value: reason``, or None: numbers that must be positive
    and finite, seeds and torques, time steps, and the folders written to."""
    given = vars(args)
    for name, unit in POSITIVE.items():
        value = given.get(name)
        if isinstance(value, (int, float)) and not (math.isfinite(value) and value > 0):
            return f"--{name} {value:g}: must be a positive, finite number ({unit})"
    if isinstance(given.get("seed"), int) and given["seed"] < 0:
        return f"--seed {given['seed']}: must be 0 or more (numpy's seeds are non-negative)"
    if isinstance(given.get("torque"), float) and not (math.isfinite(given["torque"]) and given["torque"] >= 0):
        return f"--torque {given['torque']:g}: must be a finite bound, 0 or more (N·m or N)"
    bad_dt = [dt for dt in given.get("dt") or [] if not (math.isfinite(dt) and dt > 0)]
    if bad_dt:
        return f"--dt {bad_dt[0]:g}: time steps must be positive and finite (ms)"
    for name in FOLDERS:
        if isinstance(given.get(name), str) and (why := _unwritable(given[name])):
            return f"--{name} {given[name]}: cannot write there: {why}"
    return None


# ------------------------------------------------------------------ progress


class Progress:
    """A progress bar on stderr (tqdm), advanced once per call and showing the call's message; off
    with ``--quiet`` and when stderr is not a terminal."""

    def __init__(self, args, total: int | None = None, desc: str = "", stream=None):
        stream = stream or sys.stderr
        quiet = getattr(args, "quiet", False) or not stream.isatty()
        self.bar = tqdm(total=total, desc=desc, file=stream, disable=quiet, leave=False, dynamic_ncols=True)

    def __call__(self, message: str):
        self.bar.set_postfix_str(message[:100], refresh=False)
        self.bar.update()
        self.bar.refresh()  # tasks that end together (--jobs 2) still show each count

    def close(self):
        self.bar.close()


@contextmanager
def _engines_logged(args, total: int | None, desc: str):
    """A :class:`Progress` on the terminal while whatever engines print in this process (banners,
    warnings of their URDF parsers) goes to ``engines.log`` in the output folder instead; one line
    says where, when there was something."""
    terminal = os.fdopen(os.dup(2), "w")
    lines: list[str] = []
    try:
        with native_output(lines):
            progress = Progress(args, total, desc, stream=terminal)
            try:
                yield progress
            finally:
                progress.close()
    finally:
        terminal.close()
    if lines:
        log = Path(args.out) / "engines.log"
        with log.open("a") as fh:
            fh.write(f"# {time.strftime('%Y-%m-%d %H:%M:%S')} {_command()}: {desc}\n" + "\n".join(lines) + "\n")
        print(f"{desc}: the engines printed {len(lines)} lines (banners, warnings) -> {log}", file=sys.stderr)


def _simulate_steps(robots, engines) -> int:
    """The progress calls of :func:`harness.simulate.run_simulation`: per robot, its truth, then each engine."""
    return len(robots) * (1 + len(engines))


def _loop_steps(engines) -> int:
    """The progress calls of :func:`harness.loops.run_loops`: per loop, the reference and each engine."""
    return len(loops.LOOPS) * len({"reference", *engines})


# ------------------------------------------------------------------ the comparison commands


def _cluster_ready(args) -> None:
    """``--executor dask`` needs a scheduler and dask.distributed: else one line and exit 2, before any work."""
    if args.executor != "dask":
        return
    import importlib.util

    if not args.scheduler:
        reason = "--executor dask needs --scheduler ADDRESS (the Dask scheduler, e.g. tcp://host:8786)"
    elif importlib.util.find_spec("distributed") is None:
        reason = "--executor dask needs dask.distributed: pip install 'rbd-harness[cluster]'"
    else:
        return
    print(f"harness {args.command}: {reason}", file=sys.stderr)
    raise SystemExit(2)


def _run(args, robots, quantities=None, timing=True, before_timing=None, phases=None):
    """Run the tasks; ``before_timing(results)`` between the accuracy tasks and the timings; ``phases``
    (a dict) gets ``(wall seconds, CPU seconds of the workers)`` of both, and of comparing the results
    (this process's CPU), which is done before the timings too: it needs none of them, and after them
    it was work the report waited for (1.2-1.8 s for the default report)."""
    from harness.runner import RunConfig, compare, run_tasks

    _cluster_ready(args)

    cfg = RunConfig(robots=robots, engines=_compared(args.engines), modes=args.modes,
                    quantities=quantities or list(QUANTITIES), samples=args.samples, seed=args.seed,
                    timing=timing, timeout=args.timeout, cache_dir=Path(args.cache), resume=not args.fresh,
                    jobs=args.jobs or (0 if args.executor == "dask" else LOCAL_JOBS), executor=args.executor,
                    scheduler=args.scheduler, timed=_timed_robots(getattr(args, "timed", "all"), robots),
                    timing_budget=getattr(args, "timing_budget", None) or
                    (MANY_ROBOTS_TIMING_BUDGET if len(robots) > TIMED_AT_MOST else None))
    t0, c0 = time.perf_counter(), children_cpu_seconds()
    marks, rows = {}, []

    def between(results):
        marks["accuracy tasks"] = (time.perf_counter() - t0, children_cpu_seconds() - c0)
        t1, c1 = time.perf_counter(), time.process_time()
        rows.extend(compare(results, cfg.quantities))
        marks["comparing"] = (time.perf_counter() - t1, time.process_time() - c1)
        if before_timing is not None:
            before_timing(results)
        marks["timing from"] = (time.perf_counter(), children_cpu_seconds())

    progress = Progress(args, len(robots) * len(cfg.engines) * len(cfg.modes), "tasks")
    results = run_tasks(cfg, progress=progress, before_timing=between)
    progress.close()
    if phases is not None:  # the workers' CPU: they have ended (and been waited for) at the end of each phase
        since, cpu = marks["timing from"]
        phases.update({"accuracy tasks": marks["accuracy tasks"], "comparing": marks["comparing"],
                       "timing": (time.perf_counter() - since, children_cpu_seconds() - cpu)})
    return cfg, results, rows, time.perf_counter() - t0


TIMED_AT_MOST = 12  # robots timed by default (--timed auto); more: the default report's robots among them
MANY_ROBOTS_TIMING_BUDGET = 1.0  # CPU s of timing rounds per robot by default in a run of more robots (9 rounds at least)


def _timed_names(text: str):
    """``--timed``: ``auto``, ``all``, ``default`` or catalog names."""
    return text if text in ("auto", "all", "default") else _robot_names(text)


def _timed_robots(choice, robots) -> list[str] | None:
    """The names of the robots timed (None: every one): ``auto`` times every robot when there are at most
    :data:`TIMED_AT_MOST`, else the default report's robots among them (the report lists the others)."""
    from models.catalog import DEFAULT_ROBOTS

    names = [r.name for r in robots]
    if choice == "all" or (choice == "auto" and len(names) <= TIMED_AT_MOST):
        return None
    if choice in ("auto", "default"):
        return [n for n in names if n in DEFAULT_ROBOTS] or (names[:TIMED_AT_MOST] if choice == "auto" else [])
    return list(choice)


def _catalog_robots(names: list[str]):
    from models import catalog

    return [catalog.get(n) for n in names]


def _physics_part(args, name: str, part) -> tuple[pd.DataFrame, tuple[float, float]]:
    """The data of one part of the report's physics sections (identities: its robots; simulate: one
    robot and the time steps, its figure drawn into ``--out``; loops: one loop) and the wall and CPU
    seconds it took, in a process of its own, with the engines of this environment (not pinned versions):
    found here, where the experiments import every adapter anyway, not before the processes start."""
    from threadpoolctl import threadpool_limits

    t0, c0 = time.perf_counter(), time.process_time()
    threadpool_limits(1)  # the BLAS numpy loaded before _one_thread set the environment
    chosen = [e for e in _compared(args.engines) if "==" not in e]
    if name == "identities":
        with _engines_logged(args, len(part) * len(chosen), name) as progress:
            data = identities.run_identities(list(part), chosen, progress=progress)
    elif name == "simulate":
        robot, dts = part
        with _engines_logged(args, _simulate_steps([robot], chosen), f"simulate {robot}") as progress:
            data = simulate.run_simulation([robot], engines=chosen, dts=dts, progress=progress)
        report.draw_simulation(data, Path(args.out))  # beside the other parts, not after them in the main process
    else:
        closing = [e for e in chosen if e in loops.ENGINES]  # the engines with a loop-closure adapter method
        with _engines_logged(args, _loop_steps(closing), f"loops {part}") as progress:
            data = loops.run_loops(closing, progress=progress, names=[part])
    return data, (time.perf_counter() - t0, time.process_time() - c0)


def _one_thread() -> None:
    """A section process's environment before any engine loads: one thread per BLAS and OpenMP pool, as
    the workers have (:data:`harness.executor.WORKER_ENV`): processes side by side on few cores, a pool
    of threads each would spin against the others."""
    from harness.executor import WORKER_ENV

    os.environ.update(WORKER_ENV)


def _physics_parts(skip) -> list[tuple[str, object]]:
    """The parts of the physics sections ``--skip`` leaves in, the longest first, each with what its
    process needs to know (the defaults as this process has them): the loops (the KKT steps of each, the
    larger loop first), the identities, then each simulated robot (the reference's Störmer–Verlet and RK4
    steps, the largest first). Measured, CPU s of each part in one process, in two orders (the first part also
    pays the process's first imports): two_arms 7.3-7.8, solo12 5.4-7.3, identities 5.0-7.6, four_bar 3.9-5.3,
    panda 4.1-5.2, double_pendulum 4.4-7.2: started first, the longest part no longer ends the sections (in the
    order before, simulating first, two_arms started last)."""
    import reference as rd
    from models import catalog

    def size(name):
        robot = catalog.get(name)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return rd.load_urdf(robot.path, robot.floating_base).nv

    robots = sorted(simulate.DEFAULT_ROBOTS, key=size, reverse=True)
    parts = [("loops", loop.name) for loop in sorted(loops.LOOPS, key=lambda loop: len(loop.q_guess), reverse=True)]
    parts += [("identities", tuple(identities.DEFAULT_ROBOTS))] + [("simulate", (r, simulate.DEFAULT_DTS)) for r in robots]
    return [(name, part) for name, part in parts if name not in skip]


def _section(name: str, parts: list, out: Path) -> report.Section:
    """One physics section's files in ``out`` and its section of the report, from its parts' data."""
    if name == "identities":
        return report.write_identities(parts[0], out)
    if name == "simulate":  # in the order of the robots, whichever ran first
        order = list(simulate.DEFAULT_ROBOTS)
        return report.write_simulation(simulate.combine(sorted(parts, key=lambda f: order.index(
            f.attrs["config"]["robots"][0]))), out, drawn=True)
    order = [loop.name for loop in loops.LOOPS]  # in the loops' order, whichever ran first
    return report.write_loops(loops.combine(sorted(parts, key=lambda f: order.index(next(iter(f.attrs["start"]))))), out)


@contextmanager
def _physics_started(args):
    """Start the report's physics sections that ``--skip`` leaves in, in parts (each simulated robot,
    each loop, the identities), two processes at a time, while the caller goes on with the accuracy
    tasks and their diagnosis; yields ``wait()``: ``(sections in the report's order, {name: seconds of
    its parts together})`` once all have ended. A section whose process failed is a section saying so
    (and a line on stderr); the others are kept."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    parts = _physics_parts(args.skip)
    if not parts:
        yield lambda: ([], {})
        return
    quiet = argparse.Namespace(**{**vars(args), "quiet": True})  # one progress bar: the tasks'
    pool = ProcessPoolExecutor(max_workers=min(2, len(parts)), mp_context=get_context("spawn"),
                               initializer=_one_thread)
    futures = [(name, pool.submit(_physics_part, quiet, name, part)) for name, part in parts]

    def wait():
        sections, seconds = [], {}
        for name in (n for n in PHYSICS if n in {m for m, _ in parts}):
            try:
                data = [f.result() for m, f in futures if m == name]
                seconds[name] = tuple(sum(t[i] for _, t in data) for i in (0, 1))
                section = _section(name, [d for d, _ in data], Path(args.out))
            except Exception as exc:  # noqa: BLE001 - its own section says why; the report goes on
                why = f"{type(exc).__name__}: {engines.one_line(exc)}"
                print(f"harness report: the {name} section failed ({why}); the rest of the report is written",
                      file=sys.stderr)
                section = report.Section(f"{name}: not computed", f"The process computing it failed: {why}.")
            sections.append(section)
        return sections, seconds

    try:
        yield wait
    except BaseException:  # interrupted, or the run failed: no section goes on computing
        for process in list((getattr(pool, "_processes", None) or {}).values()):
            process.terminate()
        raise
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def cmd_report(args) -> int:
    """Write the accuracy + speed report into --out: report.md, report.html, the CSV and JSON data, and the
    identities, simulation and loops sections (--skip leaves them out); prints one verdict line and exits 1
    when an engine disagrees with the reference unexplained or failed."""
    from threadpoolctl import threadpool_limits

    from harness import verdicts

    not_run = [n for n in args.timed if n not in args.robots] if isinstance(args.timed, list) else []
    if not_run:
        print(f"harness report: --timed {not_run[0]}: not among the robots run (--robots); see harness report --help",
              file=sys.stderr)
        return 2
    phases: dict[str, tuple[float, float]] = {}  # name -> (wall, CPU) seconds
    done: dict = {}

    def before_timing(results):
        t0, c0 = time.perf_counter(), time.process_time()
        if args.fresh:  # stored diagnoses are recomputed too
            shutil.rmtree(Path(args.cache) / "diagnosis", ignore_errors=True)
        done["judged"] = verdicts.judge(results, Path(args.cache))
        phases["diagnosis"] = (time.perf_counter() - t0, time.process_time() - c0)
        t1 = time.perf_counter()
        # matplotlib (0.5 s) loaded while the sections still compute, not after the timings, whose figure it draws
        from harness.report import figures  # noqa: F401
        done["sections"], seconds = wait()
        phases["waited for the sections"] = (time.perf_counter() - t1, 0.0)
        phases.update(seconds)

    # identities, simulation and loops compute while the accuracy tasks and the diagnosis do, and end
    # before the timings start
    with _physics_started(args) as wait, threadpool_limits(1):  # the diagnosis beside the sections
        cfg, results, rows, seconds = _run(args, _catalog_robots(args.robots), timing=not args.no_timing,
                                           before_timing=before_timing, phases=phases)
    report.write_report(args.out, cfg, results, rows, seconds, _command(), done["sections"], done["judged"],
                        args.baseline, phases)
    judged = done["judged"]
    code = verdicts.report_code(judged)
    print(f"{('PASS', 'FAIL', 'NOTHING COMPARED')[code]}: {verdicts.breakdown(judged, results)}; {seconds:.0f} s "
          f"-> {Path(args.out) / 'report.md'}")
    return code


def _print_refusals(fails: list[dict], name_robot: bool = True, width: int = 240):
    """One line per robot × mode × quantity × reason that was not compared, the engines that gave it
    together, the URDF's folders left out of the reason (the robot is named), cut to ``width``."""
    grouped: dict = {}
    for f in fails:
        reason = re.sub(r"(?<![\w.])/\S*/([^/\s]+\.urdf)", r"\1", f["reason"])
        grouped.setdefault((f["robot"], f["mode"], f["quantity"], reason), []).append(f["engine"])
    for (robot, mode, quantity, reason), names in grouped.items():
        line = f"not compared: {robot + ' ' if name_robot else ''}{', '.join(names)} ({mode}) {quantity}: {reason}"
        print(line if len(line) <= width else line[:width - 1] + "…")


def _verdict_table(rows) -> str:
    """The worst engine pair per quantity (which pair differs most; the verdicts are per engine)."""
    worst = report.agreement(rows)
    lines = [f"{'quantity':18} {'worst error':>12}  {'tolerance':>9}  verdict  worst pair"]
    for (mode, robot, q), r in sorted(worst.items(), key=lambda kv: list(QUANTITIES).index(kv[0][2])):
        verdict = "agree" if r["passed"] else "DISAGREE"
        lines.append(f"{q:18} {r['max_rel']:12.2e}  {r['tolerance']:9.0e}  {verdict:8} {r['engine_a']}/{r['engine_b']}")
    return "\n".join(lines)


def _engine_verdicts(judged) -> str:
    """Each engine's verdict against the reference, then its findings (largest first)."""
    from harness.verdicts import findings_lines

    lines = []
    for v in judged:
        d = v.diagnosis
        off = [k for k, q in d.quantities.items() if q["verdict"] != "agree"]
        said = f" on {', '.join(off)}" if off else ""
        expected = " (known traits of the engine)" if d.verdict == "explained" and d.expected else ""
        lines.append(f"{v.engine} ({v.mode}): {d.verdict.upper() if d.verdict in ('disagree', 'failed') else d.verdict}"
                     f"{said}{expected}" + (f": {d.reason}" if d.reason else ""))
        lines += [f"    {line}" for line in findings_lines(v, limit=8)]
    return "\n".join(lines)


def _nothing_to_compare(args) -> str | None:
    """Why the options leave nothing to compare with the reference, before any work is done."""
    if not args.modes:
        return "no mode given (--modes is empty)"
    if args.engines is not None and not [e for e in args.engines if e != "reference"]:
        return "no engine besides the reference (--engines reference compares it with nothing)"
    return None


def cmd_check(args) -> int:
    """Compare every installed engine with the reference on your URDF and give each a verdict (agree,
    explained, disagree, failed, refused) with its findings; exit 0 when every engine agrees or differs
    only by known traits of that engine (--strict: agrees), 1 when anything is unexplained or failed,
    2 for bad input or when nothing was compared."""
    import reference as rd
    from harness import verdicts
    from harness.sampling import read_model

    path = Path(args.urdf)
    try:
        read_model(path, args.floating_base)  # the runner and the verdicts read it again: kept
    except rd.URDFError as exc:
        print(f"harness check: {exc}", file=sys.stderr)
        return 2
    nothing = _nothing_to_compare(args)
    if nothing:
        print(f"harness check: nothing compared: {nothing}", file=sys.stderr)
        return 2

    class Robot:
        name, floating_base = path.stem, args.floating_base

    Robot.path = path.resolve()
    cfg, results, rows, seconds = _run(args, [Robot], timing=False)
    judged = verdicts.judge(results)
    code, line = verdicts.exit_code(judged, args.strict)
    samples, fewer = results[0].task["samples"], results[0].task.get("fewer_states")  # as many for every task
    workers = {m: {r.engine: {"seconds": r.seconds, "peak_rss_mb": r.peak_rss_mb}
                   | ({"memory": r.memory} if r.memory else {}) for r in results
                   if r.task["mode"] == m and r.peak_rss_mb is not None} for m in args.modes}
    if args.json:
        _write_json(args.json, {"urdf": str(path), "floating_base": args.floating_base, "samples": samples,
                                "fewer_states": fewer, "workers": workers,
                                "modes": args.modes, "engines": cfg.engines, "exit_code": code, "message": line,
                                "verdicts": {m: {v.engine: v.diagnosis.to_json() for v in judged if v.mode == m}
                                             for m in args.modes}})
        if args.json == "-":
            return code
    print(f"{path} ({'floating' if args.floating_base else 'fixed'} base), {samples} state{'s' * (samples != 1)}, "
          f"engines: {', '.join(cfg.engines)}, mode {','.join(args.modes)}" + (f"\ncompared on {fewer}" if fewer else ""))
    print("\n".join(h.replace("**", "") for h in verdicts.headline(judged)))
    print()
    print(_engine_verdicts(judged))
    print()
    print(_verdict_table(rows))
    _print_refusals(report.failures(results), name_robot=False)
    for mode, measured in workers.items():
        if measured:
            print(f"workers ({mode}; a task's time, peak resident memory): "
                  + ", ".join(f"{e} {w['seconds']:.1f} s {w['peak_rss_mb']:.0f} MB" for e, w in measured.items()))
            for engine, w in measured.items():
                if "memory" in w:
                    print(f"  {engine}: {w['memory']}")
    print(line, file=sys.stderr if code == 2 else sys.stdout)
    return code


def _write_json(target: str, data: dict) -> None:
    """``data`` as JSON to the file ``target``, or to stdout for ``-``."""
    import json

    text = json.dumps(data, indent=1, default=float)
    if target == "-":
        print(text)
    else:
        Path(target).write_text(text + "\n")


def cmd_compare(args) -> int:
    """Compare a chosen slice of robots × engines × quantities: print every engine pair's worst relative
    error against the tolerance (✓/✗), one row per robot × mode × quantity × pair, then what was not compared;
    exit as `check` does (0 every engine agrees or differs by known traits, 1 not, 2 nothing compared)."""
    from harness import verdicts

    cfg, results, rows, _ = _run(args, _catalog_robots(args.robots), args.quantities, timing=False)
    code, line = verdicts.exit_code(verdicts.judge(results))
    added = args.engines and "reference" not in args.engines
    added = " (the reference added: every engine is compared with it)" if added else ""
    print(f"engines: {', '.join(cfg.engines)}{added}")
    table = report.frame(rows, report.RESULT_COLUMNS)
    print(report.text_table(pd.DataFrame({
        "robot": table["robot"], "mode": table["mode"], "quantity": table["quantity"],
        "pair": table["engine_a"] + "/" + table["engine_b"], "max rel": table["max_rel"].map("{:.1e}".format),
        "tol": table["tolerance"].map("{:.0e}".format), "ok": table["passed"].map({True: "✓", False: "✗"})})))
    _print_refusals(report.failures(results))
    print(line)
    return code


def cmd_diff(args) -> int:
    """What changed from report OLD to report NEW; exit 0 no regression, 1 a regression, 2 bad input."""
    import json

    from harness import diff

    try:
        old, new = diff.load(args.old), diff.load(args.new)
    except diff.BadReport as exc:
        print(f"harness diff: {exc}", file=sys.stderr)
        return 2
    result = diff.diff(old, new, args.factor, args.fail_on_slower)
    print(json.dumps(result.to_json(), indent=1, default=str) if args.json else result.markdown())
    return 1 if result.regression else 0


# ------------------------------------------------------------------ listings and the experiments


def cmd_robots(args) -> int:
    """List the robot catalog: short name (what --robots takes), base, nq/nv/links or why the reference
    refuses it, source file; * marks the default report's robots."""
    import reference as rd
    from models.catalog import DEFAULT_ROBOTS, catalog

    for name, robot in catalog().items():
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                m = rd.load_urdf(robot.path, robot.floating_base)
            info = f"nq={m.nq:<3} nv={m.nv:<3} links={len(m.links):<3}"
        except rd.URDFError as exc:
            info = f"refused by the reference: {exc.element}: {exc.reason}"
        base = "floating" if robot.floating_base else "fixed"
        star = "*" if name in DEFAULT_ROBOTS else " "
        print(f"{star} {name:28} {base:8} {info}  {robot.source}")
    print("* in the default report")
    return 0


def cmd_engines(args) -> int:
    """List the engines (what --engines takes) and their installed versions, or how to install them."""
    for name, version in engines.available().items():
        print(f"{name:10} {version or 'not installed (pip install rbd-harness[engines])'}")
    return 0


def cmd_bench(args) -> int:
    """Time the reference's mass_matrix (CRBA), inverse_dynamics (RNEA) and forward_dynamics, per state at
    B = 1 and in a batch, against Pinocchio's crba/rnea/aba called once per state; prints µs and ratios."""
    from benchmarks.bench_reference import main as bench

    return bench(args.robots, args.batch)


def cmd_identities(args) -> int:
    """Physics identities (no ground truth needed) per engine: residual, bound, verdict; exit 1 on a failure."""
    chosen = args.engines or _installed()
    with _engines_logged(args, len(args.robots) * len(chosen), "identities") as progress:
        frame = identities.run_identities(args.robots, chosen, args.samples, args.seed, progress)
    print(report.identities_table(frame))
    report.write_identities(frame, Path(args.out))
    print(f"-> {Path(args.out) / 'identities.csv'}, identities.json")
    return 1 if (frame["passed"] == False).any() else 0  # noqa: E712 - None (not measured) is not a failure


def cmd_simulate(args) -> int:
    """Each engine's time stepping from one state: trajectory error, energy drift, wall time, orders;
    exit 1 when a fitted order of convergence misses its integrator's (±25 %) or a run failed."""
    from harness import verdicts

    with _engines_logged(args, _simulate_steps(args.robots, args.engines or _installed()), "simulate") as progress:
        result = simulate.run_simulation(args.robots, args.engines, [dt * 1e-3 for dt in args.dt], args.duration,
                                         progress, args.seed, args.torque)
    section = report.write_simulation(result, Path(args.out))
    print(section.markdown)
    print(f"\n{len(result)} rows in {result.attrs['seconds']:.0f} s -> {Path(args.out) / 'simulation.md'}")
    code, line = verdicts.simulation_code(result.attrs["orders"], int((result["status"] == "failed").sum()))
    print(line)
    return code


def cmd_loops(args) -> int:
    """Kinematic loops (four-bar, two arms holding hands): constrained q̈ and drift against the reference;
    exit 1 when a row exceeds its stated bound (exact solvers: q̈ and drift; every engine: drift) or an
    installed engine could not run."""
    from harness import verdicts

    with _engines_logged(args, _loop_steps(args.engines or loops.ENGINES), "loops") as progress:
        result = loops.run_loops(args.engines, progress=progress)
    print(report.loops_table(result))
    report.write_loops(result, Path(args.out))
    print(f"-> {Path(args.out) / 'loops.csv'}, loops.json")
    code, line = verdicts.loops_code(report.loops_frame(result))
    print(line)
    return code


# ------------------------------------------------------------------ the parser


def _command() -> str:
    return "harness " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def _engines_option(p, default="every installed one", pinned=False):
    pin = "; name==version runs that version in its own environment (built once, cached)" if pinned else ""
    p.add_argument("--engines", type=_engine_specs if pinned else ENGINE_LIST, metavar="LIST",
                   help=f"comma-separated, from: {', '.join(engines.registry())}{pin} (default: {default})")


def _robots_option(p, default: str):
    p.add_argument("--robots", type=_robot_names, default=default, metavar="LIST",
                   help=f"'default', 'all' or comma-separated catalog names, as `harness robots` lists them "
                        f"(default {'the report robots, marked * there' if default == 'default' else default})")


def _quiet_option(p):
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar (default: one on a terminal, none when stderr is not one)")


def _run_options(p, samples=100, modes="aligned,as_loaded"):
    _engines_option(p, pinned=True)
    p.add_argument("--samples", type=int, default=samples, help=f"sampled states per robot (default {samples})")
    p.add_argument("--modes", type=MODE_LIST, default=modes, metavar="LIST",
                   help=f"comma-separated, from: {', '.join(MODES)} (default {modes})")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampled states (default 0)")
    p.add_argument("--timeout", type=_positive_seconds, default=300,
                   help="seconds before an engine's task is declared hung and its worker killed (default 300)")
    p.add_argument("--jobs", type=_positive_int, default=None,
                   help=f"accuracy tasks at once: worker processes here (default {LOCAL_JOBS}), or tasks in flight on "
                        "the Dask cluster (default: as many as it takes); timings always run one process at a time, "
                        "after them")
    p.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="where the accuracy tasks run: worker processes on this machine (default), or an existing "
                        "Dask cluster (--scheduler; needs pip install 'rbd-harness[cluster]'); timings stay here")
    p.add_argument("--scheduler", metavar="ADDRESS", help="the Dask scheduler, e.g. tcp://10.0.0.5:8786 (--executor dask)")
    p.add_argument("--cache", type=_cache_dir, default="reports/runs",
                   help="per-task results, checksummed, for resuming (default reports/runs)")
    p.add_argument("--fresh", action="store_true", help="ignore cached task results and rebuild the prepared URDF copies")
    _quiet_option(p)


def _command_parser(sub, fn, **kw):
    # argparse %-formats a help string (not a description): a docstring's "±25 %)" broke `harness --help`
    p = sub.add_parser(fn.__name__.removeprefix("cmd_"), help=fn.__doc__.replace("%", "%%"), description=fn.__doc__, **kw)
    p.set_defaults(fn=fn)
    return p


class Parser(argparse.ArgumentParser):
    """argparse's parser whose usage errors are one line (what is wrong, then where help is), exit 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: {message}; see {self.prog} --help\n")


def parser() -> argparse.ArgumentParser:
    ap = Parser(prog="harness", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)

    p = _command_parser(sub, cmd_report)
    _robots_option(p, "default")
    p.add_argument("--out", default="reports/latest", help="output folder (default reports/latest)")
    p.add_argument("--no-timing", action="store_true", help="skip the timings (default: timed)")
    p.add_argument("--baseline", type=_report_folder, metavar="DIR",
                   help="an earlier report folder (e.g. reports/baseline): adds a 'Changes since the baseline' "
                        "section, as `harness diff DIR OUT` prints it (default: none)")
    p.add_argument("--skip", type=SKIP_LIST, default="", metavar="LIST",
                   help=f"comma-separated sections to leave out, from: {', '.join(PHYSICS)} "
                        "(the slow ones; e.g. --skip simulate,loops; default: none)")
    p.add_argument("--timed", type=_timed_names, default="auto", metavar="LIST",
                   help=f"the robots timed: 'auto' (every robot when there are at most {TIMED_AT_MOST}, else the "
                        "default report's robots among them: the whole catalog's accuracy in minutes), 'all', "
                        "'default' or comma-separated names; the report lists the robots not timed (default auto)")
    p.add_argument("--timing-budget", type=_positive_seconds, metavar="SECONDS",
                   help="CPU seconds of interleaved timing rounds per robot at most (at least 9 rounds are always run; "
                        f"default {TIMING_BUDGET:g}, and {MANY_ROBOTS_TIMING_BUDGET:g} in a run of more than "
                        f"{TIMED_AT_MOST} robots, such as --robots all); the report states it")
    _run_options(p)

    p = _command_parser(sub, cmd_check)
    p.add_argument("urdf", help="path to the URDF")
    p.add_argument("--floating-base", action="store_true",
                   help="attach the root link to the world by a free joint named root_joint (default: fixed base)")
    p.add_argument("--strict", action="store_true",
                   help="exit 1 on any difference, even one explained by a known trait of the engine (default: off)")
    p.add_argument("--json", nargs="?", const="-", metavar="FILE",
                   help="write the verdicts as JSON to FILE (to stdout, and nothing else, without FILE; default: none)")
    _run_options(p, samples=20, modes="aligned")

    p = _command_parser(sub, cmd_compare)
    _robots_option(p, "panda")
    p.add_argument("--quantities", type=QUANTITY_LIST, metavar="LIST",
                   help="comma-separated, from: " + ", ".join(QUANTITIES) + " (default: all)")
    _run_options(p, samples=20, modes="aligned")

    p = _command_parser(sub, cmd_diff)
    p.add_argument("old", help="the earlier report: its folder (e.g. reports/baseline) or its summary.json")
    p.add_argument("new", help="the later report: its folder (e.g. reports/latest) or its summary.json")
    p.add_argument("--factor", type=_factor, default=10.0,
                   help="an error that moved by more than this factor is listed, larger is a regression (default 10)")
    p.add_argument("--fail-on-slower", action="store_true",
                   help="a timing ratio slower beyond both runs' measured spread is a regression (default: listed "
                        "only, since two machines' timings are not comparable)")
    p.add_argument("--json", action="store_true", help="the changes as JSON instead of markdown")

    _command_parser(sub, cmd_robots)
    _command_parser(sub, cmd_engines)

    p = _command_parser(sub, cmd_bench)
    _robots_option(p, "panda,talos_reduced")
    p.add_argument("--batch", type=int, default=1024, help="states in the reference's batch (default 1024)")

    p = _command_parser(sub, cmd_identities)
    _robots_option(p, ",".join(identities.DEFAULT_ROBOTS))
    _engines_option(p)
    p.add_argument("--samples", type=int, default=5, help="sampled states per robot (default 5)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampled states (default 0)")
    p.add_argument("--out", default="reports/identities",
                   help="folder for identities.csv and identities.json (default reports/identities)")
    _quiet_option(p)

    p = _command_parser(sub, cmd_simulate)
    _robots_option(p, ",".join(simulate.DEFAULT_ROBOTS))
    _engines_option(p)
    dts = ",".join(f"{dt * 1e3:g}" for dt in simulate.DEFAULT_DTS)
    p.add_argument("--dt", type=_dts_ms, default=dts, metavar="LIST",
                   help=f"comma-separated time steps in ms (default {dts})")
    p.add_argument("--duration", type=float, default=simulate.DEFAULT_DURATION,
                   help=f"simulated seconds (default {simulate.DEFAULT_DURATION:g})")
    p.add_argument("--seed", type=int, default=0, help="seed of the initial state (default 0)")
    p.add_argument("--torque", type=float, default=0.0,
                   help="constant joint torques, seeded uniform in ±TORQUE (default 0: unforced)")
    p.add_argument("--out", default="reports/simulate", help="output folder (default reports/simulate)")
    _quiet_option(p)

    p = _command_parser(sub, cmd_loops)
    _engines_option(p, "all; the reference always")
    p.add_argument("--out", default="reports/loops",
                   help="folder for loops.csv and loops.json, with the drift series (default reports/loops)")
    _quiet_option(p)
    _state_defaults(sub)
    return ap


def _state_defaults(sub):
    """Every option's help ends with its default: added where its text does not already say it."""
    for command in sub.choices.values():
        for action in command._actions:
            if action.option_strings and action.help and action.help != argparse.SUPPRESS \
                    and "default" not in action.help and action.dest != "help":
                off = isinstance(action, argparse._StoreTrueAction)
                action.help += " (default: off)" if off else f" (default {action.default})"


def main(argv=None) -> int:
    """Parse, check the options (exit 2 with one line before any work), run; output cut short by its
    reader (``harness robots | head``) ends quietly with 141, as a shell reports SIGPIPE."""
    args = parser().parse_args(argv)
    problem = _option_problem(args)
    if problem:
        print(f"harness {args.command}: {problem}", file=sys.stderr)
        return 2
    try:
        code = args.fn(args)
        sys.stdout.flush()
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # nothing left to flush at exit
        return 141
    except OutputError as exc:
        print(f"harness {args.command}: {exc}", file=sys.stderr)
        return 2
    return code


if __name__ == "__main__":
    sys.exit(main())
