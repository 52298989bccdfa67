"""Every rule of CONVENTIONS.md, checked on every installed engine through its adapter.

The cross-engine agreement tests show that engines agree with each other; these show that what
they agree on is the documented convention (a convention error shared by all would pass those).
"""

from __future__ import annotations

import warnings
from xml.etree import ElementTree

import numpy as np
import pytest

import reference as rd
from harness import engines
from harness.engines.base import urdf_rigid_bodies
from models.catalog import get

INSTALLED = [e for e, v in engines.available().items() if v]
TOL = 1e-9  # exact statements about O(1) numbers, through double-precision engines
# engines without an energy call (the rules on energies cannot be checked on them)
NO_ENERGY = {"pybullet": "PyBullet has no call for kinetic or potential energy",
             "idyntree": "iDynTree has no call for kinetic or potential energy"}


def load(engine, robot):
    r = get(robot)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return engines.load(engine, r.path, r.floating_base, robot=robot)


def rotated_base_state(eng):
    """Base at p = (0.3, -0.2, 0.5), turned 90° about world z: quaternion (0, 0, sin 45°, cos 45°)."""
    q = rd.neutral_configuration(eng.model)
    q[:3] = [0.3, -0.2, 0.5]
    q[3:7] = [0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)]
    return q, np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def skip_without_energies(eng):
    if eng.name in NO_ENERGY:
        pytest.skip(NO_ENERGY[eng.name])


@pytest.mark.parametrize("engine", sorted(NO_ENERGY))
def test_engines_without_energies_still_say_so(engine):
    """The energy skips' reason is true today: the adapter refuses both energies as unsupported."""
    if engine not in INSTALLED:
        pytest.skip(f"{engine} is not installed")
    eng = load(engine, "panda")
    q = rd.neutral_configuration(eng.model)
    with pytest.raises(engines.Unsupported):
        eng.kinetic_energy(q, np.zeros(eng.nv))
    with pytest.raises(engines.Unsupported):
        eng.potential_energy(q)


@pytest.fixture(scope="module", params=INSTALLED)
def solo(request):
    return load(request.param, "solo12")


def document_depth_first(path):
    """The movable joints in the convention's order, from the URDF text alone (ElementTree, not the
    reference's reader): depth first from the root link, children in document order."""
    joints = ElementTree.parse(path).getroot().findall("joint")
    children: dict[str, list] = {}
    for j in joints:
        children.setdefault(j.find("parent").get("link"), []).append(j)
    root, = set(children) - {j.find("child").get("link") for j in joints}

    def visit(link):
        for j in children.get(link, []):
            if j.get("type") != "fixed":
                yield j.get("name")
            yield from visit(j.find("child").get("link"))

    return list(visit(root))


def test_joint_order_and_dimensions(solo):
    assert solo.joint_names == ["root_joint"] + document_depth_first(get("solo12").path)
    assert (solo.nq, solo.nv) == (19, 18)


def test_free_flyer_position_and_xyzw_quaternion(solo):
    q, R = rotated_base_state(solo)
    T = solo.link_poses(q)[solo.model.root_link]
    np.testing.assert_allclose(T[:3, :3], R, atol=TOL)
    np.testing.assert_allclose(T[:3, 3], q[:3], atol=TOL)


def test_base_velocity_in_base_frame_and_jacobian_angular_first(solo):
    """v[:3] moves the base origin along R v (base frame), v[3:6] turns it about R ω: the world
    Jacobian of the base link has R in its linear rows for v[:3] and in its angular rows for v[3:6]."""
    q, R = rotated_base_state(solo)
    J = solo.jacobian(q, solo.model.root_link, "world")
    np.testing.assert_allclose(J[3:, :3], R, atol=TOL)  # rows [ω; v]: v rows last
    np.testing.assert_allclose(J[:3, 3:6], R, atol=TOL)
    np.testing.assert_allclose(J[:3, :3], 0, atol=TOL)


def test_gravity_and_its_generalized_force_on_the_base(solo):
    """gravity(q) = ∂P/∂q with g = (0, 0, -9.81): on the base's linear coordinates (base frame)
    it is Rᵀ (0, 0, m 9.81), m the robot's total mass."""
    q, R = rotated_base_state(solo)
    m = solo.model.mass
    np.testing.assert_allclose(solo.gravity(q)[:3], R.T @ np.array([0, 0, m * 9.81]), atol=TOL * m)


def test_potential_energy_rises_with_height(solo):
    q, _ = rotated_base_state(solo)
    skip_without_energies(solo)
    P0 = solo.potential_energy(q)
    q[2] += 0.1
    assert solo.potential_energy(q) - P0 == pytest.approx(solo.model.mass * 9.81 * 0.1, rel=TOL)


