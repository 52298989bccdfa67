"""Cross-check of the reference against Pinocchio on every catalog robot the reference can read."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("pinocchio")

import reference as rd  # noqa: E402
from harness import engines  # noqa: E402
from models.catalog import catalog  # noqa: E402

# both are exact O(n) recursions in double precision: the difference is rounding, which grows with
# the size of the numbers (talos: |τ| ~ 1e3) — relative 1e-11 leaves a 100× margin over what we see
REL = 1e-11


def _loadable():
    out = []
    for name, robot in catalog().items():
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                rd.load_urdf(robot.path, robot.floating_base)
        except rd.URDFError:
            continue
        out.append(name)
    return out


@pytest.mark.parametrize("name", _loadable())
def test_catalog_robot_agrees_with_pinocchio(name):
    robot = catalog()[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = engines.load("reference", robot.path, robot.floating_base, robot=name)
        pin = engines.load("pinocchio", robot.path, robot.floating_base, robot=name)
    rng = np.random.default_rng(3)
    for _ in range(2):
        q = rd.random_configuration(ref.model, rng)
        v, a = rng.normal(size=(2, ref.nv))
        for what, x, y in [("M", ref.mass_matrix(q), pin.mass_matrix(q)),
                           ("rnea", ref.inverse_dynamics(q, v, a), pin.inverse_dynamics(q, v, a))]:
            assert np.abs(x - y).max() <= REL * max(1.0, np.abs(y).max()), f"{name}: {what}"
        P, Pp = ref.link_poses(q), pin.link_poses(q)
        assert max(np.abs(P[k] - Pp[k]).max() for k in P) < 1e-12, f"{name}: link poses"
