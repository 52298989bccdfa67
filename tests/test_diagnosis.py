"""The diagnosis names the engine, the body or joint, the kind and the value of every seeded fault
(tests/fault_engines.py: Pinocchio with one importer bug), proves it, and finds nothing on the real
engines in aligned mode (issue 8)."""

from __future__ import annotations

import atexit
import functools
import json
import shutil
import tempfile
import types
import warnings
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

import reference as rd
from harness import engines
from harness.diagnosis import KINDS, diagnose_engine
from harness.diagnosis.parameters import EMPTY_SHAPE_SIDE, fused_links, urdf_joint_dynamics, urdf_links
from harness.quantities import QUANTITIES, evaluate
from harness.sampling import sample_states

from . import fault_engines as fe

N = 12
ROBOTS = ("panda", "solo12")
INERTIAL = {"mass", "com", "inertia", "lost_link", "default_inertia", "inertia_from_geometry", "inertia_replaced",
            "inertia_zeroed", "inertia_diagonalized"}


DATA = Path(__file__).parent / "data"


@functools.lru_cache(maxsize=None)
def robot_setup(name):
    """``(robot, model, states as a list, states stacked, reference arrays)``; ``name+massless``: the
    robot with the first of its fused links made massless (no ``<inertial>``), for robots that have none;
    a name ending in ``.urdf``: that file of tests/data, on a fixed base."""
    from models.catalog import get

    base, _, variant = name.partition("+")
    robot = types.SimpleNamespace(path=DATA / base, floating_base=False) if base.endswith(".urdf") else get(base)
    if variant:
        robot = types.SimpleNamespace(path=_without_inertial(robot), floating_base=robot.floating_base)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = rd.load_urdf(robot.path, robot.floating_base)
    listed = sample_states(model, N, seed=7)
    states = {k: np.array([getattr(s, k) for s in listed]) for k in ("q", "v", "a", "tau")}
    ref = arrays(engines.load("reference", robot.path, robot.floating_base), model, listed)
    return robot, model, listed, states, ref


def _without_inertial(robot) -> Path:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = rd.load_urdf(robot.path, robot.floating_base)
    link = next(k for b in range(model.n_bodies) for k in fused_links(model, b))
    root = etree.parse(str(robot.path)).getroot()
    element = next(el for el in root.iter("link") if el.get("name") == link)
    element.remove(element.find("inertial"))
    folder = tempfile.mkdtemp(prefix="rbd-diagnosis-")  # cached for the session (robot_setup), removed at its end
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    out = Path(folder) / Path(robot.path).name
    out.write_bytes(etree.tostring(root))
    return out


def arrays(engine, model, listed) -> dict:
    """Every quantity the engine computes, over the states (the worker's layout)."""
    out = {}
    for name in QUANTITIES:
        try:
            out[name] = np.array([evaluate(engine, name, s, model.leaf_links) for s in listed])
        except engines.Unsupported:
            pass
    return out


def diagnose(engine, robot_name, read=True):
    robot, model, listed, states, ref = robot_setup(robot_name)
    try:
        body = engine.body_parameters() if read else None
    except engines.Unsupported:
        body = None
    return diagnose_engine(model, robot.path, engine.name, states, ref, arrays(engine, model, listed),
                           body_parameters=body, notes=engine.notes, known_traits=getattr(engine, "known_traits", {}))


