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


# the catalog's URDFs the reader refuses, each for a defect of the file it names (one line, exit 2
# from the CLI): a robot added to or dropped from this set is a change of the reader or the catalog
REFUSED = {
    "alex_psyonic_hands": "mimics joint 'index_q1', which is not defined",
    "romeo_laas_small": "inertia is not positive semi-definite",
    "tiago": "inertia is not positive semi-definite",
    "tiago_dual": "inertia is not positive semi-definite",
    "tiago_no_hand": "inertia is not positive semi-definite",
    "ur3": "required attribute 'name' is missing",
}


def _refusal(robot) -> str | None:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rd.load_urdf(robot.path, robot.floating_base)
    except rd.URDFError as exc:
        return str(exc)
    return None


def test_the_reader_refuses_exactly_the_known_defective_urdfs():
    refused = {name: _refusal(robot) for name, robot in catalog().items()}
    refused = {name: reason for name, reason in refused.items() if reason is not None}
    assert set(refused) == set(REFUSED)
    for name, reason in refused.items():
        assert REFUSED[name] in reason, f"{name}: {reason}"


@pytest.mark.parametrize("name", [name for name in catalog() if name not in REFUSED])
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
