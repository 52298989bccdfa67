"""Mutation check: seeded mistakes, one at a time, must each be caught (issue 14.6).

Two targets:

- **the reference**: each mistake is a text edit of one line of ``reference/`` in a temporary copy of
  the project (``reference``, ``harness``, ``models``, ``tests``); the reference's own tests
  (:data:`REFERENCE_TESTS`) run there with ``pytest -x`` and must fail (exit 1: a test failed, not a
  collection error). An edit whose line is no longer in the source is an error, not a pass: update
  :data:`REFERENCE_MUTATIONS` with the code.
- **the MuJoCo adapter**: each mistake is a subclass of :class:`harness.engines.mujoco.MujocoEngine`
  (below), registered through ``RBD_HARNESS_ENGINES``; ``harness check`` of panda's URDF against the
  reference must exit 1. The identities (:mod:`harness.identities`) run on each mutant too, to show
  what they see: a wrong mass, gravity or joint map applied consistently passes every one of them.

``python -m benchmarks.mutations`` prints one line per mutation and exits 1 if any escaped (with
``--sensitivity`` also the smallest damping and Coriolis error ``power_balance`` flags on panda);
``tests/test_mutations.py`` (marked slow) runs the same.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

import reference as rd
from harness.engines.base import GRAVITY
from harness.engines.mujoco import MujocoEngine
from harness.engines.reference import ReferenceEngine

ROOT = Path(__file__).resolve().parents[1]
COPIED = ("reference", "harness", "models", "tests", "benchmarks", "pyproject.toml")
REFERENCE_TESTS = ["tests/test_reference_identities.py", "tests/test_reference_closed_form.py",
                   "tests/test_conventions.py"]
CHECK_ROBOT = "panda"
SWAPPED = ("panda_joint2", "panda_joint4")  # two joints of different inertia and axis
HEAVIER = "panda_link3"


class Edit(NamedTuple):
    file: str
    old: str
    new: str


# name -> one edit of the reference's source
REFERENCE_MUTATIONS = {
    "dropped Coriolis term": Edit("reference/dynamics.py",
                                  "f[i, r, b] = a_n[r] + wn[r] + vf[r]\n                f[i, 3 + r, b] = a_f[r] + wf[r]",
                                  "f[i, r, b] = a_n[r]\n                f[i, 3 + r, b] = a_f[r]"),
    "flipped gravity": Edit("reference/model.py", "GRAVITY = np.array([0.0, 0.0, -9.81])",
                            "GRAVITY = np.array([0.0, 0.0, 9.81])"),
    "a body's inertia ×1.01": Edit("reference/model.py", "        self.nq = sum(j.nq for j in self.joints)\n",
                                   "        self.nq = sum(j.nq for j in self.joints)\n"
                                   "        self.body_inertia = self.body_inertia.copy()\n"
                                   "        self.body_inertia[-1:] *= 1.01\n"),
    "transposed joint rotations": Edit("reference/kinematics.py", "theta = q[q0, b]\n", "theta = -q[q0, b]\n"),
    "swapped joints (children in reverse order)": Edit("reference/urdf.py",
                                                       "children.setdefault(j.parent, []).append(j)\n",
                                                       "children.setdefault(j.parent, []).insert(0, j)\n"),
}


# -- the MuJoCo adapter's seeded mistakes

class DroppedCoriolis(MujocoEngine):
    """The bias without its velocity terms: b = gravity."""

    def bias(self, q, v):
        return self.gravity(q)


class FlippedGravity(MujocoEngine):
    """MuJoCo's gravity set to +9.81 m/s² up (its potential energy follows: consistent)."""

    def _spec(self):
        spec = super()._spec()
        spec.option.gravity = -np.asarray(GRAVITY)
        return spec


