"""The iDynTree adapter against the reference (aligned mode) on seeded random states, and what
iDynTree's URDF parser does as loaded: massless links become frames (ur5's ``world``, bolt's feet,
whose rotational inertia is then dropped)."""

from __future__ import annotations

import warnings
from functools import lru_cache

import numpy as np
import pytest
from lxml import etree

pytest.importorskip("idyntree")

import reference as rd  # noqa: E402
from harness import engines  # noqa: E402
from harness.engines.base import GRAVITY  # noqa: E402
from harness.sampling import sample_states  # noqa: E402
from harness.worker import TIMED  # noqa: E402
from models.catalog import get  # noqa: E402
from tests.helpers import ENGINE_CALLS, assert_close  # noqa: E402

# fixed-base arms (ur5's root link "world" is a frame of base_link in iDynTree), floating-base legged
# robots (bolt's feet; anymal_c's massless root link "base", a frame of its inertia link)
ROBOTS = ["ur5", "panda", "solo12", "bolt", "anymal_c"]
N_STATES = 4
# Exact recursions in double precision over the same parameters on both sides: ≤ 4e-15 of the
# quantity's largest entry is what we see; 1e-12 leaves room for other BLAS/CPU paths, not for a bug.
RTOL = 1e-12


@lru_cache(maxsize=None)
def pair(robot: str, mode: str = "aligned"):
    r = get(robot)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rd.URDFWarning)
        return (engines.load("idyntree", r.path, r.floating_base, mode=mode, robot=robot),
                engines.load("reference", r.path, r.floating_base, robot=robot))


