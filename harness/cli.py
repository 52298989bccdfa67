"""harness: do Pinocchio, MuJoCo, PyBullet and DART compute the same dynamics for your robot?

Every engine is driven through an adapter into one convention (CONVENTIONS.md) and compared,
quantity by quantity, on seeded random states with the project's reference implementation.

  harness report                      the default accuracy + speed report -> reports/latest/
  harness check my_robot.urdf         verdict for your own URDF (exit 0 agree, 1 disagree/failed, 2 bad input)
  harness compare --robots panda ...  a chosen slice, printed as a table
  harness robots | harness engines    what is available
  harness bench                       the reference's speed against Pinocchio (batched and not)
  harness identities                  physics identities per engine (no ground truth needed)
  harness simulate                    speed versus accuracy of each engine's time stepping
  harness loops                       kinematic loops by equality constraints
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
import warnings
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from harness import engines, identities, loops, report, simulate
from harness.engines.base import MODES
from harness.quantities import QUANTITIES

PHYSICS = ("identities", "simulate", "loops")  # the report's sections that --skip leaves out


# ------------------------------------------------------------------ list options, checked at parse time


def comma_list(text: str) -> list[str]:
    """``"a, b,,c"`` -> ``["a", "b", "c"]``: the one parser of every comma-separated option."""
    return [t.strip() for t in text.split(",") if t.strip()]


def _choice_list(what: str, choices):
    """An argparse ``type``: a comma list whose every item is one of ``choices()`` (a bad one is a usage
    error naming it and the valid names, exit 2)."""
    def parse(text: str) -> list[str]:
        valid = list(choices())
        items = comma_list(text)
        bad = [t for t in items if t not in valid]
        if bad:
            raise argparse.ArgumentTypeError(f"unknown {what} {bad[0]!r}; valid: {', '.join(valid)}")
        return items
    return parse


def _robot_names(text: str) -> list[str]:
    """``default``, ``all`` or catalog names (``harness robots``)."""
    from models import catalog

    if text == "default":
        return list(catalog.DEFAULT_ROBOTS)
    if text == "all":
        return list(catalog.catalog())
    return _choice_list("robot", catalog.catalog)(text)


def _dts_ms(text: str) -> list[float]:
    try:
        return [float(t) for t in comma_list(text)]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"time steps are numbers in ms: {exc}") from None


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
MODE_LIST = _choice_list("mode", lambda: MODES)
QUANTITY_LIST = _choice_list("quantity", lambda: QUANTITIES)
SKIP_LIST = _choice_list("section", lambda: PHYSICS)


def _installed() -> list[str]:
    return [e for e, v in engines.available().items() if v]


def _compared(chosen: list[str] | None) -> list[str]:
    """The engines of a comparison: the reference first, then the chosen (default: every installed) ones."""
    if not chosen:
        return _installed()
    return ["reference"] + [e for e in chosen if e != "reference"]


# ------------------------------------------------------------------ progress


class Progress:
    """A progress bar on stderr (tqdm), advanced once per call and showing the call's message; off
    with ``--quiet`` and when stderr is not a terminal."""

    def __init__(self, args, total: int | None = None, desc: str = ""):
        quiet = getattr(args, "quiet", False) or not sys.stderr.isatty()
        self.bar = tqdm(total=total, desc=desc, file=sys.stderr, disable=quiet, leave=False, dynamic_ncols=True)

    def __call__(self, message: str):
        self.bar.set_postfix_str(message[:100], refresh=False)
        self.bar.update()

    def close(self):
        self.bar.close()


# ------------------------------------------------------------------ the comparison commands


def _run(args, robots, quantities=None, timing=True):
    from harness.runner import RunConfig, compare, run_tasks

    cfg = RunConfig(robots=robots, engines=_compared(args.engines), modes=args.modes,
                    quantities=quantities or list(QUANTITIES), samples=args.samples, seed=args.seed,
                    timing=timing, timeout=args.timeout, jobs=args.jobs, cache_dir=Path(args.cache),
                    resume=not args.fresh)
    t0 = time.perf_counter()
    progress = Progress(args, len(robots) * len(cfg.engines) * len(cfg.modes), "tasks")
    results = run_tasks(cfg, progress=progress)
    progress.close()
    rows = compare(results, cfg.quantities)
    return cfg, results, rows, time.perf_counter() - t0


def _catalog_robots(names: list[str]):
    from models import catalog

    return [catalog.get(n) for n in names]


def _physics_sections(args, chosen: list[str]) -> list[report.Section]:
    """The report's summaries of identities, simulation and loops (``--skip`` leaves them out); their
    data files go into ``args.out``."""
    skip, out, sections = set(args.skip), Path(args.out), []
    if "identities" not in skip:
        names = list(identities.DEFAULT_ROBOTS)
        progress = Progress(args, len(names) * len(chosen), "identities")
        frame = identities.run_identities(names, chosen, progress=progress)
        progress.close()
        sections.append(report.write_identities(frame, out))
    if "simulate" not in skip:
        progress = Progress(args, desc="simulate")
        result = simulate.run_simulation(engines=chosen, progress=progress)
        progress.close()
        sections.append(report.write_simulation(result, out))
    if "loops" not in skip:
        progress = Progress(args, desc="loops")
        result = loops.run_loops(chosen, progress=progress)
        progress.close()
        sections.append(report.write_loops(result, out))
    return sections


def cmd_report(args) -> int:
    """Write the accuracy + speed report (report.md, report.html, CSV and JSON data)."""
    cfg, results, rows, seconds = _run(args, _catalog_robots(args.robots), timing=not args.no_timing)
    t0 = time.perf_counter()
    sections = _physics_sections(args, cfg.engines)
    seconds += time.perf_counter() - t0
    summary = report.write_report(args.out, cfg, results, rows, seconds, _command(), sections, args.baseline)
    print(f"{summary['pairs_compared']} comparisons, {summary['pairs_failed']} outside tolerance, "
          f"{len(summary['failures'])} refusals; {seconds:.0f} s -> {Path(args.out) / 'report.md'}")
    return 0


def _verdict_table(rows) -> str:
    worst = report.agreement(rows)
    lines = [f"{'quantity':18} {'worst error':>12}  {'tolerance':>9}  verdict  worst pair"]
    for (mode, robot, q), r in sorted(worst.items(), key=lambda kv: list(QUANTITIES).index(kv[0][2])):
        verdict = "agree" if r["passed"] else "DISAGREE"
        lines.append(f"{q:18} {r['max_rel']:12.2e}  {r['tolerance']:9.0e}  {verdict:8} {r['engine_a']}/{r['engine_b']}")
        for cause in sorted(set(r.get("causes") or []))[:4]:
            lines.append(f"{'':20}cause: {cause}")
    return "\n".join(lines)


def cmd_check(args) -> int:
    """Compare every installed engine on your URDF; exit 0 agree, 1 disagree or an engine failed, 2 bad input."""
    import reference as rd

    path = Path(args.urdf)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rd.load_urdf(path, floating_base=args.floating_base)
    except rd.URDFError as exc:
        print(f"harness check: {exc}", file=sys.stderr)
        return 2

    class Robot:
        name, floating_base = path.stem, args.floating_base

    Robot.path = path.resolve()
    cfg, results, rows, seconds = _run(args, [Robot], timing=False)
    print(f"{path} ({'floating' if args.floating_base else 'fixed'} base), {args.samples} states, "
          f"engines: {', '.join(cfg.engines)}, mode {','.join(args.modes)}")
    print(_verdict_table(rows))
    fails = report.failures(results)
    for f in fails:
        print(f"not compared: {f['engine']} ({f['mode']}) {f['quantity']}: {f['reason']}")
    failed = [f for f in fails if f["kind"] != "unsupported"]
    return 0 if all(r["passed"] for r in rows) and not failed else 1


def cmd_compare(args) -> int:
    """Compare a chosen slice of robots × engines × quantities and print the worst pairs."""
    _, results, rows, _ = _run(args, _catalog_robots(args.robots), args.quantities, timing=False)
    table = report.frame(rows, report.RESULT_COLUMNS)
    print(report.text_table(pd.DataFrame({
        "robot": table["robot"], "mode": table["mode"], "quantity": table["quantity"],
        "pair": table["engine_a"] + "/" + table["engine_b"], "max rel": table["max_rel"].map("{:.1e}".format),
        "tol": table["tolerance"].map("{:.0e}".format), "ok": table["passed"].map({True: "✓", False: "✗"})})))
    for f in report.failures(results):
        print(f"not compared: {f['robot']} {f['engine']} ({f['mode']}) {f['quantity']}: {f['reason']}")
    return 0 if all(r["passed"] for r in rows) else 1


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
    """List the robot catalog (short name, base, coordinates, source)."""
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
    """List the engines and their versions."""
    for name, version in engines.available().items():
        print(f"{name:10} {version or 'not installed (pip install rbd-harness[engines])'}")
    return 0


def cmd_bench(args) -> int:
    """Time the reference (B = 1 and B = 1024) against Pinocchio's crba/rnea/aba per state."""
    from benchmarks.bench_reference import main as bench

    return bench(args.robots, args.batch)