class HeavierLink(MujocoEngine):
    """One link's mass and inertia ×1.01 (consistent physics of a slightly different robot)."""

    def _spec(self):
        spec = super()._spec()
        body = spec.body(HEAVIER)
        mass, com, inertia = body.mass, np.array(body.ipos), np.array(body.fullinertia)
        body.mass, body.ipos = 1.01 * mass, com
        body.fullinertia = 1.01 * inertia if not np.isnan(inertia[0]) else body.fullinertia
        body.inertia = 1.01 * np.asarray(body.inertia)
        return spec


class SwappedJoints(MujocoEngine):
    """The joint map with two joints exchanged (q, q̇ and τ of one go to the other)."""

    def _map_joints(self):
        super()._map_joints()
        a, b = (self.model.joint(name) for name in SWAPPED)
        self.v_perm[[a.v_index, b.v_index]] = self.v_perm[[b.v_index, a.v_index]]
        ka, kb = (int(np.flatnonzero(self.q_src == j.q_index)[0]) for j in (a, b))
        self.q_dst[[ka, kb]] = self.q_dst[[kb, ka]]


class TransposedRotations(MujocoEngine):
    """Link poses with their rotation transposed."""

    def link_poses(self, q):
        poses = super().link_poses(q)
        for T in poses.values():
            T[:3, :3] = T[:3, :3].T.copy()
        return poses


ADAPTER_MUTATIONS = {
    "dropped Coriolis term": DroppedCoriolis,
    "flipped gravity": FlippedGravity,
    "a link's inertia ×1.01": HeavierLink,
    "swapped joints": SwappedJoints,
    "transposed rotations": TransposedRotations,
}


def engine_name(cls) -> str:
    return "mutant_" + cls.__name__.lower()


PLUGINS = ",".join(f"{engine_name(c)}=benchmarks.mutations:{c.__name__}" for c in ADAPTER_MUTATIONS.values())


class Outcome(NamedTuple):
    target: str
    mutation: str
    caught: bool
    how: str
    seconds: float


def _copy_project(into: Path) -> None:
    for name in COPIED:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, into / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        elif src.exists():
            shutil.copy2(src, into / name)


def mutate_reference(name: str, edit: Edit, tests=REFERENCE_TESTS) -> Outcome:
    """Apply ``edit`` to a temporary copy and run ``tests`` there; caught if a test fails (exit 1)."""
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="mutation-") as tmp:
        copy = Path(tmp)
        _copy_project(copy)
        path = copy / edit.file
        text = path.read_text()
        if text.count(edit.old) != 1:
            raise RuntimeError(f"mutation {name!r}: {edit.file} no longer has exactly one {edit.old!r}; "
                               "update benchmarks/mutations.py")
        path.write_text(text.replace(edit.old, edit.new))
        env = dict(os.environ, PYTHONPATH=str(copy))  # the copy before the editable install
        run = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
                             cwd=copy, env=env, capture_output=True, text=True)
    failed = [line for line in run.stdout.splitlines() if line.startswith("FAILED")]
    if run.returncode not in (0, 1):
        raise RuntimeError(f"mutation {name!r}: pytest exited {run.returncode}:\n{run.stdout[-2000:]}{run.stderr[-2000:]}")
    how = failed[0].removeprefix("FAILED ").split(" - ")[0] if failed else "every test passed"
    return Outcome("reference", name, run.returncode == 1, how, time.perf_counter() - t0)


def check_urdf() -> Path:
    from models.catalog import get

    return Path(get(CHECK_ROBOT).path)


def harness_check(engine: str, cache: Path) -> tuple[int, str]:
    """``harness check`` of :data:`CHECK_ROBOT` against the reference: (exit status, output)."""
    env = dict(os.environ, RBD_HARNESS_ENGINES=PLUGINS)
    run = subprocess.run([sys.executable, "-m", "harness.cli", "check", str(check_urdf()), "--engines", engine,
                          "--samples", "2", "--modes", "aligned", "--cache", str(cache), "--quiet"],
                         cwd=ROOT, env=env, capture_output=True, text=True)
    return run.returncode, run.stdout + run.stderr


