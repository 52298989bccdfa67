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

from harness.engines.base import MODES
from harness.quantities import QUANTITIES


def _progress(msg: str):
    print(msg, file=sys.stderr, flush=True)


def _csv(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _robots(spec: str):
    from models import catalog

    if spec == "default":
        names = catalog.DEFAULT_ROBOTS
    elif spec == "all":
        names = list(catalog.catalog())
    else:
        names = _csv(spec)
    try:
        return [catalog.get(n) for n in names]
    except KeyError as exc:
        raise SystemExit(f"harness: {exc.args[0]}") from None


def _engines(spec: str | None) -> list[str]:
    from harness import engines

    installed = [e for e, v in engines.available().items() if v]
    if not spec:
        return installed
    chosen = _csv(spec)
    for e in chosen:
        if e not in engines.registry():
            raise SystemExit(f"harness: unknown engine {e!r}; valid names: {', '.join(engines.registry())}")
    return ["reference"] + [e for e in chosen if e != "reference"]


def _quantities(spec: str | None) -> list[str]:
    if not spec:
        return list(QUANTITIES)
    chosen = _csv(spec)
    bad = [q for q in chosen if q not in QUANTITIES]
    if bad:
        raise SystemExit(f"harness: unknown quantity {bad[0]!r}; valid: {', '.join(QUANTITIES)}")
    return chosen


def _run(args, robots, quantities=None, timing=True):
    from harness.runner import RunConfig, compare, run_tasks

    modes = _csv(args.modes)
    for m in modes:
        if m not in MODES:
            raise SystemExit(f"harness: unknown mode {m!r}; valid: {', '.join(MODES)}")
    cfg = RunConfig(robots=robots, engines=_engines(args.engines), modes=modes,
                    quantities=quantities or list(QUANTITIES), samples=args.samples, seed=args.seed,
                    timing=timing, timeout=args.timeout, jobs=args.jobs, cache_dir=Path(args.cache),
                    resume=not args.fresh)
    t0 = time.perf_counter()
    results = run_tasks(cfg, progress=None if args.quiet else _progress)
    rows = compare(results, cfg.quantities)
    return cfg, results, rows, time.perf_counter() - t0


PHYSICS = ("identities", "simulate", "loops")


def _physics_sections(args, engines: list[str]) -> tuple[list[tuple[str, str]], list[str]]:
    """The report's summaries of identities, simulation and loops (``--skip`` leaves them out):
    ``([(title, markdown)], [base64 PNG figures])``; their data files go into ``args.out``."""
    import base64

    from harness import identities, loops, simulate

    skip = set(_csv(args.skip))
    out, sections, figures = Path(args.out), [], []
    progress = None if args.quiet else _progress
    if "identities" not in skip:
        rows = identities.run_identities(_csv(identities.DEFAULT_ROBOTS), engines, progress=progress)
        identities.write(rows, out)
        sections.append(("Physics identities (identities.csv)", identities.summary_markdown(rows)))
    if "simulate" not in skip:
        result = simulate.run_simulation(engines=engines, progress=progress)
        pngs = simulate.write_outputs(result, out)
        sections.append(("Simulation: speed versus accuracy (simulation.csv)", simulate.summary_markdown(result)))
        figures += [base64.b64encode(Path(p).read_bytes()).decode() for p in pngs]
    if "loops" not in skip:
        result = loops.run_loops(engines, progress=progress)
        loops.write(result, out)
        text = loops.summary_markdown(result)  # it brings its own heading
        sections.append((text.splitlines()[0].lstrip("# ") + " (loops.csv)", text.split("\n", 1)[1].strip()))
    return sections, figures


def cmd_report(args) -> int:
    """Write the accuracy + speed report (report.md, report.html, CSV and JSON data)."""
    from harness.report import write_report

    bad = set(_csv(args.skip)) - set(PHYSICS)
    if bad:
        raise SystemExit(f"harness: --skip takes {', '.join(PHYSICS)}, not {', '.join(sorted(bad))}")
    cfg, results, rows, seconds = _run(args, _robots(args.robots), timing=not args.no_timing)
    t0 = time.perf_counter()
    sections, figures = _physics_sections(args, cfg.engines)
    seconds += time.perf_counter() - t0
    summary = write_report(args.out, cfg, results, rows, seconds, _command(), sections, figures)
    print(f"{summary['pairs_compared']} comparisons, {summary['pairs_failed']} outside tolerance, "
          f"{len(summary['failures'])} refusals; {seconds:.0f} s -> {Path(args.out) / 'report.md'}")
    return 0


def _verdict_table(rows) -> str:
    from harness.report import agreement

    worst = agreement(rows)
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
    from harness.report import failures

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
          f"engines: {', '.join(cfg.engines)}, mode {args.modes}")
    print(_verdict_table(rows))
    failed = [f for f in failures(results) if f["kind"] != "unsupported"]
    for f in failures(results):
        print(f"not compared: {f['engine']} ({f['mode']}) {f['quantity']}: {f['reason']}")
    return 0 if all(r["passed"] for r in rows) and not failed else 1


