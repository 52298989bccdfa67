"""Do the timings repeat? Two identical ``harness report`` runs back to back, their ratios compared.

``python -m benchmarks.repeatability [--robots panda,talos_reduced] [--runs 2] [--timing-budget S]``: each run is a
separate ``harness report`` (aligned mode, no identities/simulate/loops sections) with its own empty
cache, so every timing is measured again in new processes. For every (robot, engine, path,
quantity) timed in both runs, the change of ``ratio_to_pinocchio`` between the first run and each
later one; printed: how many ratios moved less than ±10 % (issue 12's target: ≥ 90 %; also apart: the
engines' native calls with the reference's batch, and the adapters' paths, timed in 9 rounds only), the
median and 90th-percentile change, and the ratios that moved most. Also per robot how much longer
Pinocchio's own native calls took in the later run (:func:`harness.diff.baseline_speeds`: this VM's CPU
runs in speed states, and the engines do not slow alike), and the share within ±10 % apart for the robots
whose Pinocchio moved by at most ±10 % (one speed of the machine) and the others. ``--json FILE`` writes the same.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

from harness.diff import baseline_speeds, speed_moved

KEYS = ["robot", "engine", "path", "quantity"]
WITHIN = 0.10


def run_report(robots: str, out: Path, budget: float | None = None) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "harness.cli", "report", "--robots", robots, "--modes", "aligned",
                    "--skip", "identities,simulate,loops", "--out", str(out / "report"), "--cache", str(out / "cache"),
                    "--quiet", *(["--timing-budget", str(budget)] if budget else [])], check=False, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def compare(first: pd.DataFrame, later: pd.DataFrame) -> pd.DataFrame:
    """Per timed call in both: the two ratios and ``change = later / first - 1``."""
    ratio = "ratio_to_pinocchio"
    both = first[KEYS + [ratio]].merge(later[KEYS + [ratio]], on=KEYS, suffixes=("_1", "_2")).dropna()
    both = both[both["engine"] != "pinocchio"]  # its own ratio is 1 by definition
    both["change"] = both[f"{ratio}_2"] / both[f"{ratio}_1"] - 1
    return both


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", default="panda,talos_reduced")
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--timing-budget", type=float, metavar="SECONDS",
                        help="seconds of timing rounds per robot (default: the report's)")
    parser.add_argument("--json", metavar="FILE")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as folder:
        frames, seconds = [], []
        for i in range(args.runs):
            out = Path(folder) / f"run{i}"
            seconds.append(run_report(args.robots, out, args.timing_budget))
            frames.append(pd.read_csv(out / "report" / "timings.csv"))
    rows = []
    for i, later in enumerate(frames[1:], start=2):
        both = compare(frames[0], later)
        change = both["change"].abs()
        native = both["path"] != "adapter"
        speeds = {robot: f for (robot, _), (f, _) in baseline_speeds(frames[0], later).items()}
        same = ~both["robot"].map(lambda r: speed_moved(speeds.get(r, 1.0)))
        rows.append({"runs": f"1 vs {i}", "ratios": len(both), "within_10pct": float((change <= WITHIN).mean()),
                     "median_change": float(change.median()), "p90_change": float(change.quantile(0.9)),
                     "native_within_10pct": float((change[native] <= WITHIN).mean()),
                     "adapter_within_10pct": float((change[~native] <= WITHIN).mean()),
                     "same_speed_ratios": int(same.sum()),
                     "same_speed_within_10pct": float((change[same] <= WITHIN).mean()) if same.any() else None,
                     "other_speed_within_10pct": float((change[~same] <= WITHIN).mean()) if (~same).any() else None,
                     "pinocchio_speed": {r: round(f, 3) for r, f in sorted(speeds.items())}})
        worst = both.reindex(change.sort_values(ascending=False).index).head(8)
        print(f"run 1 vs run {i}: the ratios that moved most\n{worst.to_string(index=False)}\n")
    table = pd.DataFrame(rows)
    print(table.drop(columns="pinocchio_speed").to_string(index=False, float_format=lambda x: f"{x:.3f}"))
    for row in rows:
        print(f"run {row['runs']}: Pinocchio's own native calls took ×"
              + ", ×".join(f"{f:.2f} ({r})" for r, f in row["pinocchio_speed"].items()) + " the first run's")
    print("seconds per run:", ", ".join(f"{s:.0f}" for s in seconds))
    if args.json:
        Path(args.json).write_text(json.dumps({"robots": args.robots, "seconds": seconds, "comparisons": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