def identities_failed(cls) -> set[str]:
    """The identities a mutant fails on :data:`CHECK_ROBOT` (2 sampled states)."""
    from harness.identities import identity_residuals
    from harness.sampling import sample_states

    engine = cls(str(check_urdf()), False, robot=CHECK_ROBOT)
    return {r["identity"] for r in identity_residuals(engine, sample_states(engine.model, 2, 0)) if r["passed"] is not True}


def mutate_adapter(name: str, cls, cache: Path) -> Outcome:
    t0 = time.perf_counter()
    code, out = harness_check(engine_name(cls), cache)
    if code not in (0, 1):
        raise RuntimeError(f"mutation {name!r}: harness check exited {code}:\n{out[-2000:]}")
    disagree = [line.split()[0] for line in out.splitlines() if "DISAGREE" in line]
    failed = identities_failed(cls)
    how = (f"harness check: {', '.join(disagree) or 'exit ' + str(code)} disagree; identities failed: "
           f"{', '.join(sorted(failed)) or 'none'}")
    return Outcome("mujoco adapter", name, code == 1 and bool(disagree), how, time.perf_counter() - t0)


def run_all(progress=print) -> list[Outcome]:
    outcomes = []
    for name, edit in REFERENCE_MUTATIONS.items():
        outcomes.append(mutate_reference(name, edit))
        progress(_line(outcomes[-1]))
    with tempfile.TemporaryDirectory(prefix="mutation-cache-") as cache:
        for name, cls in ADAPTER_MUTATIONS.items():
            outcomes.append(mutate_adapter(name, cls, Path(cache)))
            progress(_line(outcomes[-1]))
    return outcomes


def _line(o: Outcome) -> str:
    return f"{'caught ' if o.caught else 'ESCAPED'}  {o.target:15} {o.mutation:45} {o.seconds:5.1f} s  {o.how}"


class _Weakened(ReferenceEngine):
    """The reference whose forward dynamics applies a joint damping and scales the Coriolis vector by
    ``1 - dropped``: what :func:`power_balance_sensitivity` feeds ``power_balance``."""

    damping = dropped = 0.0

    def forward_dynamics(self, q, v, tau):
        c = rd.coriolis(self.model, q, v)
        return super().forward_dynamics(q, v, np.asarray(tau) - self.damping * np.asarray(v) + self.dropped * c)


def power_balance_sensitivity(robot=CHECK_ROBOT, samples=5, sizes=(1e-2, 1e-3, 1e-4, 1e-5)) -> dict[str, float | None]:
    """The smallest damping (N·m·s/rad) and Coriolis fraction dropped that ``power_balance`` flags on
    ``robot`` over ``sizes`` (None: not even the largest)."""
    from harness.identities import power_balance
    from harness.sampling import sample_states
    from models.catalog import get

    r = get(robot)
    engine = _Weakened(r.path, r.floating_base, robot=robot)
    states = sample_states(engine.model, samples, 0)
    out = {}
    for attr in ("damping", "dropped"):
        flagged = []
        for size in sizes:
            setattr(engine, attr, size)
            if not all(power_balance(engine, s).passed for s in states):
                flagged.append(size)
        setattr(engine, attr, 0.0)
        out[attr] = min(flagged, default=None)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.mutations", description=__doc__.split("\n\n")[0])
    parser.add_argument("--sensitivity", action="store_true",
                        help=f"also measure the smallest damping and dropped Coriolis fraction power_balance flags on {CHECK_ROBOT}")
    args = parser.parse_args(argv)
    outcomes = run_all()
    escaped = [o for o in outcomes if not o.caught]
    print(f"{len(outcomes) - len(escaped)}/{len(outcomes)} seeded mistakes caught")
    if args.sensitivity:
        found = power_balance_sensitivity()
        print(f"power_balance on {CHECK_ROBOT} flags a damping ≥ {found['damping']} N·m·s/rad and a Coriolis vector "
              f"scaled by 1 - {found['dropped']}")
    return 1 if escaped else 0


if __name__ == "__main__":
    sys.exit(main())