def cmd_identities(args) -> int:
    """Physics identities (no ground truth needed) per engine: residual, bound, verdict; exit 1 on a failure."""
    chosen = args.engines or _installed()
    progress = Progress(args, len(args.robots) * len(chosen), "identities")
    frame = identities.run_identities(args.robots, chosen, args.samples, args.seed, progress)
    progress.close()
    print(report.identities_table(frame))
    if args.out:
        report.write_identities(frame, Path(args.out))
    return 1 if (frame["passed"] == False).any() else 0  # noqa: E712 - None (not measured) is not a failure


def cmd_simulate(args) -> int:
    """Each engine's time stepping from one state: trajectory error, energy drift, wall time, orders."""
    progress = Progress(args, desc="simulate")
    result = simulate.run_simulation(args.robots, args.engines, [dt * 1e-3 for dt in args.dt], args.duration,
                                     progress, args.seed, args.torque)
    progress.close()
    section = report.write_simulation(result, Path(args.out))
    print(section.markdown)
    print(f"\n{len(result)} rows in {result.attrs['seconds']:.0f} s -> {Path(args.out) / 'simulation.md'}")
    return 0


def cmd_loops(args) -> int:
    """Kinematic loops (four-bar, two arms holding hands): constrained q̈ and drift against the reference."""
    progress = Progress(args, desc="loops")
    result = loops.run_loops(args.engines, progress=progress)
    progress.close()
    print(report.loops_table(result))
    if args.out:
        report.write_loops(result, Path(args.out))
        print(f"-> {args.out}/loops.csv, loops.json")
    return 0


