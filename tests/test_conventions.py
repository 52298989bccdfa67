"""Every rule of CONVENTIONS.md, checked on every installed engine through its adapter.

The cross-engine agreement tests show that engines agree with each other; these show that what
they agree on is the documented convention (a convention error shared by all would pass those).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import reference as rd
from harness import engines
from models.catalog import get

INSTALLED = [e for e, v in engines.available().items() if v]
TOL = 1e-9  # exact statements about O(1) numbers, through double-precision engines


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


@pytest.fixture(scope="module", params=INSTALLED)
def solo(request):
    return load(request.param, "solo12")


def test_joint_order_and_dimensions(solo):
    model = rd.load_urdf(get("solo12").path, floating_base=True)
    assert solo.joint_names == model.joint_names  # depth first, document order, root_joint first
    assert (solo.nq, solo.nv) == (model.nv + 1, model.nv) == (19, 18)


def test_free_flyer_position_and_xyzw_quaternion(solo):
    q, R = rotated_base_state(solo)
    T = solo.link_poses(q)[solo.model.root_link]
    np.testing.assert_allclose(T[:3, :3], R, atol=TOL)
    np.testing.assert_allclose(T[:3, 3], q[:3], atol=TOL)


def test_base_velocity_in_base_frame_and_jacobian_angular_first(solo):
    """v[:3] moves the base origin along R v (base frame), v[3:6] turns it about R ω: the world
    Jacobian of the base link has R in its linear rows for v[:3] and in its angular rows for v[3:6]."""
    q, R = rotated_base_state(solo)
    try:
        J = solo.jacobian(q, solo.model.root_link, "world")
    except engines.Unsupported:
        pytest.skip(f"{solo.name} has no Jacobian")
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
    try:
        P0 = solo.potential_energy(q)
    except engines.Unsupported:
        pytest.skip(f"{solo.name} has no potential energy")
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
def test_every_link_has_a_pose(engine):
    eng = load(engine, "panda")
    assert set(eng.link_poses(rd.neutral_configuration(eng.model))) == set(eng.model.link_names)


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
    try:
        mine = eng.body_parameters()
    except engines.Unsupported:
        pytest.skip(f"{engine} does not report imported parameters")
    for body, p in ref.items():
        assert mine[body]["mass"] == pytest.approx(p["mass"], rel=1e-12, abs=1e-12), body
