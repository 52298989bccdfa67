"""The reference's speed: time per state at B = 1 and B = 1024 for CRBA, RNEA and forward
dynamics, and the ratio to Pinocchio's ``crba`` / ``rnea`` / ``aba`` called once per state from
Python, all measured in this run on this machine (``harness bench`` or ``python -m benchmarks.bench_reference``).
Target (issue: the reference): ratio ≤ 1 at B = 1024.
"""

from __future__ import annotations

import sys
import warnings

import numpy as np

import reference as rd
from harness import engines
from harness.timing import time_per_call
from models.catalog import get


def bench_robot(name: str, batch: int) -> list[dict]:
    robot = get(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = rd.load_urdf(robot.path, robot.floating_base)
        pin = engines.load("pinocchio", robot.path, robot.floating_base, robot=name)
    rng = np.random.default_rng(0)
    q = rd.random_configuration(model, rng, batch)
    v, a = rng.normal(size=(2, batch, model.nv))
    import pinocchio

    pm, pd = pin.pm, pin.pd
    pq = [pin._q(x) for x in q[:16]]
    pv = [pin._v(x) for x in v[:16]]
    cases = {
        "crba": (lambda B: rd.crba(model, q[:B]), lambda i: pinocchio.crba(pm, pd, pq[i])),
        "rnea": (lambda B: rd.rnea(model, q[:B], v[:B], a[:B]), lambda i: pinocchio.rnea(pm, pd, pq[i], pv[i], pv[i])),
        "forward_dynamics": (lambda B: rd.forward_dynamics(model, q[:B], v[:B], a[:B]),
                             lambda i: pinocchio.aba(pm, pd, pq[i], pv[i], pv[i])),
    }
    rows = []
    for algo, (ref, pin_call) in cases.items():
        t_pin = time_per_call(pin_call, [(i,) for i in range(16)])["median"]
        t1 = time_per_call(lambda: ref(1), [()])["median"]
        tB = time_per_call(lambda: ref(batch), [()], block_seconds=0.1, blocks=5)["median"] / batch
        rows.append({"robot": name, "nv": model.nv, "algorithm": algo, "pinocchio_us": t_pin * 1e6,
                     "reference_B1_us": t1 * 1e6, f"reference_B{batch}_us": tB * 1e6,
                     "ratio_B1": t1 / t_pin, f"ratio_B{batch}": tB / t_pin})
    return rows


def main(robots=("panda", "talos_reduced"), batch: int = 1024) -> int:
    print(f"{'robot':14} {'nv':>3} {'algorithm':17} {'pinocchio':>10} {'ref B=1':>10} {f'ref B={batch}':>11} "
          f"{'ratio B=1':>9} {f'ratio B={batch}':>11}   (µs per state; ratio = reference / pinocchio)")
    for name in robots:
        for r in bench_robot(name, batch):
            print(f"{r['robot']:14} {r['nv']:3} {r['algorithm']:17} {r['pinocchio_us']:10.2f} {r['reference_B1_us']:10.1f} "
                  f"{r[f'reference_B{batch}_us']:11.2f} {r['ratio_B1']:9.0f} {r[f'ratio_B{batch}']:11.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:] or ("panda", "talos_reduced")))