# ------------------------------------------------------------------ the parser


def _command() -> str:
    return "harness " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def _engines_option(p, default="every installed one"):
    p.add_argument("--engines", type=ENGINE_LIST, metavar="LIST",
                   help=f"comma-separated, from: {', '.join(engines.registry())} (default: {default})")


def _robots_option(p, default: str):
    p.add_argument("--robots", type=_robot_names, default=default, metavar="LIST",
                   help=f"'default', 'all' or comma-separated catalog names, as `harness robots` lists them "
                        f"(default {default})")


def _quiet_option(p):
    p.add_argument("--quiet", action="store_true", help="no progress bar (there is none when stderr is not a terminal)")


def _run_options(p, samples=100, modes="aligned,as_loaded"):
    _engines_option(p)
    p.add_argument("--samples", type=int, default=samples, help=f"sampled states per robot (default {samples})")
    p.add_argument("--modes", type=MODE_LIST, default=modes, metavar="LIST",
                   help=f"comma-separated, from: {', '.join(MODES)} (default {modes})")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampled states (default 0)")
    p.add_argument("--timeout", type=float, default=300, help="seconds before an engine is declared hung (default 300)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes at once (default 1: honest timings)")
    p.add_argument("--cache", default="reports/runs", help="per-task results, for resuming (default reports/runs)")
    p.add_argument("--fresh", action="store_true", help="ignore cached task results")
    _quiet_option(p)


def _command_parser(sub, fn, **kw):
    p = sub.add_parser(fn.__name__.removeprefix("cmd_"), help=fn.__doc__, description=fn.__doc__, **kw)
    p.set_defaults(fn=fn)
    return p


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="harness", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)

    p = _command_parser(sub, cmd_report)
    _robots_option(p, "default")
    p.add_argument("--out", default="reports/latest", help="output folder (default reports/latest)")
    p.add_argument("--no-timing", action="store_true", help="skip the timings")
    p.add_argument("--baseline", type=_report_folder, metavar="DIR",
                   help="an earlier report folder (e.g. reports/baseline): adds a 'Changes since the baseline' "
                        "section, as `harness diff DIR OUT` prints it")
    p.add_argument("--skip", type=SKIP_LIST, default="", metavar="LIST",
                   help=f"comma-separated sections to leave out, from: {', '.join(PHYSICS)} "
                        "(the slow ones; e.g. --skip simulate,loops)")
    _run_options(p)

    p = _command_parser(sub, cmd_check)
    p.add_argument("urdf", help="path to the URDF")
    p.add_argument("--floating-base", action="store_true", help="attach the root link by a free joint")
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
    p.add_argument("--batch", type=int, default=1024, help="the batch size (default 1024)")

    p = _command_parser(sub, cmd_identities)
    _robots_option(p, ",".join(identities.DEFAULT_ROBOTS))
    _engines_option(p)
    p.add_argument("--samples", type=int, default=5, help="sampled states per robot (default 5)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampled states (default 0)")
    p.add_argument("--out", help="folder for identities.csv and identities.json")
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
    p.add_argument("--out", help="folder to write loops.csv and loops.json to")
    _quiet_option(p)
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    return args.fn(args)


if __name__ == "__main__":
    sys.exit(main())
