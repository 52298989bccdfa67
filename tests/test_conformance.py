"""The conformance suite: every installed engine, in aligned mode, agrees with the reference on every
quantity of every robot, within the tolerance :func:`harness.quantities.tolerance` gives it (the
quantity's own, or its adapter's measured one). One test per engine × robot × quantity."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from harness import engines
from harness.quantities import QUANTITIES, tolerance
from harness.sampling import sample_states
from models import catalog

from .helpers import assert_close

ENGINES = [e for e in engines.ENGINES if e != "reference"]
ROBOTS = ["double_pendulum", "panda", "solo12", "hyq_no_sensors"]  # fixed and floating bases, 2 to 18 dof
SAMPLES, SEED = 3, 0


@lru_cache(maxsize=None)
def _loaded(engine: str, robot: str):
    r = catalog.get(robot)
    return engines.load(engine, r.path, r.floating_base, "aligned", robot)


@lru_cache(maxsize=None)
def _samples(engine: str, robot: str) -> dict:
    """``{quantity: (SAMPLES, ...) array}`` of one engine on one robot, or the reason it has none."""
    eng = _loaded(engine, robot)
    states, links = sample_states(eng.model, SAMPLES, SEED), eng.model.leaf_links
    out = {}
    for name, q in QUANTITIES.items():
        try:
            out[name] = np.array([q.of(eng, s, links) for s in states])
        except engines.Unsupported as exc:
            out[name] = exc.reason
    return out


@pytest.mark.parametrize("quantity", list(QUANTITIES))
@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("engine", ENGINES)
def test_agrees(engine, robot, quantity):
    if not engines.available().get(engine):
        pytest.skip(f"{engine} is not installed")
    got, ref = _samples(engine, robot)[quantity], _samples("reference", robot)
    if isinstance(got, str):
        pytest.skip(f"{engine} does not provide {quantity}: {got}")
    tol, why = tolerance(quantity, engine, robot)
    q = QUANTITIES[quantity]
    _, rel = q.errors(got, ref[quantity], ref)  # the quantity's own measure (rotation angle, backward error)
    worst = int(np.argmax(rel))
    assert_close(rel[worst], 0.0, tol, f"{engine} vs reference, {robot}, {quantity}: {q.unit} error of sample {worst} "
                 f"(tolerance: {why})", scale=1.0)
