"""Compile the reference's loops once (numba caches them in ``reference/__pycache__``).

``python -m reference.compile``: ``./dev`` runs it when it builds the environment, so the first
``./dev report`` or ``./dev test`` does not pay the compilation (about 10 s) in each of its worker
processes. Any later call of a pass would compile it too; this only does it ahead of time, on a
three-body robot with every joint type (free, revolute, prismatic), one state and a batch.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from . import dynamics, integrators, kinematics
from .urdf import load_urdf

_LINK = '<link name="{0}"><inertial><mass value="1"/><inertia ixx="0.1" iyy="0.2" izz="0.3" ixy="0" ixz="0" iyz="0"/></inertial></link>'
_JOINT = ('<joint name="{0}" type="{1}"><parent link="{2}"/><child link="{3}"/><axis xyz="0 0 1"/>'
          '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>')
URDF = ('<robot name="compile">' + "".join(_LINK.format(n) for n in ("base", "arm", "slider"))
        + _JOINT.format("hinge", "revolute", "base", "arm") + _JOINT.format("slide", "prismatic", "arm", "slider")
        + "</robot>")


def main() -> None:
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "compile.urdf"
        path.write_text(URDF)
        model = load_urdf(path, floating_base=True)
    rng = np.random.default_rng(0)
    for batch in (1, 4):
        q = kinematics.random_configuration(model, rng, batch)
        v = rng.normal(size=(batch, model.nv))
        dynamics.forward_dynamics(model, q, v, v)
        dynamics.crba(model, q)
        dynamics.rnea(model, q, v, v)
        kinematics.difference(model, q, kinematics.integrate(model, q, v))
    integrators.chart_rate(model, v[0], v[0])
    print(f"reference loops compiled and cached in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
