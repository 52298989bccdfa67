"""The Pinocchio adapter's public hooks for code that times Pinocchio's own calls (benchmarks/)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

import reference as rd  # noqa: E402
from harness import engines  # noqa: E402
from models.catalog import get  # noqa: E402


@pytest.mark.parametrize("robot", ["double_pendulum_continuous", "solo12", "hyq_no_sensors"])
def test_engine_state_is_what_pinocchio_takes(robot):
    """``to_engine_state`` gives Pinocchio's own (q, v): its kinetic and potential energy (both
    independent of the joint order) on them equal the reference's on the convention's (q, v)
    (continuous joints as (cos, sin), Pinocchio's joint order on HyQ, a free flyer on solo12)."""
    r = get(robot)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rd.URDFWarning)
        eng = engines.load("pinocchio", r.path, r.floating_base, robot=robot)
    rng = np.random.default_rng(2)
    q, v = rd.random_configuration(eng.model, rng), rng.normal(size=eng.nv)
    pq, pv = eng.to_engine_state(q, v)
    assert (pq.shape, pv.shape) == ((eng.pm.nq,), (eng.pm.nv,))
    assert pin.computeKineticEnergy(eng.pm, eng.pd, pq, pv) == pytest.approx(
        float(rd.kinetic_energy(eng.model, q, v)), rel=1e-12)
    assert pin.computePotentialEnergy(eng.pm, eng.pd, pq) == pytest.approx(
        float(rd.potential_energy(eng.model, q)), rel=1e-12, abs=1e-12)
