"""The DART adapter against the reference, quantity by quantity, on seeded random states."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

pytest.importorskip("dartpy")

import reference as rd  # noqa: E402
from harness import engines  # noqa: E402
from harness.engines import EngineError  # noqa: E402
from models.catalog import get  # noqa: E402

from .helpers import ENGINE_CALLS, assert_close  # noqa: E402

ROBOTS = ["double_pendulum_continuous", "ur5", "panda", "solo12", "hyq_no_sensors", "talos_reduced"]
N_STATES = 5
# Both sides are exact recursions in double precision over at most ~60 links: the errors seen are
# ≤ 2e-14 of the quantity's largest entry; 1e-12 leaves room for other BLAS/CPU paths, not for a bug.
RTOL = 1e-12
# Forward dynamics is compared through its residual M (a_dart - a_ref), which is conditioning-free
# (a itself differs by up to ~4e-13 where M is ill-conditioned, e.g. solo12's light lower legs).
FD_RTOL = 1e-10


@lru_cache(maxsize=None)
def pair(robot: str, mode: str = "aligned"):
    r = get(robot)
    return engines.load("dart", r.path, r.floating_base, mode=mode), engines.load("reference", r.path, r.floating_base)


def states(model, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(N_STATES):
        yield (rd.random_configuration(model, rng), rng.normal(size=model.nv), rng.normal(size=model.nv))


QUANTITIES = ENGINE_CALLS  # name -> f(engine, q, v, a): the same call on both engines


@pytest.mark.parametrize("quantity", QUANTITIES)
@pytest.mark.parametrize("robot", ROBOTS)
def test_matches_reference(robot, quantity):
    dart, ref = pair(robot)
    f = QUANTITIES[quantity]
    for k, (q, v, a) in enumerate(states(ref.model)):
        assert_close(f(dart, q, v, a), f(ref, q, v, a), RTOL, f"{robot} {quantity} state {k}")


@pytest.mark.parametrize("robot", ROBOTS)
def test_forward_dynamics(robot):
    dart, ref = pair(robot)
    for k, (q, v, tau) in enumerate(states(ref.model, seed=1)):
        M = ref.mass_matrix(q)
        a_ref = ref.forward_dynamics(q, v, tau)
        assert_close(M @ dart.forward_dynamics(q, v, tau), M @ a_ref, FD_RTOL, f"{robot} M·forward_dynamics state {k}")


@pytest.mark.parametrize("robot", ROBOTS)
def test_body_parameters(robot):
    dart, ref = pair(robot)
    got, want = dart.body_parameters(), ref.body_parameters()
    assert list(got) == list(want)
    for body in want:
        for key in ("mass", "com", "inertia"):
            assert_close(got[body][key], want[body][key], RTOL, f"{robot} {body} {key}")


def test_as_loaded_panda():
    """DartLoader's defaults keep the URDF's damping and the finger's mimic actuator: the rigid-body
    quantities still agree, forward dynamics does not, and the notes say why."""
    dart, ref = pair("panda", "as_loaded")
    notes = " ".join(dart.notes)
    assert "FIXED" in notes and "damping" in notes and "MIMIC" in notes, dart.notes
    q, v, tau = next(states(ref.model))
    assert_close(dart.mass_matrix(q), ref.mass_matrix(q), RTOL, "as_loaded panda mass_matrix")
    assert_close(dart.bias(q, v), ref.bias(q, v), RTOL, "as_loaded panda bias")
    assert not np.allclose(dart.forward_dynamics(q, v, tau), ref.forward_dynamics(q, v, tau))


def test_version_is_the_installed_distribution():
    """The adapter reports dartpy's own version string, the one pip installed."""
    from importlib.metadata import version

    assert engines.engine_class("dart").version() == version("dartpy")


@pytest.mark.parametrize("text", [None, "<robot name='x'><link name='a'></robot>"], ids=["missing", "malformed"])
def test_bad_urdf_names_the_file(tmp_path, text):
    path = tmp_path / "bad_robot.urdf"
    if text is not None:
        path.write_text(text)
    with pytest.raises((EngineError, ValueError), match="bad_robot"):
        engines.load("dart", path)


def test_dart_refusal_gives_the_reason(tmp_path):
    """urdfdom requires <limit> on a revolute joint, the reference does not: DartLoader returns None
    and prints why; the error carries that reason and the file."""
    inertial = '<inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>'
    path = tmp_path / "no_limit.urdf"
    path.write_text(f'<robot name="no_limit"><link name="a">{inertial}</link><link name="b">{inertial}</link>'
                    '<joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint>'
                    '</robot>')
    with pytest.raises(EngineError, match=r"cannot load: .*does not specify limits.*no_limit\.urdf"):
        engines.load("dart", path)
