"""`harness check` on a deep serial chain (``models.synthetic.serial_chain_urdf``, 5000 links by default):
wall time, the time of each phase, and each engine's worker: its task's time and peak resident memory
(what the worker measured of itself, ``harness check --json``'s ``"workers"``).

    .venv/bin/python -m benchmarks.deep_chain [--links 5000] [--engines reference,pinocchio,mujoco,idyntree]

Measured on the 5000-link chain (shared 2-core VM, one state; a worker's memory does not depend on the
load, times do): the reference's worker peaks at 542 MB, Pinocchio's 272 MB and MuJoCo's 245 MB (both
refuse), iDynTree's 726-740 MB (it agrees; its adapter calls iDynTree's algorithms without
KinDynComputations, whose three (6 + n)² buffers, 574 MB, made it 1313 MB; its peak is M twice, iDynTree's
buffer and its numpy copy); the CLI's own process 783 MB (914 MB while it held both engines' M and their
whole difference). The engines left out by default: Drake agrees but its worker peaks at 2.9 GB (its
MultibodyPlant declares a "system Jacobian" cache entry of 6n × nv doubles per tree, 1145 MB here,
whatever is asked, held by the plant and again by its context: printed under the engine's line);
PyBullet refuses (no body of 128 joints or more: it cannot report its state; 870 MB); DART refuses
(deeper than 2000 bodies; its loader took 183 s at 3000 links). With every engine the CLI peaks at 887
MB (1261 MB while it held every agreeing engine's M and their whole differences). Wall times, this
session: the default four 39 s at load 2.6-2.9, 52 s at 3.4-3.6, 74 s at 5.5; every engine 54 s at load
2.6-2.7, 57 s at 2.9-3.0, 83 s at 3.6-4.0, 96 s at 3.4-5.9 (144 s at load 8 with KinDynComputations and
the CLI holding every M).
``--engines`` takes any of them. Exits with the check's exit code.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import reference as rd
from models import synthetic

ENGINES = "reference,pinocchio,mujoco,idyntree"
_PEAK = "cli peak MB: "
# harness.cli.main, then the CLI process's own peak resident memory (VmHWM) as the last line on stderr
_CLI = ("import sys; from harness.cli import main; code = main(sys.argv[1:]); "
        "print('" + _PEAK + "' + str(next(int(l.split()[1]) / 1024 for l in open('/proc/self/status') "
        "if l.startswith('VmHWM'))), file=sys.stderr); sys.exit(code)")


def run(links: int, engines: str, out=sys.stdout) -> dict:
    """Build the chain, read it, run ``harness check`` on it (nothing cached); print and return the figures."""
    with tempfile.TemporaryDirectory(prefix="rbd-deep-") as tmp:
        t0 = time.perf_counter()
        path = synthetic.write(synthetic.serial_chain_urdf(links), Path(tmp) / f"chain{links}.urdf")
        built = time.perf_counter() - t0
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rd.load_urdf(path)
        read = time.perf_counter() - t0
        report = Path(tmp) / "check.json"
        cmd = [sys.executable, "-c", _CLI, "check", str(path), "--engines", engines, "--json", str(report),
               "--cache", str(Path(tmp) / "cache"), "--quiet"]
        t0 = time.perf_counter()
        # a fresh result cache and prepared-URDF folder: nothing from an earlier run is reused
        env = dict(os.environ, RBD_HARNESS_URDF_CACHE=str(Path(tmp) / "urdf"))
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
        wall = time.perf_counter() - t0
        largest = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        cli_peak = float(proc.stderr.strip().splitlines()[-1].removeprefix(_PEAK)) if _PEAK in proc.stderr else None
        if not report.is_file():
            raise SystemExit(f"harness check wrote no JSON (exit {proc.returncode}): {proc.stderr.strip()[-500:]}")
        data = json.loads(report.read_text())
    workers = data["workers"].get("aligned", {})
    print(f"serial chain of {links} links, harness check --engines {engines}: exit {proc.returncode}, "
          f"{wall:.1f} s wall", file=out)
    print(f"  phases: URDF written {built:.2f} s; read by the reference {read:.2f} s; each engine's task in its worker "
          "(two at a time):", file=out)
    for engine, w in workers.items():
        verdict = data["verdicts"].get("aligned", {}).get(engine, {}).get("verdict", "(the reference)")
        print(f"    {engine:10} {w['seconds']:6.1f} s  peak {w['peak_rss_mb']:6.0f} MB  {verdict}", file=out)
        if w.get("memory"):
            print(f"      {w['memory']}", file=out)
    print(f"  states compared: {data['samples']}" + (f" ({data['fewer_states']})" if data.get("fewer_states") else ""),
          file=out)
    print(f"  the CLI's own process: {cli_peak:.0f} MB peak resident (the largest of the run: {largest:.0f} MB)",
          file=out)
    print(f"  {data['message']}", file=out)
    return {"links": links, "engines": engines, "exit_code": proc.returncode, "wall_seconds": wall,
            "write_seconds": built, "read_seconds": read, "workers": workers, "samples": data["samples"],
            "cli_peak_mb": cli_peak, "largest_process_mb": largest, "verdicts": data["verdicts"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--links", type=int, default=5000, help="links of the chain (default 5000)")
    ap.add_argument("--engines", default=ENGINES, help=f"engines compared (default {ENGINES})")
    args = ap.parse_args(argv)
    return run(args.links, args.engines)["exit_code"]


if __name__ == "__main__":
    sys.exit(main())