def seeded(cls, robot_name):
    robot = robot_setup(robot_name)[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return cls(robot.path, floating_base=robot.floating_base, robot=robot_name.partition("+")[0])


CASES = [(cls, robot, read) for cls in fe.SEEDED for robot in ROBOTS for read in (False, True)
         if (read is False or cls.__name__ in {"MassFault", "ComFault", "InertiaFault", "LostLinkFault",
                                                "DefaultInertiaFault", "InertiaZeroedFault"})
         and not (cls is fe.WorldVelocityFault and robot == "panda")]


def _robot_for(cls, robot_name) -> str:
    """The robot, or its variant with a massless fused link where a default inertia needs one."""
    if cls is fe.DefaultInertiaFault:
        model = robot_setup(robot_name)[1]
        links = urdf_links(robot_setup(robot_name)[0].path)
        if not any(v["mass"] == 0 and model.links[k][0] >= 0 for k, v in links.items()):
            return robot_name + "+massless"
    return robot_name


def _expected_value(engine, finding, model):
    """Check the finding's value against what was seeded (closed forms from the URDF, not constants)."""
    s = engine.seeded
    kind = s["kind"]
    links = urdf_links(engine.urdf_path)
    if kind == "mass":
        assert finding.engine_value == pytest.approx(s["value"], rel=1e-9)
        assert finding.reference_value == pytest.approx(links[s["link"]]["mass"], rel=1e-12)
    elif kind == "com":  # the link's own centre of mass (link frame), also in a body with fused links
        np.testing.assert_allclose(finding.engine_value - finding.reference_value, s["value"], atol=1e-9)
    elif kind in ("inertia", "inertia_zeroed", "inertia_diagonalized", "inertia_replaced", "inertia_from_geometry"):
        b = model.body_names.index(s["link"])
        faulty = rd.load_urdf(engine.prepared_urdf(), model.floating_base)
        candidates = (s["value"], faulty.body_inertia_com[b])  # the link's own tensor, or the body's
        assert any(np.allclose(finding.engine_value, c, rtol=1e-6, atol=1e-12) for c in candidates)
    elif kind == "lost_link":
        assert finding.reference_value - finding.engine_value == pytest.approx(s["value"], rel=1e-9)
    elif kind == "default_inertia":
        assert finding.engine_value - finding.reference_value == pytest.approx(s["value"], rel=1e-9)
    elif kind == "joint_axis":
        np.testing.assert_allclose(finding.engine_value, s["value"], atol=1e-9)
    elif kind == "joint_origin":
        np.testing.assert_allclose(finding.engine_value - finding.reference_value, s["value"], atol=1e-9)
    elif kind == "gravity":
        np.testing.assert_allclose(finding.engine_value, s["value"], atol=1e-9)
    elif kind in ("armature", "damping", "friction"):
        assert finding.engine_value == pytest.approx(s["value"], rel=1e-6)
    elif kind == "joint_order":
        assert finding.engine_value == s["value"]
    elif kind == "velocity_frame":
        assert finding.engine_value == s["value"]
    elif kind == "missing_velocity_terms":
        assert finding.engine_value <= 1e-9 * finding.reference_value


@pytest.mark.parametrize("cls, robot, read", CASES,
                         ids=[f"{c.name}-{r}-{'imported' if i else 'identified'}" for c, r, i in CASES])
def test_seeded_fault_named_and_proven(cls, robot, read):
    robot = _robot_for(cls, robot)
    engine = seeded(cls, robot)
    d = diagnose(engine, robot, read)
    s = engine.seeded
    assert d.verdict == "explained", [f.message for f in d.findings]
    assert d.engine == cls.name
    assert [f.kind for f in d.findings] == [s["kind"]], [f.message for f in d.findings]
    finding = d.findings[0]
    assert finding.explained and finding.size > 0
    if "link" in s:
        assert finding.link == s["link"]
    if "joint" in s:
        assert finding.joint == s["joint"]
    _expected_value(engine, finding, robot_setup(robot)[1])
    assert not d.expected  # Pinocchio has no such trait: a new bug, not a known one
    assert all(d.residual[k] <= QUANTITIES[k].tolerance for k in d.residual)


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("read", [True, False], ids=["imported", "identified"])
def test_a_1e6_relative_mass_change_is_named_on_its_body(robot, read):
    class Tiny(fe.MassFault):
        factor = 1 + 1e-6

    engine = seeded(Tiny, robot)
    d = diagnose(engine, robot, read)
    assert [(f.kind, f.link) for f in d.findings] == [("mass", engine.seeded["link"])]
    assert d.findings[0].engine_value == pytest.approx(engine.seeded["value"], rel=1e-10)
    assert "+0.0001 %" in d.findings[0].message  # the digits show the difference


@pytest.mark.parametrize("robot", ROBOTS)
def test_a_rotated_tensor_is_not_called_diagonalized(robot):
    engine = seeded(fe.RotatedInertiaFault, robot)
    (finding,) = diagnose(engine, robot).findings
    assert finding.kind == "inertia" and "rotated by 0.2 rad" in finding.message
    assert "diagonaliz" not in finding.message


def test_every_check_of_a_body_is_made_after_one_fails():
    class MassAndCom(fe.ComFault):
        factor = fe.MassFault.factor

        def seed(self, root):
            fe.MassFault.seed(self, root)
            fe.ComFault.seed(self, root)
            return True

    engine = seeded(MassAndCom, "panda")
    d = diagnose(engine, "panda", read=True)
    assert d.verdict == "explained"
    assert sorted(f.kind for f in d.findings) == ["com", "mass"]
    assert {f.link for f in d.findings} == {engine.target_link()}
    sizes = [f.size for f in d.findings]
    assert sizes == sorted(sizes, reverse=True)


@pytest.mark.parametrize("read", [True, False], ids=["imported", "identified"])
def test_two_faults_on_two_bodies_are_both_named(read):
    """A 2 % mass change on one body and armature on the next joint: both found, each on its own."""
    class MassAndArmature(fe.ArmatureFault):
        factor = 1.02

        def seed(self, root):
            self.body, _ = 2, fe.MassFault.seed(self, root)
            self.mass_link, self.mass, self.body = self.seeded["link"], self.seeded["value"], 3
            return True

    engine = seeded(MassAndArmature, "solo12")
    d = diagnose(engine, "solo12", read)
    assert d.verdict == "explained"
    named = {(f.kind, f.link or f.joint): f.engine_value for f in d.findings}
    assert set(named) == {("mass", engine.mass_link), ("armature", engine.target_joint())}
    assert named[("mass", engine.mass_link)] == pytest.approx(engine.mass, rel=1e-9)
    assert named[("armature", engine.target_joint())] == pytest.approx(engine.value, rel=1e-6)


def _installed(name):
    return engines.available().get(name) is not None


def _diagnosed(name: str, robot: str, mode: str = "as_loaded"):
    """``(engine, its diagnosis, the catalog robot)`` of engine ``name`` (skipped if not installed)."""
    if not _installed(name):
        pytest.skip(f"{name} is not installed")
    r = robot_setup(robot)[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        engine = engines.load(name, r.path, r.floating_base, mode, robot)
    return engine, diagnose(engine, robot), r


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("name", ["pinocchio", "mujoco", "dart", "pybullet"])
def test_real_engines_aligned_have_no_unexplained_finding(name, robot):
    _, d, _ = _diagnosed(name, robot, "aligned")
    assert d.verdict in ("agree", "explained"), [f.message for f in d.findings]
    assert d.expected
    assert all(f.explained and f.kind != "unknown" for f in d.findings)


def test_a_small_fault_is_found_on_its_engine_next_to_pybullets_known_differences():
    """hyq: PyBullet legitimately zeroes and diagonalizes inertias; 1e-6 armature on one joint of
    another engine is still named, on that engine, and PyBullet's findings stay its known traits."""
    robot = "hyq_no_sensors"

    class SmallArmature(fe.ArmatureFault):
        value = 1e-6

    faulty = seeded(SmallArmature, robot)
    d = diagnose(faulty, robot)
    assert [(f.kind, f.joint) for f in d.findings] == [("armature", faulty.seeded["joint"])]
    assert d.findings[0].engine_value == pytest.approx(1e-6, rel=1e-4)
    if _installed("pybullet"):
        r = robot_setup(robot)[0]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pb = engines.load("pybullet", r.path, r.floating_base, "aligned", robot)
        dp = diagnose(pb, robot)
        assert dp.verdict == "explained", [f.message for f in dp.findings]
        assert dp.expected and "armature" not in {f.kind for f in dp.findings}
        assert {f.kind for f in dp.findings} <= {"inertia_zeroed", "inertia_diagonalized"}


def test_findings_json_is_the_issue_8_layout():
    engine = seeded(fe.MassFault, "panda")
    out = json.loads(json.dumps(diagnose(engine, "panda").to_json()))
    assert out["verdict"] == "explained" and out["expected"] is False
    assert set(out["findings"][0]) == {"kind", "link", "joint", "parameter", "engine_value", "reference_value",
                                       "size", "explained", "message"}
    assert out["findings"][0]["kind"] in KINDS
    assert set(out["quantities"]["mass_matrix"]) == {"error", "tolerance", "verdict"}
    assert out["quantities"]["mass_matrix"]["verdict"] == "explained"
    assert out["quantities"]["link_position"]["verdict"] == "agree"


def test_an_engine_that_produced_nothing_keeps_its_reason():
    robot, model, _, states, ref = robot_setup("panda")
    d = diagnose_engine(model, robot.path, "x", states, ref, {}, status=("failed", "the worker crashed"))
    assert (d.verdict, d.reason, d.findings, d.expected) == ("failed", "the worker crashed", [], False)
    assert d.to_json()["verdict"] == "failed"


def _urdf_damping(path) -> dict[str, float]:
    return {j.get("name"): float(j.find("dynamics").get("damping", 0)) for j in etree.parse(str(path)).iter("joint")
            if j.find("dynamics") is not None}


def test_darts_as_loaded_forward_dynamics_is_implicit_damping_and_an_ignored_mimic_force():
    """DART as loaded on panda: each joint's URDF damping, implicit with the skeleton's time step
    ((M + dt D) q̈ = τ - b - D q̇), and the mimic finger's applied force ignored (its MIMIC actuator),
    identified from DART's forward dynamics alone and proven: nothing left unexplained."""
    engine, d, r = _diagnosed("dart", "panda")
    assert d.verdict == "explained" and d.expected, [f.message for f in d.findings]
    damping = {f.joint: f for f in d.findings if f.kind == "damping"}
    urdf = {j: v for j, v in _urdf_damping(r.path).items() if v}
    assert set(damping) == set(urdf)
    dt = engine.sk.getTimeStep()
    for joint, f in damping.items():
        assert f.parameter == "damping (implicit)" and f.engine_value == pytest.approx(urdf[joint], rel=1e-6)
        assert f"implicit with time step {dt:.6g} s" in f.message
    ignored = [(f.joint, f.engine_value) for f in d.findings if f.kind == "ignored_force"]
    mimic = [j.get("name") for j in etree.parse(str(r.path)).iter("joint") if j.find("mimic") is not None]
    assert [j for j, _ in ignored] == mimic and ignored[0][1] == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("robot", ["double_pendulum", "z1"])
def test_drakes_as_loaded_damping_is_the_urdfs_on_every_damped_joint(robot):
    """Drake as loaded keeps each joint's URDF damping (its bias, inverse and forward dynamics): the
    diagnosis names every damped joint with the URDF's value, proven, and nothing else."""
    engine, d, r = _diagnosed("drake", robot)
    assert d.verdict == "explained" and d.expected, [f.message for f in d.findings]
    urdf = {j: v for j, v in _urdf_damping(r.path).items() if v}
    assert {f.joint: f.engine_value for f in d.findings if f.kind == "damping"} == pytest.approx(urdf, rel=1e-6)
    assert {f.kind for f in d.findings} == {"damping"}


@pytest.mark.parametrize("robot", ["hyq_no_sensors", "go1", "anymal_c"])
def test_drakes_spheres_are_named_on_each_link_that_drake_replaced(robot):
    """Drake as loaded replaces the tensors no rigid body has of several links (a foot welded to a lower
    leg, the base link welded to the trunk, five links of anymal_c's base) by solid spheres of their
    mass: the diagnosis finds each such link from the bodies' parameters alone, the same links Drake's
    own warnings name."""
    engine, d, r = _diagnosed("drake", robot)
    assert d.verdict == "explained" and d.expected, [f.message for f in d.findings]
    warned = {n.split("'")[1] for n in engine.notes if "replaced it" in n}
    assert warned and {f.link for f in d.findings if f.kind == "inertia_replaced"} == warned
    assert {f.kind for f in d.findings} <= {"inertia_replaced", "damping"}


def _mujoco_as_loaded(robot, friction_scale=1.0):
    """MuJoCo as loaded; ``friction_scale`` ≠ 1 multiplies every joint's imported frictionloss (a fault)."""
    from harness.engines.mujoco import MujocoEngine

    class Scaled(MujocoEngine):
        def _spec(self):
            spec = super()._spec()
            for joint in spec.joints:
                joint.frictionloss *= friction_scale
            return spec

    r = robot_setup(robot)[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Scaled(r.path, r.floating_base, "as_loaded", robot)


@pytest.mark.parametrize("robot", ["z1", "talos_reduced"])
def test_mujocos_as_loaded_friction_is_a_constraint_force_within_the_urdfs_friction(robot):
    """MuJoCo as loaded turns each joint's URDF friction into a frictionloss constraint: the force
    left on every such joint (after its URDF damping) stays within ±friction at every state, named per
    joint, and nothing else is left; the same engine with three times the friction is not explained so."""
    if not _installed("mujoco"):
        pytest.skip("mujoco is not installed")
    d = diagnose(_mujoco_as_loaded(robot), robot)
    assert d.verdict == "explained" and d.expected, [f.message for f in d.findings]
    urdf = {j: v["friction"] for j, v in urdf_joint_dynamics(robot_setup(robot)[0].path).items() if v["friction"]}
    bounded = {f.joint: f for f in d.findings if f.kind == "friction_constraint"}
    saturated = {f.joint for f in d.findings if f.kind == "friction"}  # sliding at every state: F sign(q̇) exactly
    assert bounded and set(bounded) | saturated == set(urdf)
    for joint, f in bounded.items():
        assert f.reference_value == urdf[joint] and f.engine_value <= urdf[joint] * (1 + 1e-9)
    tripled = diagnose(_mujoco_as_loaded(robot, friction_scale=3.0), robot)
    assert tripled.verdict == "disagree"
    assert not any(f.kind == "friction_constraint" and f.engine_value > urdf[f.joint] for f in tripled.findings)


@pytest.mark.parametrize("robot", ["tiago_pro", "talos_full_v2"])
def test_mujocos_as_loaded_mimics_of_one_joint_are_solved_together(robot):
    """tiago_pro's and talos_full_v2's grippers: five or six joints <mimic> one finger joint, which has
    URDF damping (tiago_pro: 0.03) or damping and friction (talos: a frictionloss). MuJoCo solves the
    joint equalities and the frictionloss together, so no pair fits alone (each pair's mimicked row
    holds the others' forces): the group is one linear system a state (tiago_pro: one equation a state
    more than forces, so a force off the couplings would not fit), every coupling's force named, the
    friction within ±F, the URDF's damping on the mimicked joint; nothing is left unexplained. talos
    with three times the friction is not explained so (its forces leave the URDF's bound)."""
    if not _installed("mujoco"):
        pytest.skip("mujoco is not installed")
    d = diagnose(_mujoco_as_loaded(robot), robot)
    assert d.verdict == "explained" and d.expected, [f.message for f in d.findings if not f.explained]
    path = robot_setup(robot)[0].path
    mimics = {j.get("name"): j.find("mimic").get("joint") for j in etree.parse(str(path)).iter("joint")
              if j.find("mimic") is not None}
    shared = {m for m in mimics.values() if list(mimics.values()).count(m) > 1}
    assert shared
    assert {j for j, m in mimics.items() if m in shared} <= {f.joint for f in d.findings if f.kind == "mimic_constraint"}
    urdf = urdf_joint_dynamics(path)
    bounded = {f.joint: f for f in d.findings if f.kind == "friction_constraint"}
    damped = {f.joint: f.engine_value for f in d.findings if f.kind == "damping"}
    for joint in shared:
        if urdf[joint]["friction"]:
            assert bounded[joint].engine_value <= urdf[joint]["friction"] * (1 + 1e-9)
            assert f"after the URDF's damping {urdf[joint]['damping']:g} " in bounded[joint].message
        else:
            assert damped[joint] == urdf[joint]["damping"]
    if any(urdf[joint]["friction"] for joint in shared):
        tripled = diagnose(_mujoco_as_loaded(robot, friction_scale=3.0), robot)
        assert tripled.verdict == "disagree"
        assert not any(f.kind == "friction_constraint" and f.engine_value > urdf[f.joint]["friction"] * (1 + 1e-9)
                       for f in tripled.findings)


def test_mujocos_as_loaded_mimic_is_a_constraint_force_along_the_coupling():
    """MuJoCo as loaded on panda: the finger <mimic> is a joint equality, so the fingers' leftover
    force is one force per state along q̇_j - m q̇_i plus each finger's own URDF damping (2 equations a
    state, one unknown a state and 6 in all: a force off the coupling would not fit); the arm's
    damping is named per joint; nothing is left unexplained."""
    if not _installed("mujoco"):
        pytest.skip("mujoco is not installed")
    r = robot_setup("panda")[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        engine = engines.load("mujoco", r.path, r.floating_base, "as_loaded", "panda")
    d = diagnose(engine, "panda")
    assert d.verdict == "explained" and d.expected, [f.message for f in d.findings]
    pairs = [(j.get("name"), j.find("mimic").get("joint")) for j in etree.parse(str(r.path)).iter("joint")
             if j.find("mimic") is not None]
    mimic, fingers = [p[0] for p in pairs], {name for p in pairs for name in p}
    coupled = [f for f in d.findings if f.kind == "mimic_constraint"]
    assert [f.joint for f in coupled] == mimic and coupled[0].engine_value > 0
    urdf = {j: v for j, v in _urdf_damping(r.path).items() if v}
    assert all(f"damping {urdf[j]:.6g} on {j}" in coupled[0].message for j in fingers)
    assert {f.joint: f.engine_value for f in d.findings if f.kind == "damping"} == pytest.approx(
        {j: v for j, v in urdf.items() if j not in fingers}, rel=1e-6)


GEOMETRY = "pybullet_geometry.urdf"


def _box_moments(mass, size):
    """A solid box's principal moments ``m (l_y² + l_z²) / 12, …``."""
    l2 = np.asarray(size, float) ** 2
    return mass / 12 * np.array([l2[1] + l2[2], l2[0] + l2[2], l2[0] + l2[1]])


def _pybullet_as_loaded(cls=None):
    if not _installed("pybullet"):
        pytest.skip("pybullet is not installed")
    from harness.engines.pybullet import PybulletEngine

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return (cls or PybulletEngine)(DATA / GEOMETRY, False, "as_loaded")


def test_pybullets_as_loaded_inertias_are_named_link_by_link_with_their_geometry():
    """PyBullet as loaded (default flags) computes each link's tensor from its collision shapes' bounding
    box, about the URDF's inertial frame (btCompoundShape::calculateLocalInertia): 'arm's one box at its
    inertial frame is the box itself; the welded 'tip's box, off its inertial frame, is a compound's
    bounding box, the compound's collision margin (half the empty shape's side) added on each side; 'bare'
    has no collision geometry: an empty compound, a cube of EMPTY_SHAPE_SIDE; the massless 'sensor' gets
    no tensor. 'arm', 'tip' and 'sensor' are one body: each link is named with its own tensor (taking the
    others as the URDF has them put every change on 'arm', a generic inertia finding)."""
    engine = _pybullet_as_loaded()
    d = diagnose(engine, GEOMETRY)
    assert d.verdict == "explained" and d.expected, [f.message for f in d.findings]
    found = {f.link: f for f in d.findings}
    assert {k: f.kind for k, f in found.items()} == {"arm": "inertia_from_geometry", "tip": "inertia_from_geometry",
                                                     "bare": "inertia_without_geometry", "sensor": "inertia_zeroed"}
    assert all(f.explained for f in d.findings)
    margin = EMPTY_SHAPE_SIDE / 2
    np.testing.assert_allclose(np.diag(found["arm"].engine_value), _box_moments(2, [0.1, 0.2, 0.3]), rtol=1e-9)
    np.testing.assert_allclose(np.diag(found["tip"].engine_value),
                               _box_moments(1, np.array([0.04, 0.06, 0.08]) + 2 * margin), rtol=1e-9)
    cube = 0.5 * EMPTY_SHAPE_SIDE ** 2 / 6
    np.testing.assert_allclose(found["bare"].engine_value, cube * np.eye(3), rtol=1e-9)
    assert not np.any(found["sensor"].engine_value) and "(a massless link)" in found["sensor"].message
    assert "link 'tip' (body 'arm')" in found["tip"].message
    assert f"a {EMPTY_SHAPE_SIDE * 1e3:g} mm cube's m s²/6 = {cube:.6g} kg m²" in found["bare"].message


def test_a_wrong_tensor_on_a_link_without_collision_geometry_is_not_called_the_empty_shapes():
    """The same robot, 'bare's tensor then scaled by 1.5 in PyBullet (changeDynamics): still a cube's,
    but not the empty shape's; a generic inertia finding, not one of PyBullet's known traits."""
    import pybullet as p

    from harness.engines.pybullet import PybulletEngine

    class Scaled(PybulletEngine):
        def _read_links(self, path):
            super()._read_links(path)
            k = self.link_index["bare"]
            self._call(p.changeDynamics, k, localInertiaDiagonal=[1.5 * x for x in self.dyn[k + 1][2]])
            super()._read_links(path)

    d = diagnose(_pybullet_as_loaded(Scaled), GEOMETRY)
    found = {f.link: f.kind for f in d.findings}
    assert found == {"arm": "inertia_from_geometry", "tip": "inertia_from_geometry", "bare": "inertia",
                     "sensor": "inertia_zeroed"}, \
        [f.message for f in d.findings]
    assert d.verdict == "explained" and not d.expected


def test_an_inertia_where_the_urdf_states_none_is_sized_by_the_engines_own():
    """A link whose URDF tensor is zero, its mass at its origin (talos_reduced's sensor frames), given a
    tensor by the engine: its change is 1 relative (against the engine's own size), not 1e-3 / 1e-300."""
    from harness.diagnosis.parameters import _differences

    zero = (0.1, np.zeros(3), np.zeros((3, 3)))
    given = (0.1, np.zeros(3), 1e-3 * np.eye(3))
    assert _differences(zero, given, 1.0, 1e-12)["inertia"] == pytest.approx(1.0)
    urdf = (1.0, np.zeros(3), 2e-3 * np.eye(3))  # a stated tensor stays the scale: half of it changed
    assert _differences(urdf, (1.0, np.zeros(3), 1e-3 * np.eye(3)), 1.0, 1e-12)["inertia"] == pytest.approx(0.5)


def test_a_cause_with_the_same_kinematics_reuses_the_link_poses_and_jacobians_bit_for_bit():
    """predict(like=...) takes the given prediction's kinematic quantities only where the kinematics are
    the same objects (an inertia changed), and they are what computing them again gives, bit for bit;
    a moved joint origin computes its own."""
    from dataclasses import replace

    from harness.diagnosis.findings import KINEMATICS
    from harness.diagnosis.parameters import set_body_inertia
    from harness.diagnosis.prove import Cause, predict, same_kinematics

    _, model, _, states, _ = robot_setup("panda")
    names, leaf = list(QUANTITIES), model.leaf_links
    base = Cause(model)
    like = (base, predict(base, states, names, leaf))
    heavier = set_body_inertia(base, 3, model.body_inertia[3] * 1.01)
    T = model.joints[2].T_parent_joint.copy()
    T[0, 3] += 1e-3  # joint 2's origin 1 mm along x
    moved = base.with_(model=replace(model, joints=[replace(j, T_parent_joint=T) if k == 2 else j
                                                    for k, j in enumerate(model.joints)]))
    assert same_kinematics(heavier, base) and not same_kinematics(moved, base)
    reused, fresh = predict(heavier, states, names, leaf, like=like), predict(heavier, states, names, leaf)
    assert list(reused) == list(fresh) == names
    for k in names:
        assert (reused[k] is like[1][k]) == (k in KINEMATICS)
        assert np.array_equal(reused[k], fresh[k])  # bit for bit (no NaN here)
    assert not np.array_equal(reused["mass_matrix"], like[1]["mass_matrix"])
    own = predict(moved, states, names, leaf, like=like)
    assert all(own[k] is not like[1][k] for k in KINEMATICS)
    assert not np.array_equal(own["link_position"], like[1]["link_position"])  # a translation: the same rotations
    assert not np.array_equal(own["jacobian"], like[1]["jacobian"])
