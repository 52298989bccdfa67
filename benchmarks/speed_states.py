"""Does the machine's speed move the timing ratios? Many timing processes of one robot, compared pairwise.

``python -m benchmarks.speed_states [--robot talos_reduced] [--processes 8] [--busy]``: each process is a
``harness report`` of one robot as :mod:`benchmarks.repeatability` runs it (aligned, no physics sections,
its own empty cache: every engine timed in new processes), one after another (``--busy``: with a busy
loop on another core the whole time). Printed: each process's Pinocchio crba time (the machine's speed as Pinocchio sees it), and for every pair of processes
how much Pinocchio's own times moved (the median over its quantities, :func:`harness.diff.baseline_speeds`)
against the share of the engines' native ratios that stayed within ±10 %, the pairs grouped by that move.

What it showed on the shared 2-core VM (2026-12-20; panda and talos_reduced, 33 processes each, the
worker's rounds and variants of its sub-blocks): Pinocchio's crba on talos_reduced took 5.2, 7.4 or 9.0 µs
in processes seconds apart, the same code; the native ratios kept within ±10 % in 88-90 % of pairs whose
Pinocchio moved less than 5 %, 45-69 % at 20-40 %, 37-57 % above 40 %. A busy loop on the other core (a
Python loop, or a 32 MB array streamed) moved Pinocchio's and MuJoCo's times by under 4 % and their ratio
by under 1 %: the speed is the host's, not this machine's load.
"""

from __future__ import annotations

import argparse
import itertools
import subprocess
import sys
import tempfile
from pathlib import Path

import pandas as pd

from benchmarks.repeatability import WITHIN, compare, run_report
from harness.diff import baseline_speeds

BUSY = "x = 0\nwhile True:\n    x += 1\n"
BINS = [0, 0.05, 0.1, 0.2, 0.4, 10]


def timed(robot: str, out: Path, busy: bool) -> pd.DataFrame:
    """One report's timings.csv (:func:`benchmarks.repeatability.run_report`), a busy loop beside it if asked."""
    loop = subprocess.Popen([sys.executable, "-c", BUSY]) if busy else None
    try:
        run_report(robot, out)
    finally:
        if loop:
            loop.kill()
            loop.wait()
    return pd.read_csv(out / "report" / "timings.csv")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="talos_reduced")
    parser.add_argument("--processes", type=int, default=8)
    parser.add_argument("--busy", action="store_true", help="a busy loop on another core during every process")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as folder:
        runs = [timed(args.robot, Path(folder) / f"run{i}", args.busy) for i in range(args.processes)]
    for i, t in enumerate(runs):
        crba = t[(t.engine == "pinocchio") & (t.path == "native") & (t.quantity == "mass_matrix")]["median_us"]
        print(f"process {i + 1}: Pinocchio's crba {float(crba.iloc[0]):.2f} µs")
    rows = []
    for a, b in itertools.combinations(runs, 2):
        (speed, _), = baseline_speeds(a, b).values()
        both = compare(a, b)
        within = (both.loc[both["path"] != "adapter", "change"].abs() <= WITHIN).mean()
        rows.append({"moved": abs(speed - 1), "within_10pct": float(within)})
    pairs = pd.DataFrame(rows)
    pairs["Pinocchio moved"] = pd.cut(pairs["moved"], BINS, include_lowest=True)
    print(pairs.groupby("Pinocchio moved", observed=True)["within_10pct"].agg(["count", "mean", "min"]).to_string(
        float_format=lambda x: f"{x:.3f}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