def cmd_compare(args) -> int:
    """Compare a chosen slice of robots × engines × quantities and print the worst pairs."""
    from harness.report import failures

    _, results, rows, _ = _run(args, _robots(args.robots), _quantities(args.quantities), timing=False)
    print(f"{'robot':22} {'mode':9} {'quantity':18} {'pair':22} {'max rel':>9} {'tol':>7}  ok")
    for r in rows:
        pair = f"{r['engine_a']}/{r['engine_b']}"
        print(f"{r['robot']:22} {r['mode']:9} {r['quantity']:18} {pair:22} {r['max_rel']:9.1e} {r['tolerance']:7.0e}  "
              f"{'✓' if r['passed'] else '✗'}")
    for f in failures(results):
        print(f"not compared: {f['robot']} {f['engine']} ({f['mode']}) {f['quantity']}: {f['reason']}")
    return 0 if all(r["passed"] for r in rows) else 1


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
    from harness import engines

    for name, version in engines.available().items():
        print(f"{name:10} {version or 'not installed (pip install rbd-harness[engines])'}")
    return 0


def cmd_bench(args) -> int:
    """Time the reference (B = 1 and B = 1024) against Pinocchio's crba/rnea/aba per state."""
    from benchmarks.bench_reference import main as bench

    return bench(_csv(args.robots), args.batch)


def _command() -> str:
    return "harness " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def _run_options(p, samples=100, modes="aligned,as_loaded"):
    p.add_argument("--engines", help="comma-separated engines (default: every installed one)")
    p.add_argument("--samples", type=int, default=samples, help=f"sampled states per robot (default {samples})")
    p.add_argument("--modes", default=modes, help=f"aligned and/or as_loaded (default {modes})")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampled states (default 0)")
    p.add_argument("--timeout", type=float, default=300, help="seconds before an engine is declared hung (default 300)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes at once (default 1: honest timings)")
    p.add_argument("--cache", default="reports/runs", help="per-task results, for resuming (default reports/runs)")
    p.add_argument("--fresh", action="store_true", help="ignore cached task results")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="harness", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("report", help=cmd_report.__doc__, description=cmd_report.__doc__)
    p.add_argument("--robots", default="default", help="'default', 'all' or comma-separated names (harness robots)")
    p.add_argument("--out", default="reports/latest", help="output folder (default reports/latest)")
    p.add_argument("--no-timing", action="store_true", help="skip the timings")
    p.add_argument("--skip", default="", help=f"comma-separated sections to leave out: {', '.join(PHYSICS)} "
                   "(the slow ones; e.g. --skip simulate,loops)")
    _run_options(p)
    p.set_defaults(fn=cmd_report)
    p = sub.add_parser("check", help=cmd_check.__doc__, description=cmd_check.__doc__)
    p.add_argument("urdf", help="path to the URDF")
    p.add_argument("--floating-base", action="store_true", help="attach the root link by a free joint")
    _run_options(p, samples=20, modes="aligned")
    p.set_defaults(fn=cmd_check)
    p = sub.add_parser("compare", help=cmd_compare.__doc__, description=cmd_compare.__doc__)
    p.add_argument("--robots", default="panda", help="comma-separated names, 'default' or 'all'")
    p.add_argument("--quantities", help="comma-separated, from: " + ", ".join(QUANTITIES))
    _run_options(p, samples=20, modes="aligned")
    p.set_defaults(fn=cmd_compare)
    sub.add_parser("robots", help=cmd_robots.__doc__).set_defaults(fn=cmd_robots)
    sub.add_parser("engines", help=cmd_engines.__doc__).set_defaults(fn=cmd_engines)
    p = sub.add_parser("bench", help=cmd_bench.__doc__, description=cmd_bench.__doc__)
    p.add_argument("--robots", default="panda,talos_reduced", help="comma-separated catalog robots (default panda,talos_reduced)")
    p.add_argument("--batch", type=int, default=1024, help="states in the reference's batched call (default 1024)")
    p.set_defaults(fn=cmd_bench)
    from harness import identities, loops, simulate

    for module in (identities, simulate, loops):
        module.add_parser(sub)
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    return args.fn(args)


if __name__ == "__main__":
    sys.exit(main())