@pytest.mark.parametrize("engine", INSTALLED)
def test_continuous_joint_is_one_angle(engine):
    eng = load(engine, "double_pendulum_continuous")
    assert eng.nq == eng.nv == 2
    q = np.array([0.4, -1.1])
    P, P2 = eng.link_poses(q), eng.link_poses(q + 2 * np.pi)
    assert max(np.abs(P[k] - P2[k]).max() for k in P) < TOL


@pytest.mark.parametrize("engine", INSTALLED)
def test_every_link_has_a_pose_including_fused_ones(engine):
    """panda's link8 and hand links are welded by fixed joints: each URDF link's pose is its body's
    pose composed with the URDF's fixed-joint origins (read from the URDF, not the reference)."""
    eng = load(engine, "panda")
    poses = eng.link_poses(rd.random_configuration(eng.model, np.random.default_rng(7)))
    assert set(poses) == {link.get("name") for link in ElementTree.parse(get("panda").path).getroot().findall("link")}
    frames = urdf_rigid_bodies(get("panda").path, eng.model.root_link)
    fused = [link for link, (head, _, _) in frames.items() if head != link]
    assert len(fused) >= 3  # link8, hand, and the fingers' parent frames: the rule is exercised
    for link, (head, T_head_link, _) in frames.items():
        np.testing.assert_allclose(poses[link], poses[head] @ T_head_link, atol=TOL, err_msg=link)


def test_local_jacobian_is_the_world_one_in_link_axes(solo):
    """``frame="local"``: [ω; v] of the link origin in its own axes, i.e. Rᵀ on both halves of the
    world-axes Jacobian (R the link's orientation)."""
    rng = np.random.default_rng(11)
    q = rd.random_configuration(solo.model, rng)
    link = solo.model.leaf_links[0]
    world, local = solo.jacobian(q, link, "world"), solo.jacobian(q, link, "local")
    R = solo.link_poses(q)[link][:3, :3]
    np.testing.assert_allclose(local, np.vstack([R.T @ world[:3], R.T @ world[3:]]), atol=TOL)


def test_minus_quaternion_is_the_same_rotation(solo):
    """``q`` and ``-q`` are the same base orientation: same poses and mass matrix."""
    q, _ = rotated_base_state(solo)
    q[3:7] = [0.1, -0.3, 0.5, 0.8] / np.linalg.norm([0.1, -0.3, 0.5, 0.8])
    flipped = q.copy()
    flipped[3:7] *= -1
    P, Pf = solo.link_poses(q), solo.link_poses(flipped)
    assert max(np.abs(P[k] - Pf[k]).max() for k in P) < TOL
    np.testing.assert_allclose(solo.mass_matrix(flipped), solo.mass_matrix(q), atol=TOL)


def test_kinetic_energy_is_half_v_M_v(solo):
    """``kinetic_energy = ½ q̇ᵀ M q̇`` with the engine's own M (an energy in another velocity frame,
    e.g. world axes for the base, would differ on a turned, moving base)."""
    rng = np.random.default_rng(13)
    q, v = rd.random_configuration(solo.model, rng), rng.normal(size=solo.nv)
    skip_without_energies(solo)
    K = solo.kinetic_energy(q, v)
    assert K == pytest.approx(0.5 * v @ solo.mass_matrix(q) @ v, rel=TOL)


@pytest.mark.parametrize("engine", INSTALLED)
def test_every_adapter_says_what_it_converts(engine):
    """The report's "what each adapter converts" reads ``converts``: one sentence each."""
    converts = engines.engine_class(engine).converts
    assert converts and all(isinstance(c, str) and c.endswith(".") for c in converts)


@pytest.mark.parametrize("engine", INSTALLED)
def test_no_damping_or_armature_in_aligned_mode(engine):
    """z1's URDF has joint damping and friction: in aligned mode M a + b = τ holds exactly."""
    eng = load(engine, "z1")
    rng = np.random.default_rng(5)
    q = rd.random_configuration(eng.model, rng)
    v, tau = rng.normal(size=(2, eng.nv))
    a = eng.forward_dynamics(q, v, tau)
    residual = eng.mass_matrix(q) @ a + eng.bias(q, v) - tau
    assert np.abs(residual).max() < 1e-9 * max(1.0, np.abs(tau).max())
    ref = load("reference", "z1")
    np.testing.assert_allclose(eng.mass_matrix(q), ref.mass_matrix(q), atol=1e-9)  # no armature on the diagonal


@pytest.mark.parametrize("engine", INSTALLED)
def test_links_without_inertial_are_massless(engine):
    """g1's imu and camera links have no <inertial>: the engine's imported body masses match the URDF's."""
    eng = load(engine, "g1_29dof_rev_1_0")
    ref = load("reference", "g1_29dof_rev_1_0").body_parameters()
    mine = eng.body_parameters()
    for body, p in ref.items():
        assert mine[body]["mass"] == pytest.approx(p["mass"], rel=1e-12, abs=1e-12), body