def states(model, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(N_STATES):
        yield rd.random_configuration(model, rng), rng.normal(size=model.nv), rng.normal(size=model.nv)


# iDynTree has no energy calls
QUANTITIES = {k: f for k, f in ENGINE_CALLS.items() if k not in ("kinetic_energy", "potential_energy")}


@pytest.mark.parametrize("quantity", QUANTITIES)
@pytest.mark.parametrize("robot", ROBOTS)
def test_matches_reference(robot, quantity):
    idyn, ref = pair(robot)
    f = QUANTITIES[quantity]
    for k, (q, v, a) in enumerate(states(ref.model)):
        assert_close(f(idyn, q, v, a), f(ref, q, v, a), RTOL, f"{robot} {quantity} state {k}")


@pytest.mark.parametrize("robot", ROBOTS)
def test_forward_dynamics_backward_error(robot):
    idyn, ref = pair(robot)
    for k, (q, v, tau) in enumerate(states(ref.model, seed=1)):
        M = ref.mass_matrix(q)
        assert_close(M @ idyn.forward_dynamics(q, v, tau), M @ ref.forward_dynamics(q, v, tau), RTOL,
                     f"{robot} M·forward_dynamics state {k}")


@pytest.mark.parametrize("robot", ROBOTS)
def test_aligned_body_parameters_are_the_urdfs(robot):
    idyn, ref = pair(robot)
    got, want = idyn.body_parameters(), ref.body_parameters()
    assert list(got) == list(want)
    for body in want:
        for key in ("mass", "com", "inertia"):
            assert_close(got[body][key], want[body][key], RTOL, f"{robot} {body} {key}", scale=1.0)


def test_the_free_functions_give_what_kindyncomputations_gives():
    """The adapter runs the algorithms KinDynComputations runs, body-fixed, without it (which would
    allocate three (6 + n)² matrices on loading): on solo12 (a floating base) its native mass matrix,
    bias, gravity and inverse dynamics are KinDynComputations' in its BODY_FIXED representation, bit for
    bit, and its body-fixed Jacobian of each leaf is KinDynComputations' ``getFrameFreeFloatingJacobian``."""
    import idyntree.bindings as idt

    idyn, ref = pair("solo12")
    assert not any(isinstance(x, idt.KinDynComputations) for x in vars(idyn).values())
    kd = idt.KinDynComputations()
    assert kd.loadRobotModel(idyn.idm) and kd.setFloatingBase(idyn.base_link)
    kd.setFrameVelocityRepresentation(idt.BODY_FIXED_REPRESENTATION)
    s = sample_states(ref.model, 1, 5)[0]
    pose, joints, twist, rates, _ = idyn._state(s.q, s.v)
    kd.setRobotState(pose, joints, twist, rates, idt.Vector3.FromPython(GRAVITY))
    native = idyn.native_calls(s.q, s.v, s.a, s.tau)
    M = idt.MatrixDynSize(6 + idyn.n, 6 + idyn.n)
    assert kd.getFreeFloatingMassMatrix(M) and np.array_equal(native["mass_matrix"]().toNumPy(), M.toNumPy())
    torques = idt.FreeFloatingGeneralizedTorques(idyn.idm)
    base_acc, joint_acc = (np.r_[idyn.Ad @ s.a[:6]], np.asarray(s.a[6:]))  # solo12: the free joint first
    joint_acc = joint_acc[np.argsort(idyn.dof)]
    for name, call in [("bias", lambda: kd.generalizedBiasForces(torques)),
                       ("gravity", lambda: kd.generalizedGravityForces(torques)),
                       ("inverse_dynamics", lambda: kd.inverseDynamics(
                           idt.Vector6.FromPython(base_acc), idt.VectorDynSize.FromPython(joint_acc),
                           idt.LinkWrenches(idyn.idm), torques))]:
        assert call()
        got = native[name]()
        assert np.array_equal(got.baseWrench().toNumPy(), torques.baseWrench().toNumPy()), name
        assert np.array_equal(got.jointTorques().toNumPy(), torques.jointTorques().toNumPy()), name
    J = idt.MatrixDynSize(6, 6 + idyn.n)
    for leaf in ref.model.leaf_links:
        assert kd.getFrameFreeFloatingJacobian(leaf, J)
        want = idyn.C.columns(J.toNumPy())
        assert_close(idyn.jacobian(s.q, leaf, "local"), np.vstack([want[3:], want[:3]]), RTOL, leaf)


def test_link_named_world_is_a_frame_at_the_world():
    """ur5's massless root link "world" becomes a frame of base_link: the base is placed so that it
    stays at the identity, and its Jacobian is zero."""
    idyn, ref = pair("ur5")
    assert idyn.idm.getFrameIndex("world") >= idyn.idm.getNrOfLinks()  # a frame, not a link
    assert idyn.base_link == "base_link"
    q = next(states(ref.model))[0]
    np.testing.assert_allclose(idyn.link_poses(q)["world"], np.eye(4), rtol=0, atol=1e-15)
    np.testing.assert_allclose(idyn.jacobian(q, "world"), np.zeros((6, ref.nv)), rtol=0, atol=1e-15)


OFFSET_ROOT = """<robot name="offset_root">
  <link name="root"/>
  <link name="body"><inertial><origin xyz="0.05 -0.02 0.01" rpy="0.1 0 0.2"/><mass value="2.0"/>
    <inertia ixx="0.02" ixy="0.001" ixz="0" iyy="0.03" iyz="0.002" izz="0.04"/></inertial></link>
  <link name="arm"><inertial><origin xyz="0 0 0.2"/><mass value="1.0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.002"/></inertial></link>
  <joint name="weld" type="fixed"><parent link="root"/><child link="body"/>
    <origin xyz="0.1 0.2 0.3" rpy="0.3 0.2 0.1"/></joint>
  <joint name="j1" type="revolute"><parent link="body"/><child link="arm"/><origin xyz="0 0.1 0" rpy="0 0.4 0"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="10" velocity="10"/></joint>
</robot>"""


def test_floating_root_that_is_a_frame(tmp_path):
    """A massless root link welded to its child at an offset becomes a frame of that child: the child
    is iDynTree's floating base, and the root's pose, twist, accelerations and forces are moved there
    by the constant transform (adjoint) between them."""
    path = tmp_path / "offset_root.urdf"
    path.write_text(OFFSET_ROOT)
    idyn = engines.load("idyntree", path, floating_base=True)
    ref = engines.load("reference", path, floating_base=True)
    assert idyn.base_link == "body" and np.abs(idyn.base_T_root[:3, 3]).max() > 0.1
    for k, (q, v, a) in enumerate(states(ref.model)):
        for quantity in ("mass_matrix", "bias", "gravity", "inverse_dynamics", "link_poses", "jacobian_world",
                         "jacobian_local"):
            f = QUANTITIES[quantity]
            assert_close(f(idyn, q, v, a), f(ref, q, v, a), RTOL, f"offset_root {quantity} state {k}")


def test_a_refusal_carries_idyntrees_own_words(tmp_path, monkeypatch):
    """What iDynTree's ModelLoader prints on stderr when it refuses a file becomes the EngineError's
    message, on one line, not a pointer to stderr."""
    broken = tmp_path / "broken.urdf"
    broken.write_text(OFFSET_ROOT.replace("</robot>", ""))  # the reference reads the intact file; iDynTree this
    path = tmp_path / "offset_root.urdf"
    path.write_text(OFFSET_ROOT)
    monkeypatch.setattr(engines.engine_class("idyntree"), "prepared_urdf", lambda self, **_: broken)
    with pytest.raises(engines.EngineError, match=r"ModelLoader refused it: .*Premature end of data") as err:
        engines.load("idyntree", path, floating_base=True)
    assert "\n" not in str(err.value)


def urdf_inertia(robot, link):
    el = next(el for el in etree.parse(str(get(robot).path)).getroot().iter("link") if el.get("name") == link)
    inertia = el.find("inertial/inertia")
    return float(el.find("inertial/mass").get("value")), \
        np.array([float(inertia.get(k)) for k in ("ixx", "iyy", "izz")])


def test_zero_mass_link_loses_its_inertia_as_loaded():
    """bolt's FL_FOOT has zero mass and a non-zero rotational inertia: as loaded, iDynTree makes it a
    frame of the lower leg and drops that inertia (the lower leg's inertia is short of it, M differs),
    the note names the body and the foot; aligned mode brings it back."""
    loaded, ref = pair("bolt", "as_loaded")
    aligned, _ = pair("bolt")
    mass, moments = urdf_inertia("bolt", "FL_FOOT")
    assert mass == 0.0 and moments.any()
    assert loaded.idm.getFrameIndex("FL_FOOT") >= loaded.idm.getNrOfLinks()
    got, want = loaded.body_parameters()["FL_LOWER_LEG"], ref.body_parameters()["FL_LOWER_LEG"]
    assert got["mass"] == pytest.approx(want["mass"], rel=1e-12)
    # the foot's frame is the lower leg's rotated and moved: compare the traces (rotation-invariant)
    assert np.trace(want["inertia"]) - np.trace(got["inertia"]) == pytest.approx(moments.sum(), rel=1e-9)
    assert any("'FL_LOWER_LEG'" in n and "'FL_FOOT'" in n for n in loaded.notes), loaded.notes
    q = next(states(ref.model))[0]
    M_ref = ref.mass_matrix(q)
    assert np.abs(loaded.mass_matrix(q) - M_ref).max() > 1e-9 * np.abs(M_ref).max()
    assert_close(aligned.mass_matrix(q), M_ref, RTOL, "aligned bolt mass_matrix")


def test_native_calls_compute_each_quantity_at_their_own_state():
    """Each native closure sets iDynTree's state: the same result again after another state's closures
    ran, a different one from the other state's. No forward dynamics (iDynTree's moves every base); the
    Jacobian from KinDynComputations, which only the native calls build (the adapter holds none)."""
    import idyntree.bindings as idt

    idyn, ref = pair("solo12")
    first, second = (idyn.native_calls(s.q, s.v, s.a, s.tau) for s in sample_states(ref.model, 2, 3))
    assert set(first) == set(TIMED) - {"forward_dynamics"}
    assert not any(isinstance(x, idt.KinDynComputations) for x in vars(idyn).values())

    def arrays(out):
        if isinstance(out, list):  # Transforms
            return [np.array([X.asHomogeneousTransform().toNumPy() for X in out])]
        if hasattr(out, "baseWrench"):  # generalized torques
            return [out.baseWrench().toNumPy(), out.jointTorques().toNumPy()]
        return [out.toNumPy().copy()]

    for name in first:
        out = arrays(first[name]())
        other = arrays(second[name]())
        again = arrays(first[name]())
        assert all(np.array_equal(x, y) for x, y in zip(out, again)), name
        assert not all(np.array_equal(x, y) for x, y in zip(out, other)), name


def test_version():
    assert engines.available()["idyntree"] == engines.engine_class("idyntree").version()
